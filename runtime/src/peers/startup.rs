//! The start-up wait: the ports each process must have opened, by process name.

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as pubsub_factory};
use protocol::messages::{ControllerCommand, GateActuation, PlantFault, PlantState};
use protocol::services::{
    bridge_for, CONTROLLER_COMMAND, CONTROLLER_COMMAND_NOTIFY, GATE_ACTUATION, GATE_TICK_DONE, NODE_BRIDGE,
    NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, PLANT_FAULT, PLANT_STATE, PLANT_STATE_NOTIFY,
};
use protocol::topology::{required_of, Port, PortKind, BRIDGE_FOR_PLANT};

use crate::stack::Stack;
use crate::StackError;

use super::nodes::node_key;
use super::*;

/// The plant's start-up check: what it still waits for before tick 0, in words, one
/// entry per process; empty when the controller, the gate and the monitor are running
/// and each has opened every port it uses, so no sample of the run can be lost to
/// start-up order.
pub struct StartupCheck {
    pub(super) state: pubsub_factory::PortFactory<ipc::Service, PlantState, ()>,
    pub(super) command: pubsub_factory::PortFactory<ipc::Service, ControllerCommand, ()>,
    pub(super) actuation: pubsub_factory::PortFactory<ipc::Service, GateActuation, ()>,
    pub(super) state_notify: event_factory::PortFactory<ipc::Service>,
    pub(super) command_notify: event_factory::PortFactory<ipc::Service>,
    pub(super) tick_done: event_factory::PortFactory<ipc::Service>,
    pub(super) fault: pubsub_factory::PortFactory<ipc::Service, PlantFault, ()>,
}

impl StartupCheck {
    /// Opens the services whose ports the check looks at (once: the wait asks often).
    pub fn open(stack: &Stack) -> Result<Self, StackError> {
        Ok(Self {
            state: stack.pubsub::<PlantState>()?,
            command: stack.pubsub::<ControllerCommand>()?,
            actuation: stack.pubsub::<GateActuation>()?,
            state_notify: stack.event(PLANT_STATE_NOTIFY)?,
            command_notify: stack.event(CONTROLLER_COMMAND_NOTIFY)?,
            tick_done: stack.event(GATE_TICK_DONE)?,
            fault: stack.pubsub::<PlantFault>()?,
        })
    }

    /// What the plant still waits for, in words; empty when every peer is ready. Also
    /// hands back the node table it read, so the caller can learn its peers' processes.
    pub fn missing(&self, stack: &Stack) -> Result<(Vec<String>, NodeTable), StackError> {
        let nodes = NodeTable::read(stack)?;
        Ok((missing_peers(&nodes, self, &[NODE_CONTROLLER, NODE_GATE, NODE_MONITOR], true), nodes))
    }

    /// What `processes` (some of controller, gate and monitor) still lack, on a host
    /// where they run and the plant does not (a bridge's wait for its side of the loop).
    pub fn missing_of(&self, stack: &Stack, processes: &[&str]) -> Result<Vec<String>, StackError> {
        let nodes = NodeTable::read(stack)?;
        Ok(missing_peers(&nodes, self, processes, false))
    }
}

impl StartupCheck {
    /// The nodes owning a port of `kind` on `service`; `None` for a port whose service the
    /// check does not open (a port the table requires must never be one: tested).
    pub(super) fn owners(&self, kind: PortKind, service: &str) -> Option<Vec<u128>> {
        let mut ids = Vec::new();
        let mut push = |id: &iceoryx2::identifiers::UniqueNodeId| {
            ids.push(node_key(id));
            CallbackProgression::Continue
        };
        match (kind, service) {
            (PortKind::Reader, PLANT_STATE) => self.state.dynamic_config().list_subscribers(|d| push(&d.node_id)),
            (PortKind::Writer, CONTROLLER_COMMAND) => {
                self.command.dynamic_config().list_publishers(|d| push(&d.node_id))
            }
            (PortKind::Reader, CONTROLLER_COMMAND) => {
                self.command.dynamic_config().list_subscribers(|d| push(&d.node_id))
            }
            (PortKind::Writer, GATE_ACTUATION) => self.actuation.dynamic_config().list_publishers(|d| push(&d.node_id)),
            (PortKind::Reader, GATE_ACTUATION) => {
                self.actuation.dynamic_config().list_subscribers(|d| push(&d.node_id))
            }
            (PortKind::Reader, PLANT_FAULT) => self.fault.dynamic_config().list_subscribers(|d| push(&d.node_id)),
            (PortKind::Listener, PLANT_STATE_NOTIFY) => {
                self.state_notify.dynamic_config().list_listeners(|d| push(&d.node_id))
            }
            (PortKind::Listener, CONTROLLER_COMMAND_NOTIFY) => {
                self.command_notify.dynamic_config().list_listeners(|d| push(&d.node_id))
            }
            (PortKind::Notifier, GATE_TICK_DONE) => {
                self.tick_done.dynamic_config().list_notifiers(|d| push(&d.node_id))
            }
            _ => return None,
        };
        Some(ids)
    }

    /// Whether `port` is open by its process.
    pub(super) fn is_open(&self, nodes: &NodeTable, port: &Port) -> bool {
        self.owners(port.kind, port.service).is_some_and(|ids| ids.iter().any(|&id| nodes.owns(port.process, id)))
    }
}

pub(super) fn missing_peers(
    nodes: &NodeTable,
    services: &StartupCheck,
    processes: &[&str],
    for_plant: bool,
) -> Vec<String> {
    let not_open = |ports: &mut dyn Iterator<Item = &Port>| -> Vec<String> {
        ports.filter(|p| !services.is_open(nodes, p)).map(Port::describe).collect()
    };
    let bridge_alive = nodes.state(NODE_BRIDGE) == PeerState::Alive;
    let bridge_closed = not_open(&mut BRIDGE_FOR_PLANT.iter());
    let bridge_reads = services.is_open(nodes, &BRIDGE_FOR_PLANT[0]);
    let carried = |process: &str| bridge_alive && nodes.state(&bridge_for(process)) == PeerState::Alive;
    let mut missing = Vec::new();
    if for_plant && bridge_alive && !bridge_reads {
        // A bridge that only mirrors the run to a remote monitor must be reading too.
        missing.push(format!(
            "{NODE_BRIDGE}: running, but has not opened its {} yet (it waits for its far side)",
            BRIDGE_FOR_PLANT[0].describe()
        ));
    }
    for &process in [NODE_CONTROLLER, NODE_GATE, NODE_MONITOR].iter().filter(|p| processes.contains(p)) {
        match nodes.state(process) {
            PeerState::Absent if carried(process) && bridge_closed.is_empty() => {} // beyond the bridge, ready
            PeerState::Absent if carried(process) => {
                if bridge_reads {
                    missing.push(format!(
                        "{process}: not here, and the bridge that would carry it has not opened its {} yet",
                        bridge_closed.join(", ")
                    ));
                }
            }
            PeerState::Alive => {
                let open = not_open(&mut required_of(process));
                if !open.is_empty() {
                    missing.push(format!("{process}: running, but has not opened its {} yet", open.join(", ")));
                }
            }
            PeerState::Dead => missing.push(format!("{process}: its process died")),
            PeerState::Absent => missing.push(format!("{process}: not running (no node named {process:?})")),
        }
    }
    missing
}
