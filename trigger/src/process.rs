//! The gate as a stack process: reads ψ every tick and publishes a new torque only when
//! the rule fires. The actuation traffic it does not send is the trigger's saving.

use std::time::{Duration, Instant};

use protocol::config::SafetyParams;
use protocol::messages::{
    ControllerCheckpoint, ControllerCommand, GateActuation, Sample, FLAG_LAST_TICK, FLAG_RESUME, FLAG_SAFE_ACTION,
};
use protocol::services::{
    Clock, EVENT_LAST_TICK_DONE, EVENT_TICK_DONE, GATE_TICK_DONE, LOOP_READER_BUFFER, NODE_CONTROLLER, NODE_GATE,
    NODE_PLANT,
};
use protocol::chain::Chain;
use protocol::Scenario;
use runtime::peers::{Lost, PeerState, Watch, WATCH_EVERY};
use runtime::{each_joint, react, say_joint_stops, LoopEnd, Notify, Reader, Stack, StackError, Writer};

use crate::policy::{GateStep, Quiet, Restarts};

/// The gate's ports and policies: what one pass of its loop works on.
struct GateProcess<'a> {
    /// How its lines on stderr begin: `gate`, or `gate: NAME` in a chain.
    who: String,
    stack: &'a Stack,
    commands: Reader<ControllerCommand>,
    actuations: Writer<GateActuation>,
    tick_done: Notify,
    watch: Watch,
    step: GateStep,
    safety: SafetyParams,
    /// With `safety.restart_wait_s` > 0 on the realtime clock: the restart policy and the
    /// checkpoint's writer.
    restarts: Option<(Restarts, Writer<ControllerCheckpoint>)>,
    /// When the plant was first seen gone while the controller was still there.
    plant_gone_at: Option<Instant>,
}

/// How long a gate waits, after the plant left, for the controller's end marker: the
/// plant's end comes to the gate through the controller, and a plant may leave right
/// after sending it (a bus host exits once its last joint has), before the controller
/// has passed it on. A controller that sees the plant leave without it exits within its
/// own watch.
const PLANT_END_GRACE: Duration = Duration::from_millis(100);

/// Runs the gate in `domain` until the controller's end marker, a termination signal,
/// or the loss of the plant or the controller (which, with `safety.restart_wait_s` > 0
/// on the realtime clock, the gate survives: it hands the last θ̂ on and waits).
pub fn run(scenario: &Scenario, domain: &str, clock: Clock) -> Result<LoopEnd, StackError> {
    let stack = Stack::join(domain, NODE_GATE, clock)?;
    let mut p = GateProcess::open(&stack, scenario, "gate".into())?;
    let wake = stack.listener_of::<ControllerCommand>()?;
    react(&[&wake], Some(WATCH_EVERY), || p.on_wake())
}

/// Runs one gate for every joint of a chain, each joint on its own domain: one wait for
/// all, and on each wake every joint's commands decided by its own rule. Ends once every
/// joint has ended (the worst joint's end) or on a termination signal.
pub fn run_chain(chain: &Chain, domains: &[String], clock: Clock) -> Result<LoopEnd, StackError> {
    let stacks = domains.iter().map(|d| Stack::join(d, NODE_GATE, clock)).collect::<Result<Vec<_>, _>>()?;
    let mut gates = Vec::with_capacity(stacks.len());
    let mut wakes = Vec::with_capacity(stacks.len());
    for (joint, stack) in chain.joints.iter().zip(&stacks) {
        gates.push(GateProcess::open(stack, &joint.scenario, format!("gate: {}", joint.name))?);
        wakes.push(stack.listener_of::<ControllerCommand>()?);
    }
    let listeners: Vec<_> = wakes.iter().collect();
    let mut ends = vec![None; gates.len()];
    react(&listeners, Some(WATCH_EVERY), || each_joint(&mut gates, &mut ends, |g, l| say_joint_stops(&g.who, l), GateProcess::on_wake))
}

impl<'a> GateProcess<'a> {
    fn open(stack: &'a Stack, scenario: &Scenario, who: String) -> Result<Self, StackError> {
        let safety = *scenario.safety();
        let restarts = if safety.restart_wait_s > 0.0 && stack.clock == Clock::Realtime {
            let wait = Duration::from_secs_f64(safety.restart_wait_s);
            Some((Restarts::new(wait), stack.writer::<ControllerCheckpoint>()?))
        } else {
            None
        };
        Ok(GateProcess {
            who,
            stack,
            commands: stack.reader::<ControllerCommand>(LOOP_READER_BUFFER)?,
            actuations: stack.writer::<GateActuation>()?,
            tick_done: stack.notifier(GATE_TICK_DONE, EVENT_TICK_DONE)?,
            watch: Watch::new(&[NODE_PLANT, NODE_CONTROLLER], WATCH_EVERY),
            step: GateStep::new(scenario),
            safety,
            restarts,
            plant_gone_at: None,
        })
    }

    /// One wake: every command queued decided, then the peers' watch.
    fn on_wake(&mut self) -> Result<Option<LoopEnd>, StackError> {
        if let Some(end) = self.decide_queued()? {
            return Ok(Some(end));
        }
        self.after_drain()
    }

    /// Every command queued decided; the end once its marker is among them.
    fn decide_queued(&mut self) -> Result<Option<LoopEnd>, StackError> {
        while let Some(c) = self.commands.take()? {
            if let Some(end) = self.on_command(&c)? {
                return Ok(Some(end));
            }
        }
        Ok(None)
    }
}

impl GateProcess<'_> {
    /// One command: the resume of a restarted controller, the end marker, a reject, or a
    /// decision of the rule; then the tick-done event.
    fn on_command(&mut self, c: &ControllerCommand) -> Result<Option<LoopEnd>, StackError> {
        let writers = self.commands.writers();
        if let Some(lost_for) = self.restarts.as_mut().and_then(|(r, _)| r.on_command(writers, Instant::now())) {
            runtime::say!(
                "{}: a new controller is sending (tick {}, {:.3} s after the loss): the next command is an event",
                self.who,
                c.tick,
                lost_for.as_secs_f64()
            );
            // Whatever the lost controller's queued commands made it hold: the first
            // decision for the new one is an event.
            self.step.gate.restart();
            self.watch.rewatch(NODE_CONTROLLER);
        }
        if c.is_end() {
            let rejects = &self.step.rejects;
            if rejects.rejected > 0 {
                runtime::say!("{}: {} rejected commands, {} safe actions", self.who, rejects.rejected, rejects.safe_actions);
            }
            self.actuations.send_end(GateActuation { tick: c.tick, t_s: c.t_s, ..Default::default() })?;
            return Ok(Some(LoopEnd::Finished));
        }
        // A rejected command, or a ψ that is not finite whoever sent it, never reaches
        // the rule: the actuator keeps what it holds, and after `max_rejects` in a row
        // it gets the safe torque.
        match self.step.on_command(c) {
            Some(send) if send.flags & FLAG_SAFE_ACTION != 0 => {
                runtime::say!(
                    "{}: {} rejected commands in a row (safety.max_rejects) at tick {}: sending the safe torque {} N·m",
                    self.who,
                    self.step.rejects.in_a_row(),
                    c.tick,
                    send.u_nm
                );
                self.send(c, send.u_nm, send.flags)?;
            }
            Some(send) => {
                let resume = self.restarts.as_mut().is_some_and(|(r, _)| r.take_resume());
                self.send(c, send.u_nm, if resume { FLAG_RESUME } else { 0 })?;
            }
            None => {}
        }
        if self.step.rejects.in_a_row() == 0 {
            if let Some((r, _)) = self.restarts.as_mut() {
                r.on_decided(c);
            }
        }
        // Not control traffic: lets the stepped plant go on, tells a realtime plant the
        // last tick's actuation (if any) is out, and is the loop's sign of progress (the
        // realtime plant reads it at its tick, without waking for it).
        let id = if c.flags & FLAG_LAST_TICK != 0 { EVENT_LAST_TICK_DONE } else { EVENT_TICK_DONE };
        self.tick_done.notify_with(id).map(|_| None)
    }

    /// The plant's leaving `l` as the gate's loss, unless the controller, still there, may
    /// yet bring its end marker (within [`PLANT_END_GRACE`] of the first sight).
    fn plant_end_in_flight(&mut self, l: Lost) -> Option<Lost> {
        if !self.watch.process(NODE_CONTROLLER).is_some_and(|p| p.alive()) {
            return Some(l);
        }
        let since = *self.plant_gone_at.get_or_insert_with(Instant::now);
        (since.elapsed() >= PLANT_END_GRACE).then_some(l)
    }

    /// An actuation answering `c` (the writer's seq counts events: it is the event index).
    fn send(&mut self, c: &ControllerCommand, u_nm: f64, flags: u32) -> Result<(), StackError> {
        self.actuations.send(GateActuation {
            tick: c.tick,
            t_s: c.t_s,
            u_nm,
            event_index: self.actuations.sent(),
            state_publish_ns: c.state_publish_ns,
            flags: (c.flags & FLAG_LAST_TICK) | flags,
            ..Default::default()
        })?;
        Ok(())
    }

    /// After the queue is drained: the peers' watch, and the restart policy's answer.
    fn after_drain(&mut self) -> Result<Option<LoopEnd>, StackError> {
        let lost = match self.watch.check(self.stack)? {
            Some(l) if l.peer == NODE_PLANT => {
                // The controller may have passed the plant's end on since the drain.
                if let Some(end) = self.decide_queued()? {
                    return Ok(Some(end));
                }
                self.plant_end_in_flight(l)
            }
            other => other,
        };
        let Some((r, checkpoint)) = self.restarts.as_mut() else { return Ok(lost.map(LoopEnd::PeerLost)) };
        match lost {
            Some(l) if l.peer == NODE_CONTROLLER => {
                // Keep what a restarted controller needs, stop watching this one, and
                // take the next writer's commands as a new stream.
                let cp = r.on_lost(Instant::now());
                checkpoint.send(cp)?;
                runtime::say!(
                    "{}: {l}: waiting up to {} s (safety.restart_wait_s) for a restarted controller; \
                     checkpoint: the law's slots {:?} after tick {} ({} commands)",
                    self.who,
                    self.safety.restart_wait_s, cp.slots, cp.tick, cp.commands
                );
                self.watch.forget(NODE_CONTROLLER);
                self.commands.accept_new_writer();
                self.step.gate.restart();
                Ok(None)
            }
            Some(l) => Ok(Some(LoopEnd::PeerLost(l))),
            None => match r.on_quiet(Instant::now(), WATCH_EVERY * 5) {
                Quiet::Idle => Ok(None),
                // A restarted controller connects late: hand it the checkpoint (history).
                Quiet::HandOver => checkpoint.connect_new_readers().map(|_| None),
                Quiet::GiveUp => Ok(Some(LoopEnd::PeerLost(Lost::here(NODE_CONTROLLER, PeerState::Dead)))),
            },
        }
    }
}
