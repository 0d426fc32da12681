//! The gate as a stack process: reads ψ every tick and publishes a new torque only when
//! the rule fires. The actuation traffic it does not send is the trigger's saving.

use protocol::messages::{ControllerCommand, GateActuation, Sample, FLAG_LAST_TICK};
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
    react(&[&wake], Some(WATCH_EVERY), || -> Result<Option<LoopEnd>, StackError> {
        while let Some(c) = commands.take()? {
            if c.is_end() {
                actuations.send_end(GateActuation { tick: c.tick, t_s: c.t_s, ..Default::default() })?;
                return Ok(Some(LoopEnd::Finished));
            }
            let d = gate.decide(c.psi_nm);
            if d.event {
                // The writer's seq counts events, so it equals the event index.
                actuations.send(GateActuation {
                    tick: c.tick,
                    t_s: c.t_s,
                    u_nm: d.u_nm,
                    event_index: gate.events() - 1,
                    state_publish_ns: c.state_publish_ns,
                    flags: c.flags & FLAG_LAST_TICK,
                    ..Default::default()
                })?;
            }
            // Simulation infrastructure, not control traffic: lets the stepped plant go
            // on, and tells a realtime plant the last tick's actuation (if any) is out.
            if c.flags & FLAG_LAST_TICK != 0 {
                notice(EVENT_LAST_TICK_DONE)?;
            } else if clock == Clock::Stepped {
                notice(EVENT_TICK_DONE)?;
            }
        }
        Ok(watch.check(&stack)?.map(LoopEnd::PeerLost))
    })
}
