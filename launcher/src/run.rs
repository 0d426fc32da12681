//! `arm run`: the supervisor. Starts the stack's processes in their places, waits for
//! their ends, carries out what the [`Supervisor`] decides, and cleans up after the run:
//! the records (`recover` when the monitor died), the idle-state hold, the domain's files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use protocol::services::{NODE_BRIDGE, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, NODE_PLANT};

use crate::domain::{self, DomainLock};
use crate::idle::IdleHold;
use crate::keeper::{self, Keeper};
use crate::options::{override_args, Plan, Refused, RunArgs};
use crate::placement::Placement;
use crate::shutdown::{self, Escalation};
use crate::signals::{Signals, Wake};
use crate::supervise::{Action, Ended, Outcome, Supervisor, REAP_AFTER, STOPPED_BOUND};

/// Which processes run on this host for a `--side`.
fn here(side: Option<&str>, process: &str) -> bool {
    match side {
        None => true,
        Some("plant") => process == NODE_PLANT,
        Some("controller") => [NODE_CONTROLLER, NODE_GATE, NODE_MONITOR].contains(&process),
        Some("publish") => true,
        Some("observe") => process == NODE_MONITOR,
        Some(_) => false,
    }
}

/// The running processes, by name.
struct Children {
    bin: PathBuf,
    plan: Plan,
    /// The plant's tick phase, ns, as chosen at registration.
    tick_phase_ns: Option<u64>,
    common: Vec<String>,
    running: BTreeMap<&'static str, Child>,
}

impl Children {
    fn command(&self, process: &'static str) -> Command {
        let path = |b: &str| self.bin.join(b);
        let mut cmd = match (process, &self.plan.args.plant_cmd) {
            (NODE_PLANT, Some(line)) => command_line(line),
            _ => Command::new(path(process)),
        };
        cmd.args(&self.common);
        let a = &self.plan.args;
        match process {
            NODE_MONITOR => {
                cmd.arg("--out").arg(&self.plan.out);
            }
            NODE_PLANT => {
                for (flag, v) in [
                    ("--spin-us", a.spin_us.clone()),
                    ("--step-timeout-s", a.step_timeout_s.map(|s| s.to_string())),
                    ("--wait-readers-s", self.plan.wait_readers_s.map(|s| s.to_string())),
                    ("--link-stall-ms", a.link_stall_ms.clone()),
                    ("--tick-phase-ns", self.tick_phase_ns.map(|p| p.to_string())),
                ] {
                    if let Some(v) = v {
                        cmd.args([flag, &v]);
                    }
                }
            }
            _ => {}
        }
        self.place(process).apply(&mut cmd);
        cmd
    }

    /// Priorities rise along the pipeline (plant < controller < gate): each stage
    /// preempts the one that fed it. The monitor and the bridge stay off the loop's CPU;
    /// the bridge carries the loop across hosts, so it runs at SCHED_FIFO one below the
    /// plant (a busy SCHED_OTHER process beside it cannot starve the link into a stall).
    fn place(&self, process: &str) -> Placement {
        let rt = |offset| self.plan.rt.map(|p| p + offset);
        match process {
            NODE_PLANT => Placement { fifo: rt(0), ..self.plan.loop_place.clone() },
            NODE_CONTROLLER => Placement { fifo: rt(1), ..self.plan.loop_place.clone() },
            NODE_GATE => Placement { fifo: rt(2), ..self.plan.loop_place.clone() },
            NODE_BRIDGE => Placement { fifo: rt(-1).map(|p| p.max(1)), ..self.plan.monitor_place.clone() },
            _ => self.plan.monitor_place.clone(),
        }
    }

    fn start(&mut self, process: &'static str, extra: &[&str]) -> anyhow::Result<()> {
        let mut cmd = self.command(process);
        cmd.args(extra);
        let child =
            cmd.spawn().map_err(|e| anyhow::anyhow!("starting the {process} ({:?}): {e}", cmd.get_program()))?;
        self.running.insert(process, child);
        Ok(())
    }

    fn start_bridge(&mut self) -> anyhow::Result<()> {
        let a = &self.plan.args;
        let mut cmd = Command::new(self.bin.join("bridge"));
        cmd.args(["--domain", &self.plan.domain, "--clock", &self.plan.args.clock.to_string()]);
        cmd.args(["--side", a.side.as_deref().unwrap_or_default(), "--arm", &a.arm]);
        cmd.args(["--ready-wait-s", &self.plan.wait_readers_s.unwrap_or(60.0).to_string()]);
        for (flag, v) in [
            ("--listen", &a.listen),
            ("--connect", &a.connect),
            ("--lease-ms", &a.lease_ms),
            ("--zenoh-config", &a.zenoh_config),
            ("--progress-every-ms", &a.progress_every_ms),
            ("--mode", &a.zenoh_mode),
        ] {
            if let Some(v) = v {
                cmd.args([flag, v]);
            }
        }
        self.place(NODE_BRIDGE).apply(&mut cmd);
        let child = cmd.spawn().map_err(|e| anyhow::anyhow!("starting the bridge: {e}"))?;
        self.running.insert(NODE_BRIDGE, child);
        // Its node up before the others start, so the plant's wait cannot pass before
        // the bridge (and the far side behind it) is ready.
        let until = Instant::now() + Duration::from_secs(5);
        while Instant::now() < until {
            let up = domain::live_nodes(&self.plan.domain).is_ok_and(|n| n.iter().any(|(name, _)| name == NODE_BRIDGE));
            let gone = self.running.get_mut(NODE_BRIDGE).is_none_or(|c| c.try_wait().ok().flatten().is_some());
            if up || gone {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(())
    }

    /// Reaps every child that has ended.
    fn ended(&mut self) -> Vec<(&'static str, Ended)> {
        let mut done = Vec::new();
        for (&name, child) in self.running.iter_mut() {
            if let Ok(Some(status)) = child.try_wait() {
                use std::os::unix::process::ExitStatusExt;
                let end = match (status.code(), status.signal()) {
                    (Some(c), _) => Ended::Code(c),
                    (None, Some(s)) => Ended::Signal(s),
                    (None, None) => Ended::Code(1),
                };
                done.push((name, end));
            }
        }
        for (name, _) in &done {
            self.running.remove(name);
        }
        done
    }

    /// The first child seen stopped (SIGSTOP, a debugger) through [`STOPPED_BOUND`], and
    /// for how long; `since` keeps when each was first seen stopped, by the launcher's
    /// own looks at `/proc` (a child cannot be mistaken for another: its pid is not free
    /// until it is reaped).
    fn stopped_past(
        &self,
        since: &mut BTreeMap<&'static str, Instant>,
        now: Instant,
    ) -> Option<(&'static str, Duration)> {
        let stopped = |c: &Child| runtime::peers::Process::of(c.id() as i32).stopped();
        since.retain(|name, _| self.running.get(name).is_some_and(stopped));
        for (&name, child) in &self.running {
            if stopped(child) {
                since.entry(name).or_insert(now);
            }
        }
        since.iter().map(|(&name, &t)| (name, now - t)).find(|(_, d)| *d >= STOPPED_BOUND)
    }

    /// Writes down an end that is the run's cause, for the monitor's records (before the
    /// others are stopped, so the monitor reads it when it ends on that stop).
    fn write_cause(&self, process: &'static str, how: String) {
        let cause = monitor::cause::LauncherCause {
            process: process.to_owned(),
            how,
            seen_ns: protocol::messages::monotonic_ns(),
        };
        if let Err(e) = cause.write(&self.plan.out) {
            eprintln!("arm run: writing the cause into {}: {e}", self.plan.out.display());
        }
    }

    fn signal_all(&self, signal: i32) {
        // The monitor first: once its signal is queued, a peer that leaves for the same
        // stop is no loss to it, and its report says INTERRUPTED.
        let order = self
            .running
            .iter()
            .filter(|(n, _)| **n == NODE_MONITOR)
            .chain(self.running.iter().filter(|(n, _)| **n != NODE_MONITOR));
        for (_, child) in order {
            // SAFETY: kill(2) on a child of ours that has not been reaped.
            unsafe { libc::kill(child.id() as i32, signal) };
        }
    }
}

/// A `--plant-cmd` driver command: a command line, split on blanks as the shell would.
pub(crate) fn command_line(line: &str) -> Command {
    let mut words = line.split_whitespace();
    let mut c = Command::new(words.next().unwrap_or("false"));
    c.args(words);
    c
}

/// Runs a stack, or a chain of stacks with their bus host; returns the launcher's exit
/// status.
pub fn run(args: RunArgs) -> i32 {
    // Everything `arm check` checks, before a single process starts; a chain runs as
    // it was checked.
    match crate::validate::scenario_file(&args.scenario) {
        Err(e) => {
            eprintln!("arm run: {e:#}");
            return 2;
        }
        Ok(crate::validate::Checked::Chain(chain)) if !args.bus_joint => {
            if let Some(why) = args.plant_cmd.is_none().then(|| crate::validate::missing_port(&chain)).flatten() {
                eprintln!("arm run: {why}");
                return 2;
            }
            return crate::chain::run(args, chain);
        }
        Ok(_) => {}
    }
    let plan = match args.plan() {
        Ok(p) => p,
        Err(Refused(why)) => {
            eprintln!("arm run: {why}");
            return 2;
        }
    };
    match supervise(plan) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("arm run: {e:#}");
            2
        }
    }
}

fn supervise(plan: Plan) -> anyhow::Result<i32> {
    let bin = std::env::current_exe()?.parent().map(Path::to_path_buf).unwrap_or_default();
    let in_use = domain::stack_nodes(&domain::live_nodes(&plan.domain)?);
    if !in_use.is_empty() {
        eprintln!("arm run: --domain {} is in use by live processes (name pid): {}", plan.domain, in_use.join(", "));
        eprintln!("arm run: choose another --domain, or stop that stack first");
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
            eprintln!("arm run: {why}");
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
    common.extend(override_args(&plan.args.scenario.overrides));
    if let Some(w) = plan.restart_wait_s {
        common.extend(["--restart-wait-s".to_owned(), w.to_string()]);
    }
    let mut children = Children { bin, plan: plan.clone(), tick_phase_ns, common, running: BTreeMap::new() };
    let side = plan.args.side.as_deref();
    let started = start_all(&mut children, side);
    let mut sup = Supervisor::new(plan.args.restart.is_some(), plan.args.max_restarts);
    if let Err((process, e)) = started {
        eprintln!("arm run: {e:#}: stopping the others");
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

/// The run in this host's registry of runs (what `arm top` lists) until the launcher
/// ends, and the plant's tick phase (`--tick-phase auto`: chosen beside the running
/// stacks, under the registry's lock). A run that cannot be registered goes on unlisted.
fn register(plan: &Plan) -> (Option<runtime::registry::Registration>, Option<u64>) {
    use crate::options::TickPhase;
    use runtime::registry::{self, Liveness};
    let pid = std::process::id();
    let period_ns = plan.scenario.period_ns();
    let mut entry = registry::Entry {
        domain: plan.domain.clone(),
        launcher_pid: pid,
        launcher_start: registry::process_start(pid).unwrap_or(0),
        out: std::fs::canonicalize(&plan.out).unwrap_or_else(|_| plan.out.clone()),
        scenario: plan.scenario.name().to_owned(),
        clock: plan.args.clock.to_string(),
        side: plan.args.side.clone(),
        started_unix_ms: runtime::files::unix_ms(),
        tick_phase_ns: None,
        period_ns,
        loop_cpus: plan.loop_cpus.clone(),
    };
    let dir = registry::dir();
    let over = |e: &registry::Entry| domain::live_nodes(&e.domain).is_ok_and(|n| n.is_empty());
    let registered = registry::locked(&dir, || {
        entry.tick_phase_ns = match plan.tick_phase {
            TickPhase::Unset => None,
            TickPhase::Fixed(ns) => Some(ns),
            TickPhase::Auto => {
                let running: Vec<crate::stagger::Loop> = registry::list(&dir)
                    .into_iter()
                    .filter(|(e, l)| *l == Liveness::Running && e.domain != plan.domain)
                    .filter_map(|(e, _)| {
                        Some(crate::stagger::Loop {
                            period_ns: e.period_ns,
                            phase_ns: e.tick_phase_ns?,
                            cpus: e.loop_cpus,
                        })
                    })
                    .collect();
                Some(crate::stagger::choose(period_ns, &plan.loop_cpus, &running))
            }
        };
        registry::register(&dir, &entry, over)
    });
    match registered {
        Ok(r) => (Some(r), entry.tick_phase_ns),
        Err(e) => {
            eprintln!("arm run: registering the run in {} failed: {e}; `arm top` will not list it", dir.display());
            // Unregistered, a stack still ticks at the phase it was asked for.
            (None, if let TickPhase::Fixed(ns) = plan.tick_phase { Some(ns) } else { None })
        }
    }
}

/// `--view`: `arm view` beside the stack, off the loop's CPU, not one of the supervised
/// processes (its end or failure is not the run's).
fn start_viewer(children: &Children) -> Option<Child> {
    let plan = &children.plan;
    let bind = plan.args.view.as_deref()?;
    let mut cmd = Command::new(children.bin.join("arm"));
    cmd.arg("view").args(&children.common).args(["--bind", bind]);
    if let Some(hz) = plan.args.view_rate_hz {
        cmd.args(["--view-rate-hz", &hz.to_string()]);
    }
    children.place(NODE_MONITOR).apply(&mut cmd);
    match cmd.spawn() {
        Ok(c) => Some(c),
        Err(e) => {
            eprintln!("arm run: --view: starting `arm view` failed: {e}; the run goes on without it");
            None
        }
    }
}

/// The viewer ends by itself after the run's end markers (and a second of lingering for
/// its clients); one that does not is stopped, so the domain's clean-up finds it gone.
fn stop_viewer(mut viewer: Child) {
    let until = Instant::now() + Duration::from_secs(5);
    while Instant::now() < until {
        if viewer.try_wait().ok().flatten().is_some() {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    shutdown::stop(&mut viewer, shutdown::GRACE, std::thread::sleep);
}

/// The run's manifest in its records directory (the monitor copies it into run.mcap and
/// summary.json): the binaries this host runs, hashed, with the build and the scenario.
fn write_manifest(plan: &Plan, bin: &Path) {
    let side = plan.args.side.as_deref();
    let mut binaries: Vec<(&str, PathBuf)> = Vec::new();
    binaries.push(("arm", std::env::current_exe().unwrap_or_default()));
    for p in [NODE_PLANT, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR]
        .into_iter()
        .filter(|p| here(side, p) && !(*p == NODE_PLANT && plan.args.bus_joint))
    {
        let path = match (p, &plan.args.plant_cmd) {
            // A driver command: its program, found on PATH as the shell would.
            (NODE_PLANT, Some(line)) => program_path(line.split_whitespace().next().unwrap_or_default()),
            _ => bin.join(p),
        };
        binaries.push((p, path));
    }
    if side.is_some() {
        binaries.push((NODE_BRIDGE, bin.join(NODE_BRIDGE)));
    }
    let binaries: Vec<(&str, &Path)> = binaries.iter().map(|(n, p)| (*n, p.as_path())).collect();
    let m = monitor::manifest::Manifest::new(&plan.scenario, &plan.config, plan.args.clock, &binaries);
    if let Err(e) = m.write(&plan.out) {
        eprintln!("arm run: writing the manifest into {}: {e}", plan.out.display());
    }
}

/// `program` as a path: itself when it names a file, else the first match on PATH.
fn program_path(program: &str) -> PathBuf {
    let direct = PathBuf::from(program);
    if program.contains('/') {
        return direct;
    }
    std::env::var_os("PATH")
        .and_then(|paths| std::env::split_paths(&paths).map(|d| d.join(program)).find(|p| p.is_file()))
        .unwrap_or(direct)
}

fn announce(plan: &Plan, config_file: &Path, tick_phase_ns: Option<u64>) {
    let rt_words = match plan.rt {
        None => "no SCHED_FIFO".to_owned(),
        Some(p) => format!("SCHED_FIFO {p}/{}/{} (plant/controller/gate)", p + 1, p + 2),
    };
    let idle = plan.cpu_latency_us.map_or(String::new(), |us| {
        let cpus: Vec<String> = plan.loop_cpus.iter().map(usize::to_string).collect();
        format!(", CPU {} idle exit ≤ {us} µs", cpus.join(","))
    });
    let phase = tick_phase_ns.map_or(String::new(), |ns| format!(", ticks at phase {:.1} µs", ns as f64 / 1e3));
    eprintln!(
        "arm run: domain {}, clock {}, config {}, pinned to CPU(s) {}, {rt_words}{idle}{phase}, records in {}",
        plan.domain,
        plan.args.clock,
        plan.config.display(),
        plan.pin_words,
        plan.out.display()
    );
    eprintln!(
        "arm run: to watch from outside: cd {} && iox2 service list   (iceoryx2 config: {})",
        plan.out.display(),
        config_file.display()
    );
}

/// Starts this host's processes; the one that could not be started, if one could not.
fn start_all(children: &mut Children, side: Option<&str>) -> Result<(), (&'static str, anyhow::Error)> {
    if let Some(s) = side {
        let runs: Vec<&str> =
            [NODE_PLANT, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR].into_iter().filter(|p| here(side, p)).collect();
        eprintln!(
            "arm run: --side {s}, arm {}: this host runs {} and the bridge",
            children.plan.args.arm,
            runs.join(" ")
        );
        children.start_bridge().map_err(|e| (NODE_BRIDGE, e))?;
    }
    for p in [NODE_MONITOR, NODE_GATE, NODE_CONTROLLER, NODE_PLANT] {
        // A chain's joint: its plant is a thread of the bus host the chain starts.
        if p == NODE_PLANT && children.plan.args.bus_joint {
            continue;
        }
        if here(side, p) {
            children.start(p, &[]).map_err(|e| (p, e))?;
        }
    }
    Ok(())
}

/// Waits for the processes' ends and carries out the supervisor's decisions.
fn watch(children: &mut Children, sup: &mut Supervisor, signals: &Signals) {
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
                eprintln!("arm run: {w}");
            }
            if let Some((process, how)) = sup.take_cause() {
                children.write_cause(process, how);
            }
            match action {
                Action::Continue => {}
                Action::Restart => {
                    if let Err(e) = children.start(NODE_CONTROLLER, &["--resume"]) {
                        eprintln!("arm run: {e:#}");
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
                eprintln!("arm run: {w}");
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
            eprintln!("arm run: interrupted: stopping every process");
            sup.interrupt();
            stop_all(children, signals);
            return;
        }
    }
}

/// Everyone stopped now (the monitor first), with [`shutdown::GRACE`] before the KILL.
fn stop_all(children: &mut Children, signals: &Signals) {
    shutdown::stop(children, shutdown::GRACE, |d| {
        let _ = signals.wait(d);
    });
}

impl shutdown::Group for Children {
    fn signal(&mut self, signal: i32) {
        self.signal_all(signal);
    }
    fn reap(&mut self) -> bool {
        let _ = self.ended();
        self.running.is_empty()
    }
}

fn finish(plan: &Plan, sup: &Supervisor, side: Option<&str>) -> anyhow::Result<i32> {
    // A chain's joint: the bus host may still be in the domain; the chain's launcher
    // cleans it up once the bus host has ended.
    if !plan.args.bus_joint {
        if let Err(why) = domain::clean_up(&plan.domain) {
            eprintln!("arm run: {why}");
        }
    }
    let out = plan.out.display();
    // A monitor that died wrote no summary: finish its records from what is on disk
    // (every row and message up to its last flush, at most a second old).
    if sup.records_lost() {
        eprintln!(
            "arm run: RECORDS LOST: the monitor could not write all of the run's records in {out} (its message is above); \
             its report covers the whole run"
        );
    } else if here(side, NODE_MONITOR) && !plan.out.join("summary.json").exists() && plan.out.join("trace.csv").exists()
    {
        eprintln!("arm run: the monitor left no summary: recovering the records in {out}");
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
            Err(e) => eprintln!("arm run: recovering the records failed: {e:#}"),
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
            eprintln!(
                "arm run: run stopped: {}; records in {out}",
                said(format!("the {name} failed (its message is above)"))
            )
        }
        Outcome::Fault(name) => eprintln!(
            "arm run: run stopped on a FAULT: {}; records in {out}",
            said(format!("the {name} reported it (see its message and the monitor's report)"))
        ),
        Outcome::LinkLost => {
            eprintln!("arm run: run stopped: {}; records in {out}", said("the link to the far host was lost".into()))
        }
        Outcome::Incomplete(p) => eprintln!(
            "arm run: run INCOMPLETE: {}; records in {out}",
            said(format!("the {p} left the run without its end-of-run marker"))
        ),
        Outcome::Interrupted => {}
        Outcome::Complete { restarts } => {
            if *restarts > 0 {
                eprintln!("arm run: the controller was restarted {restarts} time(s); the report lists each gap");
            }
            if here(side, NODE_MONITOR) {
                eprintln!("arm run: run complete; records in {out} (summary.json, trace.csv, events.csv, run.mcap)");
            } else {
                eprintln!("arm run: run complete on this host; the monitor's report and records are on the other host");
            }
        }
    }
    Ok(if sup.records_lost() { outcome.status().max(1) } else { outcome.status() })
}
