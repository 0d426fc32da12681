//! `arm bench` (the program arm-bench): the event-triggered control bench; the code is
//! `report::bench_cli`.

fn main() -> std::process::ExitCode {
    runtime::cli::tool_main("arm bench", report::bench_cli::run)
}
