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
    if args.joints.serves_a_chain() {
        let outcome = match args.resume {
            true => Err(anyhow::anyhow!("--resume restarts the controller of one stack, not of a chain (--domains)")),
            false => args.stack.chain(&args.joints).map_err(anyhow::Error::from).and_then(|(chain, domains)| {
                Ok(controller::process::run_chain(&chain, &domains, args.stack.clock)?)
            }),
        };
        runtime::cli::exit("controller", outcome)
    }
    let outcome = args.stack.scenario().map_err(anyhow::Error::from).and_then(|scenario| {
        let resume = args.resume.then_some(args.resume_wait_s);
        Ok(controller::process::run(&scenario, &args.stack.domain, args.stack.clock, resume)?)
    });
    runtime::cli::exit("controller", outcome)
}
