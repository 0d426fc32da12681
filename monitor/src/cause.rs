//! One cause per run: of everything that went wrong, the first fault is the run's cause,
//! and what the other processes did because of it are its consequences.
//!
//! Three witnesses can name it: the plant's fault record (a stall, a lost peer, its joint
//! or its driver), the launcher (it reaped a process that died, and wrote that down in
//! [`LauncherCause`] before it stopped the others), and the monitor's own watch (a peer
//! that left without its end marker). [`settle`] picks the first and rewrites the summary
//! so that it says one thing.

use std::path::Path;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::summary::{Cause, Summary};

/// The file, in the records directory, in which the launcher writes a death it saw
/// before it stops the others.
pub const LAUNCHER_CAUSE_FILE: &str = "launcher-cause.json";

/// What the launcher saw: a process that ended on its own, before any other fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LauncherCause {
    pub process: String,
    /// `died (killed by signal 9 (KILL))`, `died (exit status 101)`.
    pub how: String,
    /// When the launcher reaped it, CLOCK_MONOTONIC ns.
    pub seen_ns: u64,
}

impl LauncherCause {
    /// Writes the file whole ([`runtime::files::write_whole`]): a reader never sees half.
    pub fn write(&self, dir: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string(self).map_err(std::io::Error::other)?;
        runtime::files::write_whole(&dir.join(LAUNCHER_CAUSE_FILE), text.as_bytes())
    }

    /// Reads the file in `dir`, waiting up to `wait` for it to appear (the launcher may
    /// reap a dead process a moment after the monitor's own watch saw it go).
    pub fn read(dir: &Path, wait: Duration) -> Option<Self> {
        let path = dir.join(LAUNCHER_CAUSE_FILE);
        let until = Instant::now() + wait;
        loop {
            match std::fs::read_to_string(&path) {
                Ok(text) => {
                    return serde_json::from_str(&text)
                        .map_err(|e| runtime::say!("monitor: {} is not the launcher's account: {e}", path.display()))
                        .ok()
                }
                Err(_) if Instant::now() < until => std::thread::sleep(Duration::from_millis(10)),
                Err(_) => return None,
            }
        }
    }
}

/// What the monitor knows at the end of the run, besides the summary.
#[derive(Debug, Default)]
pub struct Witnesses {
    /// When the plant's fault record reached the monitor, CLOCK_MONOTONIC ns.
    pub fault_seen_ns: Option<u64>,
    /// The launcher's account, if it wrote one.
    pub launcher: Option<LauncherCause>,
    /// The peer the monitor's own watch lost, and how (`left the stack without …`).
    pub lost: Option<(String, String)>,
    /// The controller or gate the monitor saw stopped after the plant's fault record.
    pub stopped_here: Option<String>,
}

/// Sets `summary.cause` to the first fault, and makes the rest of the summary agree: a
/// run that stopped on a cause is not INTERRUPTED (the launcher's stop followed it), and
/// a process that left because of it is a consequence (`cause.then`), not INCOMPLETE.
pub fn settle(summary: &mut Summary, w: Witnesses) {
    let from_fault = summary.fault.as_ref().map(|f| named_here(f, w.stopped_here.as_deref()));
    let from_launcher = w.launcher.as_ref().map(|l| Cause {
        process: l.process.clone(),
        how: l.how.clone(),
        seen_by: "launcher".into(),
        then: Vec::new(),
    });
    let fault_first = match (w.fault_seen_ns, &w.launcher) {
        (Some(f), Some(l)) => f <= l.seen_ns,
        _ => true,
    };
    // The plant's record of a lost peer and the launcher's account of the same process's
    // death are one event: the launcher, which reaped it, knows how it ended. A chain's
    // joint stopped with the others is a consequence too: every process of the chain
    // serves every joint, and the launcher accounts only for a death before any other
    // fault, so its account is that joint's cause, whichever reached the monitor first.
    let same_loss = |f: &Cause, l: &Cause| {
        let kind = summary.fault.as_ref().map(|x| x.kind.as_str());
        (f.process == l.process && matches!(kind, Some("peer-died" | "peer-left"))) || kind == Some("joint-stopped")
    };
    let cause = match (from_fault, from_launcher) {
        (Some(f), Some(l)) => Some(if fault_first && !same_loss(&f, &l) { f } else { l }),
        (f, l) => f.or(l),
    };
    let cause = cause.or_else(|| {
        w.lost.as_ref().map(|(process, how)| Cause {
            process: process.clone(),
            how: how.clone(),
            seen_by: "monitor".into(),
            then: Vec::new(),
        })
    });
    let Some(mut cause) = cause else { return };
    summary.interrupted = false;
    if cause.seen_by != "monitor" {
        if let Some(incomplete) = summary.incomplete.take() {
            cause.then.push(incomplete);
        }
    }
    summary.cause = Some(cause);
}

/// A plant beyond a link sees no progress but not whose: it names "controller or
/// gate". The monitor, on their host, saw which of them was stopped.
fn named_here(fault: &crate::summary::FaultSummary, stopped_here: Option<&str>) -> Cause {
    let mut cause = Cause::of_fault(fault);
    if let (true, Some(p)) = (fault.process == protocol::messages::fault_process_name(5), stopped_here) {
        cause.process = p.to_owned();
        cause.how.push_str(" (its process was stopped: seen on the monitor's host)");
    }
    cause
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::summary::FaultSummary;
    use protocol::Scenario;

    fn summary() -> Summary {
        crate::RunStats::new(&Scenario::paper()).summary(None, None)
    }

    fn stall(process: &str) -> FaultSummary {
        FaultSummary {
            kind: "peer-stalled".into(),
            process: process.into(),
            tick: 970,
            t_s: 0.97,
            detected_after_ms: 22.4,
            torque_held_nm: 1.5,
            safe_torque_nm: 0.0,
        }
    }

    fn died(process: &str, at: u64) -> LauncherCause {
        LauncherCause { process: process.into(), how: "died (killed by signal 9 (KILL))".into(), seen_ns: at }
    }

    /// kill -9 of a process: the launcher's account is the cause, the TERM it sent the
    /// monitor afterwards is no interruption, and the peer the monitor then lost is a
    /// consequence.
    #[test]
    fn a_death_the_launcher_saw_is_the_cause_not_an_interruption() {
        let mut s = summary();
        s.interrupted = true;
        s.incomplete = Some("the gate left the stack without its end-of-run marker".into());
        settle(&mut s, Witnesses { launcher: Some(died("gate", 5)), ..Witnesses::default() });
        let c = s.cause.as_ref().unwrap();
        assert_eq!(c.words(), "the gate died (killed by signal 9 (KILL))");
        assert_eq!(c.seen_by, "launcher");
        assert!(!s.interrupted);
        assert_eq!(s.incomplete, None);
        assert_eq!(c.then, ["the gate left the stack without its end-of-run marker"]);
    }

    /// SIGSTOP of the controller: the plant's stall record came first; the gate that then
    /// left, and the launcher's stop of the monitor, are consequences.
    #[test]
    fn the_first_of_a_fault_and_a_death_is_the_cause() {
        let mut s = summary();
        s.fault = Some(stall("controller"));
        s.interrupted = true;
        s.incomplete = Some("the gate left the stack without its end-of-run marker".into());
        settle(&mut s, Witnesses { fault_seen_ns: Some(10), launcher: Some(died("gate", 20)), ..Witnesses::default() });
        let c = s.cause.unwrap();
        assert_eq!(
            (c.words().as_str(), c.seen_by.as_str()),
            ("the controller stalled: no progress for 22.4 ms", "plant")
        );
        assert!(!s.interrupted && s.incomplete.is_none());
        // The other way round, the death is first.
        let mut s = summary();
        s.fault = Some(stall("controller"));
        settle(
            &mut s,
            Witnesses { fault_seen_ns: Some(30), launcher: Some(died("controller", 20)), ..Witnesses::default() },
        );
        assert_eq!(s.cause.unwrap().seen_by, "launcher");
    }

    /// kill -9 of the gate: the plant's record of the loss may come before the
    /// launcher's account of the death; they are one event, said in the launcher's words.
    #[test]
    fn a_loss_the_plant_recorded_and_the_launcher_reaped_is_said_once_in_the_launchers_words() {
        let mut s = summary();
        s.fault = Some(FaultSummary { kind: "peer-left".into(), detected_after_ms: 0.0, ..stall("gate") });
        settle(&mut s, Witnesses { fault_seen_ns: Some(10), launcher: Some(died("gate", 20)), ..Witnesses::default() });
        let c = s.cause.unwrap();
        assert_eq!((c.words().as_str(), c.seen_by.as_str()), ("the gate died (killed by signal 9 (KILL))", "launcher"));
        // Another process's death is another event: the first one stands.
        let mut s = summary();
        s.fault = Some(FaultSummary { kind: "peer-left".into(), ..stall("controller") });
        settle(&mut s, Witnesses { fault_seen_ns: Some(10), launcher: Some(died("gate", 20)), ..Witnesses::default() });
        assert_eq!(s.cause.unwrap().process, "controller");
    }

    /// kill -9 of a chain's one controller: the joint that saw the loss first stopped the
    /// other with the chain, and that record may reach the other's monitor before the
    /// launcher's account; the account is the cause. Without one, the stop stands.
    #[test]
    fn a_joint_stopped_with_its_chain_on_a_death_is_caused_by_the_death() {
        let stopped = || FaultSummary { kind: "joint-stopped".into(), ..stall("plant") };
        let mut s = summary();
        s.fault = Some(stopped());
        settle(&mut s, Witnesses { fault_seen_ns: Some(10), launcher: Some(died("controller", 20)), ..Witnesses::default() });
        let c = s.cause.unwrap();
        assert_eq!((c.process.as_str(), c.seen_by.as_str()), ("controller", "launcher"));
        let mut s = summary();
        s.fault = Some(stopped());
        settle(&mut s, Witnesses { fault_seen_ns: Some(10), ..Witnesses::default() });
        assert_eq!(s.cause.unwrap().process, "plant");
    }

    /// A split run: the plant cannot see the far host's processes; the monitor there saw
    /// the gate stopped, and the cause names it. Without that, the plant's words stand.
    #[test]
    fn a_stall_beyond_the_link_is_named_by_what_the_monitor_saw_stopped() {
        let mut s = summary();
        s.fault = Some(stall("controller or gate"));
        let stopped_here = Some("gate".to_owned());
        settle(&mut s, Witnesses { fault_seen_ns: Some(10), stopped_here, ..Witnesses::default() });
        let c = s.cause.unwrap();
        assert_eq!(
            c.words(),
            "the gate stalled: no progress for 22.4 ms (its process was stopped: seen on the monitor's host)"
        );
        assert_eq!(c.seen_by, "plant");
        let mut s = summary();
        s.fault = Some(stall("controller or gate"));
        settle(&mut s, Witnesses { fault_seen_ns: Some(10), ..Witnesses::default() });
        assert_eq!(s.cause.unwrap().process, "loop (controller or gate)");
        // A plant that named its peer itself is not renamed.
        let mut s = summary();
        s.fault = Some(stall("controller"));
        settle(&mut s, Witnesses { stopped_here: Some("gate".into()), ..Witnesses::default() });
        assert_eq!(s.cause.unwrap().process, "controller");
    }

    /// With no other witness, the peer the monitor lost is the cause, and the run stays
    /// INCOMPLETE; a complete or user-interrupted run has no cause.
    #[test]
    fn a_lost_peer_alone_is_the_cause_and_nothing_is_no_cause() {
        let mut s = summary();
        s.incomplete = Some("the plant left the stack without its end-of-run marker; never received: …".into());
        let lost = Some(("plant".to_owned(), "left the stack without its end-of-run marker".to_owned()));
        settle(&mut s, Witnesses { lost, ..Witnesses::default() });
        assert_eq!(s.cause.as_ref().unwrap().words(), "the plant left the stack without its end-of-run marker");
        assert!(s.incomplete.is_some(), "the run is incomplete, and says what never came");
        let mut s = summary();
        s.interrupted = true;
        settle(&mut s, Witnesses::default());
        assert!(s.cause.is_none() && s.interrupted, "Ctrl-C is no fault");
    }

    #[test]
    fn the_launchers_account_is_read_whole_or_not_at_all() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(LauncherCause::read(dir.path(), Duration::ZERO), None);
        let l = died("plant", 42);
        l.write(dir.path()).unwrap();
        assert_eq!(LauncherCause::read(dir.path(), Duration::ZERO), Some(l));
        std::fs::write(dir.path().join(LAUNCHER_CAUSE_FILE), "{\"process\":").unwrap();
        assert_eq!(LauncherCause::read(dir.path(), Duration::ZERO), None);
    }
}
