//! `sweep`: a trade-off sweep of the law's parameters (also `arm sweep`; the code is
//! `report::sweep_cli`).

fn main() {
    report::sweep_cli::main()
}
