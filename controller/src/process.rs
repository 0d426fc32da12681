//! The controller as a stack process: one step of the law per plant state, one command
//! per state, until the plant's end marker.

use protocol::messages::{ControllerCommand, PlantState, Sample, FLAG_LAST_TICK};
use protocol::services::{LOOP_READER_BUFFER, NODE_CONTROLLER, NODE_GATE, NODE_PLANT};
use protocol::Scenario;
use runtime::peers::{Watch, WATCH_EVERY};
use runtime::{react, LoopEnd, Stack, StackError};

use crate::Controller;

/// The command that answers one plant state: ψ and the values it came from.
fn command_for(law: &mut Controller, s: &PlantState) -> ControllerCommand {
    let o = law.step(s.t_s, s.q_rad, s.q_dot_rad_s);
    ControllerCommand {
        tick: s.tick,
        t_s: s.t_s,
        psi_nm: o.psi_nm,
        z1_rad: o.z1_rad,
        z2_rad_s: o.z2_rad_s,
        alpha1_rad_s: o.alpha1_rad_s,
        theta_hat: o.theta_hat,
        yd_rad: o.yd_rad,
        yd_dot_rad_s: o.yd_dot_rad_s,
        state_publish_ns: s.publish_ns,
        flags: s.flags & FLAG_LAST_TICK,
        ..Default::default()
    }
}

/// Runs the controller in `domain` until the plant's end marker, a termination signal,
/// or the loss of the plant or the gate.
pub fn run(scenario: &Scenario, domain: &str, clock: protocol::Clock) -> Result<LoopEnd, StackError> {
    let stack = Stack::join(domain, NODE_CONTROLLER, clock)?;
    let mut states = stack.reader::<PlantState>(LOOP_READER_BUFFER)?;
    let wake = stack.listener_of::<PlantState>()?;
    let mut commands = stack.writer::<ControllerCommand>()?;
    let mut watch = Watch::new(&[NODE_PLANT, NODE_GATE], WATCH_EVERY);
    let mut law = Controller::new(scenario);
    react(&[&wake], Some(WATCH_EVERY), || -> Result<Option<LoopEnd>, StackError> {
        while let Some(s) = states.take()? {
            if s.is_end() {
                // The end marker answers with θ̂ after the last update; its seq is the count.
                commands.send_end(ControllerCommand {
                    tick: s.tick,
                    t_s: s.t_s,
                    theta_hat: law.theta_hat(),
                    ..Default::default()
                })?;
                return Ok(Some(LoopEnd::Finished));
            }
            commands.send(command_for(&mut law, &s))?;
        }
        Ok(watch.check(&stack)?.map(LoopEnd::PeerLost))
    })
}
