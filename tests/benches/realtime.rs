//! The stack's timing against what the machine allows, measured side by side in one
//! invocation, in alternating rounds (the machine is shared; only ratios measured
//! together hold):
//!
//! - cyclictest (rt-tests) on the loop's CPU at the plant's policy and priority: the
//!   wake-up lateness anchor for the tick jitter;
//! - `arm-ring` paced at 1 ms: three processes pass a sample A → B → C → A over the
//!   stack's services and QoS with no control work, at the stack's placement and
//!   priorities, and with CPU 1 kept out of its idle states as launch.sh keeps the
//!   loop's CPU when permitted: the anchor for state → plant latency;
//! - `arm-ring` unpaced: the anchor for the stepped clock's time per tick;
//! - the stack, realtime (10 s) and stepped (20 s), at launch.sh's defaults.
//!
//! Then the levers, each alone against the defaults in alternating rounds (ARM_RT_LEVERS=0
//! skips; ARM_RT_LEVER_ROUNDS rounds, default ARM_RT_ROUNDS); once each: the processes'
//! CPU at 1 kHz; loop rates of 2, 5 and 10 kHz beside the ring at the same pace (ARM_RT_RATES=0 skips); 1, 2, 4 and 8 stacks at once,
//! staggered and not, on the launch placement and spread over both CPUs, beside cyclictest
//! (ARM_RT_ARMS=0 skips; ARM_RT_ONLY_ARMS=1 runs that alone).
//!
//! `cargo bench -p tests --bench realtime` (ARM_RT_ROUNDS, default 3)

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use tests::{binaries, cpu_by_process, cyclictest_beside, unique_domain, Stack};

#[derive(Debug, Default, Clone)]
struct Round {
    cyclic: Option<(f64, f64, f64, u64)>, // p50, p99, max µs, over 500 µs
    ring_paced: Option<(f64, f64, f64)>,  // latency p50, p99, max µs
    ring_unpaced_us: Option<f64>,
    stack_jitter: Option<(f64, f64, u64)>, // p50, p99 µs, missed
    stack_latency: Option<(f64, f64)>,     // state → plant p50, p99 µs
    stepped_us: Option<f64>,
}

const TICKS: u64 = 10_000;

/// cyclictest on the loop's CPU at the plant's policy and priority. By default it holds
/// /dev/cpu_dma_latency at 0 (no CPU idle state but polling), as launch.sh does;
/// `--laptop` leaves the idle states alone.
fn cyclictest() -> Option<(f64, f64, f64, u64)> {
    cyclictest_with(&[])
}

fn cyclictest_with(extra: &[&str]) -> Option<(f64, f64, f64, u64)> {
    let out = Command::new("cyclictest")
        .args(["-m", "-p", "50", "-i", "1000", "-a", "1", "-l", &TICKS.to_string(), "-q", "-h", "2000"])
        .args(extra)
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let c = tests::Cyclictest::parse(&String::from_utf8_lossy(&out.stdout));
    Some((c.quantile_us(0.5)?, c.quantile_us(0.99)?, c.max_us, c.later_than(500)))
}

fn spawn(cmd: &mut Command) -> Option<Child> {
    cmd.stdout(Stdio::piped()).stderr(Stdio::null()).spawn().ok()
}

/// One ring run at the stack's placement: A on CPU 1 at FIFO 50, B 51, C 52.
/// CPU 1 kept out of its idle states while it lives, as launch.sh keeps the loop's CPU
/// (`--cpu-latency-us`, default 0 when permitted), so the ring runs as the stack does.
struct IdleHold {
    file: &'static str,
    saved: String,
}

impl IdleHold {
    const FILE: &'static str = "/sys/devices/system/cpu/cpu1/power/pm_qos_resume_latency_us";

    fn loop_cpu() -> Option<Self> {
        let saved = std::fs::read_to_string(Self::FILE).ok()?;
        std::fs::write(Self::FILE, "n/a").ok()?;
        Some(Self { file: Self::FILE, saved })
    }
}

impl Drop for IdleHold {
    fn drop(&mut self) {
        let _ = std::fs::write(self.file, self.saved.trim());
    }
}

fn ring(period_us: u64, rounds: u64) -> Option<Vec<(String, String)>> {
    let bin = binaries().ok()?.join("arm-ring");
    let _idle = IdleHold::loop_cpu();
    let domain = unique_domain("ring");
    let role = |r: &str, prio: &str| {
        let mut c = Command::new("taskset");
        c.args(["-c", "1", "chrt", "-f", prio]).arg(&bin).args(["--domain", &domain, "--role", r]);
        c
    };
    let b = spawn(&mut role("b", "51"))?;
    let c = spawn(&mut role("c", "52"))?;
    let a =
        role("a", "50").args(["--rounds", &rounds.to_string(), "--period-us", &period_us.to_string()]).output().ok();
    for mut child in [b, c] {
        let _ = child.wait();
    }
    // The domain's management file is the launcher's to remove; here it is ours.
    runtime::remove_domain_files(&domain);
    let a = a?;
    if !a.status.success() {
        return None;
    }
    Some(
        String::from_utf8_lossy(&a.stdout)
            .lines()
            .filter_map(|l| l.split_once(' ').map(|(k, v)| (k.to_owned(), v.to_owned())))
            .collect(),
    )
}

/// The paced ring's "latency_us" line: p50, p99, max µs.
fn ring_latency(period_us: u64, rounds: u64) -> Option<(f64, f64, f64)> {
    ring(period_us, rounds)?.iter().find(|(k, _)| k == "latency_us").and_then(|(_, v)| three(v))
}

fn three(v: &str) -> Option<(f64, f64, f64)> {
    let f: Vec<f64> = v.split_whitespace().filter_map(|x| x.parse().ok()).collect();
    (f.len() == 3).then(|| (f[0], f[1], f[2]))
}

/// (tick jitter p50, p99 µs, missed), (state → plant p50, p99 µs).
type RealtimeFigures = ((f64, f64, u64), (f64, f64));

fn stack_realtime() -> Option<RealtimeFigures> {
    let (summary, _) = realtime_run("rtbench", TICKS as f64 / 1000.0, &[])?;
    let rt = summary.realtime?;
    let j = rt.tick_jitter_us;
    let l = rt.latency_state_to_plant_us;
    Some(((j.p50_us?, j.p99_us?, rt.missed_deadlines), (l.p50_us?, l.p99_us?)))
}

/// CPU seconds each process said at exit ("<name>: cpu S s"), summed per name.
/// One realtime run of `seconds` with `args`: (summary, CPU per process in % of one core
/// over the run's length).
fn realtime_run(tag: &str, seconds: f64, args: &[&str]) -> Option<(tests::Summary, Vec<(String, f64)>)> {
    realtime_run_within(tag, seconds, &[], args)
}

/// [`realtime_run`] with the launcher run under `prefix` (e.g. `env ARM_MLOCK=0`).
fn realtime_run_within(
    tag: &str,
    seconds: f64,
    prefix: &[&str],
    args: &[&str],
) -> Option<(tests::Summary, Vec<(String, f64)>)> {
    let stack = Stack::new(tag)
        .ok()?
        .builtin_plant()
        .within(prefix.iter().map(|p| p.to_string()).collect())
        .args(["--duration", &seconds.to_string()])
        .args(args.iter().copied());
    let run = stack.run(Duration::from_secs(300)).ok()?;
    let cpu = cpu_by_process(&run.outcome.stderr).into_iter().map(|(n, s)| (n, 100.0 * s / seconds)).collect();
    Some((run.summary?, cpu))
}

fn cpu_words(cpu: &[(String, f64)]) -> String {
    let total: f64 = cpu.iter().map(|c| c.1).sum();
    let each: Vec<String> = cpu.iter().map(|(n, p)| format!("{n} {p:.1}")).collect();
    format!("{} = {total:.1} %", each.join(" + "))
}

/// The levers, each alone against the launch defaults, in alternating rounds beside
/// cyclictest: (name, launcher prefix, launch.sh arguments).
const LEVERS: [(&str, &[&str], &[&str]); 6] = [
    ("launch defaults", &[], &[]),
    ("CPU idle states allowed", &[], &["--cpu-latency-us", "none"]),
    ("plant spins the last 50 µs", &[], &["--spin-us", "50"]),
    ("no mlockall (ARM_MLOCK=0)", &["env", "ARM_MLOCK=0"], &[]),
    ("no SCHED_FIFO (timer slack 1 ns)", &[], &["--rt-priority", "none"]),
    ("actuation thread not above the gate", &["env", "ARM_INTAKE_BOOST=0"], &[]),
];

/// One lever run: jitter p50, p99 µs, missed per 10 000, state → plant p99 µs, CPU of all
/// four processes in % of one core.
type LeverFigures = (f64, f64, f64, f64, f64);

fn levers(rounds: usize, have_cyclictest: bool) {
    let mut figures: Vec<Vec<LeverFigures>> = vec![Vec::new(); LEVERS.len()];
    let (mut cyclic, mut cyclic_idle) = (Vec::new(), Vec::new());
    for _ in 0..rounds {
        if have_cyclictest {
            cyclic.extend(cyclictest());
            cyclic_idle.extend(cyclictest_with(&["--laptop"]));
        }
        for (i, (_, prefix, args)) in LEVERS.iter().enumerate() {
            let Some((s, cpu)) = realtime_run_within("lever", TICKS as f64 / 1000.0, prefix, args) else { continue };
            let Some(rt) = s.realtime else { continue };
            let per_10k = 1e4 * rt.missed_deadlines as f64 / s.ticks.max(1) as f64;
            figures[i].push((
                rt.tick_jitter_us.p50_us.unwrap_or(f64::NAN),
                rt.tick_jitter_us.p99_us.unwrap_or(f64::NAN),
                per_10k,
                rt.latency_state_to_plant_us.p99_us.unwrap_or(f64::NAN),
                cpu.iter().map(|c| c.1).sum(),
            ));
        }
    }
    println!("levers, each alone, {rounds} alternating rounds of {TICKS} ticks at 1 kHz (min / median / max):");
    println!(
        "{:<36} {:>24} {:>24} {:>20} {:>24} {:>24}",
        "",
        "tick jitter p50, µs",
        "tick jitter p99, µs",
        "missed per 10 000",
        "state → plant p99, µs",
        "CPU, all four, %"
    );
    for (name, c) in [("cyclictest beside them", &cyclic), ("cyclictest --laptop (idle states)", &cyclic_idle)] {
        if !c.is_empty() {
            println!(
                "{:<36} {:>24} {:>24} {:>20}",
                name,
                spread(c.iter().map(|c| c.0)),
                spread(c.iter().map(|c| c.1)),
                spread(c.iter().map(|c| c.3 as f64))
            );
        }
    }
    for ((name, _, _), f) in LEVERS.iter().zip(&figures) {
        println!(
            "{:<36} {:>24} {:>24} {:>20} {:>24} {:>24}",
            name,
            spread(f.iter().map(|x| x.0)),
            spread(f.iter().map(|x| x.1)),
            spread(f.iter().map(|x| x.2)),
            spread(f.iter().map(|x| x.3)),
            spread(f.iter().map(|x| x.4))
        );
    }
}

/// Loop rates beside the ring at the same pace.
fn rates() {
    println!("loop rates (one 5 s run each, ring paced at the same period; launch defaults):");
    println!(
        "{:<8} {:>14} {:>22} {:>22} CPU, % of one core",
        "rate", "missed", "state → plant p50/p99", "ring p50/p99"
    );
    for (khz, h) in [(1.0, "0.001"), (2.0, "0.0005"), (5.0, "0.0002"), (10.0, "0.0001")] {
        let period_us = (1000.0 / khz) as u64;
        let ticks = (5000.0 * khz) as u64;
        let ring = ring_latency(period_us, ticks);
        let Some((s, cpu)) = realtime_run("rate", 5.0, &["--sample-period", h]) else {
            println!("{khz:>4} kHz  the run failed");
            continue;
        };
        let rt = s.realtime.unwrap_or_default();
        let l = rt.latency_state_to_plant_us;
        println!(
            "{:>4} kHz {:>7} ({:.2} %) {:>9.0} / {:<10.0} {:>9} {}",
            khz,
            rt.missed_deadlines,
            100.0 * rt.missed_deadlines as f64 / s.ticks.max(1) as f64,
            l.p50_us.unwrap_or(f64::NAN),
            l.p99_us.unwrap_or(f64::NAN),
            ring.map_or("-".into(), |r| format!("{:.0} / {:.0}", r.0, r.1)),
            cpu_words(&cpu)
        );
    }
}

/// N stacks at once in their own domains, 5 s realtime each, staggered (the launch
/// default, `--tick-phase auto`) and not (`--tick-phase none`), on the launch placement
/// and spread over both CPUs, with cyclictest beside them on the loops' CPUs.
fn arms() {
    println!("many arms (N stacks at once, 5 s realtime each; per stack: min / median / max; cyclictest beside them on the loops' CPUs):");
    let variants: [(&str, bool, bool); 4] = [
        ("not staggered", false, false),
        ("staggered (default)", false, true),
        ("not staggered, spread", true, false),
        ("staggered, spread", true, true),
    ];
    for n in [1usize, 2, 4, 8] {
        for (name, spread_out, staggered) in variants {
            let mut running = Vec::new();
            for i in 0..n {
                let mut args = vec!["--duration".to_owned(), "5".to_owned()];
                if spread_out {
                    // Half the stacks' loops on each CPU, each monitor on the other one.
                    args.extend(["--pin".to_owned(), (i % 2).to_string()]);
                }
                if !staggered {
                    args.extend(["--tick-phase".to_owned(), "none".to_owned()]);
                }
                let Some(stack) = Stack::new("arms").ok().map(|s| s.builtin_plant().args(args)) else { continue };
                if let Ok(p) = stack.spawn() {
                    running.push((stack, p));
                }
            }
            let cyclic = cyclictest_beside(if spread_out { "0,1" } else { "1" }, 4000);
            let mut figures = Vec::new();
            for (stack, p) in running {
                let Ok(out) = p.wait(Duration::from_secs(300)) else { continue };
                let cpu: f64 = cpu_by_process(&out.stderr).iter().map(|c| c.1).sum::<f64>() * 100.0 / 5.0;
                if let Some(rt) = stack.finish(out).summary.and_then(|s| s.realtime) {
                    figures.push((
                        rt.missed_deadlines as f64,
                        rt.tick_jitter_us.p99_us.unwrap_or(f64::NAN),
                        rt.latency_state_to_plant_us.p99_us.unwrap_or(f64::NAN),
                        cpu,
                    ));
                }
            }
            let cyclic = cyclic
                .and_then(tests::Cyclictest::beside_figures)
                .map_or("-".into(), |(p99, late)| format!("p99 {p99:.0} µs, {late} > 500 µs"));
            println!(
                "{n} stacks {name:<24} {} finished; missed per 5 000 ticks {}; jitter p99 {} µs; state → plant p99 {} µs; CPU per stack {} %; cyclictest {cyclic}",
                figures.len(),
                spread(figures.iter().map(|f| f.0)),
                spread(figures.iter().map(|f| f.1)),
                spread(figures.iter().map(|f| f.2)),
                spread(figures.iter().map(|f| f.3))
            );
        }
    }
}

fn stack_stepped() -> Option<f64> {
    let stack = Stack::new("stbench").ok()?.builtin_plant().args(["--clock", "stepped", "--duration", "20"]);
    let run = stack.run(Duration::from_secs(120)).ok()?;
    let line = run.outcome.stderr.lines().find(|l| l.contains("ticks published in"))?.to_owned();
    let ms: f64 = line.split("published in ").nth(1)?.split(" ms").next()?.parse().ok()?;
    Some(ms * 1e3 / 20_000.0)
}

/// min / median / max, 1 decimal(s).
fn spread<I: IntoIterator<Item = T>, T: std::borrow::Borrow<f64>>(v: I) -> String {
    tests::spread(v.into_iter().map(|x| *x.borrow()), 1)
}

fn main() {
    let rounds: usize = std::env::var("ARM_RT_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(3);
    binaries().expect("build the release binaries");
    if std::env::var("ARM_RT_ONLY_ARMS").is_ok_and(|v| v == "1") {
        arms();
        return;
    }
    let have_cyclictest = Command::new("cyclictest").arg("--help").output().is_ok();
    if !have_cyclictest {
        println!("note: cyclictest (Debian package rt-tests) is not installed: its rows are skipped");
    }
    let mut all = Vec::new();
    for r in 0..rounds {
        let mut round = Round::default();
        if have_cyclictest {
            round.cyclic = cyclictest();
        }
        round.ring_paced = ring_latency(1000, TICKS);
        if let Some(kv) = ring(0, 2 * TICKS) {
            round.ring_unpaced_us = kv.iter().find(|(k, _)| k == "round_us_mean").and_then(|(_, v)| v.parse().ok());
        }
        if let Some((j, l)) = stack_realtime() {
            round.stack_jitter = Some(j);
            round.stack_latency = Some(l);
        }
        round.stepped_us = stack_stepped();
        eprintln!("round {r}: {round:?}");
        all.push(round);
    }
    let col = |f: &dyn Fn(&Round) -> Option<f64>| spread(all.iter().filter_map(f));
    println!(
        "timing against the anchors, {rounds} alternating rounds, 1 kHz, {TICKS} ticks a run (min / median / max)"
    );
    println!("{:<52} {}", "cyclictest wake-up lateness p50, µs", col(&|r| r.cyclic.map(|c| c.0)));
    println!("{:<52} {}", "cyclictest p99, µs", col(&|r| r.cyclic.map(|c| c.1)));
    println!("{:<52} {}", "cyclictest late by more than h/2, per 10 000", col(&|r| r.cyclic.map(|c| c.3 as f64)));
    println!("{:<52} {}", "stack tick jitter p50, µs", col(&|r| r.stack_jitter.map(|s| s.0)));
    println!("{:<52} {}", "stack tick jitter p99, µs", col(&|r| r.stack_jitter.map(|s| s.1)));
    println!("{:<52} {}", "stack missed deadlines (> h/2), per 10 000", col(&|r| r.stack_jitter.map(|s| s.2 as f64)));
    println!("{:<52} {}", "raw ring paced, state → back p50, µs", col(&|r| r.ring_paced.map(|p| p.0)));
    println!("{:<52} {}", "raw ring paced p99, µs", col(&|r| r.ring_paced.map(|p| p.1)));
    println!("{:<52} {}", "stack state → plant receives p50, µs", col(&|r| r.stack_latency.map(|l| l.0)));
    println!("{:<52} {}", "stack state → plant receives p99, µs", col(&|r| r.stack_latency.map(|l| l.1)));
    println!("{:<52} {}", "raw ring unpaced, µs per round", col(&|r| r.ring_unpaced_us));
    println!("{:<52} {}", "stack stepped, µs per tick", col(&|r| r.stepped_us));
    println!("ratios, each from one round's own measurements:");
    println!(
        "{:<52} {}",
        "tick jitter p99 / cyclictest p99 (target ≤ 1.5)",
        col(&|r| Some(r.stack_jitter?.1 / r.cyclic?.1))
    );
    println!(
        "{:<52} {}",
        "state → plant p99 / paced ring p99 (target ≤ 1.2)",
        col(&|r| Some(r.stack_latency?.1 / r.ring_paced?.1))
    );
    println!(
        "{:<52} {}",
        "stepped per tick / unpaced ring per round",
        col(&|r| Some(r.stepped_us? / r.ring_unpaced_us?))
    );
    match realtime_run("cpu", 10.0, &[]) {
        Some((_, cpu)) => {
            println!("CPU at 1 kHz over a 10 s run, % of one core (target ≤ 5 % all four): {}", cpu_words(&cpu))
        }
        None => println!("CPU at 1 kHz: the run failed"),
    }
    if std::env::var("ARM_RT_LEVERS").map_or(true, |v| v != "0") {
        let lever_rounds = std::env::var("ARM_RT_LEVER_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(rounds);
        levers(lever_rounds, have_cyclictest);
    }
    if std::env::var("ARM_RT_RATES").map_or(true, |v| v != "0") {
        rates();
    }
    if std::env::var("ARM_RT_ARMS").map_or(true, |v| v != "0") {
        arms();
    }
}
