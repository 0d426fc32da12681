//! A whole arm in one process per role against one stack per joint, in one invocation
//! (the machine is shared: only figures measured side by side compare), beside
//! cyclictest on the loop's CPU:
//!
//! - a chain of N = 1, 2, 4, 8, 16 simulated joints at 1 kHz: one controller, one gate,
//!   one monitor and the bus host for all (`arm run --config CHAIN`);
//! - N = 1, 2, 4, 8 separate stacks at once, each its own four processes (16 with
//!   ARM_CHAIN_STACKS_16=1: 64 processes on two cores);
//! - the emulated chain of XM540 servos on one pseudo-terminal, N = 2, 4, 6.
//!
//! Per run: missed deadlines per 10 000 ticks, tick jitter p99 and state → plant p99 per
//! joint (min / median / max over the joints), the CPU of all the run's processes (% of
//! one core), and cyclictest's p99 and wakes later than 500 µs beside it.
//!
//! `cargo bench -p tests --bench chain` (ARM_CHAIN_SECONDS per run, default 10;
//! ARM_CHAIN_ROUNDS, default 1).

use std::path::Path;
use std::time::Duration;

use tests::{binaries, cpu_by_process, cyclictest_beside, root, spread, steady_cpu_pct, Cyclictest, Stack, Summary};

/// What one run measured.
#[derive(Debug, Default)]
struct Figures {
    /// Per joint (or stack): missed deadlines per 10 000 ticks, tick jitter p99 µs,
    /// state → plant p99 µs.
    missed: Vec<f64>,
    jitter_p99_us: Vec<f64>,
    latency_p99_us: Vec<f64>,
    /// Joints (or stacks) that ran every tick without a fault.
    complete: usize,
    joints: usize,
    /// All the run's processes, % of one core over the run (start-up and end included).
    cpu_pct: f64,
    /// The same between 3 s after the start and 2 s before the end: what a long run pays.
    steady_cpu_pct: Option<f64>,
    cyclictest: Option<(f64, u64)>,
}

impl Figures {
    fn add(&mut self, s: &Summary, ticks: u64) {
        let rt = s.realtime.unwrap_or_default();
        self.missed.push(rt.missed_deadlines as f64 * 10_000.0 / s.ticks.max(1) as f64);
        self.jitter_p99_us.push(rt.tick_jitter_us.p99_us.unwrap_or(f64::NAN));
        self.latency_p99_us.push(rt.latency_state_to_plant_us.p99_us.unwrap_or(f64::NAN));
        self.complete += usize::from(s.ticks == ticks && s.fault.is_none());
    }

    fn median_missed(&self) -> f64 {
        let mut v = self.missed.clone();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    }

    fn line(&self, what: &str) -> String {
        let cyclic = self.cyclictest.map_or("-".into(), |(p99, late)| format!("p99 {p99:.0} µs, {late} > 500 µs"));
        format!(
            "{what:<28} {:>2}/{:<2} complete | missed per 10 000 {:>22} | jitter p99 µs {:>22} | state → plant p99 µs {:>22} | CPU {:6.1} % (steady {}) | cyclictest {cyclic}",
            self.complete,
            self.joints,
            spread(self.missed.iter().copied(), 1),
            spread(self.jitter_p99_us.iter().copied(), 1),
            spread(self.latency_p99_us.iter().copied(), 1),
            self.cpu_pct,
            self.steady_cpu_pct.map_or("-".into(), |c| format!("{c:5.1} %"))
        )
    }
}

/// The chain file of `n` joints: `base`'s shared sections, joints 1..=n, each from its own
/// initial angle (and `extra`, a joint's own lines).
fn chain_of(base: &str, n: u8, extra: &str, dir: &Path) -> String {
    let text = std::fs::read_to_string(root().join(base)).expect("the shipped chain file");
    let shared = text.split("\n[[joints]]").next().unwrap_or_default().to_owned() + "\n";
    let mut out = shared;
    for id in 1..=n {
        let q = 0.5 - 0.06 * f64::from(id);
        out += &format!("[[joints]]\nid = {id}\ninitial = {{ q_rad = {q} }}\n{extra}\n");
    }
    let path = dir.join(format!("chain-{n}.toml"));
    std::fs::write(&path, out).expect("writing the chain file");
    path.display().to_string()
}

/// One chain run of `seconds` (its bus host `plant`, or the built-in one).
fn chain_run(config: &str, n: usize, seconds: f64, plant: Option<String>) -> Option<Figures> {
    let stack = Stack::new("chainbench").ok()?.args(["--config", config, "--duration", &seconds.to_string()]);
    let stack = match plant {
        Some(cmd) => stack.plant(cmd),
        None => stack.builtin_plant(),
    };
    let cyclic = cyclictest_beside("1", (seconds * 1000.0) as u64 - 500);
    let running = stack.spawn().ok()?;
    // The launcher's own domain, and each joint's (its processes serve them all).
    let domains: Vec<String> =
        std::iter::once(stack.domain.clone()).chain((1..=n).map(|id| format!("{}-j{id}", stack.domain))).collect();
    let steady_cpu_pct = steady_cpu_pct(&domains, seconds);
    let run = stack.finish(running.wait(Duration::from_secs(300)).ok()?);
    let mut f = Figures {
        joints: n,
        cyclictest: cyclic.and_then(Cyclictest::beside_figures),
        steady_cpu_pct,
        ..Default::default()
    };
    let ticks = (seconds * 1000.0).round() as u64;
    for id in 1..=n {
        let path = stack.out.path().join(format!("joint-{id}")).join("summary.json");
        if let Some(s) = std::fs::read_to_string(path).ok().and_then(|t| serde_json::from_str::<Summary>(&t).ok()) {
            f.add(&s, ticks);
        }
    }
    f.cpu_pct = cpu_by_process(&run.outcome.stderr).iter().map(|c| c.1).sum::<f64>() * 100.0 / seconds;
    Some(f)
}

/// `n` separate stacks at once, each in its own domain at the launch defaults.
fn stacks_run(n: usize, seconds: f64) -> Figures {
    let mut running = Vec::new();
    for _ in 0..n {
        let Some(stack) = Stack::new("stacksbench").ok().map(|s| s.builtin_plant().args(["--duration", &seconds.to_string()]))
        else {
            continue;
        };
        if let Ok(p) = stack.spawn() {
            running.push((stack, p));
        }
    }
    let cyclic = cyclictest_beside("1", (seconds * 1000.0) as u64 - 500);
    let domains: Vec<String> = running.iter().map(|(stack, _)| stack.domain.clone()).collect();
    let mut f = Figures { joints: n, steady_cpu_pct: steady_cpu_pct(&domains, seconds), ..Default::default() };
    let mut cpu_s = 0.0;
    let ticks = (seconds * 1000.0).round() as u64;
    for (stack, p) in running {
        let Ok(out) = p.wait(Duration::from_secs(300)) else { continue };
        cpu_s += cpu_by_process(&out.stderr).iter().map(|c| c.1).sum::<f64>();
        if let Some(s) = stack.finish(out).summary {
            f.add(&s, ticks);
        }
    }
    f.cyclictest = cyclic.and_then(Cyclictest::beside_figures);
    f.cpu_pct = cpu_s * 100.0 / seconds;
    f
}

/// The emulated chain's bus host behind the emulator, with the one-servo tests' budget.
fn emulated_bus_host() -> String {
    let bin = binaries().expect("the release binaries");
    format!(
        "{} --run {} --reply-timeout-ms 20 --retries 7",
        bin.join("dxl-emulator").display(),
        bin.join("plant-dynamixel-bus").display()
    )
}

fn main() {
    binaries().expect("build the release binaries");
    let seconds: f64 = std::env::var("ARM_CHAIN_SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(10.0);
    let rounds: usize = std::env::var("ARM_CHAIN_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(1);
    let stacks_16 = std::env::var("ARM_CHAIN_STACKS_16").is_ok_and(|v| v == "1");
    if std::process::Command::new("cyclictest").arg("--help").output().is_err() {
        println!("note: cyclictest (Debian package rt-tests) is not installed: its column is empty");
    }
    println!("iceoryx2's node and service files: {}, on {}", runtime::iceoryx2_dir().display(), tests::iceoryx2_files_on());
    let dir = tempfile::tempdir().expect("a directory for the chain files");
    for round in 1..=rounds {
        println!("round {round} of {rounds}: {seconds} s realtime at 1 kHz per run, launch defaults");
        let mut chains = Vec::new();
        let mut stacks = Vec::new();
        for n in [1u8, 2, 4, 8, 16] {
            let config = chain_of("config/chain-sim.toml", n, "", dir.path());
            let c = chain_run(&config, n.into(), seconds, None).unwrap_or_default();
            println!("{}", c.line(&format!("chain of {n}, one per role")));
            chains.push((n, c));
            if n <= 8 || stacks_16 {
                let s = stacks_run(n.into(), seconds);
                println!("{}", s.line(&format!("{n} separate stacks")));
                stacks.push((n, s));
            }
        }
        for n in [2u8, 4, 6] {
            let config = chain_of("config/chain-xm540.toml", n, "", dir.path());
            let c = chain_run(&config, n.into(), seconds, Some(emulated_bus_host())).unwrap_or_default();
            println!("{}", c.line(&format!("emulated XM540 chain of {n}")));
        }
        let one = stacks.iter().find(|(n, _)| *n == 1).map(|(_, f)| f);
        let eight = chains.iter().find(|(n, _)| *n == 8).map(|(_, f)| f);
        let sixteen = chains.iter().find(|(n, _)| *n == 16).map(|(_, f)| f);
        if let (Some(one), Some(eight)) = (one, eight) {
            println!(
                "goals: CPU of 8 joints / one stack = {:.2}, steady {} (at most 2); median missed per 10 000: 8 joints {:.1}, one stack {:.1}",
                eight.cpu_pct / one.cpu_pct,
                match (eight.steady_cpu_pct, one.steady_cpu_pct) {
                    (Some(e), Some(o)) => format!("{:.2}", e / o),
                    _ => "-".into(),
                },
                eight.median_missed(),
                one.median_missed()
            );
        }
        if let Some(s) = sixteen {
            println!("goals: 16 joints at 1 kHz: {} of {} complete, median missed per 10 000 {:.1}", s.complete, s.joints, s.median_missed());
        }
    }
}
