//! The plant's loop health (realtime clock) as a pure value: fed what one tick shows,
//! it says whether the loop goes on, stalled, lost a peer, or may wait for a restarted
//! controller. The host gathers the inputs and carries the verdict out.
//!
//! The run's first ticks have a bound of their own ([`START_WINDOW`], [`START_BOUND`]):
//! iceoryx2 connects a port to its peers on its first sample, so the first tick of each
//! service maps the other side's shared memory (every page of it, under `mlockall`), and
//! a process serving a chain's joints does it once per joint in one thread. On a loaded
//! machine the first answers have taken longer than `safety.stall_s` (seen: 20 ms at
//! ticks 22 and 30 of a two-joint chain) while the loop was sound. The torque held
//! meanwhile is the first decision's; a peer that dies is still seen at once by the watch.

use runtime::peers::{Lost, PeerState};

use protocol::services::NODE_CONTROLLER;

/// How long from tick 0 the start bound applies.
pub const START_WINDOW: std::time::Duration = std::time::Duration::from_millis(250);

/// The stall bound in the start window, when it is longer than `safety.stall_s`.
pub const START_BOUND: std::time::Duration = std::time::Duration::from_millis(100);

/// What one tick shows about the loop.
#[derive(Debug, Clone, Copy)]
pub struct Observation {
    /// CLOCK_MONOTONIC now, ns.
    pub now_ns: u64,
    /// How late this tick woke against its deadline, ns.
    pub lateness_ns: u64,
    /// This tick woke more than a period late: the plant went from its last tick
    /// straight into this one, catching up, without sleeping, so its peers below it on
    /// its CPU could not run in between.
    pub behind: bool,
    /// Whether the gate finished a tick since the last look (its tick-done).
    pub progress: bool,
    /// A peer the watch reports lost.
    pub lost: Option<Lost>,
}

/// What the host does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Go,
    /// No progress for longer than the bound: `process` is the one seen stopped, if any.
    Stalled {
        process: Option<&'static str>,
        for_ns: u64,
    },
    /// A peer left or died: the run stops at the safe action.
    Lost(Lost),
    /// The controller is lost and may be replaced: hold, then the safe torque, and wait.
    AwaitRestart(Lost),
}

/// An answer later than the steady bound that was no stall: in the start window (whose
/// bound is [`START_BOUND`]), or after it, seen at a look that came later than the bound
/// where the look before it was within it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SlowAnswer {
    /// From the state's publication to the look that saw the answer, ns.
    pub waited_ns: u64,
    pub in_start_window: bool,
}

/// The loop's health: when the oldest state the gate has not answered went out.
#[derive(Debug, Clone)]
pub struct LoopHealth {
    stall_ns: u64,
    restart_allowed: bool,
    unanswered_since: Option<u64>,
    /// The longest the loop has waited for an answer so far, ns (as the stall is judged:
    /// from a state's publication to the plant's tick that saw the gate's answer).
    longest_wait_ns: u64,
    /// Until when (CLOCK_MONOTONIC ns) the start bound applies.
    start_until_ns: Option<u64>,
    /// An answer that came later than `stall_ns` without a stall, until taken.
    slow_answer: Option<SlowAnswer>,
    /// When the last tick was judged, ns.
    last_look_ns: Option<u64>,
    /// How long the plant has been behind its period without a break, ns.
    behind_for_ns: u64,
}

/// A plant behind its period for longer than this judges its peers' silence as usual,
/// its own time included: a plant that cannot keep up for that long still stops on a
/// stalled gate, and its missed deadlines say why it was behind.
pub const BEHIND_LIMIT: std::time::Duration = std::time::Duration::from_millis(100);

impl LoopHealth {
    /// A stall is no progress for longer than `stall_ns`; `restart_allowed` when a dead
    /// controller may be replaced (`safety.restart_wait_s` > 0, realtime).
    pub fn new(stall_ns: u64, restart_allowed: bool) -> Self {
        Self {
            stall_ns,
            restart_allowed,
            unanswered_since: None,
            longest_wait_ns: 0,
            start_until_ns: None,
            slow_answer: None,
            last_look_ns: None,
            behind_for_ns: 0,
        }
    }

    /// A state went out at `now_ns`: the gate owes an answer from then on.
    pub fn published(&mut self, now_ns: u64) {
        self.unanswered_since.get_or_insert(now_ns);
    }

    /// From tick 0 (at `tick0_ns`) for [`START_WINDOW`], a stall is no progress for longer
    /// than [`START_BOUND`] (if longer than the steady bound).
    pub fn start_at(&mut self, tick0_ns: u64) {
        self.start_until_ns = Some(tick0_ns + START_WINDOW.as_nanos() as u64);
    }

    /// An answer that came later than the steady bound without a stall (once).
    pub fn take_slow_answer(&mut self) -> Option<SlowAnswer> {
        self.slow_answer.take()
    }

    /// The bound at `now_ns`: the start bound in the start window, else `stall_ns`.
    fn bound_at(&self, now_ns: u64) -> u64 {
        match self.start_until_ns {
            Some(until) if now_ns < until => self.stall_ns.max(START_BOUND.as_nanos() as u64),
            _ => self.stall_ns,
        }
    }

    /// The longest wait for an answer the loop has had, ns: its margin to the stall
    /// bound.
    pub fn longest_wait_ns(&self) -> u64 {
        self.longest_wait_ns
    }

    /// The loop starts afresh (a restarted controller resumed it).
    pub fn reset(&mut self) {
        self.unanswered_since = None;
    }

    /// A plant catching up (a tick more than a period late: it ran from the last one
    /// straight into this one, at its priority above its peers) kept its peers on its CPU
    /// from running: the time since the last look was the plant's own, not its peers'
    /// silence, up to [`BEHIND_LIMIT`] of catching up in a row. Seen on this machine: a
    /// chain's plant whose ticks took 1.5 ms each for 20 ms stopped its own run on a stall.
    fn discount_catching_up(&mut self, o: &Observation) {
        let since_last = self.last_look_ns.map_or(0, |t| o.now_ns.saturating_sub(t));
        self.last_look_ns = Some(o.now_ns);
        if !o.behind {
            self.behind_for_ns = 0;
            return;
        }
        self.behind_for_ns += since_last;
        if self.behind_for_ns <= BEHIND_LIMIT.as_nanos() as u64 {
            if let Some(since) = self.unanswered_since.as_mut() {
                *since = (*since + since_last).min(o.now_ns);
            }
        }
    }

    /// Judges one tick. `gone_peer` names a loop peer (the controller or the gate) whose
    /// process is gone (asked only when a stall could be its death: a dead peer stops
    /// the progress too, and the stall bound may run out before the watch reports the
    /// death); `stopped_peer` names a loop peer whose process is stopped (only for a
    /// stall).
    pub fn observe(
        &mut self,
        o: Observation,
        gone_peer: impl FnOnce() -> Option<&'static str>,
        stopped_peer: impl FnOnce() -> Option<&'static str>,
    ) -> Verdict {
        let mut lost = o.lost;
        self.discount_catching_up(&o);
        let bound = self.bound_at(o.now_ns);
        let overdue = |since: &u64| o.now_ns.saturating_sub(*since) > bound;
        if o.progress {
            if let Some(since) = self.unanswered_since.take() {
                let waited = o.now_ns.saturating_sub(since);
                self.longest_wait_ns = self.longest_wait_ns.max(waited);
                if waited > self.stall_ns {
                    let in_start_window = self.start_until_ns.is_some_and(|until| o.now_ns < until);
                    self.slow_answer = Some(SlowAnswer { waited_ns: waited, in_start_window });
                }
            }
        } else if o.lateness_ns > self.stall_ns {
            // The plant itself was stopped (SIGSTOP, a long preemption): the silence is
            // its own, so the peers' time starts again now.
            self.unanswered_since = self.unanswered_since.map(|_| o.now_ns);
        } else if self.unanswered_since.as_ref().is_some_and(overdue) && lost.is_none() {
            // A dead peer stops the progress too, and the stall bound may run out before
            // the watch reports the death: its process is asked directly.
            lost = gone_peer().map(|p| Lost::here(p, PeerState::Dead));
        }
        match (lost, self.unanswered_since.filter(overdue)) {
            (Some(l), _) if l.peer == NODE_CONTROLLER && self.restart_allowed => Verdict::AwaitRestart(l),
            (Some(l), _) => Verdict::Lost(l),
            (None, Some(since)) => Verdict::Stalled { process: stopped_peer(), for_ns: o.now_ns - since },
            (None, None) => Verdict::Go,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::services::NODE_GATE;

    const MS: u64 = 1_000_000;

    fn at(now_ns: u64) -> Observation {
        Observation { now_ns, lateness_ns: 0, behind: false, progress: false, lost: None }
    }

    fn never() -> Option<&'static str> {
        panic!("not asked")
    }

    #[test]
    fn a_stall_is_past_the_bound_not_at_it() {
        let mut h = LoopHealth::new(20 * MS, false);
        h.published(0);
        assert_eq!(h.observe(at(20 * MS), never, || panic!("no stall")), Verdict::Go);
        let v = h.observe(at(20 * MS + 1), || None, || Some(NODE_GATE));
        assert_eq!(v, Verdict::Stalled { process: Some(NODE_GATE), for_ns: 20 * MS + 1 });
    }

    #[test]
    fn the_longest_wait_is_the_longest_from_a_publication_to_its_answer_seen() {
        let mut h = LoopHealth::new(20 * MS, false);
        assert_eq!(h.longest_wait_ns(), 0);
        h.published(0);
        h.published(MS);
        assert_eq!(h.observe(Observation { progress: true, ..at(3 * MS) }, never, || None), Verdict::Go);
        assert_eq!(h.longest_wait_ns(), 3 * MS, "from the oldest state unanswered");
        h.published(10 * MS);
        assert_eq!(h.observe(Observation { progress: true, ..at(11 * MS) }, never, || None), Verdict::Go);
        assert_eq!(h.longest_wait_ns(), 3 * MS, "a shorter wait leaves it");
        // An answer with nothing unanswered (a second notice of one tick) is no wait.
        assert_eq!(h.observe(Observation { progress: true, ..at(40 * MS) }, never, || None), Verdict::Go);
        assert_eq!(h.longest_wait_ns(), 3 * MS);
    }

    /// After the start window an answer can still come later than the bound without a
    /// stall: the look before it was within the bound. It is told, as out of the window.
    #[test]
    fn a_late_answer_after_the_start_window_is_told_as_such() {
        let mut h = LoopHealth::new(20 * MS, false);
        h.published(0);
        assert_eq!(h.observe(at(20 * MS), never, || panic!("no stall at the bound")), Verdict::Go);
        assert_eq!(h.observe(Observation { progress: true, ..at(21 * MS) }, never, || None), Verdict::Go);
        let slow = SlowAnswer { waited_ns: 21 * MS, in_start_window: false };
        assert_eq!(h.take_slow_answer(), Some(slow));
    }

    #[test]
    fn in_the_start_window_the_bound_is_the_start_bound_then_the_steady_one() {
        let (window, start) = (START_WINDOW.as_nanos() as u64, START_BOUND.as_nanos() as u64);
        let mut h = LoopHealth::new(20 * MS, false);
        h.start_at(0);
        h.published(0);
        // 30 ms without an answer at the start is no stall; the answer, late, is told once.
        assert_eq!(h.observe(at(30 * MS), never, || panic!("no stall")), Verdict::Go);
        assert_eq!(h.observe(Observation { progress: true, ..at(31 * MS) }, never, || None), Verdict::Go);
        let slow = SlowAnswer { waited_ns: 31 * MS, in_start_window: true };
        assert_eq!((h.take_slow_answer(), h.take_slow_answer()), (Some(slow), None));
        // Past the start bound, a stall even in the window.
        h.published(40 * MS);
        let v = h.observe(at(40 * MS + start + 1), || None, || None);
        assert_eq!(v, Verdict::Stalled { process: None, for_ns: start + 1 });
        // After the window, the steady bound.
        let mut h = LoopHealth::new(20 * MS, false);
        h.start_at(0);
        h.published(window);
        assert!(matches!(h.observe(at(window + 21 * MS), || None, || None), Verdict::Stalled { .. }));
        // A steady bound longer than the start bound is kept.
        let mut h = LoopHealth::new(2 * start, false);
        h.start_at(0);
        h.published(0);
        assert_eq!(h.observe(at(start + MS), never, || panic!("no stall")), Verdict::Go);
    }

    #[test]
    fn a_plant_catching_up_does_not_count_its_own_time_as_its_peers_silence() {
        // What a chain showed: answered ticks to 25 ms, then each tick took 1.5 ms, every
        // one more than a period late, for 22.5 ms; the peers below the plant never ran.
        let mut h = LoopHealth::new(20 * MS, false);
        for k in 0..=25 {
            assert_eq!(h.observe(Observation { progress: true, ..at(k * MS) }, never, || None), Verdict::Go);
            h.published(k * MS);
        }
        let behind = |now| Observation { behind: true, lateness_ns: 2 * MS, ..at(now) };
        for j in 1..=15 {
            let v = h.observe(behind(25 * MS + j * 1_500_000), never, || panic!("no stall while catching up"));
            assert_eq!(v, Verdict::Go, "tick {j} of the catch-up");
        }
        // On time again at 48.5 ms: the peers' silence so far is 1 ms, not 23.5.
        assert_eq!(h.observe(at(48 * MS + MS / 2), never, || None), Verdict::Go);
        // Silent peers with the plant on time: a stall 20 ms after the catch-up.
        assert_eq!(h.observe(at(67 * MS), never, || None), Verdict::Go);
        let v = h.observe(at(68 * MS), || None, || None);
        assert_eq!(v, Verdict::Stalled { process: None, for_ns: 20 * MS + MS / 2 });
        // The same ticks on time throughout: a stall at 46 ms.
        let mut h = LoopHealth::new(20 * MS, false);
        h.published(25 * MS);
        assert_eq!(h.observe(at(45 * MS), never, || None), Verdict::Go);
        assert!(matches!(h.observe(at(46 * MS), || None, || None), Verdict::Stalled { .. }));
    }

    #[test]
    fn a_plant_behind_for_longer_than_the_limit_judges_its_peers_as_usual() {
        let mut h = LoopHealth::new(20 * MS, false);
        h.published(0);
        let limit = BEHIND_LIMIT.as_nanos() as u64;
        let behind = |now| Observation { behind: true, lateness_ns: 2 * MS, ..at(now) };
        assert_eq!(h.observe(at(0), never, || None), Verdict::Go);
        let mut now = 0;
        let verdict = loop {
            now += 2 * MS;
            match h.observe(behind(now), || None, || None) {
                Verdict::Go => assert!(now < limit + 21 * MS, "no stall after {now} ns behind"),
                v => break v,
            }
        };
        // Discounted up to the limit, then 20 ms of silence more.
        assert!(now > limit + 20 * MS, "a stall at {now} ns, within the limit");
        assert!(matches!(verdict, Verdict::Stalled { .. }), "{verdict:?}");
    }

    #[test]
    fn progress_clears_the_clock_and_a_late_plant_restarts_it() {
        let mut h = LoopHealth::new(20 * MS, false);
        h.published(0);
        assert_eq!(h.observe(Observation { progress: true, ..at(30 * MS) }, never, || None), Verdict::Go);
        h.published(31 * MS);
        // The plant itself woke 40 ms late: the silence is its own.
        assert_eq!(h.observe(Observation { lateness_ns: 40 * MS, ..at(71 * MS) }, never, || None), Verdict::Go);
        assert_eq!(h.observe(at(90 * MS), never, || None), Verdict::Go);
        assert!(
            matches!(h.observe(at(92 * MS), || None, || None), Verdict::Stalled { for_ns, .. } if for_ns == 21 * MS)
        );
    }

    #[test]
    fn a_lost_peer_outranks_a_stall_and_a_lost_controller_may_be_awaited() {
        let gate = Lost::here(NODE_GATE, PeerState::Dead);
        let controller = Lost::here(NODE_CONTROLLER, PeerState::Dead);
        let mut h = LoopHealth::new(20 * MS, true);
        h.published(0);
        assert_eq!(h.observe(Observation { lost: Some(gate), ..at(50 * MS) }, never, never_peer), Verdict::Lost(gate));
        assert_eq!(
            h.observe(Observation { lost: Some(controller), ..at(50 * MS) }, never, never_peer),
            Verdict::AwaitRestart(controller)
        );
        let mut h = LoopHealth::new(20 * MS, false);
        assert_eq!(
            h.observe(Observation { lost: Some(controller), ..at(0) }, never, never_peer),
            Verdict::Lost(controller)
        );
    }

    fn never_peer() -> Option<&'static str> {
        panic!("not asked")
    }

    #[test]
    fn a_stalled_loop_whose_peer_is_dead_is_that_peers_loss() {
        let mut h = LoopHealth::new(20 * MS, true);
        h.published(0);
        let v = h.observe(at(25 * MS), || Some(NODE_CONTROLLER), never_peer);
        assert_eq!(v, Verdict::AwaitRestart(Lost::here(NODE_CONTROLLER, PeerState::Dead)));
        // A live controller and gate: the stall it is.
        let mut h = LoopHealth::new(20 * MS, true);
        h.published(0);
        assert!(matches!(h.observe(at(25 * MS), || None, || None), Verdict::Stalled { process: None, .. }));
        // Without restarts a dead peer is its loss, not a stall of "the loop" (the plant,
        // stopped itself while a peer died, used to blame "the controller or the gate").
        for peer in [NODE_CONTROLLER, NODE_GATE] {
            let mut h = LoopHealth::new(20 * MS, false);
            h.published(0);
            assert_eq!(
                h.observe(at(25 * MS), || Some(peer), never_peer),
                Verdict::Lost(Lost::here(peer, PeerState::Dead))
            );
        }
    }
}
