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
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use protocol::messages::{BridgeTraffic, ControllerCommand, GateActuation, PlantBus, PlantFault, PlantState, Sample};
use protocol::services::{
    bridge_for, exit_peer_lost, Clock, EVENT_LAST_TICK_DONE, EVENT_NEW_SAMPLE, EXIT_FAILED, EXIT_FINISHED,
    EXIT_INTERRUPTED, EXIT_LINK_LOST, GATE_TICK_DONE, LOOP_READER_BUFFER, NODE_BRIDGE, PLANT_STATE_NOTIFY,
};
use runtime::peers::{process_exists, NodeTable, StartupCheck};
use runtime::{termination_requested, Stack, StackError, Writer};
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

/// Runs the bridge; returns its exit status.
pub fn run(args: &BridgeArgs) -> Result<i32, BridgeError> {
    let arm = args.arm.clone().unwrap_or_else(|| args.domain.clone());
    check_arm(&arm)?;
    if !(args.progress_every_ms.is_finite() && (0.0..=1000.0).contains(&args.progress_every_ms)) {
        return Err(session::ConfigError {
            parameter: "--progress-every-ms".into(),
            rule: "must be in [0, 1000] ms".into(),
        }
        .into());
    }
    if !(args.ready_wait_s.is_finite() && args.ready_wait_s > 0.0 && args.ready_wait_s <= 3600.0) {
        return Err(
            session::ConfigError { parameter: "--ready-wait-s".into(), rule: "must be in (0, 3600] s".into() }.into()
        );
    }
    let begun = Instant::now();
    let side = args.side;
    let config = args.link.config()?;
    let ready_wait = Duration::from_secs_f64(args.ready_wait_s);
    let lease_ms = args.link.lease_ms;

    // The node that owns nothing but says "a bridge is here", and one per process it
    // stands in for: local processes take those to be beyond the link.
    let stack = Stack::join(&args.domain, NODE_BRIDGE, args.clock)?;
    let _stand_ins: Vec<Stack> = side
        .carries()
        .iter()
        .map(|p| Stack::join(&args.domain, &bridge_for(p), args.clock))
        .collect::<Result<_, _>>()?;

    let session = zenoh::open(config).wait().map_err(zerr("opening the session"))?;
    let flags = Arc::new(Flags::default());
    let counters = Arc::new(Counters::default());

    let far = side.far();
    let far_token = format!("arm/{arm}/bridge/{}", far.name());
    let f = flags.clone();
    let _far_watch = session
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
    let _hello = session
        .declare_queryable(format!("arm/{arm}/bridge/{}/hello", side.name()))
        .callback(move |q| {
            let _ = q.reply(q.key_expr().clone(), hello.clone()).wait();
        })
        .wait()
        .map_err(zerr("declaring the hello"))?;

    // Incoming: one callback per key, all into one queue, in the order the link
    // delivers them (so a gate's actuation stays ahead of its tick-done).
    let (tx, rx) = mpsc::channel::<(Channel, Vec<u8>)>();
    let mut subscribers = Vec::new();
    for &c in side.incoming() {
        let tx = tx.clone();
        let sub = session
            .declare_subscriber(wire::key(&arm, c))
            .callback(move |s| {
                let _ = tx.send((c, s.payload().to_bytes().into_owned()));
            })
            .wait()
            .map_err(zerr(format!("subscribing to {}", wire::key(&arm, c))))?;
        subscribers.push(sub);
    }
    // Kept, so a side with nothing incoming waits on an empty queue, not a closed one.
    let _tx = tx;
    let mut publishers = Vec::new();
    for &c in side.outgoing() {
        let p = session
            .declare_publisher(wire::key(&arm, c))
            .express(true)
            .priority(zenoh::qos::Priority::RealTime)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(zerr(format!("declaring {}", wire::key(&arm, c))))?;
        publishers.push((c, p));
    }

    // This host's processes first: what arrives before their readers exist is lost.
    let start = Instant::now();
    let waiting_for = |what: &str| eprintln!("bridge: waiting for {what} (--ready-wait-s {})", args.ready_wait_s);
    let local_needs: Vec<&str> =
        side.local().iter().copied().filter(|p| *p != protocol::services::NODE_PLANT).collect();
    if matches!(side, Side::Controller | Side::Observe) {
        let check = StartupCheck::open(&stack)?;
        let mut said = false;
        loop {
            let missing = check.missing_of(&stack, &local_needs)?;
            if missing.is_empty() {
                break;
            }
            if !said {
                waiting_for(&format!("this host's {}", local_needs.join(", ")));
                said = true;
            }
            if start.elapsed() >= ready_wait {
                return Err(BridgeError::Refused(format!("this host's side is not ready: {}", missing.join("; "))));
            }
            if interrupted(&stack) {
                return Ok(EXIT_INTERRUPTED);
            }
        }
    }
    // The ports. On the plant's (or a publishing loop's) host they open only once the far
    // side is ready: the plant waits for them, so it starts when nothing it sends can be
    // lost. On the other host they open before its token: a token seen means every
    // sample that crosses has a reader here (the gate's first actuation comes within a
    // millisecond of the first state).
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
    let open_ports = move || -> Result<_, BridgeError> {
        let (ready_tx, ready_rx) = mpsc::channel::<Result<(), StackError>>();
        let incoming = {
            let t = threads.clone();
            let ready = ready_tx.clone();
            std::thread::Builder::new()
                .name("from-link".into())
                .spawn(move || t.incoming(rx, ready))
                .map_err(|e| BridgeError::Refused(format!("starting a thread: {e}")))?
        };
        ready_rx.recv().map_err(|_| BridgeError::Refused("the from-link thread ended at start".into()))??;
        let outgoing = {
            let t = threads.clone();
            std::thread::Builder::new()
                .name("to-link".into())
                .spawn(move || t.outgoing(publishers, ready_tx))
                .map_err(|e| BridgeError::Refused(format!("starting a thread: {e}")))?
        };
        ready_rx.recv().map_err(|_| BridgeError::Refused("the to-link thread ended at start".into()))??;
        Ok((incoming, outgoing))
    };
    let opens_first = matches!(side, Side::Controller | Side::Observe);
    let mut open_ports = Some(open_ports);
    let mut ports = None;
    if opens_first {
        ports = open_ports.take().map(|f| f()).transpose()?;
    }
    let _token = session
        .liveliness()
        .declare_token(format!("arm/{arm}/bridge/{}", side.name()))
        .wait()
        .map_err(zerr("declaring the liveliness token"))?;
    if !flags.far_seen.load(Ordering::Acquire) {
        waiting_for(&format!("the far bridge (--side {}, arm {arm})", far.name()));
    }
    while !flags.far_seen.load(Ordering::Acquire) {
        if start.elapsed() >= ready_wait {
            return Err(BridgeError::Refused(format!(
                "no far bridge (--side {}, arm {arm}) within --ready-wait-s {} s: is it running, and are --connect/--listen right?",
                far.name(),
                args.ready_wait_s
            )));
        }
        if interrupted(&stack) {
            return Ok(EXIT_INTERRUPTED);
        }
    }
    let far_hello = ask_hello(&session, &arm, far)?;
    if let Some(why) = Hello::of(side).refuses(&far_hello) {
        return Err(BridgeError::Refused(format!("refusing the far bridge: {why}")));
    }
    eprintln!(
        "bridge: --side {} linked to --side {} (arm {arm}, lease {lease_ms} ms) after {:.0} ms",
        side.name(),
        far.name(),
        start.elapsed().as_secs_f64() * 1e3
    );

    if let Some(f) = open_ports.take() {
        ports = Some(f()?);
    }
    let Some((incoming, outgoing)) = ports else {
        return Err(BridgeError::Refused("the ports were not opened".into()));
    };

    // Watch: the far side, this host's processes, the run's end, signals. The plant's
    // end-of-run marker on arm/plant/state is the run's end, whichever way it crossed:
    // before it, a process here or the far bridge that leaves is a loss; after it, the
    // processes finish and leave, each side in its own time.
    let linked = Instant::now();
    let mut local: Vec<(&str, i32)> = Vec::new();
    let mut locals_gone_at: Option<Instant> = None;
    let code = loop {
        if interrupted(&stack) {
            break EXIT_INTERRUPTED;
        }
        let ended = flags.state_ended.load(Ordering::Acquire);
        if flags.far_lost.load(Ordering::Acquire) && !ended {
            eprintln!(
                "bridge: FAULT: the far bridge (--side {}, arm {arm}) is gone before the end of the run: the link is down \
                 or the far host's bridge died (no liveliness within the {lease_ms} ms lease); stopping, so this host's \
                 processes fail safe",
                far.name()
            );
            break EXIT_LINK_LOST;
        }
        if local.len() < side.local().len() {
            // Processes that start after the bridge is ready (the plant, on its host).
            let nodes = NodeTable::read(&stack)?;
            for p in side.local() {
                if !local.iter().any(|(n, _)| n == p) {
                    if let Some(&pid) = nodes.pids(p).first() {
                        local.push((p, pid));
                    }
                }
            }
            if local.is_empty() && linked.elapsed() >= ready_wait {
                eprintln!(
                    "bridge: no {} started on this host within --ready-wait-s {} s",
                    side.local().join(", "),
                    args.ready_wait_s
                );
                break EXIT_FAILED;
            }
        }
        if let Some((gone, _)) = local.iter().find(|(_, pid)| !process_exists(*pid)) {
            if !ended {
                // A process here that left before the end: the far side must not wait.
                eprintln!("bridge: the {gone} on this host left before the end of the run: stopping the link");
                break exit_peer_lost(gone);
            }
        }
        if ended && !local.is_empty() && local.iter().all(|(_, pid)| !process_exists(*pid)) {
            // Whatever is still to come from the far side has no reader left here.
            let since = *locals_gone_at.get_or_insert_with(Instant::now);
            let done = flags.out_done.load(Ordering::Acquire) && flags.in_done.load(Ordering::Acquire);
            if done || flags.far_lost.load(Ordering::Acquire) || since.elapsed() >= AFTER_END {
                if !flags.in_done.load(Ordering::Acquire)
                    && side.incoming().iter().any(|c| c.has_end() || *c == Channel::TickDone)
                {
                    eprintln!(
                        "bridge: the far side (--side {}) had not ended its streams {} ms after the end here: \
                         the run here ended on its own fault, or the link is down",
                        far.name(),
                        since.elapsed().as_millis()
                    );
                }
                break EXIT_FINISHED;
            }
        }
        if outgoing.is_finished() || incoming.is_finished() {
            eprintln!(
                "bridge: its {} thread stopped before the end",
                if outgoing.is_finished() { "to-link" } else { "from-link" }
            );
            break EXIT_FAILED;
        }
    };
    flags.stop.store(true, Ordering::Release);
    let results = [outgoing.join(), incoming.join()];
    let mut code = code;
    for r in results {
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
    eprintln!("bridge: {}; {}", traffic_line(&counters.snapshot(lease_ms)), cpu_line(begun.elapsed()));
    let _ = session.close().wait();
    Ok(code)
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

/// A subscriber that hands on every sample as it is (the bridge does not renumber).
struct RawIn<T: Sample> {
    sub: Subscriber<ipc::Service, T, ()>,
    _svc: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
}

impl<T: Sample> RawIn<T> {
    fn open(stack: &Stack) -> Result<Self, StackError> {
        let svc = stack.pubsub::<T>()?;
        let sub = svc
            .subscriber_builder()
            .buffer_size(LOOP_READER_BUFFER)
            .create()
            .map_err(StackError::on(format!("subscribing to {}", T::SERVICE)))?;
        Ok(Self { sub, _svc: svc })
    }

    fn next(&self) -> Result<Option<T>, StackError> {
        Ok(self.sub.receive().map_err(StackError::on_with(|| format!("receiving {}", T::SERVICE)))?.map(|s| *s))
    }
}

/// A publisher that writes samples as they came (seq and timestamps kept) and notifies.
struct RawOut<T: Sample> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    _svc: iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    _notify: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
}

impl<T: Sample> RawOut<T> {
    fn open(stack: &Stack) -> Result<Self, StackError> {
        let svc = stack.pubsub::<T>()?;
        let notify = stack.event(T::NOTIFY)?;
        let publisher = svc
            .publisher_builder()
            .create()
            .map_err(StackError::on(format!("creating the {} publisher", T::SERVICE)))?;
        let notifier = notify
            .notifier_builder()
            .default_event_id(EVENT_NEW_SAMPLE)
            .create()
            .map_err(StackError::on(format!("creating the {} notifier", T::NOTIFY)))?;
        Ok(Self { publisher, notifier, _svc: svc, _notify: notify })
    }

    fn send(&self, sample: T) -> Result<(), StackError> {
        let slot =
            self.publisher.loan_uninit().map_err(StackError::on_with(|| format!("loaning a {} sample", T::SERVICE)))?;
        slot.write_payload(sample).send().map_err(StackError::on_with(|| format!("sending {}", T::SERVICE)))?;
        self.notifier.notify().map_err(StackError::on_with(|| format!("notifying {}", T::NOTIFY)))?;
        Ok(())
    }
}

/// The local readers of the outgoing channels.
#[derive(Default)]
struct Readers {
    state: Option<RawIn<PlantState>>,
    fault: Option<RawIn<PlantFault>>,
    bus: Option<RawIn<PlantBus>>,
    command: Option<RawIn<ControllerCommand>>,
    actuation: Option<RawIn<GateActuation>>,
}

/// The local writers of the incoming channels.
#[derive(Default)]
struct Writers {
    state: Option<RawOut<PlantState>>,
    fault: Option<RawOut<PlantFault>>,
    bus: Option<RawOut<PlantBus>>,
    command: Option<RawOut<ControllerCommand>>,
    actuation: Option<RawOut<GateActuation>>,
    tick_done: Option<Notifier<ipc::Service>>,
}

impl Threads {
    /// Local → link. Wakes on the one notification that comes every tick on this side
    /// (the plant's state; on the controller's host the gate's tick-done), then hands on
    /// everything queued, the gate's actuation before its tick-done.
    fn outgoing(
        self,
        publishers: Vec<(Channel, zenoh::pubsub::Publisher<'static>)>,
        ready: mpsc::Sender<Result<(), StackError>>,
    ) -> Result<(), StackError> {
        let setup = || -> Result<_, StackError> {
            let stack = Stack::join(&self.domain, NODE_BRIDGE, self.clock)?;
            let mut r = Readers::default();
            // The state reader last: the plant starts once it exists, and every other
            // reader must be there by then.
            let mut order: Vec<Channel> = self.side.outgoing().to_vec();
            order.sort_by_key(|c| *c == Channel::State);
            for c in order {
                match c {
                    Channel::State => r.state = Some(RawIn::open(&stack)?),
                    Channel::Fault => r.fault = Some(RawIn::open(&stack)?),
                    Channel::Bus => r.bus = Some(RawIn::open(&stack)?),
                    Channel::Command => r.command = Some(RawIn::open(&stack)?),
                    Channel::Actuation => r.actuation = Some(RawIn::open(&stack)?),
                    Channel::TickDone => {}
                }
            }
            let wake = if self.side.outgoing().contains(&Channel::TickDone) {
                stack.listener(GATE_TICK_DONE)?
            } else {
                stack.listener(PLANT_STATE_NOTIFY)?
            };
            Ok((stack, r, wake))
        };
        let (_stack, r, wake) = match setup() {
            Ok(v) => {
                let _ = ready.send(Ok(()));
                v
            }
            Err(e) => {
                let _ = ready.send(Err(e));
                return Ok(());
            }
        };
        let put = |c: Channel, bytes: &[u8]| -> Result<(), StackError> {
            let p = publishers.iter().find(|(pc, _)| *pc == c).map(|(_, p)| p);
            if let Some(p) = p {
                p.put(bytes.to_vec()).wait().map_err(|e| StackError {
                    what: format!("putting {} on the link", c.suffix()),
                    detail: e.to_string(),
                })?;
            }
            Ok(())
        };
        let mut ended = [false; 6];
        let needs_end: Vec<Channel> =
            self.side.outgoing().iter().copied().filter(|c| c.has_end() || *c == Channel::TickDone).collect();
        let mut ticks: Vec<u64> = Vec::new();
        let mut last_progress: Option<Instant> = None;
        loop {
            ticks.clear();
            let stop = self.flags.stop.load(Ordering::Acquire);
            wake.timed_wait(|e| ticks.push(e.id.as_value() as u64), Duration::from_millis(10))
                .or_else(|e| match e {
                    iceoryx2::port::listener::ListenerWaitError::InterruptSignal => Ok(0),
                    other => Err(other),
                })
                .map_err(StackError::on("waiting for the local side"))?;
            macro_rules! hand_on {
                ($reader:expr, $c:expr) => {
                    if let Some(reader) = &$reader {
                        while let Some(s) = reader.next()? {
                            put($c, wire::to_bytes(&s))?;
                            if s.is_end() {
                                ended[$c.index()] = true;
                                if $c == Channel::State {
                                    self.flags.state_ended.store(true, Ordering::Release);
                                }
                            } else {
                                self.counters.sent($c, std::mem::size_of_val(&s));
                            }
                        }
                    }
                };
            }
            hand_on!(r.fault, Channel::Fault);
            hand_on!(r.bus, Channel::Bus);
            hand_on!(r.state, Channel::State);
            hand_on!(r.command, Channel::Command);
            hand_on!(r.actuation, Channel::Actuation);
            if self.side.outgoing().contains(&Channel::TickDone) {
                let last = EVENT_LAST_TICK_DONE.as_value() as u64;
                for &id in &ticks {
                    // Realtime: progress, not one event per tick, is what the plant reads.
                    if id != last && last_progress.is_some_and(|t: Instant| t.elapsed() < self.progress_every) {
                        continue;
                    }
                    last_progress = Some(Instant::now());
                    put(Channel::TickDone, &id.to_le_bytes())?;
                    self.counters.sent(Channel::TickDone, 8);
                    if id == EVENT_LAST_TICK_DONE.as_value() as u64 {
                        ended[Channel::TickDone.index()] = true;
                    }
                }
            }
            if needs_end.iter().all(|c| ended[c.index()]) {
                self.flags.out_done.store(true, Ordering::Release);
            }
            if stop {
                return Ok(());
            }
        }
    }

    /// Link → local: each message written into its local service as it came.
    fn incoming(
        self,
        rx: mpsc::Receiver<(Channel, Vec<u8>)>,
        ready: mpsc::Sender<Result<(), StackError>>,
    ) -> Result<(), StackError> {
        let setup = || -> Result<_, StackError> {
            let stack = Stack::join(&self.domain, NODE_BRIDGE, self.clock)?;
            let mut w = Writers::default();
            for &c in self.side.incoming() {
                match c {
                    Channel::State => w.state = Some(RawOut::open(&stack)?),
                    Channel::Fault => w.fault = Some(RawOut::open(&stack)?),
                    Channel::Bus => w.bus = Some(RawOut::open(&stack)?),
                    Channel::Command => w.command = Some(RawOut::open(&stack)?),
                    Channel::Actuation => w.actuation = Some(RawOut::open(&stack)?),
                    Channel::TickDone => w.tick_done = Some(stack.notifier(GATE_TICK_DONE)?),
                }
            }
            // A monitor here reads what crossed the link.
            let traffic = if self.side.local().contains(&protocol::services::NODE_MONITOR) {
                Some(stack.writer::<BridgeTraffic>()?)
            } else {
                None
            };
            Ok((stack, w, traffic))
        };
        let (_stack, w, mut traffic) = match setup() {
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
        let mut ended = [false; 6];
        if needs_end.is_empty() {
            self.flags.in_done.store(true, Ordering::Release);
        }
        let mut last_report = Instant::now();
        let report = |traffic: &mut Option<Writer<BridgeTraffic>>| -> Result<(), StackError> {
            if let Some(t) = traffic {
                t.send(self.counters.snapshot(self.lease_ms))?;
            }
            Ok(())
        };
        loop {
            if self.flags.stop.load(Ordering::Acquire) {
                return Ok(());
            }
            let (c, bytes) = match rx.recv_timeout(Duration::from_millis(20)) {
                Ok(m) => m,
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if last_report.elapsed() >= TRAFFIC_EVERY {
                        report(&mut traffic)?;
                        last_report = Instant::now();
                    }
                    continue;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(()),
            };
            macro_rules! write_on {
                ($writer:expr, $t:ty) => {{
                    match (wire::from_bytes::<$t>(&bytes), &$writer) {
                        (Some(s), Some(writer)) => {
                            if s.is_end() {
                                // The monitor's last word on the link comes before the end.
                                report(&mut traffic)?;
                                ended[c.index()] = true;
                            } else {
                                self.counters.received(c, bytes.len());
                            }
                            writer.send(s)?;
                            if s.is_end() && c == Channel::State {
                                self.flags.state_ended.store(true, Ordering::Release);
                            }
                        }
                        _ => {
                            self.counters.refused.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }};
            }
            match c {
                Channel::State => write_on!(w.state, PlantState),
                Channel::Fault => write_on!(w.fault, PlantFault),
                Channel::Bus => write_on!(w.bus, PlantBus),
                Channel::Command => write_on!(w.command, ControllerCommand),
                Channel::Actuation => write_on!(w.actuation, GateActuation),
                Channel::TickDone => match (<[u8; 8]>::try_from(bytes.as_slice()), &w.tick_done) {
                    (Ok(b), Some(n)) => {
                        let id = u64::from_le_bytes(b);
                        self.counters.received(c, 8);
                        if id == EVENT_LAST_TICK_DONE.as_value() as u64 {
                            ended[c.index()] = true;
                        }
                        n.notify_with_custom_event_id(iceoryx2::port::event_id::EventId::new(id as usize))
                            .map_err(StackError::on_with(|| format!("notifying {GATE_TICK_DONE}")))?;
                    }
                    _ => {
                        self.counters.refused.fetch_add(1, Ordering::Relaxed);
                    }
                },
            }
            if needs_end.iter().all(|c| ended[c.index()]) {
                self.flags.in_done.store(true, Ordering::Release);
            }
        }
    }
}
