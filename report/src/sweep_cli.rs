//! `sweep`: events against tracking error over one or two parameters, with the Pareto front.

use std::path::PathBuf;

use crate::chart::{Chart, Series, Style, BLUE, ORANGE, RED};
use crate::sweep::{self, Axis};
use anyhow::Context;
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};

pub fn run(args: &Args) -> anyhow::Result<()> {
    let axes: Vec<Axis> =
        args.param.iter().map(|p| Axis::parse(p)).collect::<Result<_, _>>().map_err(anyhow::Error::msg)?;
    if axes.is_empty() || axes.len() > 2 {
        anyhow::bail!("--param: give one or two parameters (got {})", axes.len());
    }
    if axes.len() == 2 && axes[0].param == axes[1].param {
        anyhow::bail!("--param: the two parameters must differ");
    }
    let base = args.scenario.raw()?;

    let bar = ProgressBar::new(sweep::grid_size(&axes) as u64 + 1);
    bar.set_style(
        ProgressStyle::with_template("{spinner} {bar:40} {pos}/{len} points, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let start = std::time::Instant::now();
    let results = sweep::run(&base, &axes, || bar.inc(1)).map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    let elapsed = start.elapsed();

    std::fs::create_dir_all(&args.out).with_context(|| format!("creating --out {}", args.out.display()))?;
    let csv_path = write_csv(&args.out.join("sweep.csv"), &axes, &results)?;

    let xy = |r: &sweep::PointResult| (r.events as f64, r.rms_after_2tc_deg);
    let mut front: Vec<(f64, f64)> = results.iter().filter(|r| r.on_front).map(xy).collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    let names: Vec<String> = axes
        .iter()
        .map(|a| {
            let (lo, hi) = a.values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| (l.min(v), h.max(v)));
            format!("{} {lo}–{hi} {}", a.param.name(), a.param.unit())
        })
        .collect();
    let chart = Chart {
        title: format!("Events against tracking error, sweep over {}", names.join(" × ")),
        x_label: "events in the run".into(),
        y_label: "RMS z1 after 2·Tc (°)".into(),
        series: vec![
            Series::new("sweep points", results.iter().map(xy).collect(), Style::Points, BLUE),
            Series::new("Pareto front", front, Style::Line, RED),
            Series::new(
                "scenario file's parameters (the paper's)",
                results.iter().filter(|r| r.is_base).map(xy).collect(),
                Style::Marker,
                ORANGE,
            ),
        ],
        ..Default::default()
    };
    let (png, svg) = chart.write(&args.out.join("sweep"))?;
    let on_front = results.iter().filter(|r| r.on_front).count();
    println!(
        "sweep: {} points in {:.2} s on {} threads; {on_front} on the Pareto front",
        results.len(),
        elapsed.as_secs_f64(),
        rayon::current_num_threads()
    );
    println!("sweep: wrote {}, {}, {}", csv_path.display(), png.display(), svg.display());
    Ok(())
}

/// One row per point: the swept values, the events and the error figures, and whether the
/// point is on the Pareto front or is the scenario file's own.
fn write_csv(
    csv_path: &std::path::Path,
    axes: &[Axis],
    results: &[sweep::PointResult],
) -> anyhow::Result<std::path::PathBuf> {
    let mut w = csv::Writer::from_path(csv_path).with_context(|| format!("creating {}", csv_path.display()))?;
    let mut header: Vec<String> = axes.iter().map(|a| a.param.column().to_owned()).collect();
    header.extend(
        [
            "events",
            "saving_vs_periodic",
            "rms_after_2tc_deg",
            "max_after_2tc_deg",
            "settling_deg2_s",
            "on_front",
            "is_base",
        ]
        .map(String::from),
    );
    w.write_record(&header)?;
    for r in results {
        let mut row: Vec<String> = r.at.iter().map(|(_, v)| v.to_string()).collect();
        row.extend([
            r.events.to_string(),
            r.saving_vs_periodic.to_string(),
            r.rms_after_2tc_deg.to_string(),
            r.max_after_2tc_deg.to_string(),
            r.settling_deg2_s.to_string(),
            (r.on_front as u8).to_string(),
            (r.is_base as u8).to_string(),
        ]);
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(csv_path.to_owned())
}

/// Sweeps one or two parameters with the in-process reference (in parallel on every
/// core) and charts events against the RMS tracking error after 2·Tc, with the Pareto
/// front (fewest events for a given error) and the scenario file's own point marked.
#[derive(Debug, Parser)]
#[command(version)]
pub struct Args {
    /// The base scenario, which the sweep varies
    #[command(flatten)]
    scenario: runtime::cli::ScenarioArgs,
    /// NAME=START:END:COUNT or NAME=V1,V2,... with NAME one of nu (ν, the relative
    /// threshold's slope, dimensionless), r1 (its offset, N·m), m (the fixed threshold,
    /// N·m; use with --rule fixed), tc (Tc, s), r_bar1 (r̄1, N·m). Once or twice.
    #[arg(long, required = true, value_name = "SPEC")]
    param: Vec<String>,
    /// Directory for sweep.csv, sweep.png and sweep.svg
    #[arg(long, default_value = "out/sweep")]
    out: PathBuf,
}
