//! `plant-dynamixel`: the plant process with a Dynamixel servo as its joint. The same
//! arguments as `plant`, and the serial port.

use clap::{CommandFactory, FromArgMatches};
use dynamixel::DynamixelArm;
use plant::cli::PlantArgs;
use plant::DriverError;

#[derive(Debug, clap::Parser)]
#[command(version)]
struct Args {
    #[command(flatten)]
    plant: PlantArgs,
    /// Serial port of the bus, e.g. /dev/ttyUSB0 (overrides dynamixel.port)
    #[arg(long)]
    port: Option<String>,
    /// How long to wait for a status packet beyond its transfer time, ms, in (0, 1000]
    /// (overrides dynamixel.reply_timeout_ms: a slow USB adapter or a loaded host)
    #[arg(long, value_name = "MS", value_parser = dynamixel::params::reply_timeout_ms)]
    reply_timeout_ms: Option<f64>,
    /// Retries of a transaction before the plant stops on the fault, 0–10 (overrides
    /// dynamixel.retries)
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(0..=10))]
    retries: Option<u32>,
}

const ABOUT: &str = "A Dynamixel X-series servo in current control as the plant of the stack: reads \
                     Present Current..Position every tick, writes Goal Current on events only, arms the Bus \
                     Watchdog, and turns the torque off on every way out. Settings: the scenario's [dynamixel].";

fn main() {
    let args = Args::from_arg_matches(&Args::command().about(ABOUT).get_matches()).unwrap_or_else(|e| e.exit());
    let outcome = plant::cli::run(&args.plant, |scenario, _| {
        let mut d =
            dynamixel::DynamixelParams::from_scenario(scenario).map_err(|e| DriverError::stop(e.to_string()))?;
        d.reply_timeout_ms = args.reply_timeout_ms.unwrap_or(d.reply_timeout_ms);
        d.retries = args.retries.unwrap_or(d.retries);
        let port = args.port.clone().or_else(|| d.port.clone()).ok_or_else(|| {
            DriverError::stop("no serial port: pass --port (e.g. /dev/ttyUSB0) or set dynamixel.port in the scenario")
        })?;
        if let Some(warning) = dynamixel::latency_timer_warning(&port) {
            runtime::say!("plant: warning: {warning}");
        }
        DynamixelArm::open(&d, &port)
    });
    runtime::cli::exit("plant", outcome);
}
