//! `sim`: the in-process reference run of a scenario.

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use monitor::records::{RunRecorder, TraceWriter};
use protocol::{Overrides, Scenario};

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("sim: error: {e:#}");
        std::process::exit(1);
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let scenario = Scenario::load(&args.config, &args.overrides)?;
    if args.check {
        return Ok(());
    }

    let mut trace = match &args.csv {
        Some(path) => Some(TraceWriter::new(BufWriter::new(
            File::create(path).with_context(|| format!("creating --csv {}", path.display()))?,
        ))),
        None => None,
    };
    let mut records = match &args.out {
        Some(dir) => Some(RunRecorder::create(dir).with_context(|| format!("creating records in --out {}", dir.display()))?),
        None => None,
    };
    let mut replay = sim::MessageReplay::default();
    let mut write_error: Option<anyhow::Error> = None;
    let start = std::time::Instant::now();
    let summary = sim::run(&scenario, |r| {
        if write_error.is_some() {
            return;
        }
        let result = (|| -> anyhow::Result<()> {
            if let Some(w) = trace.as_mut() {
                w.write(r).context("writing the --csv trace")?;
            }
            if let Some(rec) = records.as_mut() {
                let m = replay.next(r);
                rec.state(&m.state)?;
                rec.command(&m.command)?;
                if let Some(a) = &m.actuation {
                    rec.actuation(a)?;
                }
                rec.trace_row(r)?;
            }
            Ok(())
        })();
        write_error = result.err();
    });
    let elapsed = start.elapsed();
    if let Some(e) = write_error {
        return Err(e);
    }
    if let (Some(w), Some(path)) = (trace.as_mut(), &args.csv) {
        w.flush().with_context(|| format!("writing --csv {}", path.display()))?;
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&summary)?;
        std::fs::write(path, text + "\n").with_context(|| format!("writing --json {}", path.display()))?;
    }
    if let Some(rec) = records {
        rec.finish(&summary).context("finishing the records in --out")?;
    }
    if !args.quiet {
        print!("{}", monitor::report::render(&summary));
        println!("run          {} ticks in {:.1} ms (in-process reference)", summary.ticks, elapsed.as_secs_f64() * 1e3);
    }
    Ok(())
}

/// The in-process reference run: plant, controller and trigger gate composed in lockstep
/// (SPEC §5), the run the multi-process stack must equal in stepped mode.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// Scenario file (TOML; see config/)
    #[arg(long, default_value = "config/paper-tc3.toml")]
    config: PathBuf,
    #[command(flatten)]
    overrides: Overrides,
    /// Write one CSV row per tick here
    #[arg(long, value_name = "FILE")]
    csv: Option<PathBuf>,
    /// Write the run summary (JSON) here
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Write every record of the run into this directory: summary.json, trace.csv,
    /// events.csv and run.mcap (Foxglove, PlotJuggler)
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print nothing on success
    #[arg(long, short)]
    quiet: bool,
    /// Only load and validate the scenario (with the overrides), then exit
    #[arg(long)]
    check: bool,
}
