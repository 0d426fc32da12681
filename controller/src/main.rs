//! `controller`: reads the plant state, runs one step of the law per tick, publishes ψ.

fn main() {
    runtime::cli::main(
        "controller",
        "The predefined-time adaptive neural controller (eq. 10–33) as a stack process: reads \
         arm/plant/state, publishes ψ and the law's intermediate values on arm/controller/command, \
         one command per state.",
        |scenario, stack| -> anyhow::Result<_> { Ok(controller::process::run(scenario, &stack.domain, stack.clock)?) },
    )
}
