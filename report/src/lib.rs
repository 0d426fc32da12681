//! Pictures and comparisons of runs: the paper's figures (Section 3) drawn from the
//! in-process reference, the Pareto front of a parameter sweep, and the event-triggered
//! control bench (`arm bench`).

pub mod bench;
pub mod bench_cli;
pub mod bench_report;
pub mod chart;
pub mod pareto;
pub mod report_cli;
pub mod sweep;
pub mod sweep_cli;
