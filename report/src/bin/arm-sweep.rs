//! `arm sweep` (the program arm-sweep): a trade-off sweep of the law's parameters; the code
//! is `report::sweep_cli`.

fn main() -> std::process::ExitCode {
    runtime::cli::tool_main("arm sweep", report::sweep_cli::run)
}
