//! `recover`: finishes the records of a run whose monitor died (the launcher runs it).

use std::path::PathBuf;

use clap::Parser;

/// Finishes the records in DIR after the monitor died: drops a row cut in the middle,
/// rewrites run.mcap so a standard reader opens it, and writes summary.json from the
/// rows, marked incomplete.
#[derive(Debug, Parser)]
#[command(version)]
pub struct Args {
    /// The run's records directory (launch.sh --out)
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The run's scenario, for the statistics' bounds (Tc, h)
    #[command(flatten)]
    pub scenario: runtime::cli::ScenarioArgs,
}

/// Finishes the records `args` names; the summary it wrote.
pub fn run(args: &Args) -> anyhow::Result<crate::Summary> {
    let scenario = args.scenario.load()?;
    let got = crate::records::recover(&args.out, &scenario)?;
    runtime::say!(
        "recover: {}: {} ticks and {} events from the rows, {} MCAP messages kept, {} cut row(s) dropped; summary.json marked incomplete",
        args.out.display(),
        got.summary.ticks,
        got.summary.events,
        got.mcap_messages,
        got.cut_rows
    );
    Ok(got.summary)
}
