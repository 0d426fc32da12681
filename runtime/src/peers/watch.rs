//! The liveness watch over a process's peers, its lister thread, and what a lost peer is.

use std::time::{Duration, Instant};

use protocol::services::bridge_for;

use crate::stack::Stack;
use crate::StackError;

use super::*;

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
    pub(super) peers: Vec<Peer>,
    pub(super) every: Duration,
    /// The period of `every` (on CLOCK_MONOTONIC) of the last look.
    pub(super) last_check: Option<u64>,
    pub(super) last_list: Option<Instant>,
    pub(super) list_every: Duration,
    pub(super) lister: Option<Lister>,
    /// When a peer's sample first reached this process.
    pub(super) first_heard: Option<Instant>,
}

/// A watch's way to the process's one lister thread, which reads node lists off the
/// loop: a realtime loop process (SCHED_FIFO on the loop's CPU) must not spend a
/// millisecond in `Node::list`, which would hold the plant's tick off that CPU.
pub(super) struct Lister {
    config: iceoryx2::config::Config,
    ask: std::sync::mpsc::Sender<Ask>,
    reply: std::sync::mpsc::Sender<Result<NodeTable, StackError>>,
    pub(super) answers: std::sync::mpsc::Receiver<Result<NodeTable, StackError>>,
    pub(super) pending: bool,
    /// The pending answer was asked for before a [`Watch::rewatch`]: it is dropped.
    pub(super) stale: bool,
    /// When the pending answer was asked for.
    pub(super) asked_at: Option<Instant>,
}

/// One list asked of the lister thread: the domain's config and where the answer goes.
type Ask = (iceoryx2::config::Config, std::sync::mpsc::Sender<Result<NodeTable, StackError>>);

/// The process's lister thread, started by the first watch that lists (None: it could
/// not be started, and the watches list on their own thread).
///
/// One thread for the whole process, however many watches (a process serving a chain has
/// one per joint): every thread started costs its stack and its first allocations, and
/// under `mlockall(MCL_FUTURE)` each of those populates memory while holding the
/// process's address-space lock, which a loop thread mapping a new connection then
/// waits for. For the same lock the thread runs at SCHED_FIFO 1 in a realtime process
/// ([`crate::sched::below_the_loop`]): SCHED_OTHER threads kept it, lock held, off the CPU
/// for tens of milliseconds while a loop thread waited (measured: a chain's gate blocked
/// 66 ms on its first actuation).
fn lister_thread() -> Option<&'static std::sync::mpsc::Sender<Ask>> {
    static THREAD: std::sync::OnceLock<Option<std::sync::mpsc::Sender<Ask>>> = std::sync::OnceLock::new();
    THREAD
        .get_or_init(|| {
            let (ask, asked) = std::sync::mpsc::channel::<Ask>();
            std::thread::Builder::new()
                .name("node-list".into())
                .spawn(move || {
                    crate::sched::below_the_loop();
                    while let Ok((config, reply)) = asked.recv() {
                        // A watch that went away no longer needs its answer.
                        let _ = reply.send(NodeTable::read_config(&config));
                    }
                })
                .ok()?;
            Some(ask)
        })
        .as_ref()
}

impl Lister {
    pub(super) fn start(config: iceoryx2::config::Config) -> Option<Self> {
        let ask = lister_thread()?.clone();
        let (reply, answers) = std::sync::mpsc::channel();
        Some(Self { config, ask, reply, answers, pending: false, stale: false, asked_at: None })
    }

    /// Asks for one list of the watch's domain; false if the thread is gone.
    pub(super) fn ask(&self) -> bool {
        self.ask.send((self.config.clone(), self.reply.clone())).is_ok()
    }
}

#[derive(Debug, Clone)]
pub(super) struct Peer {
    pub(super) name: &'static str,
    pub(super) process: Option<Process>,
    pub(super) ended: bool,
    /// A sample of its own reached this process.
    pub(super) heard: bool,
    /// Not running here: the bridge that carries it is watched instead.
    pub(super) beyond_bridge: bool,
    /// Seen gone without its end marker: how the node list showed it then (read once, on
    /// the caller's thread; later looks report the same loss at no cost).
    pub(super) gone: Option<PeerState>,
}

/// How often a process looks at its peers by default: a lost peer is noticed within this
/// bound plus one wake.
pub const WATCH_EVERY: Duration = Duration::from_millis(20);

/// How often the node list is read while a peer has not been seen yet.
pub const LIST_EVERY: Duration = Duration::from_millis(200);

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
                .map(|&name| Peer { name, process: None, ended: false, heard: false, beyond_bridge: false, gone: None })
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
    pub(super) fn gone_unseen(&self, nodes: &NodeTable, listed_at: Instant) -> Option<Lost> {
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
                p.gone = None;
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
                p.gone = None;
                p.ended = false;
            }
        }
        self.last_list = None;
        // A list asked for before the new process was there must not count it gone.
        if let Some(l) = self.lister.as_mut() {
            l.stale |= l.pending;
        }
    }

    /// Looks at the peers once in each period `every` of CLOCK_MONOTONIC (the first call
    /// in a period looks). Every watch of a process is on the same grid, so the watches of
    /// a process serving a chain's joints look in the same wake and share one look at each
    /// peer process ([`Process::alive_kept`]); timed from each watch's own last look, they
    /// drifted apart into groups a few wakes apart, each group looking again. A peer that leaves
    /// once this process has a termination request of its own (Ctrl-C reaches the whole
    /// process group; the launcher stops them all) left for the same stop: no loss, and the
    /// caller's loop ends on the request at its next wait (SIGINT/SIGTERM end every wait).
    pub fn check(&mut self, stack: &Stack) -> Result<Option<Lost>, StackError> {
        let every_ns = (self.every.as_nanos() as u64).max(1);
        let period = protocol::messages::monotonic_ns() / every_ns;
        if self.last_check == Some(period) {
            return Ok(None);
        }
        self.last_check = Some(period);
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
                    l.pending = l.ask();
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
        for p in &mut self.peers {
            if let (Some(process), false) = (p.process, p.ended) {
                if p.gone.is_none() && !process.alive_kept((every_ns, period)) {
                    if crate::termination_requested() {
                        return Ok(None);
                    }
                    let name = if p.beyond_bridge { bridge_for(p.name) } else { p.name.to_owned() };
                    let state = NodeTable::read(stack)?.state(&name);
                    p.gone = Some(if state == PeerState::Alive { PeerState::Absent } else { state });
                }
                if let Some(state) = p.gone {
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
