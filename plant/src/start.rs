//! The start line of several joints served by one host (a bus host): the host's one
//! thread brings up every joint's stack first ([`StartLine::register`]), then activates
//! each joint ([`StartLine::arrive`]), so that the joints of one robot take their torque
//! at the same tick 0, or none does.
//!
//! A joint that ends before it reaches the line (its stack never came up) never will:
//! with `all_or_none` (a chain's `on_joint_fault = "stop_all"`) the others then fail their
//! activation, naming it, and hold no torque; otherwise they start without it.
//!
//! The line also keeps the chain's first fault: a joint whose run stops on a fault (its
//! limits, its driver, its peers, its gate's safe action) names it there, and with
//! `all_or_none` every other joint stops at its next driver call, as `joint-stopped`.

use std::sync::{Arc, Mutex, MutexGuard};

use crate::arm::Interval;
use crate::driver::{Driver, DriverError, JointState, StopReason};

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
    joints: usize,
    all_or_none: bool,
}

impl StartLine {
    pub fn new(joints: usize, all_or_none: bool) -> Arc<Self> {
        Arc::new(Self { line: Mutex::new(Line::default()), joints, all_or_none })
    }

    fn lock(&self) -> MutexGuard<'_, Line> {
        self.line.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Joint `name` is ready for its tick 0, once every joint's stack is up or gone. An
    /// error, in words, when a joint went and all must start, or when a joint is activated
    /// before every joint was registered or gone (the host's order broken: no joint may
    /// take torque before it knows the others will).
    pub fn arrive(&self, name: &str) -> Result<(), String> {
        self.register(name);
        let line = self.lock();
        if self.all_or_none && !line.gone.is_empty() {
            return Err(format!(
                "{} ended before its tick 0, and the joints of a chain start together \
                 (chain.on_joint_fault = \"stop_all\")",
                line.gone.join(", ")
            ));
        }
        if line.arrived.len() + line.gone.len() < self.joints {
            return Err(format!(
                "activated while only {} of the {} joints' stacks were up",
                line.arrived.join(", "),
                self.joints
            ));
        }
        Ok(())
    }

    /// Joint `name` will arrive: its stack is up. The host registers every joint before
    /// it activates any.
    pub fn register(&self, name: &str) {
        let mut line = self.lock();
        if !line.arrived.iter().any(|a| a == name) {
            line.arrived.push(name.to_owned());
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

    fn line(joints: usize, all_or_none: bool) -> Arc<StartLine> {
        StartLine::new(joints, all_or_none)
    }

    #[test]
    fn every_joint_starts_once_all_are_registered() {
        let l = line(3, true);
        for n in ["a", "b", "c"] {
            l.register(n);
        }
        for n in ["a", "b", "c"] {
            assert_eq!(l.arrive(n), Ok(()));
        }
    }

    #[test]
    fn a_joint_that_never_came_stops_all_or_is_left_behind() {
        let l = line(3, true);
        l.register("a");
        l.register("b");
        l.leave("c");
        for n in ["a", "b"] {
            let why = l.arrive(n).unwrap_err();
            assert!(why.contains("c ended before its tick 0"), "{why}");
        }
        let l = line(3, false);
        l.register("a");
        l.register("b");
        l.leave("c");
        assert_eq!((l.arrive("a"), l.arrive("b")), (Ok(()), Ok(())));
    }

    #[test]
    fn a_joint_that_arrived_and_then_ended_is_not_gone() {
        let l = line(1, true);
        assert_eq!(l.arrive("a"), Ok(()));
        l.leave("a");
        assert!(l.lock().gone.is_empty());
    }

    #[test]
    fn an_activation_before_every_stack_is_up_is_refused_naming_who_was() {
        let l = line(3, false);
        l.register("a");
        let why = l.arrive("b").unwrap_err();
        assert!(why.contains("only a, b of the 3 joints"), "{why}");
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
}
