//! `arm check`: everything a launch checks, before a single process starts.

#[derive(Debug, clap::Args)]
pub(super) struct CheckArgs {
    #[command(flatten)]
    pub(super) scenario: runtime::cli::ScenarioArgs,
}

pub(super) fn check(a: &CheckArgs) -> anyhow::Result<()> {
    match crate::validate::scenario_file(&a.scenario)? {
        crate::validate::Checked::Chain(chain) => {
            let names: Vec<&str> = chain.joints.iter().map(|j| j.name.as_str()).collect();
            eprintln!(
                "arm check: {}: a valid chain of {} joints ({}), each joint's reference run stays finite",
                a.scenario.config.display(),
                names.len(),
                names.join(", ")
            );
        }
        crate::validate::Checked::One(_) => {
            eprintln!("arm check: {}: valid, and the reference run stays finite", a.scenario.config.display());
        }
    }
    Ok(())
}
