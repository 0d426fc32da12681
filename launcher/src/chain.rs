//! `arm run` of a chain scenario (`[[joints]]`): one stack per joint, each an ordinary
//! `arm run` on its own domain with its own records (`OUT/joint-ID/`) and its own entry in
//! `arm top`, but with no plant of its own; and one bus host (`plant-dynamixel-bus`, or
//! `--plant-cmd`) that is the plant of every joint. At the end, each joint's report in
//! the chain's order, then the bus's.

use std::fs::File;
use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use protocol::chain::Chain;
use protocol::services::{NODE_CONTROLLER, NODE_GATE, NODE_MONITOR};
use protocol::Clock;

use crate::options::RunArgs;
use crate::placement::Placement;
use crate::shutdown::{self, Escalation};
use crate::signals::{Signals, Wake};

/// How long the rest may take to end once the bus host or the joints have ended.
const SETTLE: Duration = Duration::from_secs(15);

/// How long the joints' stacks may take to be up, s, unless `--wait-readers-s` says.
const STACK_UP_S: f64 = 10.0;

/// One process of the chain, started.
struct Proc {
    what: String,
    child: Child,
    code: Option<i32>,
}

/// Runs the chain; the launcher's exit status.
pub fn run(args: RunArgs, chain: Chain) -> i32 {
    match launch(args, &chain) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("arm run: {e:#}");
            2
        }
    }
}

fn refuse_options(args: &RunArgs) -> Result<(), String> {
    for (given, flag) in
        [(args.side.is_some(), "--side"), (args.restart.is_some(), "--restart"), (args.view.is_some(), "--view")]
    {
        if given {
            return Err(format!(
                "{flag} is for one stack; a chain runs its joints' stacks and the bus host on this host"
            ));
        }
    }
    Ok(())
}

fn launch(args: RunArgs, chain: &Chain) -> anyhow::Result<i32> {
    if let Err(why) = refuse_options(&args) {
        eprintln!("arm run: {why}");
        return Ok(2);
    }
    let config = runtime::cli::find(&args.scenario.config)?;
    let base = args.domain.clone().unwrap_or_else(crate::options::fresh_domain);
    let out = args.out.clone().unwrap_or_else(|| runtime::cli::workspace_root().join("out").join(&base));
    std::fs::create_dir_all(&out).map_err(|e| anyhow::anyhow!("--out {}: {e}", out.display()))?;
    let out = std::fs::canonicalize(&out).unwrap_or(out);
    let phase_ns = match (args.clock, args.tick_phase.parse::<u64>()) {
        (Clock::Realtime, Ok(ns)) => Some(ns),
        (Clock::Realtime, Err(_)) => Some(0),
        (Clock::Stepped, _) => None,
    };
    let bin = runtime::cli::binaries_dir()?;
    let domains: Vec<String> = chain.joints.iter().map(|j| format!("{base}-j{}", j.id)).collect();
    eprintln!(
        "arm run: chain of {} joints ({}), on_joint_fault = {}, clock {}{}, records in {}",
        chain.joints.len(),
        chain.joints.iter().map(|j| format!("{} id {}", j.name, j.id)).collect::<Vec<_>>().join(", "),
        chain.params.on_joint_fault,
        args.clock,
        phase_ns.map_or(String::new(), |ns| format!(", every joint ticks at phase {:.1} µs", ns as f64 / 1e3)),
        out.display()
    );
    let signals = Signals::block()?;
    let mut procs = Vec::new();
    for (j, domain) in chain.joints.iter().zip(&domains) {
        let dir = out.join(format!("joint-{}", j.id));
        std::fs::create_dir_all(&dir)?;
        let file = dir.join("scenario.toml");
        let text = format!("# {}: joint id {} of the chain {}\n{}", j.name, j.id, config.display(), j.toml);
        std::fs::write(&file, text)?;
        let mut cmd = joint_command(&bin, &file, domain, &dir);
        cmd.stdout(File::create(dir.join("report.txt"))?);
        Placement::default().apply(&mut cmd);
        let child = cmd.spawn().map_err(|e| anyhow::anyhow!("starting the stack of {}: {e}", j.name))?;
        procs.push(Proc { what: format!("{} (id {})", j.name, j.id), child, code: None });
    }
    // The bus host is every joint's plant: started only once every joint's stack is up,
    // so that no stack finds its domain taken by the host's plant node and none moves
    // while another has not started.
    let bound = Duration::from_secs_f64(args.wait_readers_s.unwrap_or(STACK_UP_S));
    if let Err(why) = wait_stacks_up(&mut procs, &domains, &signals, bound) {
        eprintln!("arm run: {why}: the bus host is not started and no joint moves; stopping the chain");
        wait_all(&mut procs, &signals, chain.joints.len(), Stop::Now);
        clean_up(&domains);
        conclude(chain, &out, &procs);
        return Ok(procs.iter().filter_map(|p| p.code).find(|&c| c == 2).unwrap_or(1));
    }
    let mut host = bus_command(&args, &bin, &config, chain, &domains, &out, phase_ns);
    bus_placement(&args, &out, chain).apply(&mut host);
    let stop = match host.spawn() {
        Ok(child) => {
            procs.push(Proc { what: "the bus host".into(), child, code: None });
            Stop::AtTheEnd
        }
        Err(e) => {
            eprintln!("arm run: starting the bus host ({:?}): {e}; stopping the joints' stacks", host.get_program());
            Stop::Now
        }
    };
    wait_all(&mut procs, &signals, chain.joints.len(), stop);
    clean_up(&domains);
    Ok(conclude(chain, &out, &procs))
}

fn clean_up(domains: &[String]) {
    for d in domains {
        if let Err(why) = crate::domain::clean_up(d) {
            eprintln!("arm run: {why}");
        }
    }
}

/// Whether the stack that `launcher` (a joint's `arm run`) started in `domain` is up:
/// its controller, gate and monitor are live nodes there, children of that launcher (a
/// stack already running in the domain is not this joint's).
fn stack_up(domain: &str, launcher: u32) -> bool {
    let Ok(nodes) = crate::domain::live_nodes(domain) else { return false };
    [NODE_CONTROLLER, NODE_GATE, NODE_MONITOR].iter().all(|want| {
        nodes.iter().any(|(name, pid)| {
            name == want && runtime::peers::proc_stat(*pid).is_some_and(|s| s.parent as u32 == launcher)
        })
    })
}

/// Waits until every joint's stack is up, at most `bound`; the first joint whose stack
/// ended first, or was not up in time, in words.
fn wait_stacks_up(procs: &mut [Proc], domains: &[String], signals: &Signals, bound: Duration) -> Result<(), String> {
    let until = Instant::now() + bound;
    let mut up = vec![false; procs.len()];
    loop {
        for ((p, domain), up) in procs.iter_mut().zip(domains).zip(up.iter_mut()) {
            if let Ok(Some(status)) = p.child.try_wait() {
                p.code = Some(runtime::cli::shell_status(status));
                return Err(format!("the stack of {} ended before it was up ({status})", p.what));
            }
            *up = *up || stack_up(domain, p.child.id());
        }
        if up.iter().all(|u| *u) {
            return Ok(());
        }
        if Instant::now() >= until {
            let late: Vec<&str> = procs.iter().zip(&up).filter(|(_, u)| !**u).map(|(p, _)| p.what.as_str()).collect();
            return Err(format!("the stack of {} was not up after {:.1} s", late.join(", "), bound.as_secs_f64()));
        }
        if signals.wait(Duration::from_millis(20)) == Wake::Stop {
            return Err("interrupted while the joints' stacks started".into());
        }
    }
}

/// The `arm run` of one joint: the process's own options, then the joint's scenario,
/// domain and records (later options win).
fn joint_command(bin: &Path, scenario: &Path, domain: &str, dir: &Path) -> Command {
    let own: Vec<String> = std::env::args().skip_while(|a| a != "run").skip(1).collect();
    let mut cmd = Command::new(bin.join("arm"));
    cmd.arg("run").args(own);
    cmd.arg("--config").arg(scenario).args(["--domain", domain]).arg("--out").arg(dir);
    cmd.args(["--tick-phase", "none", "--bus-joint"]);
    cmd
}

/// The bus host's command: `--plant-cmd` or `plant-dynamixel-bus` (with `--simulated`
/// when the joints have no `[dynamixel]`), with the chain, the domains and the phase.
fn bus_command(
    args: &RunArgs,
    bin: &Path,
    config: &Path,
    chain: &Chain,
    domains: &[String],
    out: &Path,
    phase_ns: Option<u64>,
) -> Command {
    let mut cmd = match &args.plant_cmd {
        Some(line) => crate::run::command_line(line),
        None => {
            let mut c = Command::new(bin.join("plant-dynamixel-bus"));
            if chain.joints.iter().all(|j| j.scenario.dynamixel().is_none()) {
                c.arg("--simulated");
            }
            c
        }
    };
    cmd.arg("--config").arg(config).args(["--clock", &args.clock.to_string()]);
    cmd.args(["--domains", &domains.join(",")]).arg("--report").arg(out.join(monitor::records::BUS_JSON));
    cmd.args(args.scenario.overrides.to_args());
    for (flag, v) in [
        ("--tick-phase-ns", phase_ns.map(|p| p.to_string())),
        ("--wait-readers-s", args.wait_readers_s.map(|s| s.to_string())),
        ("--step-timeout-s", args.step_timeout_s.map(|s| s.to_string())),
        ("--spin-us", args.spin_us.clone()),
    ] {
        if let Some(v) = v {
            cmd.args([flag, &v]);
        }
    }
    cmd
}

/// The bus host runs where one stack's plant would: the loop's CPUs, at the plant's
/// priority (the first joint's plan; its records directory is only for the check).
fn bus_placement(args: &RunArgs, out: &Path, chain: &Chain) -> Placement {
    let Some(first) = chain.joints.first() else { return Placement::default() };
    let mut one = args.clone();
    one.scenario.config = out.join(format!("joint-{}", first.id)).join("scenario.toml");
    one.plant_cmd = None;
    one.bus_joint = true;
    one.domain = Some("chain-placement".into());
    match one.plan() {
        Ok(plan) => Placement { fifo: plan.rt, ..plan.loop_place },
        Err(_) => Placement::default(),
    }
}

fn signal_all(procs: &[Proc], signal: i32) {
    for p in procs.iter().filter(|p| p.code.is_none()) {
        // SAFETY: kill(2) on a child of ours that has not been reaped.
        unsafe { libc::kill(p.child.id() as i32, signal) };
    }
}

/// When [`wait_all`] stops the chain's processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stop {
    /// At once: the chain could not start.
    Now,
    /// After the chain's end, or on an interrupt.
    AtTheEnd,
}

/// Waits for every process. Once the bus host or every joint has ended, the rest get
/// [`SETTLE`] to end by themselves (each stack sees its plant go, the bus host its
/// peers), then they are stopped ([`shutdown::Escalation`]: TERM, KILL a grace later), as
/// on an interrupt; with [`Stop::Now`] the escalation begins at once.
fn wait_all(procs: &mut [Proc], signals: &Signals, joints: usize, stop: Stop) {
    let mut settle_from: Option<Instant> = None;
    let mut stopping = Escalation::new(shutdown::GRACE);
    if stop == Stop::Now {
        for &s in stopping.begin(Instant::now()) {
            signal_all(procs, s);
        }
    }
    loop {
        for p in procs.iter_mut().filter(|p| p.code.is_none()) {
            if let Ok(Some(status)) = p.child.try_wait() {
                p.code = Some(runtime::cli::shell_status(status));
            }
        }
        if procs.iter().all(|p| p.code.is_some()) {
            return;
        }
        let host_done = procs.len() > joints && procs[joints].code.is_some();
        let joints_done = procs[..joints.min(procs.len())].iter().all(|p| p.code.is_some());
        let now = Instant::now();
        if host_done || joints_done {
            settle_from.get_or_insert(now);
        }
        if settle_from.is_some_and(|t| now >= t + SETTLE) && !stopping.begun() {
            eprintln!("arm run: stopping what is left {} s after the chain's end", SETTLE.as_secs());
            for &s in stopping.begin(now) {
                signal_all(procs, s);
            }
        }
        for &s in stopping.due(now) {
            signal_all(procs, s);
        }
        if signals.wait(Duration::from_millis(100)) == Wake::Stop {
            eprintln!("arm run: interrupted: stopping every joint's stack and the bus host");
            for &s in stopping.begin(Instant::now()) {
                signal_all(procs, s);
            }
        }
    }
}

/// Each joint's report in order, the outcome per joint, the bus report's place; the exit
/// status: the first joint's that is not 0, else the bus host's.
fn conclude(chain: &Chain, out: &Path, procs: &[Proc]) -> i32 {
    for (j, p) in chain.joints.iter().zip(procs) {
        let dir = out.join(format!("joint-{}", j.id));
        println!("── {} (id {}): {} ──", j.name, j.id, dir.display());
        print!("{}", std::fs::read_to_string(dir.join("report.txt")).unwrap_or_default());
        let cause = summary_cause(&dir.join("summary.json"));
        let how = match (p.code, cause) {
            (Some(0), _) => "complete".to_owned(),
            (code, Some(c)) => format!("ended (status {}): {c}", code.unwrap_or(-1)),
            (code, None) => format!("ended (status {})", code.unwrap_or(-1)),
        };
        eprintln!("arm run: {}: {how}", p.what);
    }
    let bus = out.join(monitor::records::BUS_JSON);
    if let Ok(text) = std::fs::read_to_string(&bus) {
        // The first joint's fault, in the bus host's words: the chain's cause.
        let first = serde_json::from_str::<serde_json::Value>(&text)
            .ok()
            .and_then(|v| v.get("first_fault").and_then(|f| f.as_str()).map(str::to_owned));
        if let Some(cause) = first {
            eprintln!("arm run: the chain's cause: {cause}");
        }
        eprintln!("arm run: the bus report: {}", bus.display());
    }
    procs.iter().filter_map(|p| p.code).find(|c| *c != 0).unwrap_or(0)
}

fn summary_cause(path: &Path) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    let s: monitor::Summary = serde_json::from_str(&text).ok()?;
    s.cause.map(|c| c.words())
}
