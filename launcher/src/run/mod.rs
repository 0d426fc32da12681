//! `arm run`: the supervisor. Starts the stack's processes in their places, waits for
//! their ends, carries out what the [`Supervisor`] decides, and cleans up after the run:
//! the records (`recover` when the monitor died), the idle-state hold, the domain's files.
//!
//! `children` holds the processes as this host runs them, `announce` what a run tells the
//! world before it starts (registry, manifest, announcement), `viewer` the `--view` beside it.

mod announce;
pub(crate) mod children;
mod viewer;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use protocol::services::{NODE_BRIDGE, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, NODE_PLANT};

use crate::domain::{self, DomainLock};
use crate::idle::IdleHold;
use crate::keeper::{self, Keeper};
use crate::options::{Plan, Refused, RunArgs};
use crate::shutdown::{self, Escalation};
use crate::signals::{Signals, Wake};
use crate::supervise::{Action, Outcome, Supervisor, REAP_AFTER};

use announce::announce;
use children::{here, Children};
pub(crate) use viewer::{stop_viewer, view};
use viewer::start_viewer;

pub(crate) use announce::{register, write_manifest};
pub(crate) use children::command_line;

/// Runs a stack, or a chain (one process per role for its joints, and the bus host); returns the launcher's exit
/// status. A realtime run names the CPU time the machine's host took from it, if any, before its outcome.
pub fn run(args: RunArgs) -> i32 {
    if args.clock == protocol::services::Clock::Realtime {
        crate::steal::mark_start();
    }
    // Everything `arm check` checks, before a single process starts; a chain runs as
    // it was checked.
    match crate::validate::scenario_file(&args.scenario) {
        Err(e) => {
            runtime::say!("arm run: {e:#}");
            return 2;
        }
        Ok(crate::validate::Checked::Chain(chain)) => {
            if let Some(why) = args.plant_cmd.is_none().then(|| crate::validate::missing_port(&chain)).flatten() {
                runtime::say!("arm run: {why}");
                return 2;
            }
            return crate::chain::run(args, chain);
        }
        Ok(_) => {}
    }
    let plan = match args.plan() {
        Ok(p) => p,
        Err(Refused(why)) => {
            runtime::say!("arm run: {why}");
            return 2;
        }
    };
    match supervise(plan) {
        Ok(code) => code,
        Err(e) => {
            runtime::say!("arm run: {e:#}");
            2
        }
    }
}

fn supervise(plan: Plan) -> anyhow::Result<i32> {
    let bin = runtime::cli::binaries_dir()?;
    let in_use = domain::stack_nodes(&domain::live_nodes(&plan.domain)?);
    if !in_use.is_empty() {
        runtime::say!("arm run: --domain {} is in use by live processes (name pid): {}", plan.domain, in_use.join(", "));
        runtime::say!("arm run: choose another --domain, or stop that stack first");
        return Ok(2);
    }
    // Declared before what it guards, so it is dropped (told `done`) after them: the
    // keeper releases the domain, the lock and the idle hold only if this launcher dies
    // before its own clean-up.
    let idle_cpus = if plan.cpu_latency_us.is_some() { plan.loop_cpus.clone() } else { Vec::new() };
    let _keeper = Keeper::start(&keeper::binary(), &plan.domain, &idle_cpus)
        .map_err(|e| anyhow::anyhow!("starting the keeper (arm keep): {e}"))?;
    let _lock = match DomainLock::take(&plan.domain) {
        Ok(l) => l,
        Err(why) => {
            runtime::say!("arm run: {why}");
            return Ok(2);
        }
    };
    std::fs::create_dir_all(&plan.out).map_err(|e| anyhow::anyhow!("--out {}: {e}", plan.out.display()))?;
    // A past run's account in the same directory is not this run's.
    let _ = std::fs::remove_file(plan.out.join(monitor::cause::LAUNCHER_CAUSE_FILE));
    let _ = std::fs::remove_file(plan.out.join(monitor::status::STATUS_FILE));
    let (_registration, tick_phase_ns) = register(&plan);
    let _idle = match plan.cpu_latency_us {
        Some(us) => Some(
            IdleHold::take(&plan.loop_cpus, us)
                .map_err(|e| anyhow::anyhow!("--cpu-latency-us {us}: setting the loop's CPUs' PM QoS failed: {e}"))?,
        ),
        None => None,
    };
    write_manifest(&plan, &bin);
    let config_file = domain::write_config_file(&plan.domain, &plan.out)?;
    announce(&plan, &config_file, tick_phase_ns);
    let signals = Signals::block()?;
    let mut common =
        vec!["--config".to_owned(), plan.config.display().to_string(), "--clock".into(), plan.args.clock.to_string()];
    common.extend(["--domain".to_owned(), plan.domain.clone()]);
    common.extend(plan.args.scenario.overrides.to_args());
    if let Some(w) = plan.restart_wait_s {
        common.extend(["--restart-wait-s".to_owned(), w.to_string()]);
    }
    let mut children = Children { bin, plan: plan.clone(), tick_phase_ns, common, running: BTreeMap::new(), chain: None };
    let side = plan.args.side.as_deref();
    let started = start_all(&mut children, side);
    let mut sup = Supervisor::new(plan.args.restart.is_some(), plan.args.max_restarts);
    if let Err((process, e)) = started {
        runtime::say!("arm run: {e:#}: stopping the others");
        sup.failed_to_start(process);
        stop_all(&mut children, &signals);
        return finish(&plan, &sup, side);
    }
    let viewer = start_viewer(&children);
    watch(&mut children, &mut sup, &signals);
    if let Some(v) = viewer {
        stop_viewer(v);
    }
    finish(&plan, &sup, side)
}

/// Starts this host's processes; the one that could not be started, if one could not.
fn start_all(children: &mut Children, side: Option<&str>) -> Result<(), (&'static str, anyhow::Error)> {
    if let Some(s) = side {
        let runs: Vec<&str> =
            [NODE_PLANT, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR].into_iter().filter(|p| here(side, p)).collect();
        runtime::say!(
            "arm run: --side {s}, arm {}: this host runs {} and the bridge",
            children.plan.args.arm,
            runs.join(" ")
        );
        children.start_bridge().map_err(|e| (NODE_BRIDGE, e))?;
    }
    for p in [NODE_MONITOR, NODE_GATE, NODE_CONTROLLER, NODE_PLANT] {
        if here(side, p) {
            children.start(p, &[]).map_err(|e| (p, e))?;
        }
    }
    Ok(())
}

/// Waits for the processes' ends and carries out the supervisor's decisions.
pub(crate) fn watch(children: &mut Children, sup: &mut Supervisor, signals: &Signals) {
    let mut reap_at: Option<Instant> = None;
    // After a stop the others notice by themselves; whoever is still there after
    // REAP_AFTER is stopped, with half a second before its KILL.
    let mut reaping = Escalation::new(Duration::from_millis(500));
    let mut stopped_since = BTreeMap::new();
    while !children.running.is_empty() {
        for (name, end) in children.ended() {
            let late = reaping.begun();
            let (action, words) = sup.on_exit(name, end, late);
            if let Some(w) = words {
                runtime::say!("arm run: {w}");
            }
            if let Some((process, how)) = sup.take_cause() {
                children.write_cause(process, how);
            }
            match action {
                Action::Continue => {}
                Action::Restart => {
                    if let Err(e) = children.start(NODE_CONTROLLER, &["--resume"]) {
                        runtime::say!("arm run: {e:#}");
                    }
                }
                Action::Reap => {
                    reap_at.get_or_insert(Instant::now() + REAP_AFTER);
                }
                Action::StopAll => {
                    stop_all(children, signals);
                    return;
                }
            }
        }
        if children.running.is_empty() {
            return;
        }
        let now = Instant::now();
        if let Some((name, for_)) = children.stopped_past(&mut stopped_since, now) {
            let (action, words) = sup.on_stopped(name, for_);
            if let Some(w) = words {
                runtime::say!("arm run: {w}");
            }
            if let Some((process, how)) = sup.take_cause() {
                children.write_cause(process, how);
            }
            if action == Action::StopAll {
                stop_all(children, signals);
                return;
            }
        }
        if reap_at.is_some_and(|t| now >= t) {
            for &s in reaping.begin(now) {
                children.signal_all(s);
            }
        }
        for &s in reaping.due(now) {
            children.signal_all(s);
        }
        let next = [reap_at, reaping.next()]
            .into_iter()
            .flatten()
            .filter(|t| *t > now)
            .min()
            .map_or(Duration::from_millis(200), |t| t - now);
        if signals.wait(next) == Wake::Stop {
            runtime::say!("arm run: interrupted: stopping every process");
            sup.interrupt();
            stop_all(children, signals);
            return;
        }
    }
}

/// Everyone stopped now (the monitor first), with [`shutdown::GRACE`] before the KILL.
pub(crate) fn stop_all(children: &mut Children, signals: &Signals) {
    shutdown::stop(children, shutdown::GRACE, |d| {
        let _ = signals.wait(d);
    });
}

fn finish(plan: &Plan, sup: &Supervisor, side: Option<&str>) -> anyhow::Result<i32> {
    crate::steal::say_since_start();
    if let Err(why) = domain::clean_up(&plan.domain) {
        runtime::say!("arm run: {why}");
    }
    let out = plan.out.display();
    // A monitor that died wrote no summary: finish its records from what is on disk
    // (every row and message up to its last flush, at most a second old).
    if sup.records_lost() {
        runtime::say!(
            "arm run: RECORDS LOST: the monitor could not write all of the run's records in {out} (its message is above); \
             its report covers the whole run"
        );
    } else if here(side, NODE_MONITOR) && !plan.out.join("summary.json").exists() && plan.out.join("trace.csv").exists()
    {
        runtime::say!("arm run: the monitor left no summary: recovering the records in {out}");
        let args = monitor::recover::Args {
            out: plan.out.clone(),
            scenario: runtime::cli::ScenarioArgs {
                config: plan.config.clone(),
                overrides: plan.args.scenario.overrides.clone(),
            },
        };
        match monitor::recover::run(&args) {
            // The report the monitor did not live to print, from the recovered records.
            Ok(summary) => print!("{}", monitor::report::render(&summary)),
            Err(e) => runtime::say!("arm run: recovering the records failed: {e:#}"),
        }
    }
    let outcome = sup.outcome();
    // The cause in the monitor's words, where its summary is on this host.
    let cause = here(side, NODE_MONITOR)
        .then(|| std::fs::read_to_string(plan.out.join("summary.json")).ok())
        .flatten()
        .and_then(|text| serde_json::from_str::<monitor::Summary>(&text).ok())
        .and_then(|s| s.cause)
        .map(|c| c.words());
    let said = |fallback: String| cause.clone().unwrap_or(fallback);
    match &outcome {
        Outcome::Failed(name) => {
            runtime::say!(
                "arm run: run stopped: {}; records in {out}",
                said(format!("the {name} failed (its message is above)"))
            )
        }
        Outcome::Fault(name) => runtime::say!(
            "arm run: run stopped on a FAULT: {}; records in {out}",
            said(format!("the {name} reported it (see its message and the monitor's report)"))
        ),
        Outcome::LinkLost => {
            runtime::say!("arm run: run stopped: {}; records in {out}", said("the link to the far host was lost".into()))
        }
        Outcome::Incomplete(p) => runtime::say!(
            "arm run: run INCOMPLETE: {}; records in {out}",
            said(format!("the {p} left the run without its end-of-run marker"))
        ),
        Outcome::Interrupted => {}
        Outcome::Complete { restarts } => {
            if *restarts > 0 {
                runtime::say!("arm run: the controller was restarted {restarts} time(s); the report lists each gap");
            }
            if here(side, NODE_MONITOR) {
                runtime::say!("arm run: run complete; records in {out} (summary.json, trace.csv, events.csv, run.mcap)");
            } else {
                runtime::say!("arm run: run complete on this host; the monitor's report and records are on the other host");
            }
        }
    }
    Ok(if sup.records_lost() { outcome.status().max(1) } else { outcome.status() })
}
