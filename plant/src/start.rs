//! The start line of several joints served by one host (a bus host): each joint's plant
//! host waits for its own stack, then, at its activation, for every other joint, so that
//! the joints of one robot take their torque at the same tick 0, or none does.
//!
//! A joint that ends before it reaches the line (its stack never came up) never will:
//! with `all_or_none` (a chain's `on_joint_fault = "stop_all"`) the others then fail their
//! activation, naming it, and hold no torque; otherwise they start without it.
//!
//! The line also keeps the chain's first fault: a joint whose run stops on a fault (its
//! limits, its driver, its peers, its gate's safe action) names it there, and with
//! `all_or_none` every other joint stops at its next driver call, as `joint-stopped`.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crate::arm::Interval;
use crate::driver::{Driver, DriverError, JointState, StopReason};

/// How often a joint waiting at the line looks whether the process was told to stop.
const LOOK_EVERY: Duration = Duration::from_millis(50);

#[derive(Debug, Default)]
struct Line {
    arrived: Vec<String>,
    /// Joints that ended without reaching the line.
    gone: Vec<String>,
    /// The first joint's fault, in words, and that joint.
    first_fault: Option<(String, String)>,
    /// Joints that stopped on their own fault: at their safe torque already, so another
    /// joint's fault stops none of their remaining calls (the safe torque, the end marker).
    faulted: Vec<String>,
}

/// The line `joints` joints start from.
#[derive(Debug)]
pub struct StartLine {
    line: Mutex<Line>,
    moved: Condvar,
    joints: usize,
    all_or_none: bool,
    bound: Duration,
    stop_requested: fn() -> bool,
}

impl StartLine {
    /// `bound`: the longest a joint waits at the line for the others (they each wait
    /// for their own stack first, within their own bound); `stop_requested`: whether the
    /// process was told to stop (SIGINT, SIGTERM), which ends the wait.
    pub fn new(joints: usize, all_or_none: bool, bound: Duration, stop_requested: fn() -> bool) -> Arc<Self> {
        Arc::new(Self {
            line: Mutex::new(Line::default()),
            moved: Condvar::new(),
            joints,
            all_or_none,
            bound,
            stop_requested,
        })
    }

    fn lock(&self) -> MutexGuard<'_, Line> {
        self.line.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Joint `name` is ready for its tick 0: waits until every joint has arrived or gone.
    /// An error, in words, when a joint went and all must start, when the wait passed its
    /// bound, or when the process was told to stop.
    pub fn arrive(&self, name: &str) -> Result<(), String> {
        let until = Instant::now() + self.bound;
        self.register(name);
        let mut line = self.lock();
        loop {
            if self.all_or_none && !line.gone.is_empty() {
                return Err(format!(
                    "{} ended before its tick 0, and the joints of a chain start together \
                     (chain.on_joint_fault = \"stop_all\")",
                    line.gone.join(", ")
                ));
            }
            if line.arrived.len() + line.gone.len() >= self.joints {
                return Ok(());
            }
            if (self.stop_requested)() {
                return Err("told to stop while waiting for the other joints".into());
            }
            let now = Instant::now();
            if now >= until {
                return Err(format!(
                    "after {:.1} s only {} of the {} joints were ready for tick 0",
                    self.bound.as_secs_f64(),
                    line.arrived.join(", "),
                    self.joints
                ));
            }
            line = self.moved.wait_timeout(line, LOOK_EVERY.min(until - now)).unwrap_or_else(|p| p.into_inner()).0;
        }
    }

    /// Joint `name` will arrive: its stack is up. One thread serving every joint registers
    /// each before it activates any, so no joint's [`StartLine::arrive`] waits for a joint
    /// the same thread has yet to activate.
    pub fn register(&self, name: &str) {
        let mut line = self.lock();
        if !line.arrived.iter().any(|a| a == name) {
            line.arrived.push(name.to_owned());
            self.moved.notify_all();
        }
    }

    /// Joint `name` stopped on `reason`: the chain's first fault if it is a fault and the
    /// first, said once on stderr with what the other joints do.
    pub fn stopped(&self, name: &str, reason: &StopReason) {
        if matches!(reason, StopReason::Finished | StopReason::Interrupted) {
            return;
        }
        let mut line = self.lock();
        if !line.faulted.iter().any(|f| f == name) {
            line.faulted.push(name.to_owned());
        }
        if line.first_fault.is_none() {
            let then = match self.all_or_none {
                true => "chain.on_joint_fault = \"stop_all\": every joint stops",
                false => "chain.on_joint_fault = \"continue\": the other joints go on",
            };
            let words = format!("{name} stopped: {reason}; {then}");
            runtime::say!("plant: {words}");
            line.first_fault = Some((name.to_owned(), words));
        }
    }

    /// The chain's first fault, in words.
    pub fn first_fault(&self) -> Option<String> {
        self.lock().first_fault.as_ref().map(|(_, words)| words.clone())
    }

    /// Why joint `name` must stop with the chain: another joint's fault, when all stop,
    /// unless `name` has stopped on a fault of its own.
    fn stops(&self, name: &str) -> Result<(), DriverError> {
        let line = self.lock();
        match &line.first_fault {
            Some((joint, words)) if self.all_or_none && joint != name && !line.faulted.iter().any(|f| f == name) => {
                Err(DriverError::stopped_with_chain(words))
            }
            _ => Ok(()),
        }
    }

    /// Joint `name`'s run ended: if it had not reached the line, it never will.
    pub fn leave(&self, name: &str) {
        let mut line = self.lock();
        if !line.arrived.iter().any(|a| a == name) && !line.gone.iter().any(|g| g == name) {
            line.gone.push(name.to_owned());
            self.moved.notify_all();
        }
    }
}

/// A joint's driver that activates only from the start line: [`StartLine::arrive`],
/// then the driver's own activation; everything else is the driver's.
pub struct AtStartLine<D> {
    pub driver: D,
    line: Arc<StartLine>,
    joint: String,
}

impl<D> AtStartLine<D> {
    pub fn new(driver: D, line: Arc<StartLine>, joint: impl Into<String>) -> Self {
        Self { driver, line, joint: joint.into() }
    }
}

impl<D: Driver> Driver for AtStartLine<D> {
    fn name(&self) -> String {
        self.driver.name()
    }
    fn activate(&mut self) -> Result<(), DriverError> {
        self.line.arrive(&self.joint).map_err(|why| DriverError::stop(format!("{}: {why}", self.joint)))?;
        self.driver.activate()
    }
    fn read(&mut self, t_s: f64) -> Result<JointState, DriverError> {
        self.line.stops(&self.joint)?;
        self.driver.read(t_s)
    }
    fn write(&mut self, torque_nm: f64) -> Result<(), DriverError> {
        self.line.stops(&self.joint)?;
        self.driver.write(torque_nm)
    }
    fn advance(&mut self, t_s: f64, h_s: f64) -> Result<(), DriverError> {
        self.line.stops(&self.joint)?;
        self.driver.advance(t_s, h_s)
    }
    /// Every way out of a joint's run: a joint that had not reached the line never will.
    fn safe_stop(&mut self, reason: &StopReason) {
        self.driver.safe_stop(reason);
        self.line.stopped(&self.joint, reason);
        self.line.leave(&self.joint);
    }
    /// The line learns of the fault before the safe torque, not at the run's end: with
    /// `stop_all` the other joints stop at their next tick, and this one's own safe torque
    /// and end marker are not stopped by a fault another joint told meanwhile.
    fn faulted(&mut self, reason: &StopReason) {
        self.driver.faulted(reason);
        self.line.stopped(&self.joint, reason);
    }
    fn bus_stats(&self) -> Option<protocol::messages::PlantBus> {
        self.driver.bus_stats()
    }
    fn interval(&self) -> Option<&Interval> {
        self.driver.interval()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn never() -> bool {
        false
    }

    fn line(joints: usize, all_or_none: bool) -> Arc<StartLine> {
        StartLine::new(joints, all_or_none, Duration::from_secs(5), never)
    }

    /// Runs `arrive` for each name in its own thread; their results in order.
    fn arrive_all(line: &Arc<StartLine>, names: &[&str]) -> Vec<Result<(), String>> {
        let threads: Vec<_> = names
            .iter()
            .map(|n| {
                let (line, n) = (line.clone(), n.to_string());
                std::thread::spawn(move || line.arrive(&n))
            })
            .collect();
        threads.into_iter().map(|t| t.join().unwrap()).collect()
    }

    #[test]
    fn every_joint_starts_once_all_have_arrived() {
        let l = line(3, true);
        assert!(arrive_all(&l, &["a", "b", "c"]).iter().all(Result::is_ok));
    }

    #[test]
    fn a_joint_that_never_came_stops_all_or_is_left_behind() {
        let l = line(3, true);
        l.leave("c");
        let ends = arrive_all(&l, &["a", "b"]);
        for e in &ends {
            let why = e.as_ref().unwrap_err();
            assert!(why.contains("c ended before its tick 0"), "{why}");
        }
        let l = line(3, false);
        l.leave("c");
        assert!(arrive_all(&l, &["a", "b"]).iter().all(Result::is_ok));
    }

    #[test]
    fn a_joint_that_arrived_and_then_ended_is_not_gone() {
        let l = line(1, true);
        assert_eq!(l.arrive("a"), Ok(()));
        l.leave("a");
        assert!(l.lock().gone.is_empty());
    }

    #[test]
    fn the_wait_is_bounded_and_names_who_arrived() {
        let l = StartLine::new(2, true, Duration::from_millis(120), never);
        let why = l.arrive("a").unwrap_err();
        assert!(why.contains("only a of the 2 joints"), "{why}");
    }

    /// A joint's fault reaches the others at its safe action (`faulted`), while it still
    /// runs: with stop_all their next driver call fails naming it; with continue it does not.
    #[test]
    fn a_fault_stops_the_others_at_the_safe_torque_not_at_its_end() {
        let scenario = protocol::Scenario::paper();
        for (all_or_none, others_stop) in [(true, true), (false, false)] {
            let l = line(2, all_or_none);
            let mut a = AtStartLine::new(crate::SimulatedArm::new(&scenario), l.clone(), "a");
            let mut b = AtStartLine::new(crate::SimulatedArm::new(&scenario), l.clone(), "b");
            assert!(b.read(0.0).is_ok());
            a.faulted(&StopReason::Fault("q = NaN".into()));
            let read = b.read(0.001);
            assert_eq!(read.is_err(), others_stop, "all_or_none {all_or_none}: {read:?}");
            if let Err(e) = read {
                assert!(e.with_chain && e.to_string().contains("a stopped: fault: q = NaN"), "{e}");
            }
            assert!(a.read(0.001).is_ok(), "the faulted joint itself is not stopped by the line");
            assert!(l.first_fault().is_some_and(|f| f.starts_with("a stopped")));
            // b faults too (the same loss, a tick later): its own safe torque still goes out.
            b.faulted(&StopReason::Fault("the controller died".into()));
            assert!(b.write(0.0).is_ok() && b.read(0.002).is_ok(), "a joint at its own fault is not stopped");
        }
    }

    /// One thread serving every joint registers them all, then activates each in turn:
    /// no activation waits for a joint yet to be activated; a joint that never came still
    /// stops all under all_or_none.
    #[test]
    fn joints_registered_by_one_thread_arrive_without_waiting_for_each_other() {
        // A wait would end at the bound, in an error.
        let l = StartLine::new(3, true, Duration::from_secs(2), never);
        for n in ["a", "b", "c"] {
            l.register(n);
        }
        for n in ["a", "b", "c"] {
            assert_eq!(l.arrive(n), Ok(()));
        }
        let l = StartLine::new(3, true, Duration::from_secs(2), never);
        l.register("a");
        l.register("b");
        l.leave("c");
        assert!(l.arrive("a").unwrap_err().contains("c ended before its tick 0"));
    }

    #[test]
    fn a_stop_request_ends_the_wait() {
        fn always() -> bool {
            true
        }
        let l = StartLine::new(2, true, Duration::from_secs(60), always);
        assert!(l.arrive("a").unwrap_err().contains("told to stop"));
    }
}
