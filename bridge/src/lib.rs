//! The bridge: one local iceoryx2 domain joined to a Zenoh session, so the plant and the
//! controller can run on different hosts and the trigger's saving is network traffic not
//! sent. iceoryx2 is local only (its own Zenoh tunnel is not released for 0.10), so the
//! bridge carries the stack's samples itself, byte for byte ([`wire`]).
//!
//! A bridge runs on each host, one `--side` each: `plant` with `controller`
//! (the split loop), `publish` with `observe` (a remote monitor). Each reads the local
//! services its side produces and puts every sample on its Zenoh key, and writes what
//! arrives from the far side into the local services, notifying their readers, so the
//! local processes see the far ones as if they ran here ([`protocol::services::bridge_for`]).
//!
//! Liveness across the link: each bridge declares a Zenoh liveliness token once its side
//! is ready, and watches the far one's. A far bridge that dies takes its token with it
//! (its TCP connection closes at once); a link that goes silent is closed after the lease
//! (`--lease-ms`, 500 ms by default, keep-alives every quarter of it). Either way the
//! bridge exits [`EXIT_LINK_LOST`], and the local processes, which watch it for the
//! processes it stands in for, see their peer lost and fail safe. On the plant's host
//! the plant is faster than that: in realtime it misses the gate's tick-done within
//! `safety.stall_s` (20 ms) and takes the safe action by itself.

pub mod session;
pub mod wire;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use protocol::live::{ReferenceNotice, TrajectoryPost};
use protocol::messages::{BridgeTraffic, ControllerCommand, GateActuation, PlantBus, PlantFault, PlantState, Sample};
use protocol::services::{
    bridge_for, exit_peer_lost, Clock, EVENT_LAST_TICK_DONE, EXIT_FAILED, EXIT_FINISHED, EXIT_INTERRUPTED,
    EXIT_LINK_LOST, GATE_TICK_DONE, LOOP_READER_BUFFER, NODE_BRIDGE, PLANT_STATE_NOTIFY,
};
use runtime::peers::{NodeTable, Process, StartupCheck};
use runtime::{termination_requested, Reader, Stack, StackError, Writer};
use zenoh::Wait;

pub use wire::{Channel, Counters, Hello, Side};

/// The bridge's options (the binary adds nothing to them).
#[derive(Debug, Clone, clap::Args)]
pub struct BridgeArgs {
    /// iceoryx2 domain of this host's part of the stack
    #[arg(long)]
    pub domain: String,
    /// The stack's clock (both hosts must use the same)
    #[arg(long, value_parser = runtime::cli::one_of::<Clock>(&Clock::NAMES), default_value_t = Clock::Realtime)]
    pub clock: Clock,
    /// Which part of the stack runs on this host (docs/across-machines.md)
    #[arg(long, value_enum)]
    pub side: Side,
    /// The arm's name in the Zenoh keys (arm/<ARM>/plant/state, …): the same on both
    /// hosts, one per arm when several share a network (default: the domain)
    #[arg(long)]
    pub arm: Option<String>,
    /// How long to wait for this host's processes and for the far bridge, s
    #[arg(long, value_name = "S", default_value_t = 30.0)]
    pub ready_wait_s: f64,
    /// Realtime clock, controller's side: hand the gate's tick-done (the plant's sign of
    /// the loop's progress, not control traffic) on at most once per this many ms, and
    /// the last one at once. Keep it well under safety.stall_s (20 ms); 0 hands on every
    /// one. The stepped clock hands on every one: the plant waits for each
    #[arg(long, value_name = "MS", default_value_t = 5.0)]
    pub progress_every_ms: f64,
    #[command(flatten)]
    pub link: session::LinkArgs,
}

#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("{0}")]
    Config(#[from] session::ConfigError),
    #[error("{0}")]
    Stack(#[from] StackError),
    #[error("zenoh: {what}: {detail}")]
    Zenoh { what: String, detail: String },
    #[error("{0}")]
    Refused(String),
}

fn zerr<E: std::fmt::Display>(what: impl Into<String>) -> impl FnOnce(E) -> BridgeError {
    let what = what.into();
    move |e| BridgeError::Zenoh { what, detail: e.to_string() }
}

/// How often the bridge looks at the far side, its local processes and signals.
const LOOK_EVERY: Duration = Duration::from_millis(10);
/// How often a bridge with a local monitor publishes its traffic counts.
const TRAFFIC_EVERY: Duration = Duration::from_secs(1);
/// After the run's end and this host's processes have left, how long the bridge still
/// hands on what comes (the far side's last end markers) before it leaves.
const AFTER_END: Duration = Duration::from_millis(500);

/// Checks the arm name: it becomes one chunk of every key.
pub fn check_arm(arm: &str) -> Result<(), session::ConfigError> {
    let ok =
        !arm.is_empty() && arm.len() <= 64 && arm.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(session::ConfigError {
            parameter: format!("--arm {arm:?}"),
            rule: "an arm name is 1 to 64 characters of A-Z, a-z, 0-9, '_' or '-' (one Zenoh key chunk)".into(),
        })
    }
}

/// What the far side and the threads tell the main loop.
#[derive(Default)]
struct Flags {
    far_seen: AtomicBool,
    far_lost: AtomicBool,
    stop: AtomicBool,
    out_done: AtomicBool,
    in_done: AtomicBool,
    /// The plant's end-of-run marker has crossed, either way.
    state_ended: AtomicBool,
}

/// The Zenoh side of the bridge: the session, the far side's watch and hello, and the
/// keys of both directions.
struct LinkEnds {
    session: zenoh::Session,
    _far_watch: zenoh::pubsub::Subscriber<()>,
    _hello: zenoh::query::Queryable<()>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    /// Incoming: one callback per key, all into one queue, in the order the link
    /// delivers them (so a gate's actuation stays ahead of its tick-done).
    rx: mpsc::Receiver<(Channel, Vec<u8>)>,
    /// Kept, so a side with nothing incoming waits on an empty queue, not a closed one.
    _tx: mpsc::Sender<(Channel, Vec<u8>)>,
    publishers: Vec<(Channel, zenoh::pubsub::Publisher<'static>)>,
}

/// The two forwarding threads, once started: from the link, to the link.
type Ports = (std::thread::JoinHandle<Result<(), StackError>>, std::thread::JoinHandle<Result<(), StackError>>);

/// Runs the bridge; returns its exit status.
pub fn run(args: &BridgeArgs) -> Result<i32, BridgeError> {
    let arm = args.arm.clone().unwrap_or_else(|| args.domain.clone());
    check_args(args, &arm)?;
    let begun = Instant::now();
    let (side, lease_ms) = (args.side, args.link.lease_ms);
    // The node that owns nothing but says "a bridge is here", and one per process it
    // stands in for: local processes take those to be beyond the link.
    let stack = Stack::join(&args.domain, NODE_BRIDGE, args.clock)?;
    let _stand_ins: Vec<Stack> = side
        .carries()
        .iter()
        .map(|p| Stack::join(&args.domain, &bridge_for(p), args.clock))
        .collect::<Result<_, _>>()?;
    let flags = Arc::new(Flags::default());
    let counters = Arc::new(Counters::default());
    let link = open_link(args, &arm, &flags)?;
    // This host's processes first: what arrives before their readers exist is lost.
    let start = Instant::now();
    if let Some(code) = wait_local(&stack, args, start)? {
        return Ok(code);
    }
    let progress_every = match args.clock {
        Clock::Realtime => Duration::from_secs_f64(args.progress_every_ms / 1e3),
        Clock::Stepped => Duration::ZERO,
    };
    let threads = Threads {
        domain: args.domain.clone(),
        clock: args.clock,
        side,
        flags: flags.clone(),
        counters: counters.clone(),
        lease_ms,
        progress_every,
    };
    let LinkEnds { session, _far_watch, _hello, _subscribers, rx, _tx, publishers } = link;
    let mut open_ports = Some(move || threads.start(rx, publishers));
    // The ports. On the plant's (or a publishing loop's) host they open only once the far
    // side is ready: the plant waits for them, so it starts when nothing it sends can be
    // lost. On the other host they open before its token: a token seen means every
    // sample that crosses has a reader here (the gate's first actuation comes within a
    // millisecond of the first state).
    let mut ports = None;
    if matches!(side, Side::Controller | Side::Observe) {
        ports = open_ports.take().map(|f| f()).transpose()?;
    }
    let _token = session
        .liveliness()
        .declare_token(format!("arm/{arm}/bridge/{}", side.name()))
        .wait()
        .map_err(zerr("declaring the liveliness token"))?;
    if let Some(code) = wait_far(&stack, &session, args, &arm, &flags, start)? {
        return Ok(code);
    }
    if let Some(f) = open_ports.take() {
        ports = Some(f()?);
    }
    let Some(ports) = ports else { return Err(BridgeError::Refused("the ports were not opened".into())) };
    let code = Watch { stack: &stack, args, arm: &arm, flags: &flags, ports: &ports }.until_done()?;
    flags.stop.store(true, Ordering::Release);
    let code = join(code, ports);
    eprintln!("bridge: {}; {}", traffic_line(&counters.snapshot(lease_ms)), cpu_line(begun.elapsed()));
    let _ = session.close().wait();
    Ok(code)
}

fn check_args(args: &BridgeArgs, arm: &str) -> Result<(), BridgeError> {
    check_arm(arm)?;
    if !(args.progress_every_ms.is_finite() && (0.0..=1000.0).contains(&args.progress_every_ms)) {
        let rule = "must be in [0, 1000] ms".into();
        return Err(session::ConfigError { parameter: "--progress-every-ms".into(), rule }.into());
    }
    if !(args.ready_wait_s.is_finite() && args.ready_wait_s > 0.0 && args.ready_wait_s <= 3600.0) {
        let rule = "must be in (0, 3600] s".into();
        return Err(session::ConfigError { parameter: "--ready-wait-s".into(), rule }.into());
    }
    Ok(())
}

/// Opens the session, watches the far bridge's token, answers its hello, and declares the
/// keys of both directions.
fn open_link(args: &BridgeArgs, arm: &str, flags: &Arc<Flags>) -> Result<LinkEnds, BridgeError> {
    let side = args.side;
    let session = zenoh::open(args.link.config()?).wait().map_err(zerr("opening the session"))?;
    let far_token = format!("arm/{arm}/bridge/{}", side.far().name());
    let f = flags.clone();
    let far_watch = session
        .liveliness()
        .declare_subscriber(&far_token)
        .history(true)
        .callback(move |s| match s.kind() {
            zenoh::sample::SampleKind::Put => f.far_seen.store(true, Ordering::Release),
            zenoh::sample::SampleKind::Delete => f.far_lost.store(true, Ordering::Release),
        })
        .wait()
        .map_err(zerr(format!("watching {far_token}")))?;
    let hello = serde_json::to_vec(&Hello::of(side)).unwrap_or_default();
    let hello = session
        .declare_queryable(format!("arm/{arm}/bridge/{}/hello", side.name()))
        .callback(move |q| {
            let _ = q.reply(q.key_expr().clone(), hello.clone()).wait();
        })
        .wait()
        .map_err(zerr("declaring the hello"))?;
    let (tx, rx) = mpsc::channel::<(Channel, Vec<u8>)>();
    let mut subscribers = Vec::new();
    for &c in side.incoming() {
        let tx = tx.clone();
        let sub = session
            .declare_subscriber(wire::key(arm, c))
            .callback(move |s| {
                let _ = tx.send((c, s.payload().to_bytes().into_owned()));
            })
            .wait()
            .map_err(zerr(format!("subscribing to {}", wire::key(arm, c))))?;
        subscribers.push(sub);
    }
    let mut publishers = Vec::new();
    for &c in side.outgoing() {
        let p = session
            .declare_publisher(wire::key(arm, c))
            .express(true)
            .priority(zenoh::qos::Priority::RealTime)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(zerr(format!("declaring {}", wire::key(arm, c))))?;
        publishers.push((c, p));
    }
    Ok(LinkEnds { session, _far_watch: far_watch, _hello: hello, _subscribers: subscribers, rx, _tx: tx, publishers })
}

fn waiting_for(args: &BridgeArgs, what: &str) {
    eprintln!("bridge: waiting for {what} (--ready-wait-s {})", args.ready_wait_s);
}

/// On the controller's (or an observer's) host: waits until this host's processes have
/// opened their ports. `Some(exit status)` when interrupted.
fn wait_local(stack: &Stack, args: &BridgeArgs, start: Instant) -> Result<Option<i32>, BridgeError> {
    if !matches!(args.side, Side::Controller | Side::Observe) {
        return Ok(None);
    }
    let needs: Vec<&str> = args.side.local().iter().copied().filter(|p| *p != protocol::services::NODE_PLANT).collect();
    let check = StartupCheck::open(stack)?;
    let mut said = false;
    loop {
        let missing = check.missing_of(stack, &needs)?;
        if missing.is_empty() {
            return Ok(None);
        }
        if !std::mem::replace(&mut said, true) {
            waiting_for(args, &format!("this host's {}", needs.join(", ")));
        }
        if start.elapsed().as_secs_f64() >= args.ready_wait_s {
            return Err(BridgeError::Refused(format!("this host's side is not ready: {}", missing.join("; "))));
        }
        if interrupted(stack) {
            return Ok(Some(EXIT_INTERRUPTED));
        }
    }
}

/// Waits for the far bridge's token and checks its hello. `Some(exit status)` when
/// interrupted.
fn wait_far(
    stack: &Stack,
    session: &zenoh::Session,
    args: &BridgeArgs,
    arm: &str,
    flags: &Flags,
    start: Instant,
) -> Result<Option<i32>, BridgeError> {
    let far = args.side.far();
    if !flags.far_seen.load(Ordering::Acquire) {
        waiting_for(args, &format!("the far bridge (--side {}, arm {arm})", far.name()));
    }
    while !flags.far_seen.load(Ordering::Acquire) {
        if start.elapsed().as_secs_f64() >= args.ready_wait_s {
            return Err(BridgeError::Refused(format!(
                "no far bridge (--side {}, arm {arm}) within --ready-wait-s {} s: is it running, and are --connect/--listen right?",
                far.name(),
                args.ready_wait_s
            )));
        }
        if interrupted(stack) {
            return Ok(Some(EXIT_INTERRUPTED));
        }
    }
    let far_hello = ask_hello(session, arm, far)?;
    if let Some(why) = Hello::of(args.side).refuses(&far_hello) {
        return Err(BridgeError::Refused(format!("refusing the far bridge: {why}")));
    }
    eprintln!(
        "bridge: --side {} linked to --side {} (arm {arm}, lease {} ms) after {:.0} ms",
        args.side.name(),
        far.name(),
        args.link.lease_ms,
        start.elapsed().as_secs_f64() * 1e3
    );
    Ok(None)
}

/// Joins the forwarding threads: an error of either makes a finished run a failed one.
fn join(mut code: i32, (incoming, outgoing): Ports) -> i32 {
    for r in [outgoing.join(), incoming.join()] {
        match r {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                eprintln!("bridge: {e}");
                if code == EXIT_FINISHED {
                    code = EXIT_FAILED;
                }
            }
            Err(_) => code = EXIT_FAILED,
        }
    }
    code
}

/// Watches the far side, this host's processes, the run's end and signals. The plant's
/// end-of-run marker on arm/plant/state is the run's end, whichever way it crossed:
/// before it, a process here or the far bridge that leaves is a loss; after it, the
/// processes finish and leave, each side in its own time.
struct Watch<'a> {
    stack: &'a Stack,
    args: &'a BridgeArgs,
    arm: &'a str,
    flags: &'a Flags,
    ports: &'a Ports,
}

impl Watch<'_> {
    /// The bridge's exit status, once the run is over here.
    fn until_done(&self) -> Result<i32, BridgeError> {
        let linked = Instant::now();
        let mut local: Vec<(&str, Process)> = Vec::new();
        let mut locals_gone_at: Option<Instant> = None;
        loop {
            if interrupted(self.stack) {
                return Ok(EXIT_INTERRUPTED);
            }
            let ended = self.flags.state_ended.load(Ordering::Acquire);
            if self.flags.far_lost.load(Ordering::Acquire) && !ended {
                eprintln!(
                    "bridge: FAULT: the far bridge (--side {}, arm {}) is gone before the end of the run: the link is \
                     down or the far host's bridge died (no liveliness within the {} ms lease); stopping, so this \
                     host's processes fail safe",
                    self.args.side.far().name(),
                    self.arm,
                    self.args.link.lease_ms
                );
                return Ok(EXIT_LINK_LOST);
            }
            if let Some(code) = self.learn_local(&mut local, linked)? {
                return Ok(code);
            }
            if let Some((gone, _)) = local.iter().find(|(_, process)| !process.alive()) {
                if !ended {
                    // A process here that left before the end: the far side must not wait.
                    eprintln!("bridge: the {gone} on this host left before the end of the run: stopping the link");
                    return Ok(exit_peer_lost(gone));
                }
            }
            if ended && !local.is_empty() && local.iter().all(|(_, process)| !process.alive()) {
                let since = *locals_gone_at.get_or_insert_with(Instant::now);
                if self.after_end(since) {
                    return Ok(EXIT_FINISHED);
                }
            }
            let (incoming, outgoing) = self.ports;
            if outgoing.is_finished() || incoming.is_finished() {
                let which = if outgoing.is_finished() { "to-link" } else { "from-link" };
                eprintln!("bridge: its {which} thread stopped before the end");
                return Ok(EXIT_FAILED);
            }
        }
    }

    /// Learns the processes that start after the bridge is ready (the plant, on its host).
    fn learn_local<'s>(&self, local: &mut Vec<(&'s str, Process)>, linked: Instant) -> Result<Option<i32>, BridgeError>
    where
        's: 'static,
    {
        let side = self.args.side;
        if local.len() >= side.local().len() {
            return Ok(None);
        }
        let nodes = NodeTable::read(self.stack)?;
        for p in side.local() {
            if !local.iter().any(|(n, _)| n == p) {
                if let Some(&pid) = nodes.pids(p).first() {
                    local.push((p, Process::of(pid)));
                }
            }
        }
        if local.is_empty() && linked.elapsed().as_secs_f64() >= self.args.ready_wait_s {
            eprintln!(
                "bridge: no {} started on this host within --ready-wait-s {} s",
                side.local().join(", "),
                self.args.ready_wait_s
            );
            return Ok(Some(EXIT_FAILED));
        }
        Ok(None)
    }

    /// After the end, with this host's processes gone: whether to leave now. Whatever is
    /// still to come from the far side has no reader left here.
    fn after_end(&self, since: Instant) -> bool {
        let f = self.flags;
        let done = f.out_done.load(Ordering::Acquire) && f.in_done.load(Ordering::Acquire);
        if !(done || f.far_lost.load(Ordering::Acquire) || since.elapsed() >= AFTER_END) {
            return false;
        }
        if !f.in_done.load(Ordering::Acquire)
            && self.args.side.incoming().iter().any(|c| c.has_end() || *c == Channel::TickDone)
        {
            eprintln!(
                "bridge: the far side (--side {}) had not ended its streams {} ms after the end here: the run here \
                 ended on its own fault, or the link is down",
                self.args.side.far().name(),
                since.elapsed().as_millis()
            );
        }
        true
    }
}

fn interrupted(stack: &Stack) -> bool {
    termination_requested() || stack.node.wait(LOOK_EVERY).is_err()
}

/// The far bridge's hello, asked once both tokens are up.
fn ask_hello(session: &zenoh::Session, arm: &str, far: Side) -> Result<Hello, BridgeError> {
    let key = format!("arm/{arm}/bridge/{}/hello", far.name());
    let replies = session.get(&key).timeout(Duration::from_secs(5)).wait().map_err(zerr(format!("asking {key}")))?;
    while let Ok(reply) = replies.recv() {
        if let Ok(sample) = reply.result() {
            let bytes = sample.payload().to_bytes();
            return serde_json::from_slice(&bytes)
                .map_err(|e| BridgeError::Refused(format!("refusing the far bridge: its hello is not ours ({e})")));
        }
    }
    Err(BridgeError::Refused(format!("the far bridge did not answer {key} within 5 s")))
}

/// The process's CPU time (all threads, Zenoh's included) against the time it ran.
fn cpu_line(ran: Duration) -> String {
    // SAFETY: getrusage fills the zeroed struct it is given.
    let usage = unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_SELF, &mut u);
        u
    };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    let cpu = secs(usage.ru_utime) + secs(usage.ru_stime);
    format!(
        "cpu {:.1} % of one core ({cpu:.2} s in {:.1} s)",
        100.0 * cpu / ran.as_secs_f64().max(1e-3),
        ran.as_secs_f64()
    )
}

/// One line of what crossed the link, for stderr.
pub fn traffic_line(t: &BridgeTraffic) -> String {
    let mut parts = Vec::new();
    for c in Channel::ALL {
        let i = c.index();
        if t.sent_messages[i] > 0 || t.received_messages[i] > 0 {
            parts.push(format!(
                "{} out {} ({} B) in {} ({} B)",
                c.suffix(),
                t.sent_messages[i],
                t.sent_bytes[i],
                t.received_messages[i],
                t.received_bytes[i]
            ));
        }
    }
    if parts.is_empty() {
        parts.push("nothing".into());
    }
    format!("link traffic: {}; refused {}", parts.join(", "), t.refused)
}

#[derive(Clone)]
struct Threads {
    domain: String,
    clock: Clock,
    side: Side,
    flags: Arc<Flags>,
    counters: Arc<Counters>,
    lease_ms: u64,
    /// The least time between two tick-done events handed on (realtime); zero: every one.
    progress_every: Duration,
}

/// The local readers of the outgoing channels.
#[derive(Default)]
struct Readers {
    state: Option<Reader<PlantState>>,
    fault: Option<Reader<PlantFault>>,
    bus: Option<Reader<PlantBus>>,
    command: Option<Reader<ControllerCommand>>,
    actuation: Option<Reader<GateActuation>>,
    post: Option<Reader<TrajectoryPost>>,
    notice: Option<Reader<ReferenceNotice>>,
}

/// The local writers of the incoming channels.
#[derive(Default)]
struct Writers {
    state: Option<Writer<PlantState>>,
    fault: Option<Writer<PlantFault>>,
    bus: Option<Writer<PlantBus>>,
    command: Option<Writer<ControllerCommand>>,
    actuation: Option<Writer<GateActuation>>,
    tick_done: Option<Notifier<ipc::Service>>,
    post: Option<Writer<TrajectoryPost>>,
    notice: Option<Writer<ReferenceNotice>>,
}

impl Threads {
    /// Starts the from-link thread, then the to-link one, each once its ports are open.
    fn start(
        self,
        rx: mpsc::Receiver<(Channel, Vec<u8>)>,
        publishers: Vec<(Channel, zenoh::pubsub::Publisher<'static>)>,
    ) -> Result<Ports, BridgeError> {
        let (ready_tx, ready_rx) = mpsc::channel::<Result<(), StackError>>();
        let spawn = |name: &str, f: Box<dyn FnOnce() -> Result<(), StackError> + Send>| {
            std::thread::Builder::new()
                .name(name.into())
                .spawn(f)
                .map_err(|e| BridgeError::Refused(format!("starting a thread: {e}")))
        };
        let (t, ready) = (self.clone(), ready_tx.clone());
        let incoming = spawn("from-link", Box::new(move || t.incoming(rx, ready)))?;
        ready_rx.recv().map_err(|_| BridgeError::Refused("the from-link thread ended at start".into()))??;
        let outgoing = spawn("to-link", Box::new(move || self.outgoing(publishers, ready_tx)))?;
        ready_rx.recv().map_err(|_| BridgeError::Refused("the to-link thread ended at start".into()))??;
        Ok((incoming, outgoing))
    }

    /// Local → link. Wakes on the one notification that comes every tick on this side
    /// (the plant's state; on the controller's host the gate's tick-done), then hands on
    /// everything queued, the gate's actuation before its tick-done.
    fn outgoing(
        self,
        publishers: Vec<(Channel, zenoh::pubsub::Publisher<'static>)>,
        ready: mpsc::Sender<Result<(), StackError>>,
    ) -> Result<(), StackError> {
        let opened = self.open_readers();
        let (_stack, mut r, wake) = match opened {
            Ok(v) => {
                let _ = ready.send(Ok(()));
                v
            }
            Err(e) => {
                let _ = ready.send(Err(e));
                return Ok(());
            }
        };
        let mut out = Outgoing { publishers, ended: [false; 8], last_progress: None };
        let needs_end: Vec<Channel> =
            self.side.outgoing().iter().copied().filter(|c| c.has_end() || *c == Channel::TickDone).collect();
        let mut ticks: Vec<u64> = Vec::new();
        loop {
            ticks.clear();
            let stop = self.flags.stop.load(Ordering::Acquire);
            wake.timed_wait(|e| ticks.push(e.id.as_value() as u64), Duration::from_millis(10))
                .or_else(|e| match e {
                    iceoryx2::port::listener::ListenerWaitError::InterruptSignal => Ok(0),
                    other => Err(other),
                })
                .map_err(StackError::on("waiting for the local side"))?;
            self.hand_on(&mut out, r.fault.as_mut(), Channel::Fault)?;
            self.hand_on(&mut out, r.bus.as_mut(), Channel::Bus)?;
            self.hand_on(&mut out, r.state.as_mut(), Channel::State)?;
            self.hand_on(&mut out, r.command.as_mut(), Channel::Command)?;
            self.hand_on(&mut out, r.actuation.as_mut(), Channel::Actuation)?;
            self.hand_on(&mut out, r.post.as_mut(), Channel::Post)?;
            self.hand_on(&mut out, r.notice.as_mut(), Channel::Notice)?;
            if self.side.outgoing().contains(&Channel::TickDone) {
                self.hand_on_ticks(&mut out, &ticks)?;
            }
            if needs_end.iter().all(|c| out.ended[c.index()]) {
                self.flags.out_done.store(true, Ordering::Release);
            }
            if stop {
                return Ok(());
            }
        }
    }

    /// The readers of this side's outgoing channels, and what the to-link thread wakes on.
    fn open_readers(&self) -> Result<(Stack, Readers, iceoryx2::port::listener::Listener<ipc::Service>), StackError> {
        let stack = Stack::join(&self.domain, NODE_BRIDGE, self.clock)?;
        let mut r = Readers::default();
        // The state reader last: the plant starts once it exists, and every other reader
        // must be there by then.
        let mut order: Vec<Channel> = self.side.outgoing().to_vec();
        order.sort_by_key(|c| *c == Channel::State);
        for c in order {
            match c {
                Channel::State => r.state = Some(stack.reader::<PlantState>(LOOP_READER_BUFFER)?),
                Channel::Fault => r.fault = Some(stack.reader::<PlantFault>(LOOP_READER_BUFFER)?),
                Channel::Bus => r.bus = Some(stack.reader::<PlantBus>(LOOP_READER_BUFFER)?),
                Channel::Command => r.command = Some(stack.reader::<ControllerCommand>(LOOP_READER_BUFFER)?),
                Channel::Actuation => r.actuation = Some(stack.reader::<GateActuation>(LOOP_READER_BUFFER)?),
                Channel::TickDone => {}
                Channel::Post => r.post = Some(stack.reader::<TrajectoryPost>(LOOP_READER_BUFFER)?),
                Channel::Notice => r.notice = Some(stack.reader::<ReferenceNotice>(LOOP_READER_BUFFER)?),
            }
        }
        let wake = if self.side.outgoing().contains(&Channel::TickDone) {
            stack.listener(GATE_TICK_DONE)?
        } else {
            stack.listener(PLANT_STATE_NOTIFY)?
        };
        Ok((stack, r, wake))
    }

    /// Everything queued on one reader, onto the link as it came.
    fn hand_on<T: Sample>(
        &self,
        out: &mut Outgoing,
        reader: Option<&mut Reader<T>>,
        c: Channel,
    ) -> Result<(), StackError> {
        let Some(reader) = reader else { return Ok(()) };
        while let Some(s) = reader.take_as_is()? {
            // Counted before it goes: the far side may answer (its end marker, and with it
            // the traffic report of the other thread) before this thread runs again.
            if !s.is_end() {
                self.counters.sent(c, std::mem::size_of_val(&s));
            }
            out.put(c, wire::to_bytes(&s))?;
            if s.is_end() {
                out.ended[c.index()] = true;
                if c == Channel::State {
                    self.flags.state_ended.store(true, Ordering::Release);
                }
            }
        }
        Ok(())
    }

    /// The gate's tick-done events of this wake: realtime, progress rather than one event
    /// per tick is what the plant reads, so at most one per `progress_every`, and the
    /// last at once.
    fn hand_on_ticks(&self, out: &mut Outgoing, ticks: &[u64]) -> Result<(), StackError> {
        let last = EVENT_LAST_TICK_DONE.as_value() as u64;
        for &id in ticks {
            let now = Instant::now();
            if !progress_due(id, out.last_progress, now, self.progress_every) {
                continue;
            }
            out.last_progress = Some(now);
            // Counted before it goes (as in `hand_on`): the plant's end marker answers the
            // last one, and the report taken on its arrival must hold it.
            self.counters.sent(Channel::TickDone, 8);
            out.put(Channel::TickDone, &id.to_le_bytes())?;
            if id == last {
                out.ended[Channel::TickDone.index()] = true;
            }
        }
        Ok(())
    }

    /// Link → local: each message written into its local service as it came.
    fn incoming(
        self,
        rx: mpsc::Receiver<(Channel, Vec<u8>)>,
        ready: mpsc::Sender<Result<(), StackError>>,
    ) -> Result<(), StackError> {
        let opened = self.open_writers();
        let (_stack, w, mut traffic) = match opened {
            Ok(v) => {
                let _ = ready.send(Ok(()));
                v
            }
            Err(e) => {
                let _ = ready.send(Err(e));
                return Ok(());
            }
        };
        let needs_end: Vec<Channel> =
            self.side.incoming().iter().copied().filter(|c| c.has_end() || *c == Channel::TickDone).collect();
        let mut ended = [false; 8];
        if needs_end.is_empty() {
            self.flags.in_done.store(true, Ordering::Release);
        }
        let mut last_report = Instant::now();
        loop {
            if self.flags.stop.load(Ordering::Acquire) {
                return Ok(());
            }
            let (c, bytes) = match rx.recv_timeout(Duration::from_millis(20)) {
                Ok(m) => m,
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if last_report.elapsed() >= TRAFFIC_EVERY {
                        self.report(&mut traffic)?;
                        last_report = Instant::now();
                    }
                    continue;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(()),
            };
            let took = match c {
                Channel::State => self.write_on(w.state.as_ref(), c, &bytes, &mut traffic)?,
                Channel::Fault => self.write_on(w.fault.as_ref(), c, &bytes, &mut traffic)?,
                Channel::Bus => self.write_on(w.bus.as_ref(), c, &bytes, &mut traffic)?,
                Channel::Command => self.write_on(w.command.as_ref(), c, &bytes, &mut traffic)?,
                Channel::Actuation => self.write_on(w.actuation.as_ref(), c, &bytes, &mut traffic)?,
                Channel::TickDone => self.notify_tick_done(w.tick_done.as_ref(), &bytes)?,
                Channel::Post => self.write_on(w.post.as_ref(), c, &bytes, &mut traffic)?,
                Channel::Notice => self.write_on(w.notice.as_ref(), c, &bytes, &mut traffic)?,
            };
            match took {
                Took::Refused => {
                    self.counters.refused.fetch_add(1, Ordering::Relaxed);
                }
                Took::End => ended[c.index()] = true,
                Took::Data => {}
            }
            if needs_end.iter().all(|c| ended[c.index()]) {
                self.flags.in_done.store(true, Ordering::Release);
            }
        }
    }

    /// The writers of this side's incoming channels, and the traffic writer when a
    /// monitor here reads what crossed the link.
    fn open_writers(&self) -> Result<(Stack, Writers, Option<Writer<BridgeTraffic>>), StackError> {
        let stack = Stack::join(&self.domain, NODE_BRIDGE, self.clock)?;
        let mut w = Writers::default();
        for &c in self.side.incoming() {
            match c {
                Channel::State => w.state = Some(stack.writer::<PlantState>()?),
                Channel::Fault => w.fault = Some(stack.writer::<PlantFault>()?),
                Channel::Bus => w.bus = Some(stack.writer::<PlantBus>()?),
                Channel::Command => w.command = Some(stack.writer::<ControllerCommand>()?),
                Channel::Actuation => w.actuation = Some(stack.writer::<GateActuation>()?),
                Channel::TickDone => w.tick_done = Some(stack.notifier(GATE_TICK_DONE)?),
                Channel::Post => w.post = Some(stack.writer::<TrajectoryPost>()?),
                Channel::Notice => w.notice = Some(stack.writer::<ReferenceNotice>()?),
            }
        }
        let traffic = if self.side.local().contains(&protocol::services::NODE_MONITOR) {
            Some(stack.writer::<BridgeTraffic>()?)
        } else {
            None
        };
        Ok((stack, w, traffic))
    }

    fn report(&self, traffic: &mut Option<Writer<BridgeTraffic>>) -> Result<(), StackError> {
        if let Some(t) = traffic {
            t.send(self.counters.snapshot(self.lease_ms))?;
        }
        Ok(())
    }

    /// One sample from the link into its local service, as it came.
    fn write_on<T: Sample>(
        &self,
        writer: Option<&Writer<T>>,
        c: Channel,
        bytes: &[u8],
        traffic: &mut Option<Writer<BridgeTraffic>>,
    ) -> Result<Took, StackError> {
        let (Some(s), Some(writer)) = (wire::from_bytes::<T>(bytes), writer) else { return Ok(Took::Refused) };
        if s.is_end() {
            // The monitor's last word on the link comes before the end.
            self.report(traffic)?;
        } else {
            self.counters.received(c, bytes.len());
        }
        writer.forward(s)?;
        if s.is_end() && c == Channel::State {
            self.flags.state_ended.store(true, Ordering::Release);
        }
        Ok(if s.is_end() { Took::End } else { Took::Data })
    }

    /// A tick-done event from the link, notified here with its id.
    fn notify_tick_done(&self, n: Option<&Notifier<ipc::Service>>, bytes: &[u8]) -> Result<Took, StackError> {
        let (Ok(b), Some(n)) = (<[u8; 8]>::try_from(bytes), n) else { return Ok(Took::Refused) };
        let id = u64::from_le_bytes(b);
        self.counters.received(Channel::TickDone, 8);
        n.notify_with_custom_event_id(iceoryx2::port::event_id::EventId::new(id as usize))
            .map_err(StackError::on_with(|| format!("notifying {GATE_TICK_DONE}")))?;
        Ok(if id == EVENT_LAST_TICK_DONE.as_value() as u64 { Took::End } else { Took::Data })
    }
}

/// Whether the gate's tick-done `id` goes on the link at `now`: the last tick's always;
/// another only when none went for `every` (since `last_sent`).
fn progress_due(id: u64, last_sent: Option<Instant>, now: Instant, every: Duration) -> bool {
    id == EVENT_LAST_TICK_DONE.as_value() as u64 || last_sent.is_none_or(|t| now.saturating_duration_since(t) >= every)
}

/// What the to-link thread keeps between wakes.
struct Outgoing {
    publishers: Vec<(Channel, zenoh::pubsub::Publisher<'static>)>,
    ended: [bool; 8],
    last_progress: Option<Instant>,
}

impl Outgoing {
    fn put(&self, c: Channel, bytes: &[u8]) -> Result<(), StackError> {
        if let Some((_, p)) = self.publishers.iter().find(|(pc, _)| *pc == c) {
            p.put(bytes.to_vec()).wait().map_err(|e| StackError {
                what: format!("putting {} on the link", c.suffix()),
                detail: e.to_string(),
            })?;
        }
        Ok(())
    }
}

/// What became of one message from the link.
enum Took {
    Data,
    End,
    /// Not a sample of its channel, or a channel this side does not write.
    Refused,
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::services::EVENT_TICK_DONE;

    #[test]
    fn tick_done_goes_on_at_most_once_per_interval_and_the_last_at_once() {
        let (tick, last) = (EVENT_TICK_DONE.as_value() as u64, EVENT_LAST_TICK_DONE.as_value() as u64);
        let t0 = Instant::now();
        let every = Duration::from_millis(5);
        assert!(progress_due(tick, None, t0, every), "the first one");
        assert!(!progress_due(tick, Some(t0), t0 + Duration::from_millis(4), every));
        assert!(progress_due(tick, Some(t0), t0 + every, every), "at the interval exactly");
        assert!(progress_due(last, Some(t0), t0, every), "the last tick's at once");
        assert!(progress_due(tick, Some(t0), t0, Duration::ZERO), "every one when the interval is 0");
    }
}
