//! `arm sim`: the in-process reference run of a scenario.

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use monitor::records::TraceWriter;
use runtime::cli::ScenarioArgs;

pub fn run(args: &Args) -> anyhow::Result<()> {
    let scenario = args.scenario.load()?;
    if !(args.actuation_delay_us.is_finite() && args.actuation_delay_us >= 0.0) {
        anyhow::bail!("--actuation-delay-us = {}: must be a delay of 0 µs or more", args.actuation_delay_us);
    }
    if args.actuation_delay_us > 0.0 && args.out.is_some() {
        anyhow::bail!("--actuation-delay-us: not with --out (the records are the reference's); use --csv or --json");
    }
    if args.check {
        crate::check_finite(&scenario)?;
        return Ok(());
    }

    let mut trace = match &args.csv {
        Some(path) => Some(TraceWriter::new(
            BufWriter::new(File::create(path).with_context(|| format!("creating --csv {}", path.display()))?),
            scenario.h_s(),
            scenario.controller().law,
        )),
        None => None,
    };
    let mut write_error: Option<anyhow::Error> = None;
    let start = std::time::Instant::now();
    let mut on_tick = |r: &monitor::records::TickRecord| {
        if let (Some(w), None) = (trace.as_mut(), write_error.as_ref()) {
            if let Err(e) = w.write(r) {
                write_error = Some(anyhow::Error::new(e).context("writing the --csv trace"));
            }
        }
    };
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating --out {}", dir.display()))?;
        let config = runtime::cli::find(&args.scenario.config)?;
        let exe = std::env::current_exe().unwrap_or_default();
        let manifest = monitor::manifest::Manifest::new(&scenario, &config, protocol::Clock::Stepped, &[("sim", &exe)]);
        manifest.write(dir).with_context(|| format!("writing the manifest into --out {}", dir.display()))?;
    }
    let summary = match &args.out {
        Some(dir) => crate::run_recorded(&scenario, dir, &mut on_tick)
            .with_context(|| format!("writing the records in --out {}", dir.display()))?,
        None if args.actuation_delay_us > 0.0 => crate::run_delayed(
            &scenario,
            args.actuation_delay_us / 1e6,
            |x| x,
            |u| u,
            |r| {
                on_tick(r);
                true
            },
        ),
        None => crate::run(&scenario, &mut on_tick),
    };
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
    if !args.quiet {
        print!("{}", monitor::report::render(&summary));
        println!(
            "run          {} ticks in {:.1} ms (in-process reference)",
            summary.ticks,
            elapsed.as_secs_f64() * 1e3
        );
    }
    Ok(())
}

/// The in-process reference run: plant, controller and trigger gate composed in lockstep
/// (SPEC §5), the run the multi-process stack must equal in stepped mode.
#[derive(Debug, Parser)]
#[command(version)]
pub struct Args {
    #[command(flatten)]
    scenario: ScenarioArgs,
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
    /// Only load and validate the scenario (with the overrides), and run its first
    /// 200 000 ticks in-process to check that the loop stays finite, then exit
    #[arg(long)]
    check: bool,
    /// A transport delay, µs: each event's torque acts this long into its interval, as on
    /// a realtime stack (whose simulated arm switches the torque when the actuation
    /// arrives). 0: the reference, whose torque holds from the sample (stepped)
    #[arg(long, value_name = "US", default_value_t = 0.0)]
    actuation_delay_us: f64,
}
