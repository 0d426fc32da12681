//! `report`: runs the paper's three scenarios in-process (Tc = 3 s, Tc = 6 s, fixed
//! threshold at Tc = 3 s), draws its Figures 3–9 and writes REPORT.md with our numbers
//! beside the paper's.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::chart::{Chart, Series, Style, VLine, BLUE, GREEN, GREY, ORANGE, PURPLE, RED};
use anyhow::Context;
use clap::Parser;
use monitor::records::TickRecord;
use monitor::Summary;
use protocol::Scenario;
use runtime::cli::Overrides;

struct Run {
    label: &'static str,
    /// The scenario file, as found.
    path: PathBuf,
    scenario: Scenario,
    summary: Summary,
    ticks: Vec<TickRecord>,
}

impl Run {
    fn series(&self, f: impl Fn(&TickRecord) -> f64) -> Vec<(f64, f64)> {
        self.ticks.iter().map(|r| (r.t_s, f(r))).collect()
    }
    /// (t_k, k + 1): the count of events sent up to each event, and at the end.
    fn cumulative_events(&self) -> Vec<(f64, f64)> {
        let mut v: Vec<(f64, f64)> =
            self.ticks.iter().filter(|r| r.event == 1).enumerate().map(|(i, r)| (r.t_s, (i + 1) as f64)).collect();
        if let (Some(last), Some(&(_, n))) = (self.ticks.last(), v.last()) {
            v.push((last.t_s, n));
        }
        v
    }
    /// (t_k, t_k+1 − t_k) at each event but the last.
    fn intervals(&self) -> Vec<(f64, f64)> {
        let events: Vec<f64> = self.ticks.iter().filter(|r| r.event == 1).map(|r| r.t_s).collect();
        events.windows(2).map(|w| (w[0], w[1] - w[0])).collect()
    }
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating --out {}", args.out.display()))?;
    let mut runs = Vec::new();
    for (label, file) in [
        ("tc3", "paper-tc3.toml"),
        ("tc6", "paper-tc6.toml"),
        ("fixed", "fixed-threshold.toml"),
        ("periodic", "periodic.toml"),
    ] {
        let path = runtime::cli::find(&args.config_dir.join(file))?;
        let scenario = args.overrides.load(&path)?;
        let mut ticks = Vec::with_capacity(scenario.ticks() as usize);
        let dir = args.out.join(label);
        let summary = if args.no_records {
            sim::run(&scenario, |r| ticks.push(*r))
        } else {
            sim::run_recorded(&scenario, &dir, |r| ticks.push(*r))
                .with_context(|| format!("recording {label} in {}", dir.display()))?
        };
        runtime::say!("report: ran {} ({} ticks, {} events)", scenario.name(), summary.ticks, summary.events);
        runs.push(Run { label, path, scenario, summary, ticks });
    }
    let [tc3, tc6, fixed, periodic] = &runs[..] else { unreachable!("four scenarios") };
    let figures = draw(&args.out, tc3, tc6, fixed, periodic)?;
    let mut text = report_md(&args.out, !args.no_records, tc3, tc6, fixed, &figures);
    text.push_str(&reproduce_md(&runs));
    let path = args.out.join("REPORT.md");
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    println!("report: wrote {} and {} figures (PNG and SVG) in {}", path.display(), figures.len(), args.out.display());
    Ok(())
}

/// A figure: its file stem and its chart.
type Figure = (&'static str, Chart);

fn draw(out: &Path, tc3: &Run, tc6: &Run, fixed: &Run, periodic: &Run) -> anyhow::Result<Vec<(&'static str, String)>> {
    let mut figs = tracking_figures(tc3, tc6);
    figs.extend(control_figures(tc3, tc6));
    figs.extend(event_figures(tc3, tc6, fixed, periodic));
    let mut written = Vec::new();
    for (stem, chart) in figs {
        chart.write(&out.join(stem))?;
        written.push((stem, chart.title));
    }
    Ok(written)
}

/// The same quantity for Tc = 3 s and Tc = 6 s, as the paper's Figs. 3 and 7 show it.
fn both(tc3: &Run, tc6: &Run, f: fn(&TickRecord) -> f64) -> Vec<Series> {
    vec![
        Series::new("Tc = 3 s", tc3.series(f), Style::Line, BLUE),
        Series::new("Tc = 6 s", tc6.series(f), Style::Line, ORANGE),
    ]
}

/// Figs. 3–5: the tracking error, the angle and the velocity.
fn tracking_figures(tc3: &Run, tc6: &Run) -> Vec<Figure> {
    // Each bound in its run's colour, labelled on the plot.
    let bound = |r: &Run, colour| VLine {
        x: r.scenario.settling_bound_s(),
        label: format!("2·Tc = {} s (Tc = {} s)", r.scenario.settling_bound_s(), r.scenario.controller().tc_s),
        colour,
    };
    let bounds = vec![bound(tc3, BLUE), bound(tc6, ORANGE)];
    vec![
        (
            "fig3_z1",
            Chart {
                title: "Fig. 3: tracking error z1 for Tc = 3 s and Tc = 6 s".into(),
                x_label: "t (s)".into(),
                y_label: "z1 (°)".into(),
                series: both(tc3, tc6, |r| r.z1_rad.to_degrees()),
                vlines: bounds.clone(),
                ..Default::default()
            },
        ),
        (
            "fig3_z1_zoom",
            Chart {
                title: "Fig. 3 (detail): z1 near zero".into(),
                x_label: "t (s)".into(),
                y_label: "z1 (°)".into(),
                series: both(tc3, tc6, |r| r.z1_rad.to_degrees()),
                vlines: bounds.clone(),
                y_range: Some((-3.0, 3.0)),
            },
        ),
        (
            "fig4_position",
            Chart {
                title: "Fig. 4: reference y_d and joint angle x1".into(),
                x_label: "t (s)".into(),
                y_label: "angle (rad)".into(),
                series: vec![
                    Series::new("y_d", tc3.series(|r| r.yd_rad), Style::Line, GREY),
                    Series::new("x1, Tc = 3 s", tc3.series(|r| r.x1_rad), Style::Line, BLUE),
                    Series::new("x1, Tc = 6 s", tc6.series(|r| r.x1_rad), Style::Line, ORANGE),
                ],
                ..Default::default()
            },
        ),
        (
            "fig5_velocity",
            Chart {
                title: "Fig. 5: reference velocity y_d' and joint velocity x2".into(),
                x_label: "t (s)".into(),
                y_label: "angular velocity (rad/s)".into(),
                series: vec![
                    Series::new("y_d'", tc3.series(|r| r.yd_dot_rad_s), Style::Line, GREY),
                    Series::new("x2, Tc = 3 s", tc3.series(|r| r.x2_rad_s), Style::Line, BLUE),
                    Series::new("x2, Tc = 6 s", tc6.series(|r| r.x2_rad_s), Style::Line, ORANGE),
                ],
                ..Default::default()
            },
        ),
    ]
}

/// Figs. 6–7: the control signal with the held torque, and θ̂.
fn control_figures(tc3: &Run, tc6: &Run) -> Vec<Figure> {
    vec![
        (
            "fig6_control",
            Chart {
                title: "Fig. 6: control signal ψ and the held torque u (Tc = 3 s)".into(),
                x_label: "t (s)".into(),
                y_label: "torque (N·m)".into(),
                series: vec![
                    Series::new("ψ (continuous)", tc3.series(|r| r.psi_nm), Style::Line, GREY),
                    Series::new("u (held between events)", tc3.series(|r| r.u_nm), Style::Step, RED),
                    Series::new(
                        format!("events ({}): where u changes", tc3.summary.events),
                        tc3.ticks.iter().filter(|r| r.event == 1).map(|r| (r.t_s, 0.0)).collect(),
                        Style::Rug,
                        BLUE,
                    ),
                ],
                ..Default::default()
            },
        ),
        (
            "fig7_theta",
            Chart {
                title: "Fig. 7: adaptive parameter θ̂".into(),
                x_label: "t (s)".into(),
                y_label: "estimate of θ (dimensionless)".into(),
                series: both(tc3, tc6, |r| r.slots[2]),
                ..Default::default()
            },
        ),
    ]
}

/// Figs. 8–10: when the events came, under each rule.
fn event_figures(tc3: &Run, tc6: &Run, fixed: &Run, periodic: &Run) -> Vec<Figure> {
    vec![
        (
            "fig8_intervals",
            Chart {
                title: "Fig. 8: inter-event intervals t_k+1 − t_k (relative threshold)".into(),
                x_label: "t_k (s)".into(),
                y_label: "t_k+1 − t_k (s)".into(),
                series: vec![
                    Series::new(
                        format!("Tc = 3 s ({} events)", tc3.summary.events),
                        tc3.intervals(),
                        Style::Points,
                        BLUE,
                    ),
                    Series::new(
                        format!("Tc = 6 s ({} events)", tc6.summary.events),
                        tc6.intervals(),
                        Style::Points,
                        ORANGE,
                    ),
                ],
                ..Default::default()
            },
        ),
        (
            "fig9_fixed_vs_relative",
            Chart {
                title: "Fig. 9: inter-event intervals, fixed vs relative threshold (Tc = 3 s)".into(),
                x_label: "t_k (s)".into(),
                y_label: "t_k+1 − t_k (s)".into(),
                series: vec![
                    Series::new(
                        format!("relative ({} events)", tc3.summary.events),
                        tc3.intervals(),
                        Style::Points,
                        GREEN,
                    ),
                    Series::new(
                        format!(
                            "fixed m = {} N·m ({} events)",
                            fixed.scenario.trigger().fixed_threshold_nm,
                            fixed.summary.events
                        ),
                        fixed.intervals(),
                        Style::Points,
                        PURPLE,
                    ),
                ],
                ..Default::default()
            },
        ),
        (
            "fig10_cumulative_events",
            Chart {
                title: "Events so far against time: relative, fixed and periodic rules (Tc = 3 s)".into(),
                x_label: "t (s)".into(),
                y_label: "events sent (count)".into(),
                series: [(tc3, GREEN, "relative"), (fixed, PURPLE, "fixed"), (periodic, GREY, "periodic")]
                    .into_iter()
                    .map(|(r, colour, rule)| {
                        Series::new(
                            format!("{rule} ({} events)", r.summary.events),
                            r.cumulative_events(),
                            Style::Step,
                            colour,
                        )
                    })
                    .collect(),
                ..Default::default()
            },
        ),
    ]
}

fn pct(x: f64) -> String {
    format!("{:.2} %", 100.0 * x)
}

fn settled(s: &Summary) -> String {
    match s.settling_time_s.deg2 {
        Some(t) if t < s.settling_bound_s => format!("yes: inside 2° from {t:.3} s (bound {} s)", s.settling_bound_s),
        Some(t) => format!("NO: inside 2° only from {t:.3} s (bound {} s)", s.settling_bound_s),
        None => format!("NO: never stays inside 2° (bound {} s)", s.settling_bound_s),
    }
}

/// The RMS of z1 after 2·Tc, degrees.
fn rms(s: &Summary) -> String {
    s.z1_after_2tc_deg.rms.map_or("n/a".into(), |v| format!("{v:.4}°"))
}

fn versus(ours: f64, paper: f64) -> String {
    format!("{:+.1} %", 100.0 * (ours / paper - 1.0))
}

fn report_md(out: &Path, records: bool, tc3: &Run, tc6: &Run, fixed: &Run, figures: &[(&str, String)]) -> String {
    let (s3, s6) = (&tc3.summary, &tc6.summary);
    let mut o = String::new();
    let _ = writeln!(o, "# The paper's Section 3, reproduced by the in-process reference run\n");
    let _ = writeln!(o, "Generated by `{}`. Every number below was computed by", command_line());
    let _ = out;
    let _ = writeln!(
        o,
        "that command from `config/paper-tc3.toml`, `config/paper-tc6.toml` and `config/fixed-threshold.toml`"
    );
    let _ = writeln!(
        o,
        "(RK4 with {} sub-steps per {} ms sample, {} s).",
        tc3.scenario.simulation().rk4_substeps,
        tc3.scenario.h_s() * 1e3,
        tc3.scenario.simulation().duration_s
    );
    if records {
        let _ = writeln!(o, "Each run's records (summary.json, trace.csv, events.csv, run.mcap) are in the sub-directories `{}/`, `{}/` and `{}/`.", tc3.label, tc6.label, fixed.label);
    }
    let _ = writeln!(o);
    events_rows(&mut o, tc3, tc6, fixed);
    tracking_rows(&mut o, tc3, tc6, fixed);
    let _ = writeln!(
        o,
        "Steady tracking error after 2·Tc (RMS, signed mean): Tc = 3 s {} / {:.4}°, Tc = 6 s {} / {:.4}°.",
        rms(s3),
        s3.z1_after_2tc_deg.mean.unwrap_or(f64::NAN),
        rms(s6),
        s6.z1_after_2tc_deg.mean.unwrap_or(f64::NAN)
    );
    let _ = writeln!(o, "The error does not go to zero: the gate holds u until ψ has drifted by ν|u| + r1, and the");
    let _ = writeln!(o, "paper's guarantee is convergence to a neighbourhood of 0, not to 0.\n");
    let _ = writeln!(o, "## Figures\n");
    for (stem, title) in figures {
        let _ = writeln!(o, "### {title}\n\n![{title}]({stem}.png)\n\n([SVG]({stem}.svg))\n");
    }
    o
}

/// The table's head and its rows on the events and the savings.
fn events_rows(o: &mut String, tc3: &Run, tc6: &Run, fixed: &Run) {
    let (s3, s6, sf) = (&tc3.summary, &tc6.summary, &fixed.summary);
    let m = fixed.scenario.trigger().fixed_threshold_nm;
    let _ = writeln!(o, "## Our numbers beside the paper's\n");
    let _ = writeln!(o, "| quantity | paper | ours | difference |");
    let _ = writeln!(o, "|---|---|---|---|");
    let _ = writeln!(
        o,
        "| events, Tc = 3 s, relative threshold | 986 | {} | {}: the paper gives neither its integrator nor its step |",
        s3.events,
        versus(s3.events as f64, 986.0)
    );
    let _ = writeln!(o, "| events, Tc = 6 s, relative threshold | 735 | {} | {}: the paper's Tc = 6 s run sends {:.0} % fewer events than its Tc = 3 s run, ours {:.0} % fewer |",
        s6.events, versus(s6.events as f64, 735.0), 100.0 * (1.0 - 735.0 / 986.0), 100.0 * (1.0 - s6.events as f64 / s3.events as f64));
    let _ = writeln!(o, "| events, Tc = 3 s, fixed threshold | 1582 | {} (m = {m} N·m) | {}: the paper does not give m; ours is m = r1 |", sf.events, versus(sf.events as f64, 1582.0));
    let _ = writeln!(
        o,
        "| saving vs 500 Hz, relative | 90.14 % | {} | follows from the event count |",
        pct(s3.saving_vs_500hz)
    );
    let _ = writeln!(
        o,
        "| saving vs 500 Hz, fixed | 84.18 % | {} | follows from the event count |",
        pct(sf.saving_vs_500hz)
    );
}

/// The table's rows on convergence, tracking, θ̂ and the torque.
fn tracking_rows(o: &mut String, tc3: &Run, tc6: &Run, fixed: &Run) {
    let (s3, s6, sf) = (&tc3.summary, &tc6.summary, &fixed.summary);
    let _ = writeln!(o, "| z1 converged before 2·Tc, Tc = 3 s | yes | {} | |", settled(s3));
    let _ = writeln!(o, "| z1 converged before 2·Tc, Tc = 6 s | yes | {} | |", settled(s6));
    let faster = match (s3.settling_time_s.deg2, s6.settling_time_s.deg2) {
        (Some(a), Some(b)) if a < b => format!("yes ({a:.3} s against {b:.3} s into 2°)"),
        (Some(a), Some(b)) => format!("NO ({a:.3} s against {b:.3} s into 2°)"),
        _ => "n/a".into(),
    };
    let _ = writeln!(o, "| faster for Tc = 3 s than Tc = 6 s | yes | {faster} | |");
    let _ = writeln!(
        o,
        "| fixed threshold sends more | yes | {} ({:.2}× the relative rule's events) | |",
        if sf.events > s3.events { "yes" } else { "NO" },
        sf.events as f64 / s3.events as f64
    );
    let ratio = match (sf.z1_after_2tc_deg.rms, s3.z1_after_2tc_deg.rms) {
        (Some(f), Some(r)) if r > 0.0 => f / r,
        _ => f64::NAN,
    };
    let verdict = if ratio > 1.05 {
        "yes"
    } else if ratio >= 0.95 {
        "no measurable difference"
    } else {
        "no, it tracks better"
    };
    let _ = writeln!(
        o,
        "| fixed threshold tracks worse | yes | {verdict} (RMS z1 after 2·Tc {} against {}, ratio {ratio:.3}) | {} |",
        rms(sf),
        rms(s3),
        if ratio > 1.05 {
            ""
        } else {
            "the steady error here comes from the controller's bias, which both rules share; the fixed rule with m = r1 also sends twice as often"
        }
    );
    let _ = writeln!(
        o,
        "| θ̂ bounded | yes | [{:.4}, {:.4}] (Tc = 3 s) | |",
        s3.theta_hat.min.unwrap_or(f64::NAN),
        s3.theta_hat.max.unwrap_or(f64::NAN)
    );
    let _ = writeln!(o, "| max \\|u\\| | (Fig. 6) | {:.3} N·m (Tc = 3 s) | |\n", s3.max_abs_u_nm.unwrap_or(f64::NAN));
}

/// The command this report was made with, as run (shell-quoted where needed).
fn command_line() -> String {
    std::env::args()
        .map(|a| {
            if a.is_empty() || a.contains(|c: char| c.is_whitespace() || "'\"$`\\".contains(c)) {
                format!("'{}'", a.replace('\'', "'\\''"))
            } else {
                a
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The scenario files as they were, so the report can be reproduced from itself.
fn reproduce_md(runs: &[Run]) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "## Reproducing this report
"
    );
    let _ = writeln!(o, "The command: `{}`, with these scenario files as they were read:\n", command_line());
    for r in runs {
        let text = std::fs::read_to_string(&r.path).unwrap_or_else(|e| format!("# could not read it again: {e}\n"));
        let _ = writeln!(o, "`{}`:\n\n```toml\n{}```\n", r.path.display(), text);
    }
    o
}

/// Runs the paper's three scenarios with the in-process reference and writes its
/// Figures 3–9 (PNG and SVG), REPORT.md (our numbers beside the paper's) and each run's
/// records.
#[derive(Debug, Parser)]
#[command(version)]
pub struct Args {
    /// Output directory
    #[arg(long, default_value = "out/report")]
    out: PathBuf,
    /// Where the scenario files are
    #[arg(long, default_value = "config")]
    config_dir: PathBuf,
    /// Write only the figures and REPORT.md, not each run's records
    #[arg(long)]
    no_records: bool,
    /// Applied to all three scenarios (e.g. --substeps 20 or --sample-period 0.002)
    #[command(flatten)]
    overrides: Overrides,
}
