//! The gate as a stack process: reads ψ every tick and publishes a new torque only when
//! the rule fires. The actuation traffic it does not send is the trigger's saving.

use protocol::messages::{ControllerCommand, GateActuation, Sample, FLAG_LAST_TICK, FLAG_REJECTED, FLAG_SAFE_ACTION};
use protocol::services::{
    Clock, EVENT_LAST_TICK_DONE, EVENT_TICK_DONE, GATE_TICK_DONE, LOOP_READER_BUFFER, NODE_CONTROLLER, NODE_GATE,
    NODE_PLANT,
};
use protocol::Scenario;
use runtime::peers::{Watch, WATCH_EVERY};
use runtime::{react, LoopEnd, Stack, StackError};

use crate::Gate;

/// Runs the gate in `domain` until the controller's end marker, a termination signal,
/// or the loss of the plant or the controller.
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
            .map_err(StackError::on(format!("notifying {GATE_TICK_DONE}")))
    };
    let mut watch = Watch::new(&[NODE_PLANT, NODE_CONTROLLER], WATCH_EVERY);
    let mut gate = Gate::new(scenario);
    let safety = *scenario.safety();
    let (mut rejected, mut consecutive, mut safe_actions) = (0u64, 0u32, 0u64);
    react(&[&wake], Some(WATCH_EVERY), || -> Result<Option<LoopEnd>, StackError> {
        while let Some(c) = commands.take()? {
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
                // The writer's seq counts events, so it equals the event index.
                actuations.send(GateActuation {
                    tick: c.tick,
                    t_s: c.t_s,
                    u_nm: d.u_nm,
                    event_index: actuations.sent(),
                    state_publish_ns: c.state_publish_ns,
                    flags: c.flags & FLAG_LAST_TICK,
                    ..Default::default()
                })?;
            }
            // Not control traffic: lets the stepped plant go on, tells a realtime plant
            // the last tick's actuation (if any) is out, and is the loop's sign of
            // progress (the realtime plant reads it at its tick, without waking for it).
            notice(if c.flags & FLAG_LAST_TICK != 0 { EVENT_LAST_TICK_DONE } else { EVENT_TICK_DONE })?;
        }
        Ok(watch.check(&stack)?.map(LoopEnd::PeerLost))
    })
}
