//! `replay-plant --records RUN_DIR [plant options]`: a plant process that publishes a
//! run's recorded joint states, one per tick, instead of reading a joint
//! ([`replay::processes::Replaying`]). `arm replay --processes` runs it in the stepped
//! clock under the real controller, gate and monitor.

use std::path::PathBuf;

use clap::Parser;

/// Plays a run's recorded joint states back as the plant of a stack (stepped clock).
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// The records directory whose states to play back
    #[arg(long, value_name = "RUN_DIR")]
    records: PathBuf,
    #[command(flatten)]
    plant: plant::cli::PlantArgs,
}

fn main() {
    let args = Args::parse();
    let outcome = match replay::Recorded::read(&args.records) {
        Ok(rec) => plant::cli::run(&args.plant, |scenario, _| {
            replay::processes::Replaying::new(&rec, scenario.ticks(), scenario.h_s())
        })
        .map_err(anyhow::Error::from),
        Err(e) => Err(anyhow::Error::from(e)),
    };
    runtime::cli::exit("plant", outcome);
}
