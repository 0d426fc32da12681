//! The one loop idiom of the reacting processes.

use std::time::Duration;

use crate::StackError;
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use crate::peers::Lost;

/// How a reactive loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopEnd {
    /// The run is over: the end marker went through.
    Finished,
    /// SIGINT or SIGTERM.
    Interrupted,
    /// A peer left the stack without its end-of-run marker.
    PeerLost(Lost),
    /// The plant stopped the run on a fault and took the safe action.
    Fault(protocol::messages::FaultKind),
}

impl LoopEnd {
    /// The worst of several joints' ends, the one a process serving them all exits with:
    /// a fault, then a lost peer, an interrupt, the finish. None of no end.
    pub fn worst(ends: impl IntoIterator<Item = LoopEnd>) -> Option<LoopEnd> {
        let rank = |e: &LoopEnd| match e {
            LoopEnd::Fault(_) => 3,
            LoopEnd::PeerLost(_) => 2,
            LoopEnd::Interrupted => 1,
            LoopEnd::Finished => 0,
        };
        ends.into_iter().fold(None, |worst: Option<LoopEnd>, e| match worst {
            Some(w) if rank(&w) >= rank(&e) => Some(w),
            _ => Some(e),
        })
    }
}

/// One wake of a process serving a chain's joints: `wake` for every joint still running,
/// each joint's end kept in `ends`; the process's end once every joint has ended (the
/// worst of them), else None. A joint that lost a peer while others go on is handed to
/// `say_lost` (the gate and the controller say it on stderr: that joint's plant sees only
/// the silence, and the process's exit names the worst end alone).
pub fn each_joint<T, E>(
    joints: &mut [T],
    ends: &mut [Option<LoopEnd>],
    say_lost: impl Fn(&T, &Lost),
    mut wake: impl FnMut(&mut T) -> Result<Step, E>,
) -> Result<Step, E> {
    let mut lost_now = Vec::new();
    for (i, (joint, end)) in joints.iter_mut().zip(ends.iter_mut()).enumerate().filter(|(_, (_, e))| e.is_none()) {
        *end = wake(joint)?;
        if let Some(LoopEnd::PeerLost(l)) = end {
            lost_now.push((i, *l));
        }
    }
    let all_ended = ends.iter().all(Option::is_some);
    if !all_ended {
        for (i, lost) in lost_now {
            say_lost(&joints[i], &lost);
        }
    }
    Ok(all_ended.then(|| LoopEnd::worst(ends.iter().flatten().copied())).flatten())
}

/// How the gate and the controller say a joint's loss while they serve the others.
pub fn say_joint_stops(who: &str, lost: &Lost) {
    crate::say!("{who}: this joint stops: {lost}");
}

/// What a wake's handler says.
pub type Step = Option<LoopEnd>;

/// Waits on `listeners` (and at least every `wake_every`), drains the events of the ones
/// that fired and calls `on_wake` once per wait, however many fired (a process serving
/// every joint of a chain wakes once for the joints whose samples came together), which
/// drains the readers and returns `Some(end)` to stop. Only SIGINT and SIGTERM end the
/// loop from outside: an interrupted wait (EINTR, e.g. after SIGSTOP and SIGCONT) is
/// resumed.
pub fn react<E: From<StackError>>(
    listeners: &[&Listener<ipc::Service>],
    wake_every: Option<Duration>,
    mut on_wake: impl FnMut() -> Result<Step, E>,
) -> Result<LoopEnd, E> {
    let waitset = WaitSetBuilder::new().create::<ipc::Service>().map_err(StackError::on("creating the wait set"))?;
    let mut guards = Vec::with_capacity(listeners.len());
    for l in listeners {
        guards.push(waitset.attach_notification(*l).map_err(StackError::on("attaching a listener to the wait set"))?);
    }
    let _interval = match wake_every {
        Some(period) => {
            Some(waitset.attach_interval(period).map_err(StackError::on("attaching an interval to the wait set"))?)
        }
        None => None,
    };
    loop {
        let mut woke = false;
        let mut drained = Ok(());
        let result = waitset.wait_and_process_once(|id| {
            woke = true;
            for (l, guard) in listeners.iter().zip(&guards) {
                if id.has_event_from(guard) {
                    if let Err(e) = l.try_wait(|_| {}) {
                        drained = Err(StackError::on("draining a listener")(e));
                        return CallbackProgression::Stop;
                    }
                }
            }
            CallbackProgression::Continue
        });
        drained?;
        match result.map_err(StackError::on("waiting in the wait set"))? {
            WaitSetRunResult::TerminationRequest => {
                crate::hangup::detach_hung_up_streams();
                return Ok(LoopEnd::Interrupted);
            }
            // EINTR: a signal that is not a termination request (SIGCONT after SIGSTOP,
            // SIGCHLD, …) woke the wait. SIGINT's own EINTR shows up as the flag.
            WaitSetRunResult::Interrupt => {
                if crate::termination_requested() {
                    return Ok(LoopEnd::Interrupted);
                }
            }
            WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled => {
                if woke {
                    if let Some(end) = on_wake()? {
                        return Ok(end);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::peers::PeerState;

    /// Joint 2 loses its plant while joint 1 runs on: said once, for joint 2; when the
    /// last joint ends, the process's end (the worst) is what is left to say.
    #[test]
    fn a_joint_that_loses_a_peer_while_others_run_is_said_once() {
        let lost = Lost::here("plant", PeerState::Dead);
        let mut joints = [(1, None), (2, Some(LoopEnd::PeerLost(lost)))];
        let mut ends = [None, None];
        let said = std::cell::RefCell::new(Vec::new());
        let say = |j: &(i32, Option<LoopEnd>), l: &Lost| said.borrow_mut().push((j.0, l.peer));
        let step = each_joint(&mut joints, &mut ends, say, |j| Ok::<_, StackError>(j.1.take())).unwrap();
        assert_eq!((step, said.take()), (None, vec![(2, "plant")]));
        joints[0].1 = Some(LoopEnd::PeerLost(lost));
        let step = each_joint(&mut joints, &mut ends, say, |j| Ok::<_, StackError>(j.1.take())).unwrap();
        assert_eq!(step, Some(LoopEnd::PeerLost(lost)), "the process's end");
        assert!(said.take().is_empty(), "the last joint's loss is the process's end, said at its exit");
    }
}
