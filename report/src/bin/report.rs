//! `report`: the paper's figures and the comparison report (also `arm report`; the code
//! is `report::report_cli`).

fn main() {
    report::report_cli::main()
}
