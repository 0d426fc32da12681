//! Who else is in the stack: the start-up wait by process name, and the liveness watch.
//!
//! iceoryx2 keeps a node per process: `Node::list` reports it `Alive`, `Dead` (its
//! process died: its file lock is gone) or not at all (it left cleanly). Every port
//! records the node that created it, so the start-up wait can ask for "the controller's
//! reader of arm/plant/state", which an outside reader cannot satisfy.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use protocol::messages::{ControllerCommand, GateActuation, PlantState};
use protocol::services::{
    StackError, CONTROLLER_COMMAND_NOTIFY, GATE_TICK_DONE, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, PLANT_STATE_NOTIFY,
};

use crate::stack::{err, Stack};

/// How a peer's node stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerState {
    Alive,
    /// Its process died without cleaning up (kill -9, a crash).
    Dead,
    /// No node of that name: not started yet, or left.
    Absent,
}

/// The nodes of the domain, by name: the ids of the alive ones, and whether a dead one
/// of that name is there.
#[derive(Debug, Default)]
pub struct NodeTable {
    alive: HashMap<String, Vec<u128>>,
    dead: HashMap<String, u32>,
}

fn node_key(id: &iceoryx2::identifiers::UniqueNodeId) -> u128 {
    id.value()
}

impl NodeTable {
    /// Lists the nodes of `stack`'s domain.
    pub fn read(stack: &Stack) -> Result<Self, StackError> {
        Self::read_config(&stack.config)
    }

    /// Lists the nodes of the domain that `config` names.
    pub fn read_config(config: &iceoryx2::config::Config) -> Result<Self, StackError> {
        let mut table = Self::default();
        Node::<ipc::Service>::list(config, |state| {
            match state {
                NodeState::Alive(view) => {
                    if let Some(details) = view.details() {
                        table.alive.entry(details.name().as_str().to_owned()).or_default().push(node_key(view.id()));
                    }
                }
                NodeState::Dead(view) => {
                    if let Some(details) = view.details() {
                        *table.dead.entry(details.name().as_str().to_owned()).or_default() += 1;
                    }
                }
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
            }
            CallbackProgression::Continue
        })
        .map_err(|e| err("listing the nodes of the domain")(&e))?;
        Ok(table)
    }

    pub fn state(&self, name: &str) -> PeerState {
        if self.alive.get(name).is_some_and(|v| !v.is_empty()) {
            PeerState::Alive
        } else if self.dead.contains_key(name) {
            PeerState::Dead
        } else {
            PeerState::Absent
        }
    }

    /// Alive nodes of all names (the stack's own and outside readers).
    pub fn alive_names(&self) -> Vec<String> {
        let mut v: Vec<String> = self.alive.keys().cloned().collect();
        v.sort();
        v
    }

    fn owns(&self, name: &str, node: u128) -> bool {
        self.alive.get(name).is_some_and(|ids| ids.contains(&node))
    }
}

/// A port the plant needs before tick 0, and the process that must own it.
struct Need {
    process: &'static str,
    what: &'static str,
}

/// What the plant still waits for before tick 0, in words, one entry per process; empty
/// when the controller, the gate and the monitor are running and each has opened every
/// port it uses, so no sample of the run can be lost to start-up order.
pub fn missing_peers(stack: &Stack) -> Result<Vec<String>, StackError> {
    let nodes = NodeTable::read(stack)?;
    let state = stack.pubsub::<PlantState>()?;
    let command = stack.pubsub::<ControllerCommand>()?;
    let actuation = stack.pubsub::<GateActuation>()?;
    let state_notify = stack.event(PLANT_STATE_NOTIFY)?;
    let command_notify = stack.event(CONTROLLER_COMMAND_NOTIFY)?;
    let tick_done = stack.event(GATE_TICK_DONE)?;

    let mut have: Vec<(&'static str, &'static str)> = Vec::new();
    let owners = |ids: Vec<u128>, what: &'static str, have: &mut Vec<(&'static str, &'static str)>| {
        for process in [NODE_CONTROLLER, NODE_GATE, NODE_MONITOR] {
            if ids.iter().any(|&id| nodes.owns(process, id)) {
                have.push((process, what));
            }
        }
    };
    // The node that owns each port of a kind on a service.
    macro_rules! ids {
        ($service:expr, $list:ident) => {{
            let mut ids = Vec::new();
            $service.dynamic_config().$list(|d| {
                ids.push(node_key(&d.node_id));
                CallbackProgression::Continue
            });
            ids
        }};
    }
    owners(ids!(state, list_subscribers), "reader of arm/plant/state", &mut have);
    owners(ids!(state_notify, list_listeners), "listener on arm/plant/state/notify", &mut have);
    owners(ids!(command, list_publishers), "writer of arm/controller/command", &mut have);
    owners(ids!(command, list_subscribers), "reader of arm/controller/command", &mut have);
    owners(ids!(command_notify, list_listeners), "listener on arm/controller/command/notify", &mut have);
    owners(ids!(actuation, list_publishers), "writer of arm/gate/actuation", &mut have);
    owners(ids!(actuation, list_subscribers), "reader of arm/gate/actuation", &mut have);
    owners(ids!(tick_done, list_notifiers), "notifier on arm/gate/tick-done", &mut have);

    let needs = [
        Need { process: NODE_CONTROLLER, what: "reader of arm/plant/state" },
        Need { process: NODE_CONTROLLER, what: "listener on arm/plant/state/notify" },
        Need { process: NODE_CONTROLLER, what: "writer of arm/controller/command" },
        Need { process: NODE_GATE, what: "reader of arm/controller/command" },
        Need { process: NODE_GATE, what: "listener on arm/controller/command/notify" },
        Need { process: NODE_GATE, what: "writer of arm/gate/actuation" },
        Need { process: NODE_GATE, what: "notifier on arm/gate/tick-done" },
        Need { process: NODE_MONITOR, what: "reader of arm/plant/state" },
        Need { process: NODE_MONITOR, what: "reader of arm/controller/command" },
        Need { process: NODE_MONITOR, what: "reader of arm/gate/actuation" },
    ];
    let mut missing = Vec::new();
    for process in [NODE_CONTROLLER, NODE_GATE, NODE_MONITOR] {
        match nodes.state(process) {
            PeerState::Alive => {
                let open: Vec<&str> = needs
                    .iter()
                    .filter(|n| n.process == process && !have.contains(&(process, n.what)))
                    .map(|n| n.what)
                    .collect();
                if !open.is_empty() {
                    missing.push(format!("{process}: running, but has not opened its {} yet", open.join(", ")));
                }
            }
            PeerState::Dead => missing.push(format!("{process}: its process died")),
            PeerState::Absent => missing.push(format!("{process}: not running (no node named {process:?})")),
        }
    }
    Ok(missing)
}

/// A peer that left the stack without its end-of-run marker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lost {
    pub peer: &'static str,
    pub state: PeerState,
}

impl std::fmt::Display for Lost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.state {
            PeerState::Dead => write!(f, "the {} died without its end-of-run marker", self.peer),
            _ => write!(f, "the {} left the stack without its end-of-run marker", self.peer),
        }
    }
}

/// Watches named peers: a peer is lost when it was seen alive and is now dead or gone,
/// and its end marker has not arrived ([`Watch::ended`]). Checks at most every `every`,
/// so a loop can call [`Watch::check`] on every wake.
pub struct Watch {
    peers: Vec<(&'static str, bool /* seen alive */, bool /* ended */)>,
    every: Duration,
    last: Option<Instant>,
}

/// How often a process looks at its peers' nodes by default: a lost peer is noticed
/// within this bound plus one wake.
pub const WATCH_EVERY: Duration = Duration::from_millis(20);

impl Watch {
    pub fn new(peers: &[&'static str], every: Duration) -> Self {
        Self { peers: peers.iter().map(|&p| (p, false, false)).collect(), every, last: None }
    }

    /// The peer's run is over (its end marker arrived): its leaving is no loss.
    pub fn ended(&mut self, peer: &str) {
        for p in &mut self.peers {
            if p.0 == peer {
                p.2 = true;
            }
        }
    }

    /// Looks at the peers' nodes if `every` has passed since the last look.
    pub fn check(&mut self, stack: &Stack) -> Result<Option<Lost>, StackError> {
        if self.last.is_some_and(|t| t.elapsed() < self.every) {
            return Ok(None);
        }
        self.last = Some(Instant::now());
        self.check_now(&NodeTable::read(stack)?)
    }

    /// Looks at the peers in `nodes`.
    pub fn check_now(&mut self, nodes: &NodeTable) -> Result<Option<Lost>, StackError> {
        for p in &mut self.peers {
            let state = nodes.state(p.0);
            if state == PeerState::Alive {
                p.1 = true;
            } else if p.1 && !p.2 {
                return Ok(Some(Lost { peer: p.0, state }));
            }
        }
        Ok(None)
    }
}
