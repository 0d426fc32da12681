//! The loop of one run, in either clock: each tick's state out and actuation in, the
//! deadlines, the stall and loss watches, the restart recovery, and the end of the run.

use std::sync::{Arc, Mutex};

use protocol::config::SafetyParams;
use protocol::messages::{GateActuation, PlantState, FLAG_AWAITING_RESTART, FLAG_LAST_TICK};
use protocol::services::Clock;
use protocol::services::{NODE_CONTROLLER, NODE_GATE};
use protocol::Scenario;
use runtime::peers::Lost;
use runtime::LoopEnd;

use crate::driver::{Driver, DriverError, StopReason};
use crate::health::{LoopHealth, Observation, Verdict};

use super::actuator::{lock, retry_once, Core};
use super::fault::{commands_rejected, lost_fault, out_of_limits, stall_fault, Fault, StallBound};
use super::peers::{HostError, Link, Wake};
use super::{HostOptions, HostReport};

/// What a run has counted so far.
pub(super) struct Tally {
    published: u64,
    pub(super) missed: u64,
    pub(super) restarts: u64,
}

/// The plant waits at the safe action for a restarted controller.
pub(super) struct Recovery {
    pub(super) lost: Lost,
    pub(super) tick: u64,
    pub(super) since_ns: u64,
    /// The tick from which the safe torque replaces the held one (`hold_s` after the loss).
    pub(super) safe_from_tick: u64,
    pub(super) safe_applied: bool,
}

/// What one tick of the loop tells the loop.
pub(super) enum Next {
    Go,
    /// Leave the loop for the end of the run (the safe action, if faulted).
    Leave,
    /// The run is over now (interrupted, or the peers ended it).
    Return(HostReport),
}

/// One run of the loop: the scenario's constants, the driver's core, the stack's link, and
/// what the run has found so far.
pub(super) struct Run<'a, D: Driver, L: Link> {
    pub(super) scenario: &'a Scenario,
    pub(super) core: &'a Arc<Mutex<Core<D>>>,
    pub(super) link: &'a mut L,
    pub(super) options: HostOptions,
    pub(super) name: &'a str,
    pub(super) safety: SafetyParams,
    pub(super) h: f64,
    pub(super) tolerance_ns: u64,
    pub(super) hold_ticks: u64,
    /// Realtime: how long a dead controller may take to be replaced, ns (0: never).
    pub(super) restart_ns: u64,
    /// The ticks' period and, from right before tick 0 (realtime), their deadlines.
    pub(super) grid: protocol::TickGrid,
    pub(super) tally: Tally,
    pub(super) recovery: Option<Recovery>,
    pub(super) health: LoopHealth,
    pub(super) fault: Option<Fault>,
    pub(super) stop_at_tick: u64,
    /// Ticks between two publications of the driver's bus statistics.
    bus_every: u64,
    /// States go out without waking their readers: a host serving several joints wakes
    /// the controller once a tick, for all of them ([`Link::wake_readers`]).
    pub(super) quiet: bool,
}

/// What the host of several joints did once for every joint's realtime tick: the sleep to
/// the tick's deadline, and (when one gate process serves them all) the read of the gate's
/// progress (None: each joint reads its own, [`Link::progress`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct ChainTick {
    pub(super) woke: Wake,
    pub(super) progress: Option<bool>,
}

pub(super) fn run_loop<D: Driver + 'static, L: Link>(
    scenario: &Scenario,
    core: &Arc<Mutex<Core<D>>>,
    link: &mut L,
    options: HostOptions,
    name: &str,
) -> Result<HostReport, HostError> {
    let mut run = Run::new(scenario, core, link, options, name);
    if let Some(end) = run.start()? {
        return Ok(end);
    }
    for k in 0..scenario.ticks() {
        match run.tick(k, None)? {
            Next::Go => {}
            Next::Leave => break,
            Next::Return(report) => return Ok(report),
        }
    }
    run.finish()
}

impl<'a, D: Driver + 'static, L: Link> Run<'a, D, L> {
    pub(super) fn new(
        scenario: &'a Scenario,
        core: &'a Arc<Mutex<Core<D>>>,
        link: &'a mut L,
        options: HostOptions,
        name: &'a str,
    ) -> Self {
        let safety = *scenario.safety();
        let h = scenario.h_s();
        // Realtime: a dead controller may be replaced (`safety.restart_wait_s`).
        let restart_ns = if options.clock == Clock::Realtime { (safety.restart_wait_s * 1e9) as u64 } else { 0 };
        Run {
            scenario,
            core,
            link,
            options,
            name,
            safety,
            h,
            tolerance_ns: (options.deadline_tolerance * h * 1e9) as u64,
            hold_ticks: (safety.hold_s / h).ceil() as u64,
            restart_ns,
            grid: protocol::TickGrid::new(protocol::period_ns(h), 0),
            tally: Tally { published: 0, missed: 0, restarts: 0 },
            recovery: None,
            health: LoopHealth::new((safety.stall_s * 1e9) as u64, restart_ns > 0),
            fault: None,
            stop_at_tick: scenario.ticks(),
            // A bus driver's statistics go out about once a second (and before the end marker).
            bus_every: ((1.0 / h).round() as u64).max(1),
            quiet: false,
        }
    }
}

impl<D: Driver + 'static, L: Link> Run<'_, D, L> {
    fn drive(&self) -> impl Fn(DriverError) -> HostError + '_ {
        |e| HostError::Driver { driver: self.name.to_owned(), source: e }
    }

    /// What the run came to, ending with `end` (and the fault it found, if any).
    pub(super) fn report(&mut self, end: LoopEnd) -> HostReport {
        let act = lock(self.core).act;
        HostReport {
            end,
            ticks_published: self.tally.published,
            actuations_received: act.received,
            actuations_rejected: act.rejected,
            actuations_clamped: act.clamped,
            missed_deadlines: self.tally.missed,
            fault: self.fault.take(),
            restarts: self.tally.restarts,
            longest_wait_ns: self.health.longest_wait_ns(),
        }
    }

    /// The intake, the peer wait and the driver's activation: `Some` when the run ends
    /// before tick 0.
    fn start(&mut self) -> Result<Option<HostReport>, HostError> {
        if let Some(end) = self.connect()? {
            return Ok(Some(end));
        }
        self.activate()?;
        Ok(None)
    }

    /// The intake and the peer wait: `Some` when the run ends before tick 0.
    pub(super) fn connect(&mut self) -> Result<Option<HostReport>, HostError> {
        // Realtime: each actuation reaches the driver the moment it arrives. Started before
        // the peer wait so its reader is connected when tick 0 goes out.
        if self.options.clock == Clock::Realtime {
            let shared = self.core.clone();
            self.link.start_intake(Arc::new(move |a: &GateActuation, at_ns: u64| lock(&shared).actuate(a, at_ns)))?;
        }
        // No sample may be lost to start-up order: every peer must be connected first.
        let (wake, missing) = self.link.wait_for_peers(self.options.wait_peers)?;
        if let Some(end) = wake.end() {
            return Ok(Some(self.report(end)));
        }
        if wake == Wake::TimedOut {
            return Err(HostError::PeersMissing {
                waited_s: self.options.wait_peers.as_secs_f64(),
                missing: missing.join("; "),
            });
        }
        // Across a link the gate's progress comes through the bridges: the bound covers it.
        if self.options.clock == Clock::Realtime && self.link.gate_beyond_bridge() {
            let bound = self.safety.stall_s + self.options.link_allowance.as_secs_f64();
            runtime::say!(
                "plant: the gate is beyond a bridge: stall bound {:.0} ms (safety.stall_s {:.0} ms + {:.0} ms for the link, --link-stall-ms)",
                bound * 1e3,
                self.safety.stall_s * 1e3,
                self.options.link_allowance.as_secs_f64() * 1e3
            );
            self.health = LoopHealth::new((bound * 1e9) as u64, self.restart_ns > 0);
        }
        Ok(None)
    }

    /// The driver's activation (only now, right before tick 0, may the actuator hold
    /// torque), and the ticks' deadlines from now on.
    pub(super) fn activate(&mut self) -> Result<(), HostError> {
        let mut c = lock(self.core);
        c.driver.activate().map_err(self.drive())?;
        c.activated = true;
        drop(c);
        self.grid = protocol::TickGrid::starting(self.link.now_ns(), self.grid.period_ns(), self.options.tick_phase_ns);
        self.health.start_at(self.grid.deadline(0));
        Ok(())
    }

    /// Tick `k`: `chain` is what the caller did once for several joints (realtime: the
    /// sleep to the deadline, the gate's progress), None to do it here.
    pub(super) fn tick(&mut self, k: u64, chain: Option<ChainTick>) -> Result<Next, HostError> {
        if !self.before_tick(k)? {
            return Ok(Next::Leave);
        }
        match self.options.clock {
            Clock::Realtime => self.realtime_tick(k, chain),
            Clock::Stepped => match self.stepped_publish(k)? {
                Some(next) => Ok(next),
                None => self.stepped_settle(k),
            },
        }
    }

    /// Whether tick `k` runs (a fault's hold may end the run before its last tick); the
    /// driver's bus statistics, when they are due.
    pub(super) fn before_tick(&mut self, k: u64) -> Result<bool, HostError> {
        if k >= self.stop_at_tick {
            return Ok(false);
        }
        if k > 0 && k.is_multiple_of(self.bus_every) {
            self.publish_bus()?;
        }
        Ok(true)
    }

    /// The last tick's flag on tick `k`'s state.
    fn last_flag(&self, k: u64) -> u32 {
        if k + 1 == self.scenario.ticks() {
            FLAG_LAST_TICK
        } else {
            0
        }
    }

    fn publish(&mut self, state: PlantState) -> Result<(), HostError> {
        match self.quiet {
            true => self.link.publish_quiet(state),
            false => self.link.publish(state),
        }
    }

    fn publish_bus(&mut self) -> Result<(), HostError> {
        let bus = lock(self.core).driver.bus_stats();
        if let Some(b) = bus {
            self.link.publish_bus(b)?;
        }
        Ok(())
    }

    /// A realtime tick: sleep to the deadline, judge the loop (or the wait for a restart),
    /// then sample, publish and advance.
    fn realtime_tick(&mut self, k: u64, chain: Option<ChainTick>) -> Result<Next, HostError> {
        let deadline = self.grid.deadline(k);
        let woke = chain.map_or_else(|| self.link.sleep_until(deadline), |c| c.woke);
        if let Some(end) = woke.end() {
            return Ok(Next::Return(self.report(end)));
        }
        let now = self.link.now_ns();
        let lateness_ns = now.saturating_sub(deadline);
        if lateness_ns > self.tolerance_ns {
            self.tally.missed += 1;
        }
        if self.fault.is_none() {
            if self.recovery.is_some() {
                self.recovering(k, now)?;
            } else {
                self.judge(k, now, lateness_ns, chain.and_then(|c| c.progress))?;
            }
        }
        // The driver is held from the read to the advance: an actuation that arrives
        // meanwhile is applied from the next interval on.
        let t = self.scenario.time_of_tick(k);
        let mut c = lock(self.core);
        let state = c.sample(self.scenario, k, lateness_ns, self.tally.missed, self.last_flag(k));
        let state = state.map_err(self.drive())?;
        self.publish(state)?;
        self.tally.published += 1;
        if self.recovery.is_none() {
            self.health.published(self.link.now_ns());
        }
        if self.fault.is_none() {
            let rejected = c.safe_action_tick.map(|tick| commands_rejected(tick, self.safety.max_rejects));
            if let Some(f) = out_of_limits(&state, &self.safety).or(rejected) {
                c.faulted = true;
                self.fault = Some(f);
                self.stop_at_tick = k + 1 + self.hold_ticks;
            }
        }
        retry_once(&mut c.driver, |d| d.advance(t, self.h)).map_err(self.drive())?;
        Ok(Next::Go)
    }

    /// Waiting at the safe action for a restarted controller: resumed, given up, or the
    /// safe torque once `hold_s` has passed (and the gate's loss ends it).
    fn recovering(&mut self, k: u64, now: u64) -> Result<(), HostError> {
        let Some(rec) = self.recovery.as_mut() else { return Ok(()) };
        let mut c = lock(self.core);
        if !c.paused {
            drop(c);
            self.tally.restarts += 1;
            runtime::say!(
                "plant: the loop resumed at tick {k} with a restarted controller, {} ticks ({:.3} s) after the loss",
                k - rec.tick,
                (now - rec.since_ns) as f64 / 1e9
            );
            self.recovery = None;
            self.health.reset();
            let _ = self.link.progress()?;
            return Ok(());
        }
        if now.saturating_sub(rec.since_ns) > self.restart_ns {
            drop(c);
            self.fault = Some(Fault {
                message: format!(
                    "{}, and no restarted controller resumed the loop within {} s (safety.restart_wait_s)",
                    rec.lost, self.safety.restart_wait_s
                ),
                ..lost_fault(rec.lost, rec.tick)
            });
            // The safe torque is on already, or goes on now.
            self.stop_at_tick = k.max(rec.safe_from_tick);
        } else {
            if k >= rec.safe_from_tick && !rec.safe_applied {
                let name = self.name;
                c.driver
                    .write(self.safety.safe_torque_nm)
                    .map_err(|e| HostError::Driver { driver: name.to_owned(), source: e })?;
                c.act.torque_nm = self.safety.safe_torque_nm;
                rec.safe_applied = true;
            }
            drop(c);
            // The controller's own loss is known (and may come late from the watch, after
            // the stall check saw it): only the gate's matters now.
            if let Some(lost) = self.link.lost_peer()?.filter(|l| l.peer != NODE_CONTROLLER) {
                self.fault = Some(lost_fault(lost, k));
                self.stop_at_tick = k + self.hold_ticks;
            }
        }
        if self.fault.is_some() {
            lock(self.core).faulted = true;
        }
        Ok(())
    }

    /// The loop's health at this tick, carried out: go on, a fault, or the wait for a
    /// restarted controller.
    /// `progress`: the gate's progress as the host of several joints read it for all of
    /// them (None: read here).
    fn judge(&mut self, k: u64, now: u64, lateness_ns: u64, progress: Option<bool>) -> Result<(), HostError> {
        // Liveness without control traffic: the gate's tick-done, which costs no wake-up
        // here, is the loop's progress; silence on the actuation service is normal under
        // an event trigger and proves nothing.
        let seen = Observation {
            now_ns: now,
            lateness_ns,
            behind: lateness_ns > self.grid.period_ns(),
            progress: match progress {
                Some(seen) => seen,
                None => self.link.progress()?,
            },
            lost: self.link.lost_peer()?,
        };
        let link = &*self.link;
        let gone = || [NODE_CONTROLLER, NODE_GATE].into_iter().find(|p| link.peer_gone(p));
        let verdict = self.health.observe(seen, gone, || link.stopped_peer());
        if let Some(slow) = self.health.take_slow_answer() {
            let why = if slow.in_start_window {
                format!(
                    "the run's first {:.0} ms allow {:.0} ms: the peers map each other's shared memory on their first samples",
                    crate::health::START_WINDOW.as_secs_f64() * 1e3,
                    crate::health::START_BOUND.as_secs_f64() * 1e3
                )
            } else {
                "no stall: the plant's look before this one was within the bound".to_owned()
            };
            runtime::say!(
                "plant: warning: {}: the gate's answer took {:.1} ms at tick {k}, more than safety.stall_s = {:.0} ms ({why})",
                self.name,
                slow.waited_ns as f64 / 1e6,
                self.safety.stall_s * 1e3,
            );
        }
        match verdict {
            Verdict::Go => {}
            Verdict::Stalled { process, for_ns } => {
                self.fault = Some(stall_fault(process, k, for_ns, StallBound::Progress(self.safety.stall_s)));
            }
            Verdict::Lost(lost) => self.fault = Some(lost_fault(lost, k)),
            Verdict::AwaitRestart(lost) => self.await_restart(lost, k, now)?,
        }
        if self.fault.is_some() {
            lock(self.core).faulted = true;
            self.stop_at_tick = k + self.hold_ticks;
        }
        Ok(())
    }

    /// Hold, then the safe torque, and wait for a restarted controller: the run goes on if
    /// the gate resumes it in time.
    fn await_restart(&mut self, lost: Lost, k: u64, now: u64) -> Result<(), HostError> {
        let mut c = lock(self.core);
        c.paused = true;
        let held = c.act.torque_nm;
        drop(c);
        let f = lost_fault(lost, k);
        let (t, safety) = (self.scenario.time_of_tick(k), &self.safety);
        runtime::say!(
            "plant: FAULT at tick {k} (t = {t:.3} s): {}; holding {held:.3} N·m for {} s, then the \
             safe torque {} N·m, and waiting up to {} s (safety.restart_wait_s) for a restarted controller",
            f.message, safety.hold_s, safety.safe_torque_nm, safety.restart_wait_s
        );
        self.link.publish_fault(f.record(t, held, safety.safe_torque_nm, FLAG_AWAITING_RESTART))?;
        self.recovery =
            Some(Recovery { lost, tick: k, since_ns: now, safe_from_tick: k + self.hold_ticks, safe_applied: false });
        Ok(())
    }

    /// A stepped tick's first half: sample and publish (Some: the run leaves, out of
    /// its limits).
    pub(super) fn stepped_publish(&mut self, k: u64) -> Result<Option<Next>, HostError> {
        let state = lock(self.core).sample(self.scenario, k, 0, 0, self.last_flag(k)).map_err(self.drive())?;
        self.publish(state)?;
        self.tally.published += 1;
        if let Some(f) = out_of_limits(&state, &self.safety) {
            self.fault = Some(f);
            return Ok(Some(Next::Leave));
        }
        Ok(None)
    }

    /// A stepped tick's second half: wait for the gate's decision, apply what it sent,
    /// advance. Tick k+1 starts only when the gate has decided tick k.
    pub(super) fn stepped_settle(&mut self, k: u64) -> Result<Next, HostError> {
        match self.link.wait_tick_done(false, self.options.step_timeout)? {
            Wake::Ready => {}
            Wake::Lost(lost) => {
                self.fault = Some(lost_fault(lost, k));
                return Ok(Next::Leave);
            }
            Wake::Stalled { process, for_ns } => {
                self.fault = Some(stall_fault(Some(process), k, for_ns, StallBound::SeenStopped));
                return Ok(Next::Leave);
            }
            Wake::Interrupted => return Ok(Next::Return(self.report(LoopEnd::Interrupted))),
            Wake::TimedOut => {
                return Err(HostError::TickTimeout { tick: k, timeout_s: self.options.step_timeout.as_secs_f64() })
            }
        }
        let t = self.scenario.time_of_tick(k);
        let mut c = lock(self.core);
        self.link.take_actuations(&mut |a, at_ns| c.actuate(a, at_ns))?;
        if let Some(e) = c.failure.take() {
            return Err((self.drive())(e));
        }
        if let Some(tick) = c.safe_action_tick {
            self.fault = Some(commands_rejected(tick, self.safety.max_rejects));
            return Ok(Next::Leave);
        }
        retry_once(&mut c.driver, |d| d.advance(t, self.h)).map_err(self.drive())?;
        Ok(Next::Go)
    }

    /// After the last tick: the safe action on a fault (or the last tick's confirmation),
    /// the bus report, and the end marker.
    pub(super) fn finish(&mut self) -> Result<HostReport, HostError> {
        if let (None, Some(rec)) = (&self.fault, &self.recovery) {
            self.fault = Some(Fault {
                message: format!("{}, and the run ended before a restarted controller resumed it", rec.lost),
                ..lost_fault(rec.lost, rec.tick)
            });
        }
        let n = self.scenario.ticks();
        if self.fault.is_some() {
            self.safe_action()?;
        } else if self.options.clock == Clock::Realtime && n > 0 {
            // Count the last tick's actuation too: wait (bounded) until the gate has decided it.
            match self.link.wait_tick_done(true, self.options.step_timeout)? {
                Wake::Lost(lost) => self.fault = Some(lost_fault(lost, n)),
                Wake::Stalled { process, for_ns } => {
                    self.fault = Some(stall_fault(Some(process), n, for_ns, StallBound::SeenStopped))
                }
                Wake::Interrupted => return Ok(self.report(LoopEnd::Interrupted)),
                Wake::TimedOut => runtime::say!(
                    "plant: warning: the gate did not confirm the last tick within {} s",
                    self.options.step_timeout.as_secs_f64()
                ),
                Wake::Ready => {}
            }
            self.link.stop_intake()?;
        }
        // Nothing is timed from here on: the ports' teardown must not hold the peers off
        // the CPU while they pass the end marker on.
        runtime::sched::leave_realtime();
        self.publish_bus()?;
        // The end marker carries the final state and, as its seq, the number of data
        // samples sent.
        let end = lock(self.core).sample(self.scenario, self.tally.published, 0, self.tally.missed, 0);
        let end = end.map_err(self.drive())?;
        self.link.publish_end(end)?;
        let end = self.fault.as_ref().map_or(LoopEnd::Finished, |f| LoopEnd::Fault(f.kind));
        Ok(self.report(end))
    }

    /// The safe action: the last torque was held for `hold_s`; now the safe torque, the
    /// fault on its service, and the end marker, so every peer still alive ends.
    fn safe_action(&mut self) -> Result<(), HostError> {
        let Some(f) = &self.fault else { return Ok(()) };
        let safe = self.safety.safe_torque_nm;
        let mut c = lock(self.core);
        c.faulted = true;
        let held = c.act.torque_nm;
        c.driver.faulted(&StopReason::Fault(f.message.clone()));
        c.driver.write(safe).map_err(|e| HostError::Driver { driver: self.name.to_owned(), source: e })?;
        c.act.torque_nm = safe;
        drop(c);
        let t = self.scenario.time_of_tick(f.tick);
        runtime::say!(
            "plant: FAULT at tick {} (t = {t:.3} s): {}; held {held:.3} N·m for {} s, then the safe torque {safe} N·m",
            f.tick, f.message, self.safety.hold_s
        );
        self.link.publish_fault(f.record(t, held, safe, 0))?;
        Ok(())
    }
}
