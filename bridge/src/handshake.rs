//! The bridge's start: its Zenoh session and keys ([`open_link`]), the wait for this
//! host's processes and for the far bridge, and the far side's hello.

use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use protocol::services::EXIT_INTERRUPTED;
use runtime::peers::StartupCheck;
use runtime::{termination_requested, Stack};
use zenoh::Wait;

use crate::wire::{self, Channel, Hello, Side};

use crate::{zerr, BridgeArgs, BridgeError, Flags, LinkEnds, LOOK_EVERY};

/// Opens the session, watches the far bridge's token, answers its hello, and declares the
/// keys of both directions.
pub(crate) fn open_link(args: &BridgeArgs, arm: &str, flags: &Arc<Flags>) -> Result<LinkEnds, BridgeError> {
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

pub(crate) fn waiting_for(args: &BridgeArgs, what: &str) {
    runtime::say!("bridge: waiting for {what} (--ready-wait-s {})", args.ready_wait_s);
}

/// On the controller's (or an observer's) host: waits until this host's processes have
/// opened their ports. `Some(exit status)` when interrupted.
pub(crate) fn wait_local(stack: &Stack, args: &BridgeArgs, start: Instant) -> Result<Option<i32>, BridgeError> {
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
pub(crate) fn wait_far(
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
    runtime::say!(
        "bridge: --side {} linked to --side {} (arm {arm}, lease {} ms) after {:.0} ms",
        args.side.name(),
        far.name(),
        args.link.lease_ms,
        start.elapsed().as_secs_f64() * 1e3
    );
    Ok(None)
}

pub(crate) fn interrupted(stack: &Stack) -> bool {
    termination_requested() || stack.node.wait(LOOK_EVERY).is_err()
}

/// The far bridge's hello, asked once both tokens are up.
pub(crate) fn ask_hello(session: &zenoh::Session, arm: &str, far: Side) -> Result<Hello, BridgeError> {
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
