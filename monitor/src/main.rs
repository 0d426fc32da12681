//! `monitor`: reads all three services, counts the traffic, computes the trigger and
//! tracking statistics with the same code as `sim`, prints a live line and a report.

fn main() {
    runtime::hangup::install();
    use clap::Parser;
    let args = monitor::process::MonitorArgs::parse();
    runtime::cli::exit("monitor", monitor::process::run(&args));
}
