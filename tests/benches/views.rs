//! What watching a run costs: the realtime stack at launch.sh's defaults, in alternating
//! rounds, with
//!
//! - nothing watching (the monitor writes its live status file, live.json, 4 times a
//!   second: the default);
//! - no live status file either (`ARM_STATUS_EVERY_S=0`): the stack as it was before
//!   `arm top`;
//! - `arm run --view` with one Foxglove client connected (tests/fixtures/foxglove_client.py);
//! - `arm top` open in a terminal (tmux), refreshing 4 times a second;
//!
//! and per condition the tick jitter p99, missed deadlines, state → plant p99 and the CPU
//! of each process, and the watcher's own CPU. cyclictest beside them, once a round, for
//! the machine's own wake-up lateness.
//!
//! `cargo bench -p tests --bench views` (ARM_VIEW_ROUNDS, default 3; ARM_VIEW_SECONDS,
//! default 10)

use std::process::Command;
use std::time::Duration;

use tests::{binaries, python, root, spread, Spawned, Stack};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Watch {
    Nothing,
    NoStatus,
    Viewer,
    Top,
}

const WATCHES: [(Watch, &str); 4] = [
    (Watch::Nothing, "nothing watching (live.json at 4 Hz)"),
    (Watch::NoStatus, "no live status (ARM_STATUS_EVERY_S=0)"),
    (Watch::Viewer, "arm view + one Foxglove client"),
    (Watch::Top, "arm top open (tmux, 4 Hz)"),
];

/// One run's figures: jitter p99 µs, missed, state → plant p99 µs, CPU % of one core per
/// process (plant, controller, gate, monitor), the watcher's CPU %.
#[derive(Debug, Clone, Default)]
struct Figures {
    jitter_p99: f64,
    missed: f64,
    to_plant_p99: f64,
    cpu: [f64; 4],
    watcher: Option<f64>,
}

/// CPU seconds each process said at exit ("<name>: cpu S s").
fn cpu_of(stderr: &str, name: &str) -> f64 {
    let prefix = format!("{name}: cpu ");
    stderr.lines().filter_map(|l| l.strip_prefix(&prefix)?.strip_suffix(" s")?.parse::<f64>().ok()).sum()
}

/// The viewer's CPU seconds from its last line ("arm view: read …; cpu S s").
fn viewer_cpu(stderr: &str) -> Option<f64> {
    let line = stderr.lines().find(|l| l.starts_with("arm view: read "))?;
    line.rsplit("cpu ").next()?.strip_suffix(" s")?.parse().ok()
}

/// CPU seconds (user + system) of process `pid` so far.
fn proc_cpu_s(pid: u32) -> Option<f64> {
    runtime::peers::proc_stat(i32::try_from(pid).ok()?).map(|s| s.cpu_s())
}

/// `arm top` in a tmux server of its own; killed on drop.
struct TopTerm {
    socket: String,
}

impl TopTerm {
    fn start(bin: &std::path::Path, registry: &str) -> Option<Self> {
        let socket = format!("armbench-{}", std::process::id());
        let cmd = format!("exec env ARM_RUNS_DIR={registry} {} top", bin.join("arm").display());
        let ok = Command::new("tmux")
            .args(["-L", &socket, "-f", "/dev/null", "new-session", "-d", "-s", "top", "-x", "200", "-y", "50", &cmd])
            .status()
            .ok()?
            .success();
        ok.then_some(Self { socket })
    }

    fn pids(&self) -> Vec<u32> {
        let out = Command::new("tmux")
            .args(["-L", &self.socket, "display-message", "-p", "-t", "top", "#{pane_pid} #{pid}"])
            .output();
        out.map(|o| String::from_utf8_lossy(&o.stdout).split_whitespace().filter_map(|p| p.parse().ok()).collect())
            .unwrap_or_default()
    }
}

impl Drop for TopTerm {
    fn drop(&mut self) {
        let _ = Command::new("tmux").args(["-L", &self.socket, "kill-server"]).status();
    }
}

fn run_once(watch: Watch, seconds: f64) -> Option<Figures> {
    let bin = binaries().ok()?;
    let registry = tempfile::tempdir().ok()?;
    let reg = registry.path().display().to_string();
    let mut stack = Stack::new("views").ok()?.builtin_plant().env("ARM_RUNS_DIR", &reg);
    stack = stack.args(["--duration".to_owned(), seconds.to_string()]);
    match watch {
        Watch::NoStatus => stack = stack.env("ARM_STATUS_EVERY_S", "0"),
        Watch::Viewer => stack = stack.args(["--view", "127.0.0.1:0"]),
        _ => {}
    }
    let term = if watch == Watch::Top { Some(TopTerm::start(&bin, &reg)?) } else { None };
    let term_before: f64 = term.as_ref().map_or(0.0, |t| t.pids().into_iter().filter_map(proc_cpu_s).sum());
    let mut running = stack.spawn().ok()?;
    let mut client = None;
    if watch == Watch::Viewer {
        let line = running.wait_for_stderr("arm view: domain", Duration::from_secs(60)).ok()?;
        let url = line.split_whitespace().find(|w| w.starts_with("ws://"))?.to_owned();
        let out = registry.path().join("client.jsonl");
        let mut cmd = Command::new(python().ok()?);
        cmd.arg(root().join("tests/fixtures/foxglove_client.py")).arg(url).arg(out).args(["--timeout-s", "300"]);
        client = Some(Spawned::spawn(cmd).ok()?);
    }
    let outcome = running.wait(Duration::from_secs(300)).ok()?;
    if let Some(c) = client {
        let _ = c.wait(Duration::from_secs(60));
    }
    // `arm top` (and its tmux server) over the run: it still runs, showing the end.
    let term_cpu = term.as_ref().map(|t| t.pids().into_iter().filter_map(proc_cpu_s).sum::<f64>() - term_before);
    let stderr = outcome.stderr.clone();
    let s = stack.finish(outcome).summary?;
    let rt = s.realtime?;
    let pct = |secs: f64| 100.0 * secs / seconds;
    Some(Figures {
        jitter_p99: rt.tick_jitter_us.p99_us?,
        missed: rt.missed_deadlines as f64,
        to_plant_p99: rt.latency_state_to_plant_us.p99_us?,
        cpu: ["plant", "controller", "gate", "monitor"].map(|p| pct(cpu_of(&stderr, p))),
        watcher: match watch {
            Watch::Viewer => viewer_cpu(&stderr).map(pct),
            Watch::Top => term_cpu.map(pct),
            _ => None,
        },
    })
}

/// cyclictest on the loop's CPU at the plant's priority, 10 000 wakes: p99 µs.
fn cyclictest_p99() -> Option<f64> {
    let out = Command::new("cyclictest")
        .args(["-m", "-p", "50", "-i", "1000", "-a", "1", "-l", "10000", "-q", "-h", "2000"])
        .output()
        .ok()?;
    tests::Cyclictest::parse(&String::from_utf8_lossy(&out.stdout)).quantile_us(0.99)
}

fn main() {
    let rounds: usize = std::env::var("ARM_VIEW_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(3);
    let seconds: f64 = std::env::var("ARM_VIEW_SECONDS").ok().and_then(|v| v.parse().ok()).unwrap_or(10.0);
    binaries().expect("build the release binaries");
    let mut figures: Vec<Vec<Figures>> = vec![Vec::new(); WATCHES.len()];
    let mut cyclic = Vec::new();
    for r in 0..rounds {
        cyclic.extend(cyclictest_p99());
        for (i, (watch, name)) in WATCHES.iter().enumerate() {
            match run_once(*watch, seconds) {
                Some(f) => {
                    eprintln!("round {r}: {name}: {f:?}");
                    figures[i].push(f);
                }
                None => eprintln!("round {r}: {name}: the run failed"),
            }
        }
    }
    let s = |v: Vec<f64>| spread(v, 1);
    println!("what watching costs: {rounds} alternating rounds of {seconds} s at 1 kHz, launch defaults (min / median / max)");
    if !cyclic.is_empty() {
        println!("cyclictest p99 beside them: {} µs", s(cyclic));
    }
    println!(
        "{:<40} {:>20} {:>16} {:>20} {:>16} {:>16} {:>16} {:>16} {:>16}",
        "",
        "tick jitter p99, µs",
        "missed",
        "state → plant p99",
        "plant CPU %",
        "controller %",
        "gate %",
        "monitor %",
        "watcher CPU %"
    );
    for ((_, name), f) in WATCHES.iter().zip(&figures) {
        let col = |g: fn(&Figures) -> f64| s(f.iter().map(g).collect());
        println!(
            "{:<40} {:>20} {:>16} {:>20} {:>16} {:>16} {:>16} {:>16} {:>16}",
            name,
            col(|x| x.jitter_p99),
            col(|x| x.missed),
            col(|x| x.to_plant_p99),
            col(|x| x.cpu[0]),
            col(|x| x.cpu[1]),
            col(|x| x.cpu[2]),
            col(|x| x.cpu[3]),
            if f.iter().any(|x| x.watcher.is_some()) {
                s(f.iter().filter_map(|x| x.watcher).collect())
            } else {
                "-".into()
            }
        );
    }
}
