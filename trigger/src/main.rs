//! `gate`: the event gate. Reads ψ every tick, sends a new torque to the actuator only
//! when the trigger rule fires.

use runtime::cli::Serve;

fn main() {
    runtime::cli::main(
        "gate",
        "The event gate (trigger rules eq. 34–35, fixed, periodic) as a stack process: reads ψ on \
         arm/controller/command and publishes arm/gate/actuation only on events; with --domains, one gate for \
         every joint of a chain.",
        |serve, stack| -> anyhow::Result<_> {
            Ok(match serve {
                Serve::One(scenario) => trigger::process::run(scenario, &stack.domain, stack.clock)?,
                Serve::Chain(chain, domains) => trigger::process::run_chain(chain, domains, stack.clock)?,
            })
        },
    )
}
