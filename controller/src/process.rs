//! The controller as a stack process: one step of the law per plant state, one command
//! per state, until the plant's end marker.

use protocol::config::SafetyParams;
use std::time::{Duration, Instant};

use protocol::live::{describe, LiveInput, ReferenceNotice, TrajectoryPost};
use protocol::messages::{
    ControllerCheckpoint, ControllerCommand, PlantState, RejectReason, Sample, FLAG_LAST_TICK, FLAG_REJECTED,
};
use protocol::services::{LOOP_READER_BUFFER, NODE_CONTROLLER, NODE_GATE, NODE_PLANT};
use protocol::Scenario;
use runtime::peers::{Watch, WATCH_EVERY};
use protocol::chain::Chain;
use runtime::{each_joint, react, say_joint_stops, LoopEnd, Reader, Stack, StackError, Writer};

use crate::Law;

/// Why a state must not reach the law, if it must not.
pub fn check_state(s: &PlantState, safety: &SafetyParams) -> Option<RejectReason> {
    if !(s.q_rad.is_finite() && s.q_dot_rad_s.is_finite()) {
        Some(RejectReason::NonFiniteState)
    } else if s.q_rad.abs() > safety.q_limit_rad || s.q_dot_rad_s.abs() > safety.q_dot_limit_rad_s {
        Some(RejectReason::StateOutOfLimits)
    } else {
        None
    }
}

/// The command that answers one plant state: ψ and the values it came from, or a
/// rejection (ψ = 0, the law's state unchanged, in the slots) naming why.
pub fn command_for(law: &mut dyn Law, s: &PlantState, safety: &SafetyParams) -> ControllerCommand {
    let slots = law.state();
    let rejected = |reason: RejectReason| ControllerCommand {
        tick: s.tick,
        t_s: s.t_s,
        slots,
        state_publish_ns: s.publish_ns,
        flags: (s.flags & FLAG_LAST_TICK) | FLAG_REJECTED,
        reject_reason: reason as u32,
        ..Default::default()
    };
    if let Some(reason) = check_state(s, safety) {
        return rejected(reason);
    }
    let Some(o) = law.try_step(s.t_s, s.q_rad, s.q_dot_rad_s) else {
        return rejected(RejectReason::NonFiniteLaw);
    };
    ControllerCommand { state_publish_ns: s.publish_ns, flags: s.flags & FLAG_LAST_TICK, ..o.command(s.tick, s.t_s) }
}

/// The controller's command line: the stack's arguments and the restart.
#[derive(Debug, clap::Parser)]
#[command(version)]
pub struct ControllerArgs {
    #[command(flatten)]
    pub stack: runtime::cli::StackArgs,
    /// Replace a controller that died: take θ̂ from the gate's
    /// checkpoint (arm/gate/checkpoint) and go on from the plant's next state. The run must
    /// allow restarts (safety.restart_wait_s > 0, realtime clock); `launch.sh --restart
    /// controller` passes this
    #[arg(long)]
    pub resume: bool,
    /// With --resume: how long to wait for the gate's checkpoint, s
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    pub resume_wait_s: f64,
    #[command(flatten)]
    pub joints: runtime::cli::JointsArgs,
}

/// Errors of a resuming controller that are not the stack's.
#[derive(Debug, thiserror::Error)]
pub enum ResumeError {
    #[error("--resume: {0}")]
    Refused(String),
    #[error(transparent)]
    Stack(#[from] StackError),
}

/// Takes over from a dead controller: waits (bounded) for the gate's checkpoint.
fn resume(stack: &Stack, scenario: &Scenario, wait_s: f64) -> Result<ControllerCheckpoint, ResumeError> {
    if scenario.safety().restart_wait_s <= 0.0 || stack.clock != protocol::Clock::Realtime {
        return Err(ResumeError::Refused(format!(
            "this run does not allow a restart (safety.restart_wait_s = {} s, {} clock): the plant has ended it \
             at the safe action; launch a new run",
            scenario.safety().restart_wait_s,
            stack.clock
        )));
    }
    if !(wait_s.is_finite() && wait_s > 0.0 && wait_s <= 3600.0) {
        return Err(ResumeError::Refused(format!("--resume-wait-s = {wait_s}: must be between 0 and 3600 s")));
    }
    // What the dead controller left (its ports, its node) iceoryx2 removed when this
    // process created its node (the domain's config keeps `cleanup-dead-nodes-on-creation`).
    let mut checkpoints = stack.reader::<ControllerCheckpoint>(1)?;
    let start = Instant::now();
    loop {
        if let Some(cp) = checkpoints.take()? {
            runtime::say!(
                "controller: resuming: {} from the gate's checkpoint (last command at tick {}, t = {:.3} s)",
                slots_in_words(scenario.controller().law, &cp.slots),
                cp.tick,
                cp.t_s
            );
            return Ok(cp);
        }
        if runtime::termination_requested() {
            return Err(ResumeError::Refused("interrupted while waiting for the gate's checkpoint".into()));
        }
        if start.elapsed().as_secs_f64() > wait_s {
            return Err(ResumeError::Refused(format!(
                "no checkpoint from the gate on arm/gate/checkpoint within {wait_s} s (--resume-wait-s): \
                 is the gate running, and did it lose a controller?"
            )));
        }
        // The gate hands its history to new readers on its own wake (every 20 ms).
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Runs the controller in `domain` until the plant's end marker, a termination signal,
/// or the loss of the plant or the gate. `resume_wait_s`: replace a dead controller.
pub fn run(
    scenario: &Scenario,
    domain: &str,
    clock: protocol::Clock,
    resume_wait_s: Option<f64>,
) -> Result<LoopEnd, ResumeError> {
    let stack = Stack::join(domain, NODE_CONTROLLER, clock)?;
    let mut law = crate::for_scenario(scenario);
    if let Some(wait_s) = resume_wait_s {
        // A checkpoint of no command: the lost controller decided nothing, so the law
        // starts where a fresh one does.
        let cp = resume(&stack, scenario, wait_s)?;
        if cp.commands > 0 {
            law.restore(&cp.slots);
        }
    }
    let wake = stack.listener_of::<PlantState>()?;
    let mut joint = JointController::open(stack, law, scenario, "controller".into(), true)?;
    react(&[&wake], Some(WATCH_EVERY), || joint.on_wake())
}

/// Runs one controller for every joint of a chain, each joint on its own domain: one
/// wait for all, and on each wake every joint's states drained through its own law.
/// Ends once every joint has ended (the worst joint's end) or on a termination signal.
pub fn run_chain(chain: &Chain, domains: &[String], clock: protocol::Clock) -> Result<LoopEnd, ResumeError> {
    let mut served = Vec::with_capacity(domains.len());
    let mut wakes = Vec::with_capacity(domains.len());
    for (joint, domain) in chain.joints.iter().zip(domains) {
        let stack = Stack::join(domain, NODE_CONTROLLER, clock)?;
        wakes.push(stack.listener_of::<PlantState>()?);
        let law = crate::for_scenario(&joint.scenario);
        served.push(JointController::open(stack, law, &joint.scenario, format!("controller: {}", joint.name), false)?);
    }
    let listeners: Vec<_> = wakes.iter().collect();
    let mut ends = vec![None; served.len()];
    react(&listeners, Some(WATCH_EVERY), || {
        let step = each_joint(&mut served, &mut ends, |j, l| say_joint_stops(&j.who, l), JointController::on_wake)?;
        // One wake-up of the gate for every joint's commands of this wake: it drains
        // every joint's commands on each wake, so one joint's listener is enough.
        let sent = served.iter_mut().filter_map(|j| std::mem::take(&mut j.unannounced).then_some(j)).last();
        if let Some(joint) = sent {
            joint.commands.wake_readers()?;
        }
        Ok(step)
    })
}

/// One joint's controller: its node's ports, its law, its live input and its peers.
struct JointController {
    /// How its lines on stderr begin: `controller`, or `controller: NAME` in a chain.
    who: String,
    stack: Stack,
    law: Box<dyn Law>,
    states: Reader<PlantState>,
    commands: Writer<ControllerCommand>,
    posts: Reader<TrajectoryPost>,
    notices: Writer<ReferenceNotice>,
    live: LiveInput,
    watch: Watch,
    safety: SafetyParams,
    rejects: [u64; 3],
    /// Whether each command wakes the gate (one stack); a chain's controller sends every
    /// joint's commands unannounced and wakes the gate once a wake.
    announce: bool,
    /// A command went out unannounced since the last wake-up of the gate.
    unannounced: bool,
}

impl JointController {
    /// `announce`: each command wakes the gate (one stack), or not (a chain's controller,
    /// which wakes the gate once a wake).
    fn open(stack: Stack, law: Box<dyn Law>, scenario: &Scenario, who: String, announce: bool) -> Result<Self, StackError> {
        Ok(Self {
            who,
            states: stack.reader::<PlantState>(LOOP_READER_BUFFER)?,
            commands: stack.writer::<ControllerCommand>()?,
            posts: stack.reader::<TrajectoryPost>(POST_READER_BUFFER)?,
            notices: stack.writer::<ReferenceNotice>()?,
            live: LiveInput::new(scenario),
            watch: Watch::new(&[NODE_PLANT, NODE_GATE], WATCH_EVERY),
            safety: *scenario.safety(),
            rejects: [0; 3],
            announce,
            unannounced: false,
            law,
            stack,
        })
    }

    /// One wake: every state queued answered by one command, then the peers' watch.
    fn on_wake(&mut self) -> Result<Option<LoopEnd>, ResumeError> {
        if let Some(end) = self.answer_states()? {
            return Ok(Some(end));
        }
        match self.watch.check(&self.stack)? {
            // Its end marker may have come after the drain, and it left right after.
            Some(l) if l.peer == NODE_PLANT => Ok(Some(self.answer_states()?.unwrap_or(LoopEnd::PeerLost(l)))),
            lost => Ok(lost.map(LoopEnd::PeerLost)),
        }
    }

    /// Every state queued answered by one command; Finished at the end marker.
    fn answer_states(&mut self) -> Result<Option<LoopEnd>, ResumeError> {
        while let Some(s) = self.states.take()? {
            if s.is_end() {
                // The end marker answers with the law's state after the last update (θ̂
                // for the paper's); its seq is the count.
                self.commands.send_end(ControllerCommand {
                    tick: s.tick,
                    t_s: s.t_s,
                    slots: self.law.state(),
                    ..Default::default()
                })?;
                report_rejects(&self.who, &self.rejects);
                report_posts(&self.who, &self.live);
                return Ok(Some(LoopEnd::Finished));
            }
            // At most one post a tick, before the law: its cost per tick is bounded
            // whatever a poster does (a flood overflows the queue, counted from seq).
            if let Some(post) = self.posts.take_as_is()? {
                let n = self.live.decide(self.law.reference_mut(), &post, s.tick, s.t_s);
                if n.verdict == 0 {
                    runtime::say!("{}: live post of writer {:#x}: {}", self.who, post.writer, describe(&n));
                }
                // Its readers poll (the monitor, a poster): no wake-up from the loop.
                self.notices.send_unannounced(n)?;
            }
            let c = command_for(self.law.as_mut(), &s, &self.safety);
            if c.reject_reason != 0 {
                self.rejects[c.reject_reason as usize - 1] += 1;
                if self.rejects.iter().sum::<u64>() == 1 {
                    runtime::say!(
                        "{}: rejected the state of tick {} (q = {}, q' = {}): {}",
                        self.who,
                        s.tick,
                        s.q_rad,
                        s.q_dot_rad_s,
                        RejectReason::ALL[c.reject_reason as usize - 1].name()
                    );
                }
            }
            if self.announce {
                self.commands.send(c)?;
            } else {
                self.commands.send_unannounced(c)?;
                self.unannounced = true;
            }
        }
        Ok(None)
    }
}

/// A law's state in words, `θ̂ = 0.93` or `integral_rad_s = 0.01, derivative_rad_s = 0.2`:
/// the slots a restart resumes from (the paper's law resumes from θ̂ alone).
fn slots_in_words(law: protocol::law::LawKind, slots: &[f64; protocol::law::LAW_SLOTS]) -> String {
    match law.theta_slot() {
        Some(i) => format!("θ̂ = {}", slots[i]),
        None => law.slots().iter().zip(slots).take(2).map(|(s, v)| format!("{} = {v}", s.name)).collect::<Vec<_>>().join(", "),
    }
}

/// Posts the controller's queue holds: a flood overflows it (the oldest lost, counted
/// from the writer's seq), and the controller reads one a tick.
const POST_READER_BUFFER: usize = 8;

/// Says on stderr how many live posts came, accepted and refused (nothing when none did).
fn report_posts(who: &str, live: &LiveInput) {
    let c = live.counts;
    if c.accepted + c.refused_total() > 0 {
        runtime::say!(
            "{who}: live posts: {} accepted, {} refused ({}), {} unread",
            c.accepted,
            c.refused_total(),
            c.refusals_in_words(),
            c.unread
        );
    }
}

/// Says on stderr how many states were rejected, per reason (nothing when none were).
fn report_rejects(who: &str, rejects: &[u64; 3]) {
    if rejects.iter().any(|&n| n > 0) {
        let parts: Vec<String> =
            RejectReason::ALL.iter().zip(rejects).map(|(r, n)| format!("{n} {}", r.name())).collect();
        runtime::say!("{who}: states rejected: {}", parts.join(", "));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(q: f64, w: f64) -> PlantState {
        PlantState { q_rad: q, q_dot_rad_s: w, t_s: 0.3, tick: 300, ..Default::default() }
    }

    #[test]
    fn bad_states_never_reach_theta_hat() {
        let scenario = protocol::Scenario::paper();
        let safety = *scenario.safety();
        let mut law = crate::Controller::new(&scenario);
        let before = law.theta_hat();
        for (s, reason) in [
            (state(f64::NAN, 0.0), RejectReason::NonFiniteState),
            (state(0.5, f64::INFINITY), RejectReason::NonFiniteState),
            (state(1e300, 0.0), RejectReason::StateOutOfLimits),
            (state(0.5, -1e3), RejectReason::StateOutOfLimits),
        ] {
            let c = command_for(&mut law, &s, &safety);
            assert_eq!(c.reject_reason, reason as u32, "{s:?}");
            assert!(c.flags & FLAG_REJECTED != 0 && c.psi_nm == 0.0);
            assert_eq!(law.theta_hat(), before, "θ̂ moved on a rejected state");
        }
        // A good state goes through and moves θ̂.
        let c = command_for(&mut law, &state(1.0, 1.5), &safety);
        assert_eq!((c.reject_reason, c.flags & FLAG_REJECTED), (0, 0));
        assert!(c.psi_nm.is_finite() && law.theta_hat() != before);
    }

    #[test]
    fn a_law_that_would_go_non_finite_is_refused() {
        let scenario = protocol::Scenario::paper();
        let mut law = crate::Controller::new(&scenario);
        law.set_theta_hat(f64::MAX);
        let theta = law.theta_hat();
        assert!(law.try_step(0.0, 1.0, 1.5).is_none());
        assert_eq!(law.theta_hat(), theta);
    }
}
