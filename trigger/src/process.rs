//! The gate as a stack process: reads ψ every tick and publishes a new torque only when
//! the rule fires. The actuation traffic it does not send is the trigger's saving.

use std::time::{Duration, Instant};

use protocol::messages::{
    ControllerCheckpoint, ControllerCommand, GateActuation, Sample, FLAG_LAST_TICK, FLAG_REJECTED, FLAG_RESUME,
    FLAG_SAFE_ACTION,
};
use protocol::services::{
    Clock, EVENT_LAST_TICK_DONE, EVENT_TICK_DONE, GATE_TICK_DONE, LOOP_READER_BUFFER, NODE_CONTROLLER, NODE_GATE,
    NODE_PLANT,
};
use protocol::Scenario;
use runtime::peers::{Lost, PeerState, Watch, WATCH_EVERY};
use runtime::{react, LoopEnd, Stack, StackError, Writer};

use crate::Gate;

/// What the gate keeps for a restarted controller, and whether it is waiting for one.
struct Restart {
    checkpoint: Writer<ControllerCheckpoint>,
    /// The last command accepted from the current controller.
    last: Option<ControllerCheckpoint>,
    accepted: u64,
    /// Since when the controller is lost, while no new one has sent a command.
    waiting_since: Option<Instant>,
    /// The next event is the first after a restart.
    resume_pending: bool,
    wait: Duration,
}

/// Runs the gate in `domain` until the controller's end marker, a termination signal,
/// or the loss of the plant or the controller (which, with `safety.restart_wait_s` > 0
/// on the realtime clock, the gate survives: it hands the last θ̂ on and waits).
pub fn run(scenario: &Scenario, domain: &str, clock: Clock) -> Result<LoopEnd, StackError> {
    let stack = Stack::join(domain, NODE_GATE, clock)?;
    let mut commands = stack.reader::<ControllerCommand>(LOOP_READER_BUFFER)?;
    let wake = stack.listener_of::<ControllerCommand>()?;
    let mut actuations = stack.writer::<GateActuation>()?;
    let tick_done = stack.notifier(GATE_TICK_DONE)?;
    let notice = |id| {
        tick_done
            .notify_with_custom_event_id(id)
            .map(|_| ())
            .map_err(StackError::on_with(|| format!("notifying {GATE_TICK_DONE}")))
    };
    let mut watch = Watch::new(&[NODE_PLANT, NODE_CONTROLLER], WATCH_EVERY);
    let mut gate = Gate::new(scenario);
    let safety = *scenario.safety();
    let theta_hat0 = scenario.controller().theta_hat0;
    let mut writers_before_loss = 1u64;
    let (mut rejected, mut consecutive, mut safe_actions) = (0u64, 0u32, 0u64);
    let mut restart = if safety.restart_wait_s > 0.0 && clock == Clock::Realtime {
        Some(Restart {
            checkpoint: stack.writer::<ControllerCheckpoint>()?,
            last: None,
            accepted: 0,
            waiting_since: None,
            resume_pending: false,
            wait: Duration::from_secs_f64(safety.restart_wait_s),
        })
    } else {
        None
    };
    react(&[&wake], Some(WATCH_EVERY), || -> Result<Option<LoopEnd>, StackError> {
        while let Some(c) = commands.take()? {
            // A new controller is the first command of a new writer (the lost one's last
            // commands may still be queued when the loss is seen).
            let new_writer = commands.writers() > writers_before_loss;
            if let Some(r) = restart.as_mut().filter(|r| r.waiting_since.is_some() && new_writer) {
                writers_before_loss = commands.writers();
                let lost_for = r.waiting_since.map_or(0.0, |t| t.elapsed().as_secs_f64());
                eprintln!(
                    "gate: a new controller is sending (tick {}, {:.3} s after the loss): the next command is an event",
                    c.tick, lost_for
                );
                r.waiting_since = None;
                r.resume_pending = true;
                // Whatever the lost controller's queued commands made it hold: the first
                // decision for the new one is an event.
                gate.restart();
                watch.rewatch(NODE_CONTROLLER);
            }
            if c.is_end() {
                if rejected > 0 {
                    eprintln!("gate: {rejected} rejected commands, {safe_actions} safe actions");
                }
                actuations.send_end(GateActuation { tick: c.tick, t_s: c.t_s, ..Default::default() })?;
                return Ok(Some(LoopEnd::Finished));
            }
            // A rejected command, or a ψ that is not finite whoever sent it, never reaches
            // the rule: the actuator keeps what it holds, and after `max_rejects` in a row
            // it gets the safe torque.
            if c.flags & FLAG_REJECTED != 0 || !c.psi_nm.is_finite() {
                rejected += 1;
                consecutive += 1;
                if consecutive == safety.max_rejects {
                    gate.hold(safety.safe_torque_nm);
                    safe_actions += 1;
                    eprintln!(
                        "gate: {consecutive} rejected commands in a row (safety.max_rejects) at tick {}: sending the safe torque {} N·m",
                        c.tick, safety.safe_torque_nm
                    );
                    actuations.send(GateActuation {
                        tick: c.tick,
                        t_s: c.t_s,
                        u_nm: safety.safe_torque_nm,
                        event_index: actuations.sent(),
                        state_publish_ns: c.state_publish_ns,
                        flags: (c.flags & FLAG_LAST_TICK) | FLAG_SAFE_ACTION,
                        ..Default::default()
                    })?;
                }
                notice(if c.flags & FLAG_LAST_TICK != 0 { EVENT_LAST_TICK_DONE } else { EVENT_TICK_DONE })?;
                continue;
            }
            consecutive = 0;
            let d = gate.decide(c.psi_nm);
            if d.event {
                let resume = restart.as_mut().is_some_and(|r| std::mem::take(&mut r.resume_pending));
                // The writer's seq counts events, so it equals the event index.
                actuations.send(GateActuation {
                    tick: c.tick,
                    t_s: c.t_s,
                    u_nm: d.u_nm,
                    event_index: actuations.sent(),
                    state_publish_ns: c.state_publish_ns,
                    flags: (c.flags & FLAG_LAST_TICK) | if resume { FLAG_RESUME } else { 0 },
                    ..Default::default()
                })?;
            }
            if let Some(r) = restart.as_mut() {
                r.accepted += 1;
                r.last = Some(ControllerCheckpoint {
                    tick: c.tick,
                    t_s: c.t_s,
                    theta_hat: c.theta_hat,
                    commands: r.accepted,
                    ..Default::default()
                });
            }
            // Not control traffic: lets the stepped plant go on, tells a realtime plant
            // the last tick's actuation (if any) is out, and is the loop's sign of
            // progress (the realtime plant reads it at its tick, without waking for it).
            notice(if c.flags & FLAG_LAST_TICK != 0 { EVENT_LAST_TICK_DONE } else { EVENT_TICK_DONE })?;
        }
        let lost = watch.check(&stack)?;
        let Some(r) = restart.as_mut() else { return Ok(lost.map(LoopEnd::PeerLost)) };
        match lost {
            Some(l) if l.peer == NODE_CONTROLLER => {
                // Keep what a restarted controller needs, stop watching this one, and
                // take the next writer's commands as a new stream.
                let cp = r.last.unwrap_or(ControllerCheckpoint { theta_hat: theta_hat0, ..Default::default() });
                r.checkpoint.send(ControllerCheckpoint { commands: r.accepted, ..cp })?;
                eprintln!(
                    "gate: {l}: waiting up to {} s (safety.restart_wait_s) for a restarted controller; \
                     checkpoint: θ̂ = {} after tick {}",
                    safety.restart_wait_s, cp.theta_hat, cp.tick
                );
                watch.forget(NODE_CONTROLLER);
                commands.accept_new_writer();
                gate.restart();
                r.accepted = 0;
                r.waiting_since = Some(Instant::now());
                Ok(None)
            }
            Some(l) => Ok(Some(LoopEnd::PeerLost(l))),
            None => match r.waiting_since {
                // A restarted controller connects late: hand it the checkpoint (history).
                Some(since) if since.elapsed() <= r.wait + WATCH_EVERY * 5 => {
                    r.checkpoint.connect_new_readers()?;
                    Ok(None)
                }
                Some(_) => Ok(Some(LoopEnd::PeerLost(Lost::here(NODE_CONTROLLER, PeerState::Dead)))),
                None => Ok(None),
            },
        }
    })
}
