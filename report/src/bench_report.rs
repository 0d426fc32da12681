//! What `arm bench` writes: bench.csv (one row a cell), bench.md (the tables and the
//! answer: per motion and plant, the rule with the fewest events whose IAE is within 10 %
//! of the periodic loop's, and what the adaptive law buys over the PID), and a Pareto
//! figure (events against IAE) per motion and plant.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use protocol::config::TriggerRule;
use protocol::law::LawKind;

use crate::bench::{papers_events, Motion, PlantKind};
use crate::bench_cli::Scored;
use crate::chart::{Chart, Series, Style, BLUE, ORANGE, RED};

/// How much worse than the periodic loop's IAE a rule may track and still be the answer.
pub const IAE_WITHIN: f64 = 1.10;

/// Writes every output into `out`; the paths written.
pub fn write(out: &Path, scored: &[Scored]) -> anyhow::Result<Vec<PathBuf>> {
    let mut written = vec![write_csv(&out.join("bench.csv"), scored)?];
    let md = out.join("bench.md");
    std::fs::write(&md, markdown(scored)).with_context(|| format!("writing {}", md.display()))?;
    written.push(md);
    for (motion, plant) in groups(scored) {
        let (png, svg) = pareto(scored, motion, plant).write(&out.join(format!("pareto-{}-{}", motion.name(), plant.name())))?;
        written.extend([png, svg]);
    }
    Ok(written)
}

/// The (motion, plant) pairs present, in matrix order.
fn groups(scored: &[Scored]) -> Vec<(Motion, PlantKind)> {
    let mut seen = Vec::new();
    for s in scored {
        let g = (s.cell.motion, s.cell.plant);
        if !seen.contains(&g) {
            seen.push(g);
        }
    }
    seen
}

fn opt(v: Option<f64>) -> String {
    v.map(|v| v.to_string()).unwrap_or_default()
}

fn write_csv(path: &Path, scored: &[Scored]) -> anyhow::Result<PathBuf> {
    let mut w = csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
    w.write_record([
        "cell", "law", "rule", "motion", "plant", "seed", "iae_rad_s", "ise_rad2_s", "itae_rad_s2",
        "max_z1_after_2tc_deg", "settling_2deg_s", "events", "ticks", "inter_event_min_s", "inter_event_mean_s",
        "inter_event_p99_s", "actuation_bytes", "u2_integral_nm2_s", "wear_nm", "papers_events", "processes",
    ])?;
    for s in scored {
        let (c, x) = (&s.cell, &s.score);
        w.write_record([
            c.id(),
            c.law.to_string(),
            c.rule.to_string(),
            c.motion.name().into(),
            c.plant.name().into(),
            c.seed.to_string(),
            x.iae_rad_s.to_string(),
            x.ise_rad2_s.to_string(),
            x.itae_rad_s2.to_string(),
            opt(x.max_z1_after_2tc_deg),
            opt(x.settling_2deg_s),
            x.events.to_string(),
            x.ticks.to_string(),
            opt(x.inter_event_min_s),
            opt(x.inter_event_mean_s),
            opt(x.inter_event_p99_s),
            x.actuation_bytes.to_string(),
            x.u2_integral_nm2_s.to_string(),
            x.wear_nm.to_string(),
            papers_events(c).map(|n| n.to_string()).unwrap_or_default(),
            match &s.processes {
                None => String::new(),
                Some(Ok(())) => "identical".into(),
                Some(Err(e)) => e.clone(),
            },
        ])?;
    }
    w.flush()?;
    Ok(path.to_owned())
}

/// Mean IAE and mean events of one (law, rule) over the seeds of a (motion, plant).
#[derive(Debug, Clone, Copy, Default)]
struct Mean {
    iae: f64,
    events: f64,
    /// max |z1| after 2·Tc, ° (NaN when a seed's run has none).
    after_deg: f64,
    n: u32,
}

fn means(scored: &[Scored], motion: Motion, plant: PlantKind) -> BTreeMap<(String, String), Mean> {
    let mut m: BTreeMap<(String, String), Mean> = BTreeMap::new();
    for s in scored.iter().filter(|s| s.cell.motion == motion && s.cell.plant == plant) {
        let e = m.entry((s.cell.law.to_string(), s.cell.rule.to_string())).or_default();
        let n = f64::from(e.n);
        e.iae = (e.iae * n + s.score.iae_rad_s) / (n + 1.0);
        e.events = (e.events * n + s.score.events as f64) / (n + 1.0);
        e.after_deg = (e.after_deg * n + s.score.max_z1_after_2tc_deg.unwrap_or(f64::NAN)) / (n + 1.0);
        e.n += 1;
    }
    m
}

fn ms(v: Option<f64>) -> String {
    v.map_or("–".into(), |v| format!("{:.0}", v * 1e3))
}

fn cells_table(md: &mut String, scored: &[Scored], motion: Motion, plant: PlantKind) {
    let _ = writeln!(md, "\n### {} on the {} plant\n", motion.name(), plant.name());
    md.push_str("| law | rule | seed | IAE, rad·s | max \\|z1\\| after 2·Tc, ° | settling into 2°, s | events (paper's) | inter-event min / mean / p99, ms | ∫u² dt, N²m²s | Σ\\|Δu\\|, N·m |\n");
    md.push_str("|---|---|---|---|---|---|---|---|---|---|\n");
    for s in scored.iter().filter(|s| s.cell.motion == motion && s.cell.plant == plant) {
        let (c, x) = (&s.cell, &s.score);
        let papers = papers_events(c).map_or(String::new(), |n| format!(" ({n})"));
        let _ = writeln!(
            md,
            "| {} | {} | {} | {:.4} | {} | {} | {}{papers} | {} / {} / {} | {:.1} | {:.1} |",
            c.law,
            c.rule,
            c.seed,
            x.iae_rad_s,
            x.max_z1_after_2tc_deg.map_or("–".into(), |v| format!("{v:.3}")),
            x.settling_2deg_s.map_or("never".into(), |v| format!("{v:.3}")),
            x.events,
            ms(x.inter_event_min_s),
            ms(x.inter_event_mean_s),
            ms(x.inter_event_p99_s),
            x.u2_integral_nm2_s,
            x.wear_nm,
        );
    }
}

/// Per law: the rule with the fewest events whose mean IAE is within [`IAE_WITHIN`] of the
/// same law's periodic loop.
fn answer(md: &mut String, scored: &[Scored], motion: Motion, plant: PlantKind) {
    let m = means(scored, motion, plant);
    for law in LawKind::ALL.map(|l| l.to_string()) {
        let Some(periodic) = m.get(&(law.clone(), TriggerRule::Periodic.to_string())) else { continue };
        let best = m
            .iter()
            .filter(|((l, r), x)| *l == law && *r != "periodic" && x.iae <= IAE_WITHIN * periodic.iae)
            .min_by(|a, b| a.1.events.total_cmp(&b.1.events));
        let _ = match best {
            Some(((_, rule), x)) => writeln!(
                md,
                "| {} | {} | {law} | {:.4} | **{rule}** | {:.0} ({:.0} % fewer) | {:.4} |",
                motion.name(),
                plant.name(),
                periodic.iae,
                x.events,
                100.0 * (1.0 - x.events / periodic.events),
                x.iae
            ),
            None => writeln!(
                md,
                "| {} | {} | {law} | {:.4} | none within 10 % | – | – |",
                motion.name(),
                plant.name(),
                periodic.iae
            ),
        };
    }
}

/// The adaptive law against the PID and against itself frozen, at the same rule.
fn laws_compared(md: &mut String, scored: &[Scored], motion: Motion, plant: PlantKind) {
    let m = means(scored, motion, plant);
    for rule in TriggerRule::ALL.map(|r| r.to_string()) {
        let get = |law: LawKind| m.get(&(law.to_string(), rule.clone())).copied();
        let (Some(paper), Some(pid)) = (get(LawKind::Paper), get(LawKind::Pid)) else { continue };
        let cell = |m: Mean| format!("{:.4} / {:.3} / {:.0}", m.iae, m.after_deg, m.events);
        let frozen = get(LawKind::PaperFrozen).map_or("–".into(), cell);
        let _ = writeln!(
            md,
            "| {} | {} | {rule} | {} | {frozen} | {} | {:.2} | {:.2} |",
            motion.name(),
            plant.name(),
            cell(paper),
            cell(pid),
            pid.iae / paper.iae,
            pid.after_deg / paper.after_deg
        );
    }
}

fn markdown(scored: &[Scored]) -> String {
    let mut md = String::from("# arm bench\n\nEvery figure from the in-process loop (the stack's own cores); IAE = ∫|z1| dt.\n");
    md.push_str("\n## Fewest events for an IAE within 10 % of the periodic loop's\n\n");
    md.push_str("| motion | plant | law | periodic IAE | rule | events | its IAE |\n|---|---|---|---|---|---|---|\n");
    for (motion, plant) in groups(scored) {
        answer(&mut md, scored, motion, plant);
    }
    md.push_str("\n## What the adaptive law buys (IAE, rad·s / max |z1| after 2·Tc, ° / events; mean over the seeds)\n\n");
    md.push_str("| motion | plant | rule | paper | paper-frozen | pid | IAE pid ÷ paper | after 2·Tc pid ÷ paper |\n|---|---|---|---|---|---|---|---|\n");
    for (motion, plant) in groups(scored) {
        laws_compared(&mut md, scored, motion, plant);
    }
    md.push_str("\n## Every cell\n");
    for (motion, plant) in groups(scored) {
        cells_table(&mut md, scored, motion, plant);
    }
    md
}

/// Events against IAE for one motion and plant: a glyph per rule, a colour per law.
fn pareto(scored: &[Scored], motion: Motion, plant: PlantKind) -> Chart {
    // A rule or a law beyond these reuses a glyph or a colour (its legend still names it).
    const GLYPHS: [&str; 8] = ["●", "▲", "■", "◆", "✚", "○", "△", "□"];
    let colours = [BLUE, ORANGE, RED];
    let mut series = Vec::new();
    for (li, law) in LawKind::ALL.iter().enumerate() {
        for (ri, rule) in TriggerRule::ALL.iter().enumerate() {
            let points: Vec<(f64, f64)> = scored
                .iter()
                .filter(|s| (s.cell.law, s.cell.rule, s.cell.motion, s.cell.plant) == (*law, *rule, motion, plant))
                .map(|s| (s.score.events as f64, s.score.iae_rad_s))
                .collect();
            if !points.is_empty() {
                series.push(Series::new(format!("{law}, {rule}"), points, Style::Glyph(GLYPHS[ri % GLYPHS.len()]), colours[li % colours.len()]));
            }
        }
    }
    Chart {
        title: format!("Events against tracking error: {} on the {} plant", motion.name(), plant.name()),
        x_label: "events in the run (messages on arm/gate/actuation)".into(),
        y_label: "IAE = ∫|z1| dt (rad·s)".into(),
        series,
        ..Default::default()
    }
}
