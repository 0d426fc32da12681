//! What `arm check` checks, and `arm run` checks before it starts a single process: one
//! function for both, so a file `arm check` refuses never starts a stack (a chain whose
//! bus host would exit at once, with every joint's stack up at SCHED_FIFO).

use protocol::chain::Chain;
use protocol::Scenario;
use runtime::cli::ScenarioArgs;

/// A scenario file that passed every check.
#[allow(clippy::large_enum_variant, reason = "one value a command, made once: its size costs nothing")]
pub enum Checked {
    One(Scenario),
    Chain(Chain),
}

/// The file of `args` (with its overrides) read, validated, each scenario's reference run
/// finite, and each device section checked by its own crate's rules; the error names the
/// joint, the key and the rule.
pub fn scenario_file(args: &ScenarioArgs) -> anyhow::Result<Checked> {
    let path = runtime::cli::find(&args.config)?;
    let overrides = &args.overrides;
    if let Some(chain) = Chain::from_file(&path, &|raw| overrides.apply(raw))? {
        for j in &chain.joints {
            let joint = |e: &dyn std::fmt::Display| anyhow::anyhow!("joint {} (id {}): {e}", j.name, j.id);
            sim::check_finite(&j.scenario).map_err(|e| joint(&format!("{e:#}")))?;
            devices(&j.scenario).map_err(|e| joint(&e))?;
        }
        return Ok(Checked::Chain(chain));
    }
    let scenario = args.load()?;
    sim::check_finite(&scenario)?;
    devices(&scenario)?;
    Ok(Checked::One(scenario))
}

/// The device sections a scenario carries, each typed and checked by its device's crate
/// (the contract does not know them).
fn devices(scenario: &Scenario) -> anyhow::Result<()> {
    if scenario.dynamixel().is_some() {
        dynamixel::DynamixelParams::from_scenario(scenario)?;
    }
    Ok(())
}

/// A chain of servos to be driven by the bus host without a serial port to drive them
/// on: the words of the refusal. (A `--plant-cmd` brings its own port, an emulator's.)
pub fn missing_port(chain: &Chain) -> Option<String> {
    let servos = chain.joints.iter().filter(|j| j.scenario.dynamixel().is_some()).count();
    if servos == 0 {
        return None;
    }
    let port = chain
        .joints
        .iter()
        .find_map(|j| dynamixel::DynamixelParams::from_scenario(&j.scenario).ok().and_then(|d| d.port));
    port.is_none().then(|| {
        format!(
            "a chain of {servos} servos and no serial port: set dynamixel.port (e.g. \"/dev/ttyUSB0\") in the chain \
             file, or run an emulated bus with --plant-cmd (docs/bus.md)"
        )
    })
}
