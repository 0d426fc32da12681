//! The stack's processes as this host runs them: which run here for a `--side`, how each
//! is started (its binary, its arguments, its CPU and priority), and the group the
//! shutdown escalation stops.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use protocol::services::{NODE_BRIDGE, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, NODE_PLANT};

use crate::domain::{self};
use crate::options::Plan;
use crate::placement::Placement;
use crate::shutdown::{self};
use crate::supervise::{Ended, STOPPED_BOUND};

/// Which processes run on this host for a `--side`.
pub(super) fn here(side: Option<&str>, process: &str) -> bool {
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
pub(crate) struct Children {
    pub(crate) bin: PathBuf,
    pub(crate) plan: Plan,
    /// The plant's tick phase, ns, as chosen at registration.
    pub(crate) tick_phase_ns: Option<u64>,
    pub(crate) common: Vec<String>,
    pub(crate) running: BTreeMap<&'static str, Child>,
    /// A chain's: one process per role serves every joint.
    pub(crate) chain: Option<ChainRun>,
}

/// What a chain's processes need beyond one stack's.
pub(crate) struct ChainRun {
    /// Each joint's records directory, where a cause is written for every joint.
    pub(crate) dirs: Vec<PathBuf>,
    /// The bus host: its program and arguments (it takes its own, not the stack's).
    pub(crate) bus_host: Command,
}

impl Children {
    pub(super) fn command(&self, process: &'static str) -> Command {
        if let (NODE_PLANT, Some(chain)) = (process, &self.chain) {
            let mut cmd = Command::new(chain.bus_host.get_program());
            cmd.args(chain.bus_host.get_args());
            self.place(process).apply(&mut cmd);
            return cmd;
        }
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
    pub(super) fn place(&self, process: &str) -> Placement {
        let rt = |offset| self.plan.rt.map(|p| p + offset);
        if self.chain.is_some() {
            if let Some(offset) = chain_priority(process) {
                return Placement { fifo: rt(offset), ..self.plan.loop_place.clone() };
            }
        }
        match process {
            NODE_PLANT => Placement { fifo: rt(0), ..self.plan.loop_place.clone() },
            NODE_CONTROLLER => Placement { fifo: rt(1), ..self.plan.loop_place.clone() },
            NODE_GATE => Placement { fifo: rt(2), ..self.plan.loop_place.clone() },
            NODE_BRIDGE => Placement { fifo: rt(-1).map(|p| p.max(1)), ..self.plan.monitor_place.clone() },
            _ => self.plan.monitor_place.clone(),
        }
    }

    pub(crate) fn start(&mut self, process: &'static str, extra: &[&str]) -> anyhow::Result<()> {
        let mut cmd = self.command(process);
        cmd.args(extra);
        let child =
            cmd.spawn().map_err(|e| anyhow::anyhow!("starting the {process} ({:?}): {e}", cmd.get_program()))?;
        self.running.insert(process, child);
        Ok(())
    }

    pub(super) fn start_bridge(&mut self) -> anyhow::Result<()> {
        let a = &self.plan.args;
        let mut cmd = Command::new(self.bin.join("bridge"));
        cmd.args(["--domain", &self.plan.domain, "--clock", &self.plan.args.clock.to_string()]);
        cmd.args(["--side", a.side.as_deref().unwrap_or_default(), "--arm", &a.arm]);
        cmd.args(["--ready-wait-s", &self.plan.wait_readers_s.unwrap_or(60.0).to_string()]);
        cmd.arg("--counts-json").arg(self.plan.out.join(monitor::records::BRIDGE_JSON));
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
    pub(crate) fn ended(&mut self) -> Vec<(&'static str, Ended)> {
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
    pub(super) fn stopped_past(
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
    pub(super) fn write_cause(&self, process: &'static str, how: String) {
        let cause = monitor::cause::LauncherCause {
            process: process.to_owned(),
            how,
            seen_ns: protocol::messages::monotonic_ns(),
        };
        let dirs = match &self.chain {
            Some(c) => c.dirs.iter().collect(),
            None => vec![&self.plan.out],
        };
        for dir in dirs {
            if let Err(e) = cause.write(dir) {
                runtime::say!("arm run: writing the cause into {}: {e}", dir.display());
            }
        }
    }

    pub(super) fn signal_all(&self, signal: i32) {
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

/// A chain's loop priorities, above the run's base: the bus host on top, the controller
/// and the gate one below it, equal. At a tick every joint's plant thread publishes before
/// the controller runs, which then answers all the joints in one wake; the gate runs once
/// the controller sleeps and decides them all in one wake. One stack's rising order (each
/// stage preempting the one that fed it) would wake the controller and the gate once per
/// joint: at 8 joints that missed about 60× more deadlines (docs/performance.md, "A whole
/// arm in one process per role").
fn chain_priority(process: &str) -> Option<i32> {
    match process {
        NODE_PLANT => Some(2),
        NODE_CONTROLLER | NODE_GATE => Some(1),
        _ => None,
    }
}

/// A `--plant-cmd` driver command: a command line, split on blanks as the shell would.
pub(crate) fn command_line(line: &str) -> Command {
    let mut words = line.split_whitespace();
    let mut c = Command::new(words.next().unwrap_or("false"));
    c.args(words);
    c
}

/// `program` as a path: itself when it names a file, else the first match on PATH.
pub(super) fn program_path(program: &str) -> PathBuf {
    let direct = PathBuf::from(program);
    if program.contains('/') {
        return direct;
    }
    std::env::var_os("PATH")
        .and_then(|paths| std::env::split_paths(&paths).map(|d| d.join(program)).find(|p| p.is_file()))
        .unwrap_or(direct)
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

