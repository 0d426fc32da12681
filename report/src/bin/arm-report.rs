//! `arm report` (the program arm-report): the paper's figures and the comparison report;
//! the code is `report::report_cli`.

fn main() -> std::process::ExitCode {
    runtime::cli::tool_main("arm report", report::report_cli::run)
}
