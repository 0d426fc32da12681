//! `monitor`: reads all three services, counts the traffic, computes the trigger and
//! tracking statistics with the same code as `sim`, prints a live line and a report.

fn main() {
    runtime::hangup::install();
    use clap::Parser;
    let args = monitor::process::MonitorArgs::parse();
    let outcome = match args.joints.serves_a_chain() {
        true => monitor::process::run_chain(&args),
        false => monitor::process::run_recording(&args),
    };
    match outcome {
        // The run went through; its records did not all reach the disk.
        Ok((runtime::LoopEnd::Finished, Some(why))) => {
            runtime::say!("monitor: cpu {:.3} s", runtime::cli::cpu_seconds());
            runtime::say!("monitor: {why}");
            std::process::exit(protocol::services::EXIT_RECORDS_LOST);
        }
        outcome => runtime::cli::exit("monitor", outcome.map(|(end, _)| end)),
    }
}
