//! `arm replay RUN_DIR`: verify a run's records (and re-simulate its plant), or fork it.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use monitor::manifest::{sha256, Build, Manifest};
use protocol::config::RawScenario;
use protocol::Scenario;

use crate::records::Recorded;
use crate::resim::Resim;
use crate::verify::Verdict;

/// Exit status: every output identical.
pub const EXIT_IDENTICAL: i32 = 0;
/// Exit status: a divergence (printed).
pub const EXIT_DIVERGED: i32 = 1;
/// Exit status: refused (another build or scenario), or the records cannot be read.
pub const EXIT_REFUSED: i32 = 2;
/// Exit status: identical as far as the records go, but the monitor lost samples.
pub const EXIT_INCOMPLETE: i32 = 3;

/// Re-runs a run's records through the controller's law and the gate's step and compares
/// every output with what was recorded, bit for bit (exit 0 identical, 1 a divergence,
/// 2 refused, 3 the records lost samples); or forks the run at a time with changed
/// parameters.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A records directory (`arm run --out DIR`, `./launch.sh --out DIR`, `arm sim --out DIR`)
    #[arg(value_name = "RUN_DIR")]
    pub dir: PathBuf,
    /// Also re-simulate the plant: re-integrate the simulated arm over every recorded
    /// interval, each torque switched at the instant it arrived, and compare every recorded
    /// state, bit for bit (a hardware run's plant cannot be re-run, and says so)
    #[arg(long, conflicts_with = "fork_at")]
    pub resim: bool,
    /// Fork instead of verifying: start the in-process loop from the recorded state at
    /// tick ⌈T/h⌉ (the joint's state, θ̂, the held torque) and run it to the end, s
    #[arg(long, value_name = "T")]
    pub fork_at: Option<f64>,
    /// With --fork-at: a scenario value changed from the fork on, as KEY=VALUE with a
    /// dotted key of the scenario file (repeatable): --set trigger.nu=0.2
    #[arg(long, value_name = "KEY=VALUE", requires = "fork_at")]
    pub set: Vec<String>,
    /// Verify through the processes: the real controller, gate and monitor binaries run
    /// in the stepped clock, fed by a plant that plays the recorded states back
    /// (`replay-plant`); their commands and actuations compared with the recorded ones,
    /// bit for bit
    #[arg(long, conflicts_with_all = ["fork_at", "resim"])]
    pub processes: bool,
    /// With --fork-at or --processes: where the new run's records go [default:
    /// RUN_DIR/fork-at-T, RUN_DIR/replay-processes]
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Replay with this scenario file instead of the one the manifest holds; refused
    /// unless it is the same scenario (or with --any-build)
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Replay records of another build of the stack (another commit, compiler or CPU
    /// features) or another scenario: the result says what was compared, not that it was
    /// the same code
    #[arg(long)]
    pub any_build: bool,
}

/// Runs the command; its exit status.
pub fn run(args: &Args) -> i32 {
    match go(args) {
        Ok(code) => code,
        Err(e) => {
            runtime::say!("arm replay: {e:#}");
            EXIT_REFUSED
        }
    }
}

/// The scenario to replay: the manifest's, or `--config`'s if it is the same one.
fn scenario(args: &Args, manifest: &Manifest) -> anyhow::Result<Scenario> {
    let recorded = RawScenario::from_toml(&manifest.scenario_toml)
        .map_err(|e| anyhow::anyhow!("the manifest's scenario does not parse: {e}"))?
        .validate()
        .context("the manifest's scenario")?;
    if sha256(manifest.scenario_toml.as_bytes()) != manifest.scenario_sha256 {
        anyhow::bail!("the manifest's scenario does not match its own SHA-256: the records were changed");
    }
    let Some(path) = &args.config else { return Ok(recorded) };
    let given = Scenario::load(&runtime::cli::find(path)?)?;
    let hash = sha256(given.to_toml().as_bytes());
    if hash != manifest.scenario_sha256 && !args.any_build {
        anyhow::bail!(
            "--config {}: not the scenario the run ran (SHA-256 {} against the recorded {}; the run's file was {}); \
             --any-build replays it anyway",
            path.display(),
            &hash[..12],
            &manifest.scenario_sha256[..12],
            manifest.scenario_file
        );
    }
    Ok(given)
}

fn go(args: &Args) -> anyhow::Result<i32> {
    let rec = Recorded::read(&args.dir)?;
    let manifest = rec.manifest.clone().ok_or_else(|| {
        anyhow::anyhow!("{}: no manifest (manifest.json, or summary.json's manifest)", args.dir.display())
    })?;
    if let Some((field, here, there)) = Build::this().difference(&manifest.build) {
        if !args.any_build {
            anyhow::bail!(
                "the records are of another build: {field} {there} (this build: {here}); \
                 --any-build replays them anyway"
            );
        }
        runtime::say!("arm replay: another build ({field} {there}, this build: {here}): replaying anyway (--any-build)");
    }
    let scenario = scenario(args, &manifest)?;
    if args.out.is_some() && args.fork_at.is_none() && !args.processes {
        anyhow::bail!("--out: goes with --fork-at or --processes (a verification writes no records)");
    }
    if args.processes {
        return processes(args, &rec, &scenario);
    }
    match args.fork_at {
        Some(t) => fork(args, &rec, &scenario, t),
        None => {
            let code = verify(&rec, &scenario, &manifest);
            Ok(if args.resim { worse(code, resim(&rec, &scenario)) } else { code })
        }
    }
}

fn verify(rec: &Recorded, scenario: &Scenario, manifest: &Manifest) -> i32 {
    let started = Instant::now();
    let verdict = crate::verify(scenario, rec);
    let took_ms = started.elapsed().as_secs_f64() * 1e3;
    let what = format!("{} run of {}, {} states recorded", manifest.clock, scenario.name(), rec.states.len());
    say("arm replay", &verdict, &format!("{what}; {took_ms:.0} ms"))
}

/// Prints a verification's verdict under `prefix`, with `what` was verified; its status.
pub(crate) fn say(prefix: &str, verdict: &Verdict, what: &str) -> i32 {
    match verdict {
        Verdict::Identical(n) => {
            println!(
                "{prefix}: identical: {} commands and {} actuations replayed bit for bit ({} rejected states, {} restarts{}); {what}",
                n.commands,
                n.actuations,
                n.rejects,
                n.restarts,
                if n.posts > 0 { format!(", {} live posts answered again", n.posts) } else { String::new() }
            );
            EXIT_IDENTICAL
        }
        Verdict::Diverged(d, n) => {
            println!("{prefix}: DIVERGED at {d}");
            println!(
                "{prefix}: the {} commands and {} actuations before it were identical; {what}",
                n.commands, n.actuations
            );
            EXIT_DIVERGED
        }
        Verdict::Incomplete(why, n) => {
            println!(
                "{prefix}: identical as far as the records go ({} commands, {} actuations), but {why}; {what}",
                n.commands, n.actuations
            );
            EXIT_INCOMPLETE
        }
    }
}

/// The worse of two exit statuses: a divergence over lost records over identical.
fn worse(a: i32, b: i32) -> i32 {
    let rank = |c: i32| [EXIT_IDENTICAL, EXIT_INCOMPLETE, EXIT_DIVERGED].iter().position(|x| *x == c).unwrap_or(3);
    if rank(a) >= rank(b) {
        a
    } else {
        b
    }
}

fn resim(rec: &Recorded, scenario: &Scenario) -> i32 {
    let started = Instant::now();
    let verdict = crate::resim::resim(scenario, rec);
    let took_ms = started.elapsed().as_secs_f64() * 1e3;
    match verdict {
        Resim::Identical(n) => {
            println!(
                "arm replay --resim: identical: {} intervals re-integrated, every recorded state reproduced bit for bit ({} torque switches mid-interval); {took_ms:.0} ms",
                n.intervals, n.switches
            );
            EXIT_IDENTICAL
        }
        Resim::Diverged(d, n) => {
            println!("arm replay --resim: DIVERGED at {d}");
            println!("arm replay --resim: the {} intervals before it were identical", n.intervals);
            EXIT_DIVERGED
        }
        Resim::Incomplete(why, n) => {
            println!("arm replay --resim: identical over {} intervals, but {why}", n.intervals);
            EXIT_INCOMPLETE
        }
        Resim::NotSimulated => {
            println!(
                "arm replay --resim: the plant's states record no integration intervals: it was not the simulated arm \
                 (a hardware driver reads the world, which no replay can re-run); the controller and the gate were verified only"
            );
            EXIT_IDENTICAL
        }
    }
}

/// `--processes`: the stack's own binaries run over the recorded states, stepped.
fn processes(args: &Args, rec: &Recorded, scenario: &Scenario) -> anyhow::Result<i32> {
    let span = crate::processes::span(scenario, rec);
    if span.ticks == 0 {
        anyhow::bail!("nothing to replay through the processes: {}", span.why.unwrap_or_default());
    }
    let records = std::fs::canonicalize(&args.dir).with_context(|| args.dir.display().to_string())?;
    let out = args.out.clone().unwrap_or_else(|| crate::processes::default_out(&records));
    std::fs::create_dir_all(&out).with_context(|| format!("--out {}", out.display()))?;
    let out = std::fs::canonicalize(&out)?;
    let bin = &runtime::cli::binaries_dir().context("finding the arm binary's directory")?;
    if [&records, &out, &bin.to_path_buf()].iter().any(|p| p.to_string_lossy().contains(char::is_whitespace)) {
        anyhow::bail!("--processes: the records, --out and the binaries' paths must not contain blanks (a plant command line is split on them)");
    }
    // The run's scenario over the span: a whole number of periods, so the ticks are exact.
    let mut raw = RawScenario::from_toml(&scenario.to_toml()).map_err(|e| anyhow::anyhow!("{e}"))?;
    raw.simulation.duration_s = span.ticks as f64 * scenario.h_s();
    let shortened = raw.validate().context("the replay's scenario")?;
    let config = out.join("replayed-scenario.toml");
    std::fs::write(&config, shortened.to_toml()).with_context(|| config.display().to_string())?;
    println!(
        "arm replay --processes: controller, gate and monitor over the {} recorded states of ticks 0-{} (stepped clock); records in {}",
        span.ticks,
        span.ticks - 1,
        out.display()
    );
    let started = Instant::now();
    let ran = std::process::Command::new(bin.join("arm"))
        .args(["run", "--clock", "stepped", "--config"])
        .arg(&config)
        .arg("--plant-cmd")
        .arg(crate::processes::plant_cmd(bin, &records))
        .arg("--out")
        .arg(&out)
        .output()
        .context("starting `arm run`")?;
    let took_s = started.elapsed().as_secs_f64();
    if !ran.status.success() {
        let err = String::from_utf8_lossy(&ran.stderr);
        let tail: Vec<&str> = err.lines().rev().take(12).collect();
        runtime::say!("arm replay --processes: the replayed run failed ({}):", ran.status);
        tail.iter().rev().for_each(|l| runtime::say!("  {l}"));
    }
    let got = Recorded::read(&out)?;
    let verdict = crate::processes::compare(rec, &got, span.ticks, span.why.is_none(), scenario.controller().law);
    let what = format!("the processes' run took {took_s:.1} s");
    let code = say("arm replay --processes", &verdict, &what);
    let shortened_by = span.why;
    if let Some(why) = &shortened_by {
        println!("arm replay --processes: replayed up to tick {}: {why}", span.ticks);
    }
    Ok(match code {
        EXIT_IDENTICAL if !ran.status.success() => EXIT_REFUSED,
        EXIT_IDENTICAL if shortened_by.is_some() => EXIT_INCOMPLETE,
        c => c,
    })
}

fn fork(args: &Args, rec: &Recorded, recorded: &Scenario, t_s: f64) -> anyhow::Result<i32> {
    let scenario = crate::fork::with_sets(&recorded.to_toml(), &args.set)?;
    if scenario.ticks() != recorded.ticks() || scenario.h_s().to_bits() != recorded.h_s().to_bits() {
        anyhow::bail!("--set: a fork keeps the run's sample period and duration");
    }
    let k = crate::fork::fork_tick(&scenario, t_s)?;
    let (start, prefix) = crate::fork::start_at(rec, &scenario, k)?;
    let out = args.out.clone().unwrap_or_else(|| args.dir.join(format!("fork-at-{t_s}")));
    let summary = crate::fork::run(&scenario, start, &prefix, &out)?;
    let original: Option<monitor::Summary> = std::fs::read_to_string(args.dir.join(monitor::records::SUMMARY_JSON))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    println!(
        "arm replay: forked at t = {t_s} s (tick {k}) with {}; records in {}",
        sets_words(&args.set),
        out.display()
    );
    println!("{:<24} {:>14} {:>14}", "", "recorded", "fork");
    let row = |name: &str, f: &dyn Fn(&monitor::Summary) -> String| {
        let a = original.as_ref().map_or("-".into(), f);
        println!("{name:<24} {a:>14} {:>14}", f(&summary));
    };
    row("events", &|s| s.events.to_string());
    row("saving vs periodic, %", &|s| format!("{:.1}", s.saving_vs_periodic * 100.0));
    row("settling into 2°, s", &|s| s.settling_time_s.deg2.map_or("never".into(), |t| format!("{t:.3}")));
    row("max |z1| after 2·Tc, °", &|s| s.z1_after_2tc_deg.max.map_or("-".into(), |z| format!("{z:.4}")));
    Ok(0)
}

fn sets_words(sets: &[String]) -> String {
    if sets.is_empty() {
        "no changes".into()
    } else {
        sets.join(", ")
    }
}
