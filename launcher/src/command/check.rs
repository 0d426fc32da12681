//! `arm check`: everything a launch checks, before a single process starts; with
//! `--plant-cmd`, the driver's own check of its device table too.

use std::time::Duration;

#[derive(Debug, clap::Args)]
pub(super) struct CheckArgs {
    #[command(flatten)]
    pub(super) scenario: runtime::cli::ScenarioArgs,
    /// Also ask this plant driver (its command line, as `arm run --plant-cmd` takes it) to
    /// check the scenario and its own device table (`[device.NAME]`): it runs with the
    /// scenario's arguments and `--check`, opens nothing, and says whether they are valid
    #[arg(long, value_name = "CMD")]
    pub(super) plant_cmd: Option<String>,
}

/// How long a driver's `--check` may take: it reads a file and opens nothing.
const DRIVER_CHECK_BOUND: Duration = Duration::from_secs(30);

pub(super) fn check(a: &CheckArgs) -> anyhow::Result<()> {
    match crate::validate::scenario_file(&a.scenario)? {
        crate::validate::Checked::Chain(chain) => {
            if a.plant_cmd.is_some() {
                anyhow::bail!(
                    "--plant-cmd: a chain's plant is its bus host, which reads every joint's table itself; \
                     `arm check --plant-cmd` asks a one-joint scenario's driver"
                );
            }
            let names: Vec<&str> = chain.joints.iter().map(|j| j.name.as_str()).collect();
            runtime::say!(
                "arm check: {}: a valid chain of {} joints ({}), each joint's reference run stays finite",
                a.scenario.config.display(),
                names.len(),
                names.join(", ")
            );
        }
        crate::validate::Checked::One(_) => {
            runtime::say!("arm check: {}: valid, and the reference run stays finite", a.scenario.config.display());
            if let Some(line) = &a.plant_cmd {
                ask_the_driver(line, &a.scenario)?;
            }
        }
    }
    Ok(())
}

/// Runs the driver `line` with the scenario's arguments and `--check` (its stderr is
/// this command's), at most [`DRIVER_CHECK_BOUND`]; Ok when it says the scenario is valid.
fn ask_the_driver(line: &str, scenario: &runtime::cli::ScenarioArgs) -> anyhow::Result<()> {
    let config = runtime::cli::find(&scenario.config)?;
    let mut cmd = crate::run::command_line(line);
    cmd.arg("--config").arg(&config).args(scenario.overrides.to_args()).arg("--check");
    let mut child = cmd.spawn().map_err(|e| anyhow::anyhow!("--plant-cmd: starting {line:?}: {e}"))?;
    let Some(status) = crate::shutdown::wait_for(&mut child, DRIVER_CHECK_BOUND) else {
        crate::shutdown::stop(&mut child, crate::shutdown::GRACE, std::thread::sleep);
        anyhow::bail!("--plant-cmd: {line:?} gave no answer to --check within {} s", DRIVER_CHECK_BOUND.as_secs());
    };
    if !status.success() {
        anyhow::bail!("--plant-cmd: the driver {line:?} refused the scenario ({status}): its reason is above");
    }
    runtime::say!("arm check: the driver {line:?} accepts it");
    Ok(())
}
