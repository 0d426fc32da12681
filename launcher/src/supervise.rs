//! The supervisor's policy as a value: fed the end of each process (and the user's
//! stop), it says what the launcher does next, and at the end how the run went, in the
//! words of `protocol`'s exit table. No processes here: [`crate::run`] carries the
//! actions out.

use protocol::services::{
    lost_peer_of_exit, EXIT_FAULT, EXIT_INTERRUPTED, EXIT_LINK_LOST, EXIT_RECORDS_LOST, NODE_BRIDGE, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR,
};

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// It exited with this status.
    Code(i32),
    /// A signal killed it.
    Signal(i32),
}

impl Ended {
    /// The shell's convention: 128 + the signal.
    pub fn status(self) -> i32 {
        match self {
            Ended::Code(c) => c,
            Ended::Signal(s) => 128 + s,
        }
    }

    /// The signal that ended it: its own, or the one a wrapper that passes its child's
    /// end on as 128 + the signal reports (a plant behind an emulated device).
    fn signal(self) -> Option<i32> {
        match self {
            Ended::Signal(s) => Some(s),
            Ended::Code(c) if c > 128 && c <= 128 + 64 && c != EXIT_INTERRUPTED => Some(c - 128),
            Ended::Code(_) => None,
        }
    }
}

impl std::fmt::Display for Ended {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.signal(), self) {
            (Some(s), _) => write!(f, "killed by signal {s} ({})", signal_name(s)),
            (None, Ended::Code(c)) => write!(f, "exit status {c}"),
            (None, Ended::Signal(_)) => Ok(()),
        }
    }
}

fn signal_name(s: i32) -> &'static str {
    match s {
        libc::SIGHUP => "HUP",
        libc::SIGINT => "INT",
        libc::SIGQUIT => "QUIT",
        libc::SIGABRT => "ABRT",
        libc::SIGKILL => "KILL",
        libc::SIGSEGV => "SEGV",
        libc::SIGPIPE => "PIPE",
        libc::SIGTERM => "TERM",
        libc::SIGBUS => "BUS",
        _ => "?",
    }
}

/// What the launcher does after a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Nothing: the others go on (or are ending by themselves).
    Continue,
    /// Start a new controller that resumes from the gate's checkpoint.
    Restart,
    /// The others notice by themselves and fail safe: stop whoever is still there after
    /// [`REAP_AFTER`].
    Reap,
    /// Stop everyone now, the monitor first.
    StopAll,
}

/// How long the others have to end by themselves after a loss or a fault (they notice
/// within ~50 ms; the monitor writes what it has).
pub const REAP_AFTER: std::time::Duration = std::time::Duration::from_secs(1);

/// How long a process of this host may stay stopped (SIGSTOP, or held by a debugger:
/// `/proc` state `T` or `t`) before the launcher names it as the run's stall and stops
/// the run. The plant names a stopped controller or gate well within it (one `stall_s`
/// in the realtime clock, half a second in the stepped one); this bound is for the two
/// nobody else can judge: a stopped plant, whose actuator the stack can no longer
/// command (the servo's own watchdog is then the arm's guard), and a stopped monitor. A
/// shorter pause is survived.
pub const STOPPED_BOUND: std::time::Duration = std::time::Duration::from_secs(1);

/// How a finished run went.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    /// Every process finished its run (`restarts` controller restarts on the way).
    Complete {
        restarts: u32,
    },
    Interrupted,
    /// A process failed or died; its message was printed when it did.
    Failed(&'static str),
    /// The run stopped on a FAULT (the process that reported it first).
    Fault(&'static str),
    /// The bridge lost the far host.
    LinkLost,
    /// This peer left the run without its end-of-run marker.
    Incomplete(&'static str),
}

impl Outcome {
    /// The launcher's exit status.
    pub fn status(&self) -> i32 {
        match self {
            Outcome::Complete { .. } => 0,
            Outcome::Interrupted => EXIT_INTERRUPTED,
            _ => 1,
        }
    }
}

/// A death the remaining processes notice by themselves and fail safe on, in words: the
/// bridge's (the processes it stood for are gone with it; the ones here lose the far
/// side), a loop process's (the plant, every joint's in a chain, judges its loss within
/// safety.stall_s, takes the safe action and records its fault; a stop of ours now would
/// race it). None for the others, whose death stops the run at once.
fn left_to_the_others(name: &str, end: Ended) -> Option<String> {
    match name {
        NODE_BRIDGE => Some(format!("the bridge died ({end}): this host's processes lose the far side and fail safe")),
        NODE_CONTROLLER | NODE_GATE => Some(format!("{name} died ({end}): the plant takes the safe action on its loss")),
        _ => None,
    }
}

/// The policy's state.
#[derive(Debug, Default)]
pub struct Supervisor {
    restart_controller: bool,
    max_restarts: u32,
    restarts: u32,
    interrupted: bool,
    failed: Option<&'static str>,
    fault: Option<&'static str>,
    incomplete: Option<&'static str>,
    link_lost: bool,
    /// The monitor saw the run through but could not write all of its records.
    records_lost: bool,
    /// The run has stopped (a loss, a fault): the reaper's clock runs.
    reaping: bool,
    /// The process whose end is the run's cause, and how it ended in words (`died
    /// (killed by signal 9 (KILL))`), until taken.
    cause: Option<(&'static str, String)>,
}

impl Supervisor {
    /// `restart_controller`: a controller that crashes is replaced, at most `max_restarts` times.
    pub fn new(restart_controller: bool, max_restarts: u32) -> Self {
        Self { restart_controller, max_restarts, ..Self::default() }
    }

    /// SIGINT or SIGTERM reached the launcher.
    pub fn interrupt(&mut self) -> Action {
        self.interrupted = true;
        Action::StopAll
    }

    /// The monitor said its records are incomplete (exit 9).
    pub fn records_lost(&self) -> bool {
        self.records_lost
    }

    pub fn interrupted(&self) -> bool {
        self.interrupted
    }

    /// `process` could not be started: the run fails on it.
    pub fn failed_to_start(&mut self, process: &'static str) {
        self.failed.get_or_insert(process);
    }

    /// `name` ended as `end`; `reaped_late` says the reaper had to stop it. Returns what
    /// to do, and what to say.
    pub fn on_exit(&mut self, name: &'static str, end: Ended, reaped_late: bool) -> (Action, Option<String>) {
        let rc = end.status();
        let peer = lost_peer_of_exit(rc);
        // After a stop of ours, or a failure already named, nothing is a second cause.
        if self.interrupted || self.failed.is_some() {
            return (Action::Continue, None);
        }
        if name == NODE_CONTROLLER && self.may_restart(rc, peer) {
            if self.restarts < self.max_restarts {
                self.restarts += 1;
                let words = format!(
                    "the controller died ({end}): starting a new one (restart {} of {}); the plant holds the safe action meanwhile",
                    self.restarts, self.max_restarts
                );
                return (Action::Restart, Some(words));
            }
            let words = format!("the controller died ({end}) and --max-restarts {} is used up", self.max_restarts);
            self.failed = Some(name);
            self.cause = Some((name, format!("died ({end})")));
            return (Action::StopAll, Some(words));
        }
        if rc == EXIT_RECORDS_LOST && name == NODE_MONITOR {
            self.records_lost = true;
            return (Action::Continue, None);
        }
        if rc == EXIT_LINK_LOST {
            if !self.link_lost && self.fault.is_none() {
                self.cause = Some((name, "lost the link to the far host (its message is above)".into()));
            }
            self.link_lost = true;
            return self
                .reap("the bridge lost the far host (its message is above): this host's processes fail safe".into());
        }
        if rc == EXIT_FAULT {
            let first = self.fault.is_none();
            self.fault.get_or_insert(name);
            return match name {
                // The monitor ended on the plant's end marker after the fault record: the
                // others end by themselves too (a bridge within its link lease), but a
                // stopped process (the fault's cause, perhaps) never does: reaped after
                // REAP_AFTER.
                NODE_MONITOR if first => self.reap(
                    "the monitor's records show the run stopped on a FAULT (the plant's message is on its host)".into(),
                ),
                NODE_MONITOR => (Action::Continue, None),
                _ => self.reap(format!(
                    "the {name} stopped the run on a FAULT and took the safe action (its message is above)"
                )),
            };
        }
        if let Some(peer) = peer {
            if self.fault.is_some() {
                return self.reap_quietly();
            }
            self.incomplete.get_or_insert(peer);
            return self.reap(format!("{name} stopped: the {peer} left the run without its end-of-run marker"));
        }
        if rc == 0 {
            return (Action::Continue, None);
        }
        // Once the reaper has signalled, however a process ends is the reaper's doing.
        if self.reaping && reaped_late {
            return (
                Action::Continue,
                Some(format!("{name} did not end by itself after the run stopped: the launcher stopped it")),
            );
        }
        self.failed = Some(name);
        self.cause = Some((name, format!("died ({end})")));
        match left_to_the_others(name, end) {
            Some(words) => self.reap(words),
            None => (Action::StopAll, Some(format!("{name} died ({end}): stopping the others"))),
        }
    }

    /// `name` has been seen stopped for `for_` (at least [`STOPPED_BOUND`]): the run's
    /// stall, unless the run already stopped on another cause (a stopped gate the plant
    /// named, say, which the reaper is about to stop).
    pub fn on_stopped(&mut self, name: &'static str, for_: std::time::Duration) -> (Action, Option<String>) {
        if self.interrupted || self.failed.is_some() || self.fault.is_some() || self.reaping {
            return (Action::Continue, None);
        }
        self.failed = Some(name);
        let how = format!("stalled: stopped for {:.1} s (SIGSTOP or a debugger)", for_.as_secs_f64());
        let words = format!("the {name} {how}: stopping the run");
        self.cause = Some((name, how));
        (Action::StopAll, Some(words))
    }

    /// The end that has just become the run's cause (once): the launcher writes it down
    /// for the monitor before it stops the others.
    pub fn take_cause(&mut self) -> Option<(&'static str, String)> {
        self.cause.take()
    }

    /// A controller that crashed (not one that stopped for a peer, a fault or a signal
    /// of ours) may be replaced.
    fn may_restart(&self, rc: i32, peer: Option<&str>) -> bool {
        self.restart_controller
            && self.fault.is_none()
            && self.failed.is_none()
            && !self.reaping
            && rc != 0
            && rc != EXIT_INTERRUPTED
            && rc != EXIT_FAULT
            && peer.is_none()
    }

    fn reap(&mut self, words: String) -> (Action, Option<String>) {
        let first = !self.reaping;
        self.reaping = true;
        (if first { Action::Reap } else { Action::Continue }, Some(words))
    }

    fn reap_quietly(&mut self) -> (Action, Option<String>) {
        let (action, _) = self.reap(String::new());
        (action, None)
    }

    /// How the run went, once every process has ended.
    pub fn outcome(&self) -> Outcome {
        if let Some(name) = self.failed {
            Outcome::Failed(name)
        } else if let Some(name) = self.fault {
            Outcome::Fault(name)
        } else if self.link_lost {
            Outcome::LinkLost
        } else if let Some(peer) = self.incomplete {
            Outcome::Incomplete(peer)
        } else if self.interrupted {
            Outcome::Interrupted
        } else {
            Outcome::Complete { restarts: self.restarts }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::services::{exit_peer_lost, NODE_PLANT};

    #[test]
    fn an_end_is_said_in_the_shells_words() {
        assert_eq!(Ended::Code(1).to_string(), "exit status 1");
        assert_eq!(Ended::Signal(9).to_string(), "killed by signal 9 (KILL)");
        // A wrapper (the emulated servo) passes its driver's death on as 128 + 9.
        assert_eq!(Ended::Code(137).to_string(), "killed by signal 9 (KILL)");
        assert_eq!(Ended::Code(EXIT_INTERRUPTED).to_string(), "exit status 130");
    }

    #[test]
    fn a_process_that_cannot_start_fails_the_run() {
        let mut s = Supervisor::new(false, 3);
        s.failed_to_start(NODE_PLANT);
        assert_eq!(s.on_exit(NODE_MONITOR, Ended::Signal(libc::SIGTERM), false), (Action::Continue, None));
        assert_eq!((s.outcome(), s.outcome().status()), (Outcome::Failed(NODE_PLANT), 1));
    }

    #[test]
    fn a_clean_run_is_complete() {
        let mut s = Supervisor::new(false, 3);
        for p in [NODE_PLANT, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR] {
            assert_eq!(s.on_exit(p, Ended::Code(0), false), (Action::Continue, None));
        }
        assert_eq!(s.outcome(), Outcome::Complete { restarts: 0 });
        assert_eq!(s.outcome().status(), 0);
    }

    #[test]
    fn a_killed_process_stops_the_others_and_is_named() {
        let mut s = Supervisor::new(false, 3);
        let (a, words) = s.on_exit(NODE_MONITOR, Ended::Signal(9), false);
        assert_eq!(a, Action::StopAll);
        assert_eq!(words.as_deref(), Some("monitor died (killed by signal 9 (KILL)): stopping the others"));
        assert_eq!(s.take_cause(), Some((NODE_MONITOR, "died (killed by signal 9 (KILL))".to_owned())));
        assert_eq!(s.outcome(), Outcome::Failed(NODE_MONITOR));
    }

    /// A dead loop process is the plant's to judge: the others are reaped, not stopped at
    /// once, so that the plant's own fault (its safe action) comes first.
    #[test]
    fn a_killed_loop_process_is_named_and_left_to_the_plant() {
        let mut s = Supervisor::new(false, 3);
        let (a, words) = s.on_exit(NODE_GATE, Ended::Signal(9), false);
        assert_eq!(a, Action::Reap);
        assert_eq!(
            words.as_deref(),
            Some("gate died (killed by signal 9 (KILL)): the plant takes the safe action on its loss")
        );
        assert_eq!(s.take_cause(), Some((NODE_GATE, "died (killed by signal 9 (KILL))".to_owned())));
        // The plant's fault after it is no second cause.
        assert_eq!(s.on_exit(NODE_PLANT, Ended::Code(EXIT_FAULT), false), (Action::Continue, None));
        assert_eq!(s.take_cause(), None, "written down once");
        // What the others do after that is no second cause.
        assert_eq!(s.on_exit(NODE_PLANT, Ended::Code(exit_peer_lost(NODE_GATE)), false), (Action::Continue, None));
        assert_eq!(s.outcome(), Outcome::Failed(NODE_GATE));
        assert_eq!(s.take_cause(), None);
    }

    /// SIGSTOP of the gate: the plant's fault stops the run, the reaper stops the rest,
    /// and a monitor that then ends on the reaper's signal (exit 130, or killed by INT)
    /// is the reaper's doing, not a death.
    #[test]
    fn whatever_ends_after_the_reaper_signalled_is_the_reapers_doing() {
        for end in [Ended::Code(EXIT_INTERRUPTED), Ended::Signal(libc::SIGINT), Ended::Signal(libc::SIGKILL)] {
            let mut s = Supervisor::new(false, 3);
            assert_eq!(s.on_exit(NODE_PLANT, Ended::Code(EXIT_FAULT), false).0, Action::Reap);
            let (a, w) = s.on_exit(NODE_MONITOR, end, true);
            assert_eq!(a, Action::Continue, "{end:?}");
            assert!(w.unwrap().contains("did not end by itself"), "{end:?}");
            assert_eq!((s.outcome(), s.take_cause()), (Outcome::Fault(NODE_PLANT), None), "{end:?}");
        }
    }

    #[test]
    fn a_lost_peer_is_the_first_reported_and_the_others_are_reaped() {
        let mut s = Supervisor::new(false, 3);
        let (a, w) = s.on_exit(NODE_CONTROLLER, Ended::Code(exit_peer_lost(NODE_PLANT)), false);
        assert_eq!(a, Action::Reap);
        assert!(w.unwrap().contains("the plant left the run without its end-of-run marker"));
        let (a, _) = s.on_exit(NODE_MONITOR, Ended::Code(exit_peer_lost(NODE_GATE)), false);
        assert_eq!(a, Action::Continue, "one reaper");
        assert_eq!(s.outcome(), Outcome::Incomplete(NODE_PLANT));
        // A process the reaper had to stop is said so, and is no failure.
        let (_, w) = s.on_exit(NODE_GATE, Ended::Signal(libc::SIGTERM), true);
        assert!(w.unwrap().contains("did not end by itself"));
        assert_eq!(s.outcome(), Outcome::Incomplete(NODE_PLANT));
    }

    #[test]
    fn a_fault_outranks_the_losses_it_causes_and_a_monitor_reports_a_remote_one() {
        let mut s = Supervisor::new(false, 3);
        assert_eq!(s.on_exit(NODE_PLANT, Ended::Code(EXIT_FAULT), false).0, Action::Reap);
        assert_eq!(s.on_exit(NODE_MONITOR, Ended::Code(EXIT_FAULT), false), (Action::Continue, None));
        assert_eq!(s.on_exit(NODE_GATE, Ended::Code(exit_peer_lost(NODE_CONTROLLER)), false), (Action::Continue, None));
        assert_eq!(s.outcome(), Outcome::Fault(NODE_PLANT));
        // On the controller's host the plant is remote: the monitor's exit says it.
        let mut s = Supervisor::new(false, 3);
        let (a, w) = s.on_exit(NODE_MONITOR, Ended::Code(EXIT_FAULT), false);
        assert_eq!(a, Action::Reap, "the others have REAP_AFTER to end by themselves");
        assert!(w.unwrap().contains("FAULT"));
        assert_eq!(s.outcome().status(), 1);
    }

    #[test]
    fn a_crashed_controller_is_restarted_up_to_the_limit() {
        let mut s = Supervisor::new(true, 2);
        let (a, w) = s.on_exit(NODE_CONTROLLER, Ended::Signal(9), false);
        assert_eq!(a, Action::Restart);
        assert!(w.unwrap().contains("starting a new one (restart 1 of 2)"));
        assert_eq!(s.on_exit(NODE_CONTROLLER, Ended::Signal(9), false).0, Action::Restart);
        let (a, w) = s.on_exit(NODE_CONTROLLER, Ended::Signal(9), false);
        assert_eq!(a, Action::StopAll);
        assert!(w.unwrap().contains("--max-restarts 2 is used up"));
        // One that stopped for a lost peer or was interrupted is not a crash.
        let mut s = Supervisor::new(true, 2);
        assert_ne!(s.on_exit(NODE_CONTROLLER, Ended::Code(exit_peer_lost(NODE_GATE)), false).0, Action::Restart);
        let mut s = Supervisor::new(true, 2);
        assert_ne!(s.on_exit(NODE_CONTROLLER, Ended::Code(EXIT_INTERRUPTED), false).0, Action::Restart);
    }

    #[test]
    fn after_an_interrupt_nothing_is_a_cause() {
        let mut s = Supervisor::new(true, 2);
        assert_eq!(s.interrupt(), Action::StopAll);
        assert_eq!(s.on_exit(NODE_CONTROLLER, Ended::Signal(9), false), (Action::Continue, None));
        assert_eq!(s.on_exit(NODE_PLANT, Ended::Code(EXIT_FAULT), false), (Action::Continue, None));
        assert_eq!(s.outcome(), Outcome::Interrupted);
        assert_eq!(s.outcome().status(), 130);
    }

    /// A stopped plant or monitor, which no other process judges: the launcher names it
    /// and stops the run; a stopped process after the run already stopped is no second
    /// cause.
    #[test]
    fn a_process_stopped_past_the_bound_is_the_cause_once() {
        let mut s = Supervisor::new(false, 3);
        let (a, w) = s.on_stopped(NODE_PLANT, STOPPED_BOUND);
        assert_eq!(a, Action::StopAll);
        assert_eq!(
            w.as_deref(),
            Some("the plant stalled: stopped for 1.0 s (SIGSTOP or a debugger): stopping the run")
        );
        assert_eq!(s.take_cause(), Some((NODE_PLANT, "stalled: stopped for 1.0 s (SIGSTOP or a debugger)".to_owned())));
        assert_eq!(s.on_stopped(NODE_MONITOR, STOPPED_BOUND), (Action::Continue, None));
        assert_eq!((s.outcome(), s.outcome().status()), (Outcome::Failed(NODE_PLANT), 1));
        // The plant named a stopped gate first: the reaper's business, not a new cause.
        let mut s = Supervisor::new(false, 3);
        assert_eq!(s.on_exit(NODE_PLANT, Ended::Code(EXIT_FAULT), false).0, Action::Reap);
        assert_eq!(s.on_stopped(NODE_GATE, STOPPED_BOUND), (Action::Continue, None));
        assert_eq!((s.outcome(), s.take_cause()), (Outcome::Fault(NODE_PLANT), None));
    }

    #[test]
    fn a_dead_bridge_and_a_lost_link_are_reaped() {
        let mut s = Supervisor::new(false, 3);
        let (a, w) = s.on_exit(NODE_BRIDGE, Ended::Code(EXIT_LINK_LOST), false);
        assert_eq!(a, Action::Reap);
        assert!(w.unwrap().contains("lost the far host"));
        assert_eq!(s.outcome(), Outcome::LinkLost);
        assert_eq!(s.take_cause().map(|(p, how)| (p, how.starts_with("lost the link"))), Some((NODE_BRIDGE, true)));
        let mut s = Supervisor::new(false, 3);
        assert_eq!(s.on_exit(NODE_BRIDGE, Ended::Signal(9), false).0, Action::Reap);
        assert_eq!(s.outcome(), Outcome::Failed(NODE_BRIDGE));
    }
}
