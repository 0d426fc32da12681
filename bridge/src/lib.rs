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

//!
//! - [`handshake`]: the session, the waits for this host's processes and the far bridge;
//! - [`liveness`]: the watch over a run that decides the exit;
//! - [`carry`]: the two threads that carry samples each way;
//! - [`report`]: the CPU and traffic lines;
//! - [`session`], [`wire`]: the Zenoh settings, the bytes on the link.

pub mod carry;
pub mod handshake;
pub mod liveness;
pub mod report;
pub mod session;
pub mod wire;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use protocol::services::{bridge_for, Clock, EXIT_FAILED, EXIT_FINISHED, NODE_BRIDGE};
use runtime::{Stack, StackError};
use zenoh::Wait;

pub use wire::{Channel, Counters, Hello, Side};

pub use report::traffic_line;

use carry::Threads;
use handshake::{open_link, wait_far, wait_local};
use liveness::RunWatch;
use report::cpu_line;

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
    /// At the end, write what crossed the link (the last traffic counts, per channel of
    /// `arm/<ARM>/…`) to this file as JSON, beside the line on stderr for people
    #[arg(long, value_name = "FILE")]
    pub counts_json: Option<std::path::PathBuf>,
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

pub(crate) fn zerr<E: std::fmt::Display>(what: impl Into<String>) -> impl FnOnce(E) -> BridgeError {
    let what = what.into();
    move |e| BridgeError::Zenoh { what, detail: e.to_string() }
}

/// How often the bridge looks at the far side, its local processes and signals.
pub(crate) const LOOK_EVERY: Duration = Duration::from_millis(10);

/// How often a bridge with a local monitor publishes its traffic counts.
pub(crate) const TRAFFIC_EVERY: Duration = Duration::from_secs(1);

/// After the run's end and this host's processes have left, how long the bridge still
/// hands on what comes (the far side's last end markers) before it leaves.
pub(crate) const AFTER_END: Duration = Duration::from_millis(500);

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
pub(crate) struct Flags {
    pub(crate) far_seen: AtomicBool,
    pub(crate) far_lost: AtomicBool,
    pub(crate) stop: AtomicBool,
    pub(crate) out_done: AtomicBool,
    pub(crate) in_done: AtomicBool,
    /// The plant's end-of-run marker has crossed, either way.
    pub(crate) state_ended: AtomicBool,
}

/// The Zenoh side of the bridge: the session, the far side's watch and hello, and the
/// keys of both directions.
pub(crate) struct LinkEnds {
    pub(crate) session: zenoh::Session,
    pub(crate) _far_watch: zenoh::pubsub::Subscriber<()>,
    pub(crate) _hello: zenoh::query::Queryable<()>,
    pub(crate) _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    /// Incoming: one callback per key, all into one queue, in the order the link
    /// delivers them (so a gate's actuation stays ahead of its tick-done).
    pub(crate) rx: mpsc::Receiver<(Channel, Vec<u8>)>,
    /// Kept, so a side with nothing incoming waits on an empty queue, not a closed one.
    pub(crate) _tx: mpsc::Sender<(Channel, Vec<u8>)>,
    pub(crate) publishers: Vec<(Channel, zenoh::pubsub::Publisher<'static>)>,
}

/// The two forwarding threads, once started: from the link, to the link.
pub(crate) type Ports =
    (std::thread::JoinHandle<Result<(), StackError>>, std::thread::JoinHandle<Result<(), StackError>>);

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
    let code = RunWatch { stack: &stack, args, arm: &arm, flags: &flags, ports: &ports }.until_done()?;
    flags.stop.store(true, Ordering::Release);
    let code = join(code, ports);
    let counts = counters.snapshot(lease_ms);
    runtime::say!("bridge: {}; {}", traffic_line(&counts), cpu_line(begun.elapsed()));
    if let Some(path) = &args.counts_json {
        if let Err(e) = report::write_counts(path, &counts) {
            runtime::say!("bridge: --counts-json {}: {e}", path.display());
        }
    }
    let _ = session.close().wait();
    Ok(code)
}

pub(crate) fn check_args(args: &BridgeArgs, arm: &str) -> Result<(), BridgeError> {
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

/// Joins the forwarding threads: an error of either makes a finished run a failed one.
pub(crate) fn join(mut code: i32, (incoming, outgoing): Ports) -> i32 {
    for r in [outgoing.join(), incoming.join()] {
        match r {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                runtime::say!("bridge: {e}");
                if code == EXIT_FINISHED {
                    code = EXIT_FAILED;
                }
            }
            Err(_) => code = EXIT_FAILED,
        }
    }
    code
}
