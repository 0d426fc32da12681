//! `arm run` of a chain scenario (`[[joints]]`): one process per role for the whole arm.
//! One controller, one gate and one monitor serve every joint (`--domains`), each joint on
//! its own domain with its own records (`OUT/joint-ID/`) and its own entry in `arm top`;
//! one bus host (`plant-dynamixel-bus`, or `--plant-cmd`) is the plant of every joint.
//! They are supervised as one stack's processes are. At the end, each joint's report in
//! the chain's order, then the bus's.
//!
//! `joints` holds what the run keeps for each joint (its domain, registration, records).

mod joints;
mod view;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use protocol::chain::Chain;
use protocol::services::{NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, NODE_PLANT};
use protocol::Clock;

use crate::options::RunArgs;
use crate::run::children::{ChainRun, Children};
use crate::signals::Signals;
use crate::supervise::Supervisor;
use monitor::process::REPORT_TXT;

/// How long the chain's processes may take to be up in every joint's domain, s, unless
/// `--wait-readers-s` says.
const STACK_UP_S: f64 = 10.0;

/// Runs the chain; the launcher's exit status.
pub fn run(args: RunArgs, chain: Chain) -> i32 {
    match launch(args, &chain) {
        Ok(code) => code,
        Err(e) => {
            runtime::say!("arm run: {e:#}");
            2
        }
    }
}

fn refuse_options(args: &RunArgs) -> Result<(), String> {
    for (given, flag) in [(args.side.is_some(), "--side"), (args.restart.is_some(), "--restart")] {
        if given {
            return Err(format!("{flag} is for one stack; a chain runs its processes and the bus host on this host"));
        }
    }
    Ok(())
}

fn launch(args: RunArgs, chain: &Chain) -> anyhow::Result<i32> {
    if let Err(why) = refuse_options(&args) {
        runtime::say!("arm run: {why}");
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
    let domains: Vec<String> = chain.joints.iter().map(|j| j.domain(&base)).collect();
    runtime::say!(
        "arm run: chain of {} joints ({}), on_joint_fault = {}, clock {}{}, records in {}",
        chain.joints.len(),
        chain.joints.iter().map(|j| format!("{} id {}", j.name, j.id)).collect::<Vec<_>>().join(", "),
        chain.params.on_joint_fault,
        args.clock,
        phase_ns.map_or(String::new(), |ns| format!(", every joint ticks at phase {:.1} µs", ns as f64 / 1e3)),
        out.display()
    );
    let planned = chain.joints.iter().zip(&domains).map(|(j, d)| joints::plan(&args, j, &config, d, &out));
    let (plans, viewers) = match planned.collect::<anyhow::Result<Vec<_>>>().and_then(|p| view::plan(&args, p)) {
        Ok(p) => p,
        Err(why) => {
            runtime::say!("arm run: {why:#}");
            return Ok(2);
        }
    };
    let Some(first) = plans.first().cloned() else { anyhow::bail!("the chain lists no joint") };
    let held = match joints::hold(chain, plans, &bin) {
        Ok(h) => h,
        Err(why) => {
            runtime::say!("arm run: {why}: no process of the chain is started and no joint moves");
            return Ok(2);
        }
    };
    let signals = Signals::block()?;
    let mut common = vec!["--config".to_owned(), config.display().to_string(), "--clock".into(), args.clock.to_string()];
    common.extend(["--domains".to_owned(), domains.join(",")]);
    common.extend(args.scenario.overrides.to_args());
    let bus_host = bus_command(&args, &bin, &config, chain, &domains, &out, phase_ns);
    let dirs = held.iter().map(|j| j.plan.out.clone()).collect();
    // The chain's processes are placed as one stack's: the first joint's plan, with the
    // chain's records directory (the monitor's --out).
    let plan = crate::options::Plan { out: out.clone(), domain: base, ..first };
    let mut children = Children {
        bin,
        plan,
        tick_phase_ns: phase_ns,
        common,
        running: BTreeMap::new(),
        chain: Some(ChainRun { dirs, bus_host }),
    };
    let bound = Duration::from_secs_f64(args.wait_readers_s.unwrap_or(STACK_UP_S));
    let sup = supervise(&mut children, &domains, &viewers, &signals, bound);
    for d in &domains {
        if let Err(why) = crate::domain::clean_up(d) {
            runtime::say!("arm run: {why}");
        }
    }
    let code = conclude(chain, &out, &args, &sup);
    drop(held);
    Ok(code)
}

/// Starts the chain and supervises it to its end (or stops what started when it could
/// not start); the viewers stop after it.
fn supervise(
    children: &mut Children,
    domains: &[String],
    views: &[view::JointView],
    signals: &Signals,
    bound: Duration,
) -> Supervisor {
    let mut sup = Supervisor::new(false, 0);
    let viewers = match start(children, domains, views, signals, bound) {
        Err((why, viewers)) => {
            runtime::say!("arm run: {why}: no joint moves; stopping the chain");
            sup.failed_to_start(NODE_MONITOR);
            crate::run::stop_all(children, signals);
            viewers
        }
        Ok(viewers) => {
            crate::run::watch(children, &mut sup, signals);
            viewers
        }
    };
    view::stop(viewers);
    sup
}

/// Starts the monitor, the gate and the controller, waits until they are up in every
/// joint's domain, starts the viewers (--view) and waits for them, then starts the bus
/// host: no joint moves before every joint's loop is there, and none finds its domain
/// taken by the host's plant node. The viewers started, or why the chain did not start
/// and the viewers to stop.
fn start(
    children: &mut Children,
    domains: &[String],
    views: &[view::JointView],
    signals: &Signals,
    bound: Duration,
) -> Result<Vec<view::Viewer>, (String, Vec<view::Viewer>)> {
    for p in [NODE_MONITOR, NODE_GATE, NODE_CONTROLLER] {
        children.start(p, &[]).map_err(|e| (format!("{e:#}"), Vec::new()))?;
    }
    joints::wait_up(children, domains, signals, bound).map_err(|e| (e, Vec::new()))?;
    let mut viewers = view::start(children, views);
    view::wait_up(&mut viewers, signals, bound);
    match children.start(NODE_PLANT, &[]) {
        Ok(()) => Ok(viewers),
        Err(e) => Err((format!("{e:#}: the bus host is not started"), viewers)),
    }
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

/// Each joint's report in order (recovered from its records if the monitor died), the
/// outcome per joint, the bus report's place; the exit status, the supervisor's.
fn conclude(chain: &Chain, out: &Path, args: &RunArgs, sup: &Supervisor) -> i32 {
    crate::steal::say_since_start();
    for j in &chain.joints {
        let dir = joints::dir(out, j);
        println!("── {} (id {}): {} ──", j.name, j.id, dir.display());
        let summary = std::fs::read_to_string(dir.join("summary.json")).ok();
        match summary {
            Some(_) => print!("{}", std::fs::read_to_string(dir.join(REPORT_TXT)).unwrap_or_default()),
            None => recover(&dir, args),
        }
        let summary = std::fs::read_to_string(dir.join("summary.json"))
            .ok()
            .and_then(|text| serde_json::from_str::<monitor::Summary>(&text).ok());
        let how = match summary {
            None => "ended with no summary (the monitor's message is above)".to_owned(),
            Some(s) => match s.cause {
                Some(c) => format!("ended: {}", c.words()),
                None if s.fault.is_none() && s.incomplete.is_none() => "complete".to_owned(),
                None => "ended".to_owned(),
            },
        };
        runtime::say!("arm run: {} (id {}): {how}", j.name, j.id);
    }
    let bus = out.join(monitor::records::BUS_JSON);
    if let Ok(text) = std::fs::read_to_string(&bus) {
        // The first joint's fault, in the bus host's words: the chain's cause.
        let first = serde_json::from_str::<dynamixel::bus::BusReport>(&text).ok().and_then(|r| r.first_fault);
        if let Some(cause) = first {
            runtime::say!("arm run: the chain's cause: {cause}");
        }
        runtime::say!("arm run: the bus report: {}", bus.display());
    }
    let outcome = sup.outcome().status();
    if sup.records_lost() {
        outcome.max(1)
    } else {
        outcome
    }
}

/// A joint whose monitor left no summary: its records finished from what is on disk,
/// and the report it did not live to print.
fn recover(dir: &Path, args: &RunArgs) {
    if !dir.join("trace.csv").exists() {
        return;
    }
    runtime::say!("arm run: the monitor left no summary: recovering the records in {}", dir.display());
    let recovery = monitor::recover::Args {
        out: dir.to_owned(),
        scenario: runtime::cli::ScenarioArgs {
            config: dir.join("scenario.toml"),
            overrides: args.scenario.overrides.clone(),
        },
    };
    match monitor::recover::run(&recovery) {
        Ok(summary) => print!("{}", monitor::report::render(&summary)),
        Err(e) => runtime::say!("arm run: recovering the records failed: {e:#}"),
    }
}
