//! `gate`: the event gate. Reads ψ every tick, sends a new torque to the actuator only
//! when the trigger rule fires.

use clap::Parser;
use runtime::cli::StackArgs;

/// The event-trigger gate (eq. 34–35, fixed, periodic) as a stack process.
///
/// Reads ψ on arm/controller/command and publishes arm/gate/actuation only on events.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[command(flatten)]
    stack: StackArgs,
}

fn main() {
    let args = Args::parse();
    let run = || -> anyhow::Result<_> {
        let scenario = args.stack.scenario()?;
        Ok(gate::process::run(&scenario, &args.stack.domain, args.stack.clock)?)
    };
    runtime::cli::exit("gate", run());
}
