//! `plant`: the simulated arm (SPEC §1) as a stack process. A hardware driver's main
//! looks the same with its own [`plant::Driver`].

fn main() {
    plant::cli::main(|scenario, _args| Ok(plant::SimulatedArm::new(scenario)))
}
