//! Which process opens which port: the stack's wiring as one table, read by the plant's
//! start-up wait (`runtime::peers`) and stated in `docs/driver-contract.md`.
//!
//! The wait holds tick 0 until every port marked [`Port::before_tick0`] is open, so no
//! sample of a run can be lost to start-up order (iceoryx2 connects a writer to a reader
//! only once both exist).

use crate::services::{
    BRIDGE_TRAFFIC, CONTROLLER_COMMAND, CONTROLLER_COMMAND_NOTIFY, GATE_ACTUATION, GATE_CHECKPOINT, GATE_TICK_DONE,
    NODE_BRIDGE, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, NODE_PLANT, PLANT_BUS, PLANT_FAULT, PLANT_STATE,
    PLANT_STATE_NOTIFY,
};

/// What a port does on its service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PortKind {
    /// Publishes samples on a pub-sub service.
    Writer,
    /// Subscribes to a pub-sub service.
    Reader,
    /// Sends events on an event service.
    Notifier,
    /// Waits for events on an event service.
    Listener,
}

/// One port of one process of the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Port {
    /// The node name of the process that opens it.
    pub process: &'static str,
    pub kind: PortKind,
    pub service: &'static str,
    /// The plant's start-up wait requires it before tick 0.
    pub before_tick0: bool,
}

impl Port {
    const fn new(process: &'static str, kind: PortKind, service: &'static str, before_tick0: bool) -> Self {
        Self { process, kind, service, before_tick0 }
    }

    /// The port in words, as the start-up wait reports it: "reader of arm/plant/state".
    pub fn describe(&self) -> String {
        describe(self.kind, self.service)
    }
}

/// A kind of port on a service in words: "writer of …", "listener on …".
pub fn describe(kind: PortKind, service: &str) -> String {
    match kind {
        PortKind::Writer => format!("writer of {service}"),
        PortKind::Reader => format!("reader of {service}"),
        PortKind::Notifier => format!("notifier on {service}"),
        PortKind::Listener => format!("listener on {service}"),
    }
}

use PortKind::{Listener, Notifier, Reader, Writer};

/// Every port the stack's own processes open (the plant's, whatever its driver; a bus
/// driver's [`PLANT_BUS`] and a bridge's [`BRIDGE_TRAFFIC`] only where they run).
pub const PORTS: [Port; 22] = [
    Port::new(NODE_PLANT, Writer, PLANT_STATE, false),
    Port::new(NODE_PLANT, Notifier, PLANT_STATE_NOTIFY, false),
    Port::new(NODE_PLANT, Reader, GATE_ACTUATION, false),
    Port::new(NODE_PLANT, Listener, GATE_TICK_DONE, false),
    Port::new(NODE_PLANT, Writer, PLANT_FAULT, false),
    Port::new(NODE_PLANT, Writer, PLANT_BUS, false),
    Port::new(NODE_CONTROLLER, Reader, PLANT_STATE, true),
    Port::new(NODE_CONTROLLER, Listener, PLANT_STATE_NOTIFY, true),
    Port::new(NODE_CONTROLLER, Writer, CONTROLLER_COMMAND, true),
    Port::new(NODE_CONTROLLER, Notifier, CONTROLLER_COMMAND_NOTIFY, false),
    Port::new(NODE_CONTROLLER, Reader, GATE_CHECKPOINT, false),
    Port::new(NODE_GATE, Reader, CONTROLLER_COMMAND, true),
    Port::new(NODE_GATE, Listener, CONTROLLER_COMMAND_NOTIFY, true),
    Port::new(NODE_GATE, Writer, GATE_ACTUATION, true),
    Port::new(NODE_GATE, Notifier, GATE_TICK_DONE, true),
    Port::new(NODE_GATE, Writer, GATE_CHECKPOINT, false),
    Port::new(NODE_MONITOR, Reader, PLANT_STATE, true),
    Port::new(NODE_MONITOR, Reader, CONTROLLER_COMMAND, true),
    Port::new(NODE_MONITOR, Reader, GATE_ACTUATION, true),
    Port::new(NODE_MONITOR, Reader, PLANT_FAULT, true),
    Port::new(NODE_MONITOR, Reader, PLANT_BUS, false),
    Port::new(NODE_MONITOR, Reader, BRIDGE_TRAFFIC, false),
];

/// The ports a bridge opens on the plant's host for the processes beyond it: it reads the
/// state and the faults, and writes the actuations and the tick-done events. It opens them
/// only once its far side is ready, so they are its "ready"; the first is its sign that it
/// is reading at all.
pub const BRIDGE_FOR_PLANT: [Port; 5] = [
    Port::new(NODE_BRIDGE, Reader, PLANT_STATE, true),
    Port::new(NODE_BRIDGE, Listener, PLANT_STATE_NOTIFY, true),
    Port::new(NODE_BRIDGE, Reader, PLANT_FAULT, true),
    Port::new(NODE_BRIDGE, Writer, GATE_ACTUATION, true),
    Port::new(NODE_BRIDGE, Notifier, GATE_TICK_DONE, true),
];

/// The ports `process` must have open before tick 0.
pub fn required_of(process: &str) -> impl Iterator<Item = &'static Port> + '_ {
    PORTS.iter().filter(move |p| p.process == process && p.before_tick0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_required_reader_has_a_writer_and_each_listener_a_notifier() {
        for p in PORTS.iter().filter(|p| p.before_tick0) {
            let peer = match p.kind {
                Reader => Writer,
                Listener => Notifier,
                Writer => Reader,
                Notifier => Listener,
            };
            assert!(
                PORTS.iter().any(|q| q.service == p.service && q.kind == peer && q.process != p.process),
                "{} of {} has no {:?} in another process",
                p.describe(),
                p.process,
                peer
            );
        }
    }

    #[test]
    fn the_wait_requires_the_three_peers_and_never_the_plant() {
        assert_eq!(required_of(NODE_CONTROLLER).count(), 3);
        assert_eq!(required_of(NODE_GATE).count(), 4);
        assert_eq!(required_of(NODE_MONITOR).count(), 4);
        assert_eq!(required_of(NODE_PLANT).count(), 0);
        assert_eq!(required_of(NODE_MONITOR).last().map(|p| p.describe()), Some("reader of arm/plant/fault".into()));
    }
}
