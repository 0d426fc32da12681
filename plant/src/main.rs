//! `plant`: the simulated arm (SPEC §1) as a stack process. A hardware driver's main
//! looks the same with its own [`plant::Driver`].

fn main() {
    plant::cli::main(|scenario, args| {
        let arm = plant::SimulatedArm::new(scenario);
        // Realtime: each torque acts from the instant it arrived (the measured transport
        // delay), not from the next sample; stepped: the reference's zero-order hold.
        Ok(match args.stack.clock {
            protocol::Clock::Realtime => arm.switching_on_arrival(),
            protocol::Clock::Stepped => arm,
        })
    })
}
