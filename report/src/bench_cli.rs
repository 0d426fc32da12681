//! `arm bench`: the event-triggered control bench over laws × rules × motions × plants ×
//! seeds ([`crate::bench`]), in-process on every core or, with `--processes`, through the
//! real stack in the stepped clock. Writes bench.csv, bench.md, a Pareto figure per
//! motion and plant, and each cell's scenario (and with `--records` its records).

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context;
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use protocol::config::{RawScenario, TriggerRule};
use protocol::law::LawKind;
use rayon::prelude::*;

use crate::bench::{self, Bases, Cell, Matrix, Motion, PlantKind, Score};
use crate::bench_report;

/// Scores every cell of laws × rules × motions × plants × seeds on the same plant model,
/// the same motions and the same figures (IAE, ISE, ITAE of z1, max |z1| after 2·Tc,
/// settling, events, inter-event times, actuation bytes, ∫u² dt, Σ|Δu|).
#[derive(Debug, Parser)]
#[command(version)]
pub struct Args {
    /// Laws, comma-separated: paper, paper-frozen (θ̂ held), pid
    #[arg(long, value_delimiter = ',', default_value = "paper,paper-frozen,pid")]
    pub laws: Vec<LawKind>,
    /// Event rules, comma-separated: periodic, relative, fixed, switching, dynamic
    #[arg(long, value_delimiter = ',', default_value = "periodic,relative,fixed,switching,dynamic")]
    pub rules: Vec<TriggerRule>,
    /// Motions, comma-separated: sine (the paper's), moves (config/moves.toml), step (the
    /// sine with a 3 N·m disturbance step at 10 s)
    #[arg(long, value_delimiter = ',', default_value = "sine,moves,step", value_parser = motion)]
    pub motions: Vec<Motion>,
    /// Plants, comma-separated: sim (the exact arm), servo (the emulated XM540: its
    /// resolution, its current steps, its 10.6 N·m limit)
    #[arg(long, value_delimiter = ',', default_value = "sim,servo", value_parser = plant)]
    pub plants: Vec<PlantKind>,
    /// Seeds per cell: seed 0 is the motion's own start, seed n > 0 moves it by up to
    /// ±0.1 rad and ±0.2 rad/s (a fixed draw of n)
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub seeds: u64,
    /// Shorten every cell to this many seconds (default: each motion's own length)
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// The sine's (and the step's) scenario
    #[arg(long, default_value = "config/paper-tc3.toml", value_name = "FILE")]
    pub sine: PathBuf,
    /// The moves' scenario
    #[arg(long, default_value = "config/moves.toml", value_name = "FILE")]
    pub moves: PathBuf,
    /// Also write each cell's records into OUT/cells/ID/ (about 11 MB and 2 s a cell):
    /// `arm replay OUT/cells/ID` re-runs it bit for bit
    #[arg(long)]
    pub records: bool,
    /// Run the cells through the real stack (`arm run --clock stepped`, one at a time)
    /// and check each equals its in-process run bit for bit; the sim plant only
    #[arg(long)]
    pub processes: bool,
    /// Directory for bench.csv, bench.md, the figures and cells/
    #[arg(long, default_value = "out/bench", value_name = "DIR")]
    pub out: PathBuf,
}

fn motion(s: &str) -> Result<Motion, String> {
    Motion::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| format!("'{s}' is not a motion: sine, moves, step"))
}

fn plant(s: &str) -> Result<PlantKind, String> {
    PlantKind::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| format!("'{s}' is not a plant: sim, servo"))
}

/// One scored cell.
#[derive(Debug, Clone)]
pub struct Scored {
    pub cell: Cell,
    pub score: Score,
    /// With `--processes`: whether the stack's run scored the same, bit for bit.
    pub processes: Option<Result<(), String>>,
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let bases = bases(args)?;
    let matrix = Matrix {
        laws: args.laws.clone(),
        rules: args.rules.clone(),
        motions: args.motions.clone(),
        plants: args.plants.clone(),
        seeds: args.seeds,
    };
    if args.seeds == 0 {
        anyhow::bail!("--seeds 0: give at least one seed");
    }
    if args.processes && args.plants.contains(&PlantKind::Servo) {
        anyhow::bail!(
            "--processes runs the sim plant only (the servo's cells need the emulated bus: `arm run --config \
             config/dynamixel-xm540.toml`); add --plants sim"
        );
    }
    let cells = matrix.cells();
    let dir = args.out.join("cells");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating --out {}", dir.display()))?;
    let start = std::time::Instant::now();
    let scored = score_all(&cells, &bases, &dir, args)?;
    let elapsed = start.elapsed().as_secs_f64();
    let written = bench_report::write(&args.out, &scored)?;
    println!(
        "arm bench: {} cells in {elapsed:.1} s on {} threads{}",
        scored.len(),
        rayon::current_num_threads(),
        if args.processes { " (each also through the processes)" } else { "" }
    );
    for path in written {
        println!("arm bench: wrote {}", path.display());
    }
    let differ = scored.iter().filter(|s| matches!(s.processes, Some(Err(_)))).count();
    if differ > 0 {
        anyhow::bail!("{differ} cells differ between the processes and the in-process run (bench.csv, column processes)");
    }
    Ok(())
}

/// The motions' base scenarios, each shortened by `--duration`.
fn bases(args: &Args) -> anyhow::Result<Bases> {
    let load = |path: &Path| -> anyhow::Result<RawScenario> {
        let found = runtime::cli::find(path)?;
        let mut raw = RawScenario::from_file(&found).with_context(|| format!("reading {}", found.display()))?;
        if let Some(d) = args.duration {
            raw.simulation.duration_s = d;
        }
        Ok(raw)
    };
    Ok(Bases { sine: load(&args.sine)?, moves: load(&args.moves)? })
}

/// Every cell scored in parallel (in the processes one at a time after), with a progress
/// bar; each cell's scenario written as DIR/ID.toml.
fn score_all(cells: &[Cell], bases: &Bases, dir: &Path, args: &Args) -> anyhow::Result<Vec<Scored>> {
    let bar = ProgressBar::new(cells.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{spinner} {bar:40} {pos}/{len} cells, {elapsed} (eta {eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let in_process: Vec<anyhow::Result<Scored>> = cells
        .par_iter()
        .map(|cell| {
            let scenario = bench::scenario(cell, bases).with_context(|| format!("cell {}", cell.id()))?;
            let file = dir.join(format!("{}.toml", cell.id()));
            std::fs::write(&file, scenario.to_toml()).with_context(|| format!("writing {}", file.display()))?;
            let records = args.records.then(|| dir.join(cell.id()));
            if let Some(r) = &records {
                write_manifest(&scenario, &file, r)?;
            }
            let score = bench::run(cell, &scenario, records.as_deref())
                .with_context(|| format!("writing the records of cell {}", cell.id()))?;
            bar.inc(1);
            Ok(Scored { cell: *cell, score, processes: None })
        })
        .collect();
    bar.finish_and_clear();
    let mut scored = in_process.into_iter().collect::<anyhow::Result<Vec<_>>>()?;
    if args.processes {
        for (i, s) in scored.iter_mut().enumerate() {
            let verdict = through_processes(&s.cell, &s.score, dir, i)?;
            runtime::say!("arm bench: {} through the processes: {}", s.cell.id(), verdict.as_ref().err().map_or("identical", |e| e));
            s.processes = Some(verdict);
        }
    }
    Ok(scored)
}

/// The manifest `arm replay` reads, for a cell's records in `dir` (its scenario `file`).
fn write_manifest(scenario: &protocol::Scenario, file: &Path, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let exe = std::env::current_exe().unwrap_or_default();
    let manifest = monitor::manifest::Manifest::new(scenario, file, protocol::Clock::Stepped, &[("arm bench", &exe)]);
    manifest.write(dir).with_context(|| format!("writing the manifest into {}", dir.display()))
}

/// Runs `cell` through the stack (`arm run --clock stepped`) and scores its records: Ok
/// when the score equals the in-process one bit for bit, else the first figure that differs.
fn through_processes(cell: &Cell, expected: &Score, dir: &Path, index: usize) -> anyhow::Result<Result<(), String>> {
    let file = dir.join(format!("{}.toml", cell.id()));
    let out = dir.join(format!("{}.processes", cell.id()));
    // `arm` is beside this program (arm-bench), as it runs us.
    let arm = runtime::cli::binaries_dir().context("finding the arm binary")?.join("arm");
    let domain = format!("bench{}c{index}", std::process::id());
    let ran = Command::new(&arm)
        .args(["run", "--clock", "stepped", "--domain", &domain, "--config"])
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .output()
        .with_context(|| format!("starting {} run", arm.display()))?;
    if !ran.status.success() {
        let err = String::from_utf8_lossy(&ran.stderr);
        return Ok(Err(format!("`arm run` failed ({}): {}", ran.status, err.lines().last().unwrap_or(""))));
    }
    let scenario = protocol::Scenario::load(&file)?;
    let got = bench::score_records(&out, &scenario)?;
    Ok(bench::first_difference(expected, &got).map_or(Ok(()), Err))
}
