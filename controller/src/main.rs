//! `controller`: reads the plant state, runs one step of the law per tick, publishes ψ.

use clap::Parser;
use runtime::cli::StackArgs;

/// The predefined-time adaptive neural controller (eq. 10–33) as a stack process.
///
/// Reads arm/plant/state, publishes ψ and the law's intermediate values on
/// arm/controller/command, one command per state.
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
        Ok(controller::process::run(&scenario, &args.stack.domain, args.stack.clock)?)
    };
    runtime::cli::exit("controller", run());
}
