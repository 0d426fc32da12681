//! Pictures and comparisons of runs: the paper's figures (Section 3) drawn from the
//! in-process reference, and the Pareto front of a parameter sweep.

pub mod chart;
pub mod pareto;
pub mod report_cli;
pub mod sweep;
pub mod sweep_cli;
