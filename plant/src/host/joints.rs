//! Several joints' runs in one thread (a bus host's): one sleep to each tick's deadline
//! for all of them, each joint's tick after it in the chain's order, and one wake-up of
//! the controller for every joint's state of the tick (it drains every joint's states on
//! each wake). A thread per joint paid its own timer wake, and a notification, per joint
//! and tick.
//!
//! Each joint is still its own loop: its own link, its own deadlines judged (its lateness
//! counts the joints ticked before it), its own faults, its own safe stop and end marker.
//! A joint whose run ends is concluded at once, and the others go on without it.

use std::sync::{Arc, Mutex};

use protocol::services::Clock;
use protocol::Scenario;

use crate::driver::Driver;

use super::actuator::Core;
use super::run_loop::{ChainTick, Next, Run};
use super::{conclude, core_of, take_back, HostError, HostOptions, HostReport, Link};

/// One joint of a shared run: its scenario, its driver and its link to its own stack.
pub struct Joint<'a, D, L> {
    pub scenario: &'a Scenario,
    pub driver: D,
    pub link: &'a mut L,
}

/// A joint's parts while its run goes on: its scenario, its driver's core, its link.
type Parts<'p, D, L> = (&'p Scenario, Arc<Mutex<Core<D>>>, &'p mut L);

/// What a joint's run came to, and its driver back (None if its link kept it).
pub type JointEnd<D> = (Result<HostReport, HostError>, Option<D>);

/// Runs every joint in this thread, each stopped safely on every way out, and hands back
/// each one's report and driver in their order. `connected(i)` is told when joint `i`'s
/// stack is up, before any joint is activated (a start line learns who will come).
pub fn run_joints<D: Driver + 'static, L: Link>(
    joints: Vec<Joint<'_, D, L>>,
    options: HostOptions,
    connected: impl FnMut(usize),
) -> Vec<JointEnd<D>> {
    let names: Vec<String> = joints.iter().map(|j| j.driver.name()).collect();
    let mut parts: Vec<Parts<D, L>> =
        joints.into_iter().map(|j| (j.scenario, core_of(j.scenario, j.driver, options), j.link)).collect();
    let results = {
        let mut shared = Shared::new(&mut parts, &names, options);
        shared.run(connected);
        shared.results
    };
    parts
        .into_iter()
        .zip(results)
        .map(|((_, core, _), result)| {
            let result = result.unwrap_or_else(|| Err(HostError::Intake("the joint's run never ended".into())));
            take_back(core, result)
        })
        .collect()
}

/// The joints' runs while they go on (None once concluded) and what each came to.
struct Shared<'a, D: Driver, L: Link> {
    runs: Vec<Option<Run<'a, D, L>>>,
    results: Vec<Option<Result<HostReport, HostError>>>,
    clock: Clock,
    /// Every joint's gate is one process, seen by each joint's watch: its progress is one
    /// fact, read once a tick ([`Shared::chain_progress`]).
    one_gate: bool,
}

impl<'a, D: Driver + 'static, L: Link> Shared<'a, D, L> {
    fn new<'p: 'a>(
        parts: &'a mut [Parts<'p, D, L>],
        names: &'a [String],
        options: HostOptions,
    ) -> Self {
        let runs: Vec<_> = parts
            .iter_mut()
            .zip(names)
            .map(|((scenario, core, link), name)| {
                let mut run = Run::new(scenario, core, &mut **link, options, name);
                run.quiet = true;
                Some(run)
            })
            .collect();
        let results = runs.iter().map(|_| None).collect();
        Self { runs, results, clock: options.clock, one_gate: false }
    }

    /// Every joint's stack, then every joint's activation and one grid of deadlines for
    /// all, then the ticks until every joint has ended.
    fn run(&mut self, mut connected: impl FnMut(usize)) {
        for i in 0..self.runs.len() {
            let Some(run) = self.runs[i].as_mut() else { continue };
            match run.connect() {
                Ok(None) => connected(i),
                Ok(Some(report)) => self.end(i, Ok(report)),
                Err(e) => self.end(i, Err(e)),
            }
        }
        for i in 0..self.runs.len() {
            let Some(run) = self.runs[i].as_mut() else { continue };
            if let Err(e) = run.activate() {
                self.end(i, Err(e));
            }
        }
        // Seen here, on this host: a gate beyond a bridge is the bridge's process.
        let here = self.runs.iter().flatten().all(|r| !r.link.gate_beyond_bridge());
        let mut gates = self.runs.iter().flatten().map(|r| r.link.gate_process());
        let first = gates.next().flatten();
        self.one_gate = here && first.is_some() && gates.all(|g| g == first);
        // One tick k for every joint: the first joint's deadlines are everyone's.
        let Some(grid) = self.runs.iter().flatten().next().map(|r| r.grid) else { return };
        for run in self.runs.iter_mut().flatten() {
            run.grid = grid;
        }
        let ticks = self.runs.iter().flatten().map(|r| r.scenario.ticks()).max().unwrap_or(0);
        for k in 0..ticks {
            if self.runs.iter().all(Option::is_none) {
                return;
            }
            match self.clock {
                Clock::Realtime => self.realtime_tick(k),
                Clock::Stepped => self.stepped_tick(k),
            }
        }
        for i in 0..self.runs.len() {
            if let Some(run) = self.runs[i].as_mut() {
                let result = run.finish();
                self.end(i, result);
            }
        }
    }

    /// One sleep to the deadline, then each joint's tick; the controller woken once (every
    /// joint still running has published its state: a realtime tick that goes on did).
    fn realtime_tick(&mut self, k: u64) {
        let Some(first) = self.runs.iter_mut().flatten().next() else { return };
        let woke = first.link.sleep_until(first.grid.deadline(k));
        let progress = self.chain_progress();
        for i in 0..self.runs.len() {
            let Some(run) = self.runs[i].as_mut() else { continue };
            let next = run.tick(k, Some(ChainTick { woke, progress }));
            self.carry_out(i, next);
        }
        self.wake_controller();
    }

    /// A realtime tick's progress for every joint, when one gate process serves them all:
    /// it decides every joint's commands in each of its wakes, so the tick-done of the
    /// first joint still running is read alone, as every joint's (docs/bus.md). None: each
    /// joint reads its own; a failure is that joint's, and the others read their own.
    fn chain_progress(&mut self) -> Option<bool> {
        if !self.one_gate {
            return None;
        }
        let i = self.runs.iter().position(Option::is_some)?;
        let run = self.runs[i].as_mut()?;
        match run.link.progress() {
            Ok(seen) => Some(seen),
            Err(e) => {
                self.end(i, Err(e));
                None
            }
        }
    }

    /// Every joint's state out, the controller woken once, then each joint's wait for its
    /// gate's decision.
    fn stepped_tick(&mut self, k: u64) {
        let mut waiting = Vec::with_capacity(self.runs.len());
        for i in 0..self.runs.len() {
            let Some(run) = self.runs[i].as_mut() else { continue };
            let next = match run.before_tick(k) {
                Ok(false) => Ok(Some(Next::Leave)),
                Ok(true) => run.stepped_publish(k),
                Err(e) => Err(e),
            };
            match next {
                Ok(None) => waiting.push(i),
                Ok(Some(next)) => self.carry_out(i, Ok(next)),
                Err(e) => self.carry_out(i, Err(e)),
            }
        }
        self.wake_controller();
        for i in waiting {
            if let Some(run) = self.runs[i].as_mut() {
                let next = run.stepped_settle(k);
                self.carry_out(i, next);
            }
        }
    }

    /// The controller's one wake-up for the states published quietly this tick, through
    /// the last joint still running (none: nothing to wake for; a joint that ended woke it
    /// with its end marker); a failure is that joint's.
    fn wake_controller(&mut self) {
        let Some(i) = self.runs.iter().rposition(Option::is_some) else { return };
        let Some(run) = self.runs[i].as_mut() else { return };
        if let Err(e) = run.link.wake_readers() {
            self.end(i, Err(e));
        }
    }

    /// What joint `i`'s tick said: go on, or its run's end.
    fn carry_out(&mut self, i: usize, next: Result<Next, HostError>) {
        match next {
            Ok(Next::Go) => {}
            Ok(Next::Leave) => {
                if let Some(run) = self.runs[i].as_mut() {
                    let result = run.finish();
                    self.end(i, result);
                }
            }
            Ok(Next::Return(report)) => self.end(i, Ok(report)),
            Err(e) => self.end(i, Err(e)),
        }
    }

    /// Joint `i`'s run is over: concluded now (its safe stop), the others go on.
    fn end(&mut self, i: usize, result: Result<HostReport, HostError>) {
        if let Some(run) = self.runs[i].take() {
            let Run { scenario, core, link, .. } = run;
            self.results[i] = Some(conclude(scenario, core, link, result));
        }
    }
}
