//! `gate`: the event gate. Reads ψ every tick, sends a new torque to the actuator only
//! when the trigger rule fires.

fn main() {
    runtime::cli::main(
        "gate",
        "The event gate (trigger rules eq. 34–35, fixed, periodic) as a stack process: reads ψ on \
         arm/controller/command and publishes arm/gate/actuation only on events.",
        |scenario, stack| -> anyhow::Result<_> { Ok(trigger::process::run(scenario, &stack.domain, stack.clock)?) },
    )
}
