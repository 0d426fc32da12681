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
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as pubsub_factory};
use protocol::messages::{ControllerCommand, GateActuation, PlantFault, PlantState};
use protocol::services::{
    bridge_for, CONTROLLER_COMMAND, CONTROLLER_COMMAND_NOTIFY, GATE_ACTUATION, GATE_TICK_DONE, NODE_BRIDGE,
    NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, PLANT_FAULT, PLANT_STATE, PLANT_STATE_NOTIFY,
};
use protocol::topology::{required_of, Port, PortKind, BRIDGE_FOR_PLANT};

use crate::stack::Stack;
use crate::StackError;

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
#[derive(Debug, Default, Clone)]
pub struct NodeTable {
    alive: HashMap<String, Vec<u128>>,
    pids: HashMap<String, Vec<i32>>,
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
                        let name = details.name().as_str().to_owned();
                        table.pids.entry(name.clone()).or_default().push(details.process_id().value());
                        table.alive.entry(name).or_default().push(node_key(view.id()));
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
        .map_err(StackError::on("listing the nodes of the domain"))?;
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

    /// Process ids of the alive nodes named `name`.
    pub fn pids(&self, name: &str) -> &[i32] {
        self.pids.get(name).map_or(&[], Vec::as_slice)
    }

    fn owns(&self, name: &str, node: u128) -> bool {
        self.alive.get(name).is_some_and(|ids| ids.contains(&node))
    }
}

/// The plant's start-up check: what it still waits for before tick 0, in words, one
/// entry per process; empty when the controller, the gate and the monitor are running
/// and each has opened every port it uses, so no sample of the run can be lost to
/// start-up order.
pub struct StartupCheck {
    state: pubsub_factory::PortFactory<ipc::Service, PlantState, ()>,
    command: pubsub_factory::PortFactory<ipc::Service, ControllerCommand, ()>,
    actuation: pubsub_factory::PortFactory<ipc::Service, GateActuation, ()>,
    state_notify: event_factory::PortFactory<ipc::Service>,
    command_notify: event_factory::PortFactory<ipc::Service>,
    tick_done: event_factory::PortFactory<ipc::Service>,
    fault: pubsub_factory::PortFactory<ipc::Service, PlantFault, ()>,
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
    fn owners(&self, kind: PortKind, service: &str) -> Option<Vec<u128>> {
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
    fn is_open(&self, nodes: &NodeTable, port: &Port) -> bool {
        self.owners(port.kind, port.service).is_some_and(|ids| ids.iter().any(|&id| nodes.owns(port.process, id)))
    }
}

fn missing_peers(nodes: &NodeTable, services: &StartupCheck, processes: &[&str], for_plant: bool) -> Vec<String> {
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

/// A peer that left the stack without its end-of-run marker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lost {
    pub peer: &'static str,
    pub state: PeerState,
    /// The peer runs on another host; what was lost is the bridge that carried it.
    pub beyond_bridge: bool,
}

impl Lost {
    /// A peer of this host lost.
    pub fn here(peer: &'static str, state: PeerState) -> Self {
        Self { peer, state, beyond_bridge: false }
    }
}

impl std::fmt::Display for Lost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.beyond_bridge {
            let how = if self.state == PeerState::Dead { "died" } else { "left" };
            return write!(
                f,
                "the {} is beyond a bridge, and the bridge {how} before the end-of-run marker (the link or the far side is gone; the bridge's message says which)",
                self.peer
            );
        }
        match self.state {
            PeerState::Dead => write!(f, "the {} died without its end-of-run marker", self.peer),
            _ => write!(f, "the {} left the stack without its end-of-run marker", self.peer),
        }
    }
}

/// Watches named peers: a peer is lost when it was seen alive and is now dead or gone,
/// and its end marker has not arrived ([`Watch::ended`]).
///
/// Listing the domain's nodes costs about 1 ms here (iceoryx2 reads a few files per
/// node), far too much for a 1 kHz loop. So the watch lists the nodes only until it has
/// seen each peer (at most every [`LIST_EVERY`]), keeps the peer's process id, and from
/// then on checks the process itself (`kill(pid, 0)`, about a microsecond) at most every
/// `every`. Only after a loss does it list again, to tell a death from a clean exit.
pub struct Watch {
    peers: Vec<Peer>,
    every: Duration,
    last_check: Option<Instant>,
    last_list: Option<Instant>,
    list_every: Duration,
    lister: Option<Lister>,
    /// When a peer's sample first reached this process.
    first_heard: Option<Instant>,
}

/// Lists the domain's nodes on a thread of its own, at SCHED_OTHER: a realtime loop
/// process (SCHED_FIFO on the loop's CPU) must not spend a millisecond in `Node::list`,
/// which would hold the plant's tick off that CPU.
struct Lister {
    ask: std::sync::mpsc::Sender<()>,
    answers: std::sync::mpsc::Receiver<Result<NodeTable, StackError>>,
    pending: bool,
    /// The pending answer was asked for before a [`Watch::rewatch`]: it is dropped.
    stale: bool,
    /// When the pending answer was asked for.
    asked_at: Option<Instant>,
}

impl Lister {
    fn start(config: iceoryx2::config::Config) -> Option<Self> {
        let (ask, asked) = std::sync::mpsc::channel::<()>();
        let (answer, answers) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name("node-list".into())
            .spawn(move || {
                // SAFETY: sched_setscheduler on the calling thread with a valid parameter.
                unsafe {
                    let param = libc::sched_param { sched_priority: 0 };
                    libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
                }
                while asked.recv().is_ok() {
                    if answer.send(NodeTable::read_config(&config)).is_err() {
                        return;
                    }
                }
            })
            .ok()?;
        Some(Self { ask, answers, pending: false, stale: false, asked_at: None })
    }
}

#[derive(Debug, Clone)]
struct Peer {
    name: &'static str,
    process: Option<Process>,
    ended: bool,
    /// A sample of its own reached this process.
    heard: bool,
    /// Not running here: the bridge that carries it is watched instead.
    beyond_bridge: bool,
}

/// How often a process looks at its peers by default: a lost peer is noticed within this
/// bound plus one wake.
pub const WATCH_EVERY: Duration = Duration::from_millis(20);
/// How often the node list is read while a peer has not been seen yet.
pub const LIST_EVERY: Duration = Duration::from_millis(200);

/// One process as the kernel knows it: its pid and its start time (clock ticks after
/// boot, `/proc/<pid>/stat` field 22), taken when the process was first seen. A pid is a
/// number the kernel gives again once its process is gone; the start time tells the
/// peer from a newer process under the same number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Process {
    pub pid: i32,
    /// None where `/proc` could not be read when it was seen (the pid alone then).
    start: Option<u64>,
}

impl Process {
    /// Process `pid` as it is now.
    pub fn of(pid: i32) -> Self {
        Self { pid, start: proc_stat(pid).map(|s| s.start) }
    }

    /// Whether it is alive: the pid exists, is not a zombie (a zombie has died and waits
    /// only for its parent to reap it, late or never; `kill(pid, 0)` still answers for
    /// it), and is still this process, not a newer one given the same pid.
    pub fn alive(&self) -> bool {
        // SAFETY: kill(2) with signal 0 only checks that the process exists.
        let rc = unsafe { libc::kill(self.pid, 0) };
        if rc != 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH) {
            return false;
        }
        match proc_stat(self.pid) {
            Some(now) => !matches!(now.state, 'Z' | 'X') && self.start.is_none_or(|s| s == now.start),
            // /proc unreadable (another mount namespace): the pid's existence alone.
            None => true,
        }
    }

    /// Whether it is stopped (SIGSTOP, a debugger): state `T` or `t`. A stopped process's
    /// node stays `Alive`; only its progress tells.
    pub fn stopped(&self) -> bool {
        proc_stat(self.pid)
            .is_some_and(|now| matches!(now.state, 'T' | 't') && self.start.is_none_or(|s| s == now.start))
    }
}

/// Whether process `pid` is alive now (see [`Process::alive`]); for a pid learned at
/// this moment. A pid kept for later is a [`Process`], which a reused pid cannot fool.
pub fn process_exists(pid: i32) -> bool {
    Process::of(pid).alive()
}

/// What `/proc/<pid>/stat` says of a process (proc(5)): the one reader of that file in
/// the workspace (the peer watch, `arm top`'s registry, the benches' CPU figures).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProcStat {
    /// Its state (field 3): R, S, D, T (stopped), t (traced), Z (zombie), X (dead), …
    pub state: char,
    /// Its parent's pid (field 4).
    pub parent: i32,
    /// CPU time in user and kernel mode (fields 14 and 15), clock ticks.
    pub cpu_ticks: u64,
    /// When it started after boot (field 22), clock ticks: with the pid, a process no
    /// later one given the same pid can be mistaken for.
    pub start: u64,
}

impl ProcStat {
    /// The CPU time, s.
    pub fn cpu_s(&self) -> f64 {
        // SAFETY: sysconf(3) reads a constant.
        self.cpu_ticks as f64 / unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64
    }
}

/// `/proc/<pid>/stat` of process `pid`, if it can be read.
pub fn proc_stat(pid: i32) -> Option<ProcStat> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The fields follow the command name, which is in parentheses and may hold spaces:
    // the state (field 3) first, the parent (field 4) next, utime and stime 11 and 12
    // after the state, the start time (field 22) 19 after it.
    let fields: Vec<&str> = stat[stat.rfind(')')? + 1..].split_whitespace().collect();
    let number = |i: usize| fields.get(i)?.parse::<u64>().ok();
    Some(ProcStat {
        state: fields.first()?.chars().next()?,
        parent: fields.get(1)?.parse().ok()?,
        cpu_ticks: number(11)? + number(12)?,
        start: number(19)?,
    })
}

impl Watch {
    /// The process id of `peer`, once seen.
    pub fn pid(&self, peer: &str) -> Option<i32> {
        self.process(peer).map(|p| p.pid)
    }

    /// The process of `peer`, once seen.
    pub fn process(&self, peer: &str) -> Option<Process> {
        self.peers.iter().find(|p| p.name == peer).and_then(|p| p.process)
    }

    pub fn new(peers: &[&'static str], every: Duration) -> Self {
        Self {
            peers: peers
                .iter()
                .map(|&name| Peer { name, process: None, ended: false, heard: false, beyond_bridge: false })
                .collect(),
            every,
            last_check: None,
            last_list: None,
            list_every: LIST_EVERY,
            lister: None,
            first_heard: None,
        }
    }

    /// Reads the node list every `every` (instead of [`LIST_EVERY`]) while a peer has
    /// not been seen: for a process off the loop that must learn its peers quickly.
    pub fn listing_every(mut self, every: Duration) -> Self {
        self.list_every = every;
        self
    }

    /// A sample of `peer`'s own (data or end marker) reached this process: the run has
    /// begun, so every peer was there (tick 0 goes out only when all are), and one that
    /// is not in the node list any more has left, even if the watch never saw its process.
    pub fn heard(&mut self, peer: &str) {
        self.first_heard.get_or_insert_with(Instant::now);
        for p in &mut self.peers {
            if p.name == peer {
                p.heard = true;
            }
        }
    }

    /// Whether the watch knows every peer's process (or has its end marker).
    pub fn all_seen(&self) -> bool {
        self.peers.iter().all(|p| p.process.is_some() || p.ended)
    }

    /// The peers whose process the watch does not know yet.
    pub fn unseen(&self) -> Vec<&'static str> {
        self.peers.iter().filter(|p| p.process.is_none() && !p.ended).map(|p| p.name).collect()
    }

    /// A peer never seen here, not ended, and gone from `nodes` (itself and any bridge
    /// that would carry it), once the run has begun: `nodes` was read after a sample was
    /// heard (`listed_at`), so a peer missing from it is not one that had yet to start.
    fn gone_unseen(&self, nodes: &NodeTable, listed_at: Instant) -> Option<Lost> {
        if self.first_heard.is_none_or(|h| h > listed_at) {
            return None;
        }
        self.peers
            .iter()
            .filter(|p| p.process.is_none() && !p.ended)
            .find(|p| nodes.state(p.name) != PeerState::Alive && nodes.state(&bridge_for(p.name)) != PeerState::Alive)
            .map(|p| Lost::here(p.name, nodes.state(p.name)))
    }

    /// The peer's run is over (its end marker arrived): its leaving is no loss.
    pub fn ended(&mut self, peer: &str) {
        for p in &mut self.peers {
            if p.name == peer {
                p.ended = true;
            }
        }
    }

    /// Stops watching `peer` (it is lost and may be restarted): no loss is reported for it
    /// until [`Watch::rewatch`].
    pub fn forget(&mut self, peer: &str) {
        for p in &mut self.peers {
            if p.name == peer {
                p.process = None;
                p.ended = true;
            }
        }
    }

    /// Watches `peer` again (a restarted process): its new process is learned from the
    /// node list, which costs about 1 ms, at most every [`LIST_EVERY`] until seen.
    pub fn rewatch(&mut self, peer: &str) {
        for p in &mut self.peers {
            if p.name == peer {
                p.process = None;
                p.ended = false;
            }
        }
        self.last_list = None;
        // A list asked for before the new process was there must not count it gone.
        if let Some(l) = self.lister.as_mut() {
            l.stale |= l.pending;
        }
    }

    /// Looks at the peers if `every` has passed since the last look. A peer that leaves
    /// once this process has a termination request of its own (Ctrl-C reaches the whole
    /// process group; the launcher stops them all) left for the same stop: no loss, and the
    /// caller's loop ends on the request at its next wait (SIGINT/SIGTERM end every wait).
    pub fn check(&mut self, stack: &Stack) -> Result<Option<Lost>, StackError> {
        if self.last_check.is_some_and(|t| t.elapsed() < self.every) {
            return Ok(None);
        }
        self.last_check = Some(Instant::now());
        let unseen = self.peers.iter().any(|p| p.process.is_none() && !p.ended);
        // The list is read off the loop (see [`Lister`]); its answer is taken at a later look.
        let answer = self.lister.as_mut().and_then(|l| {
            let table = l.answers.try_recv().ok()?;
            l.pending = false;
            let asked_at = l.asked_at.take()?;
            // Dropped if stale; asked again below.
            (!std::mem::take(&mut l.stale)).then_some((table, asked_at))
        });
        if let Some((table, asked_at)) = answer {
            let table = table?;
            self.learn(&table);
            if let Some(lost) = self.gone_unseen(&table, asked_at) {
                if crate::termination_requested() {
                    return Ok(None);
                }
                return Ok(Some(lost));
            }
        }
        if unseen && self.last_list.is_none_or(|t| t.elapsed() >= self.list_every) {
            self.last_list = Some(Instant::now());
            if self.lister.is_none() {
                self.lister = Lister::start(stack.config.clone());
            }
            match self.lister.as_mut() {
                Some(l) if !l.pending => {
                    l.asked_at = Some(Instant::now());
                    l.pending = l.ask.send(()).is_ok();
                }
                Some(_) => {}
                // No thread: list here.
                None => {
                    let listed_at = Instant::now();
                    let table = NodeTable::read(stack)?;
                    self.learn(&table);
                    if let Some(lost) = self.gone_unseen(&table, listed_at) {
                        return Ok((!crate::termination_requested()).then_some(lost));
                    }
                }
            }
        }
        for p in &self.peers {
            if let (Some(process), false) = (p.process, p.ended) {
                if !process.alive() {
                    if crate::termination_requested() {
                        return Ok(None);
                    }
                    let name = if p.beyond_bridge { bridge_for(p.name) } else { p.name.to_owned() };
                    let state = NodeTable::read(stack)?.state(&name);
                    let state = if state == PeerState::Alive { PeerState::Absent } else { state };
                    return Ok(Some(Lost { peer: p.name, state, beyond_bridge: p.beyond_bridge }));
                }
            }
        }
        Ok(None)
    }

    /// Takes the process ids of the peers that `nodes` shows alive; a peer that is not
    /// here while a bridge carries it ([`bridge_for`]) is beyond the bridge: the bridge's
    /// process is watched.
    pub fn learn(&mut self, nodes: &NodeTable) {
        for p in &mut self.peers {
            if p.process.is_none() {
                p.process = nodes.pids(p.name).first().copied().map(Process::of);
                p.beyond_bridge = false;
                if p.process.is_none() && nodes.state(p.name) == PeerState::Absent {
                    p.process = nodes.pids(&bridge_for(p.name)).first().copied().map(Process::of);
                    p.beyond_bridge = p.process.is_some();
                }
            }
        }
    }

    /// Whether `peer` was found beyond a bridge (not running here).
    pub fn beyond_bridge(&self, peer: &str) -> bool {
        self.peers.iter().any(|p| p.name == peer && p.beyond_bridge)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A child that has exited but is not reaped yet is a zombie: gone to the watch,
    /// though `kill(pid, 0)` still answers for it.
    #[test]
    fn a_zombie_is_not_alive() {
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id() as i32;
        // Wait for the exit without reaping it (WNOWAIT leaves the zombie in place).
        // SAFETY: waitid on our own child with a zeroed siginfo to fill.
        let rc = unsafe {
            let mut info: libc::siginfo_t = std::mem::zeroed();
            libc::waitid(libc::P_PID, pid as libc::id_t, &mut info, libc::WEXITED | libc::WNOWAIT)
        };
        assert_eq!(rc, 0);
        assert_eq!(proc_stat(pid).map(|s| s.state), Some('Z'));
        assert!(!process_exists(pid), "a zombie counted as alive");
        child.wait().unwrap();
        assert!(!process_exists(pid));
        assert!(process_exists(std::process::id() as i32));
    }

    /// A pid the kernel has given to a newer process is not the peer: the start time
    /// kept when the peer was seen no longer matches. (The kernel cannot be made to hand
    /// out a given pid, so the newer process is this one, seen with another start.)
    #[test]
    fn a_reused_pid_is_not_the_peer() {
        let me = Process::of(std::process::id() as i32);
        let start = me.start.expect("/proc/self/stat has a start time");
        assert!(me.alive() && !me.stopped());
        let earlier = Process { start: Some(start.saturating_sub(1)), ..me };
        assert!(!earlier.alive(), "a process that started at another time took the pid over");
        // A stopped child is stopped under its own start, not under a stale one.
        let mut child = std::process::Command::new("sleep").arg("30").spawn().unwrap();
        let c = Process::of(child.id() as i32);
        // SAFETY: signals to our own child.
        unsafe { libc::kill(c.pid, libc::SIGSTOP) };
        let until = std::time::Instant::now() + Duration::from_secs(10);
        while !c.stopped() && std::time::Instant::now() < until {
            std::thread::yield_now();
        }
        assert!(c.stopped() && c.alive(), "a stopped child is stopped and alive");
        assert!(!Process { start: c.start.map(|s| s + 1), ..c }.stopped());
        child.kill().unwrap();
        child.wait().unwrap();
        assert!(!c.alive(), "a reaped child is gone");
    }

    /// The table's ports are the ones the check looks at: a controller that has opened
    /// nothing is missing exactly its three, and opening one takes it off the list.
    #[test]
    fn the_wait_reads_the_topology_table() {
        use protocol::topology::PORTS;
        let domain = format!("rtpeers{}", std::process::id());
        let plant = Stack::join(&domain, protocol::services::NODE_PLANT, protocol::Clock::Stepped).unwrap();
        let check = StartupCheck::open(&plant).unwrap();
        for p in PORTS.iter().filter(|p| p.before_tick0).chain(BRIDGE_FOR_PLANT.iter()) {
            assert!(check.owners(p.kind, p.service).is_some(), "the wait does not look at the {}", p.describe());
        }
        let controller = Stack::join(&domain, NODE_CONTROLLER, protocol::Clock::Stepped).unwrap();
        let missing = check.missing_of(&plant, &[NODE_CONTROLLER]).unwrap();
        assert_eq!(
            missing,
            ["controller: running, but has not opened its reader of arm/plant/state, listener on \
              arm/plant/state/notify, writer of arm/controller/command yet"]
        );
        let _reader = controller.reader::<PlantState>(1).unwrap();
        let missing = check.missing_of(&plant, &[NODE_CONTROLLER]).unwrap();
        assert!(missing[0].contains("its listener on arm/plant/state/notify, writer of"), "{missing:?}");
        drop((_reader, controller, check, plant));
        // The domain's management segment outlives its nodes (the launcher removes it).
        let prefix = protocol::services::domain_prefix(&domain);
        for e in std::fs::read_dir("/dev/shm").into_iter().flatten().flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }

    fn table(alive: &[(&str, i32)]) -> NodeTable {
        let mut t = NodeTable::default();
        for (i, &(name, pid)) in alive.iter().enumerate() {
            t.alive.entry(name.to_owned()).or_default().push(i as u128);
            t.pids.entry(name.to_owned()).or_default().push(pid);
        }
        t
    }

    const PEERS: [&str; 3] = [NODE_CONTROLLER, NODE_GATE, "plant"];

    #[test]
    fn a_peer_never_seen_is_lost_only_once_the_run_has_begun() {
        let mut w = Watch::new(&PEERS, WATCH_EVERY);
        let before = Instant::now();
        // Nothing heard: an absent peer may not have started yet.
        assert_eq!(w.gone_unseen(&table(&[]), before), None);
        w.heard(NODE_GATE);
        // A list read before the first sample cannot tell "gone" from "not yet".
        assert_eq!(w.gone_unseen(&table(&[]), before), None);
        let after = Instant::now();
        w.learn(&table(&[(NODE_GATE, 11)]));
        let lost = w.gone_unseen(&table(&[(NODE_GATE, 11)]), after).expect("the controller left");
        assert_eq!((lost.peer, lost.state), (NODE_CONTROLLER, PeerState::Absent));
    }

    #[test]
    fn an_ended_or_carried_peer_is_not_lost_unseen() {
        let mut w = Watch::new(&PEERS, WATCH_EVERY);
        w.heard("plant");
        w.ended(NODE_CONTROLLER);
        w.ended("plant");
        let now = Instant::now();
        // The gate is beyond a bridge that is still here.
        let carried = table(&[(&bridge_for(NODE_GATE), 12)]);
        assert_eq!(w.gone_unseen(&carried, now), None);
        assert_eq!(w.gone_unseen(&table(&[]), now).map(|l| l.peer), Some(NODE_GATE));
    }

    #[test]
    fn every_peer_learned_is_all_seen() {
        let mut w = Watch::new(&PEERS, WATCH_EVERY);
        assert!(!w.all_seen());
        w.learn(&table(&[(NODE_CONTROLLER, 1), (NODE_GATE, 2)]));
        assert_eq!(w.unseen(), vec!["plant"]);
        w.learn(&table(&[("plant", 3)]));
        assert!(w.all_seen() && w.unseen().is_empty());
    }
}
