//! `controller`: reads the plant state, runs one step of the law per tick, publishes ψ.

use clap::{CommandFactory, FromArgMatches};
use controller::process::ControllerArgs;

const ABOUT: &str = "The predefined-time adaptive neural controller (eq. 10–33) as a stack process: reads \
                     arm/plant/state, publishes ψ and the law's intermediate values on arm/controller/command, \
                     one command per state.";

fn main() {
    runtime::hangup::install();
    let args = ControllerArgs::from_arg_matches(&ControllerArgs::command().about(ABOUT).get_matches())
        .unwrap_or_else(|e| e.exit());
    let outcome = args.stack.scenario().map_err(anyhow::Error::from).and_then(|scenario| {
        let resume = args.resume.then_some(args.resume_wait_s);
        Ok(controller::process::run(&scenario, &args.stack.domain, args.stack.clock, resume)?)
    });
    runtime::cli::exit("controller", outcome)
}
