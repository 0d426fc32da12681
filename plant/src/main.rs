//! `plant`: the simulated arm as a process: publishes its state every tick, applies the
//! newest actuation from the trigger gate. The seam where a hardware driver replaces it
//! (the contract is in `protocol::services`).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Parser;
use iceoryx2::prelude::*;
use iceoryx2_bb_posix::signal::SignalHandler;
use plant::Arm;
use protocol::cli::StackArgs;
use protocol::messages::{monotonic_ns, GateActuation, PlantState, FLAG_END, FLAG_LAST_TICK};
use protocol::services::{self, LoopEnd, Stack, EVENT_LAST_TICK_DONE, EVENT_NEW_SAMPLE, EVENT_TICK_DONE};
use protocol::Clock;

fn main() {
    let args = Args::parse();
    protocol::cli::exit("plant", run(&args));
}

/// What the plant knows about the actuations it has taken.
#[derive(Default, Clone, Copy)]
struct Actuator {
    torque_nm: f64,
    received: u64,
    seq_applied: Option<u64>,
    /// (received at, answers state published at) of the newest actuation since the last state.
    fresh: Option<(u64, u64)>,
    end_seen: bool,
}

impl Actuator {
    /// Takes every queued actuation; the newest one's torque is held from now on.
    fn drain(
        &mut self,
        sub: &iceoryx2::port::subscriber::Subscriber<ipc::Service, GateActuation, ()>,
    ) -> anyhow::Result<()> {
        while let Some(sample) = sub.receive().context("receiving arm/gate/actuation")? {
            let a: &GateActuation = &sample;
            if a.flags & FLAG_END != 0 {
                self.end_seen = true;
                continue;
            }
            self.torque_nm = a.u_nm;
            self.received += 1;
            self.seq_applied = Some(a.seq);
            self.fresh = Some((monotonic_ns(), a.state_publish_ns));
        }
        Ok(())
    }
}

fn run(args: &Args) -> anyhow::Result<LoopEnd> {
    for (flag, v) in [
        ("--wait-readers-s", args.wait_readers_s),
        ("--step-timeout-s", args.step_timeout_s),
        ("--deadline-tolerance", args.deadline_tolerance),
    ] {
        if !(v.is_finite() && v > 0.0 && v < 1e6) {
            bail!("{flag} = {v}: must be a positive number below 1e6");
        }
    }
    let scenario = args.stack.scenario()?;
    let clock = args.stack.clock;
    let stack = Stack::join(&args.stack.domain, "plant", clock)?;
    let ports = stack.ports()?;
    let state_pub = ports.state.publisher_builder().create().context("creating the arm/plant/state publisher")?;
    let state_notifier = ports
        .state_notify
        .notifier_builder()
        .default_event_id(EVENT_NEW_SAMPLE)
        .create()
        .context("creating the arm/plant/state notifier")?;
    // Stepped: the tick loop drains actuations itself, after the gate's tick-done, so the
    // run is deterministic. Realtime: a receiver thread takes each actuation the moment it
    // is notified (what a driver does to apply it at once, and what makes the measured
    // state → plant latency the transport's, not the tick's); the simulated arm holds it
    // from its next tick.
    let (actuation_sub, receiver) = match clock {
        Clock::Stepped => (
            Some(
                ports
                    .actuation
                    .subscriber_builder()
                    .buffer_size(services::LOOP_READER_BUFFER)
                    .create()
                    .context("subscribing to arm/gate/actuation")?,
            ),
            None,
        ),
        Clock::Realtime => (None, Some(Receiver::start(&args.stack.domain, clock)?)),
    };
    let tick_done = ports.tick_done.listener_builder().create().context("listening to arm/gate/tick-done")?;

    // No sample may be lost to start-up order: every reader must be connected first.
    let wait_start = Instant::now();
    let bound = Duration::from_secs_f64(args.wait_readers_s);
    loop {
        let missing = ports.missing_peers();
        if missing.is_empty() {
            break;
        }
        if wait_start.elapsed() >= bound {
            bail!(
                "after waiting {:.1} s (--wait-readers-s) for the stack in domain {:?}, still missing: {}",
                args.wait_readers_s,
                args.stack.domain,
                missing.join("; ")
            );
        }
        if stack.node.wait(Duration::from_millis(2)).is_err() {
            return Ok(LoopEnd::Interrupted);
        }
    }

    if clock == Clock::Realtime {
        // Linux lets a sleeping thread wake up to 50 µs late by default (timer slack): at a
        // 1 ms period that is jitter we do not want.
        // SAFETY: PR_SET_TIMERSLACK takes an unsigned long and has no memory effects.
        unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
    }
    let h = scenario.h_s();
    let n = scenario.ticks();
    let mut arm = Arm::new(&scenario);
    let mut act = Actuator::default();
    let tolerance_ns = (args.deadline_tolerance * h * 1e9) as u64;
    let period_ns = (h * 1e9).round() as u64;
    let mut missed = 0u64;
    let start_ns = monotonic_ns() + period_ns;
    let loop_start = Instant::now();
    let mut published = 0u64;

    let publish = |seq: u64,
                   tick: u64,
                   x: plant::ArmState,
                   act: &mut Actuator,
                   lateness_ns: u64,
                   missed: u64,
                   flags: u32|
     -> anyhow::Result<()> {
        let (received_ns, answers_ns) = act.fresh.take().unwrap_or((0, 0));
        let sample = state_pub.loan_uninit().context("loaning an arm/plant/state sample")?;
        let sample = sample.write_payload(PlantState {
            seq,
            tick,
            t_s: scenario.time_of_tick(tick),
            q_rad: x.q_rad,
            q_dot_rad_s: x.q_dot_rad_s,
            torque_applied_nm: act.torque_nm,
            publish_ns: monotonic_ns(),
            actuations_received: act.received,
            actuation_seq_applied: act.seq_applied.unwrap_or(u64::MAX),
            actuation_received_ns: received_ns,
            actuation_answers_ns: answers_ns,
            lateness_ns,
            missed_deadlines: missed,
            flags,
            _reserved: 0,
        });
        sample.send().context("sending arm/plant/state")?;
        state_notifier.notify().context("notifying arm/plant/state")?;
        Ok(())
    };

    let mut interrupted = false;
    for k in 0..n {
        let t = scenario.time_of_tick(k);
        let last = if k + 1 == n { FLAG_LAST_TICK } else { 0 };
        let mut lateness_ns = 0;
        if clock == Clock::Realtime {
            let deadline = start_ns + k * period_ns;
            if sleep_until(deadline) {
                interrupted = true;
                break;
            }
            lateness_ns = monotonic_ns().saturating_sub(deadline);
            if lateness_ns > tolerance_ns {
                missed += 1;
            }
            // The simulated arm takes the newest actuation at the tick: one sample of delay.
            if let Some(r) = &receiver {
                r.take(&mut act);
            }
        }
        publish(k, k, arm.state(), &mut act, lateness_ns, missed, last)?;
        published += 1;
        if clock == Clock::Stepped {
            // Tick k+1 starts only when the gate has decided tick k.
            match wait_tick_done(&stack, &tick_done, Duration::from_secs_f64(args.step_timeout_s))? {
                Wait::Done => {}
                Wait::Interrupted => {
                    interrupted = true;
                    break;
                }
                Wait::TimedOut => bail!(
                    "the trigger gate did not finish tick {k} within {} s (--step-timeout-s)",
                    args.step_timeout_s
                ),
            }
            if let Some(sub) = &actuation_sub {
                act.drain(sub)?;
            }
        }
        arm.step(t, h, act.torque_nm);
        if clock == Clock::Realtime && SignalHandler::termination_requested() {
            interrupted = true;
            break;
        }
    }

    if !interrupted && clock == Clock::Realtime {
        // Count the last tick's actuation too: wait (bounded) until the gate has decided it.
        let deadline = Instant::now() + Duration::from_secs_f64(args.step_timeout_s);
        let mut seen_last = false;
        while !seen_last && Instant::now() < deadline {
            tick_done
                .timed_wait(|e| seen_last |= e.id == EVENT_LAST_TICK_DONE, Duration::from_millis(5))
                .context("waiting on arm/gate/tick-done")?;
            if SignalHandler::termination_requested() {
                interrupted = true;
                break;
            }
        }
        if !seen_last && !interrupted {
            eprintln!("plant: warning: the gate did not confirm the last tick within {} s", args.step_timeout_s);
        }
    }
    if let Some(r) = receiver {
        r.finish(&mut act)?;
    }

    // The end marker carries the final state x(N·h) and the number of data samples sent.
    publish(published, published, arm.state(), &mut act, 0, missed, FLAG_END)?;
    eprintln!(
        "plant: {} ticks published in {:.1} ms, {} actuations received, {} missed deadlines{}",
        published,
        loop_start.elapsed().as_secs_f64() * 1e3,
        act.received,
        missed,
        if interrupted { " (interrupted)" } else { "" }
    );
    Ok(if interrupted { LoopEnd::Interrupted } else { LoopEnd::Finished })
}

/// The realtime plant's actuation receiver: its own node and subscriber on a thread that
/// sleeps until the gate notifies.
struct Receiver {
    shared: Arc<Mutex<Actuator>>,
    stop: Arc<AtomicBool>,
    /// Taken by `finish`; `Drop` stops and joins a thread not finished (an error path),
    /// so its node is released before the process exits.
    handle: Option<std::thread::JoinHandle<anyhow::Result<()>>>,
}

impl Drop for Receiver {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Receiver {
    /// Starts the thread and returns once its subscriber exists (so the start-up wait
    /// counts it).
    fn start(domain: &str, clock: Clock) -> anyhow::Result<Self> {
        let shared = Arc::new(Mutex::new(Actuator::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let (domain, thread_shared, thread_stop) = (domain.to_owned(), shared.clone(), stop.clone());
        let handle = std::thread::Builder::new().name("actuation".into()).spawn(move || -> anyhow::Result<()> {
            let setup = || -> anyhow::Result<_> {
                let stack = Stack::join(&domain, "plant-actuator", clock)?;
                let ports = stack.ports()?;
                let sub = ports
                    .actuation
                    .subscriber_builder()
                    .buffer_size(services::LOOP_READER_BUFFER)
                    .create()
                    .context("subscribing to arm/gate/actuation")?;
                let listener =
                    ports.actuation_notify.listener_builder().create().context("listening to arm/gate/actuation")?;
                Ok((stack, ports, sub, listener))
            };
            let (_stack, _ports, sub, listener) = match setup() {
                Ok(v) => {
                    let _ = ready_tx.send(Ok(()));
                    v
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return Ok(());
                }
            };
            let lock = || thread_shared.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
            loop {
                let stopping = thread_stop.load(Ordering::Acquire);
                // Woken at once by a notification; the timeout only bounds how late `stop` is seen.
                listener.timed_wait(|_| {}, Duration::from_millis(20)).context("waiting on arm/gate/actuation")?;
                let mut local = *lock();
                local.drain(&sub)?;
                *lock() = local;
                if stopping {
                    return Ok(());
                }
            }
        })?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(Self { shared, stop, handle: Some(handle) }),
            Ok(Err(e)) => Err(e),
            Err(_) => bail!("the actuation receiver thread ended during start-up"),
        }
    }

    /// Copies what was received into `act`, taking the fresh-actuation timestamps.
    fn take(&self, act: &mut Actuator) {
        let mut shared = self.shared.lock().unwrap_or_else(|p| p.into_inner());
        *act = *shared;
        shared.fresh = None;
    }

    /// Stops the thread after a last drain and takes its final counts.
    fn finish(mut self, act: &mut Actuator) -> anyhow::Result<()> {
        self.stop.store(true, Ordering::Release);
        if let Some(handle) = self.handle.take() {
            match handle.join() {
                Ok(result) => result?,
                Err(_) => bail!("the actuation receiver thread panicked"),
            }
        }
        *act = *self.shared.lock().unwrap_or_else(|p| p.into_inner());
        Ok(())
    }
}

enum Wait {
    Done,
    Interrupted,
    TimedOut,
}

/// Waits for the gate's tick-done event, up to `timeout`.
fn wait_tick_done(
    stack: &Stack,
    listener: &iceoryx2::port::listener::Listener<ipc::Service>,
    timeout: Duration,
) -> anyhow::Result<Wait> {
    let deadline = Instant::now() + timeout;
    loop {
        let mut done = false;
        // A blocking wait in slices, so SIGINT/SIGTERM are seen within 50 ms.
        listener
            .timed_wait(|e| done |= e.id == EVENT_TICK_DONE || e.id == EVENT_LAST_TICK_DONE, Duration::from_millis(50))
            .context("waiting on arm/gate/tick-done")?;
        if done {
            return Ok(Wait::Done);
        }
        if stack.node.wait(Duration::ZERO).is_err() {
            return Ok(Wait::Interrupted);
        }
        if Instant::now() >= deadline {
            return Ok(Wait::TimedOut);
        }
    }
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute, so ticks never drift).
/// Returns true if a termination signal arrived.
fn sleep_until(deadline_ns: u64) -> bool {
    let ts = libc::timespec { tv_sec: (deadline_ns / 1_000_000_000) as _, tv_nsec: (deadline_ns % 1_000_000_000) as _ };
    loop {
        // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let rc =
            unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if rc == 0 {
            return false;
        }
        if rc == libc::EINTR && SignalHandler::termination_requested() {
            return true;
        }
    }
}

/// The simulated single-link arm (eq. 1–2, RK4) as a stack process.
///
/// Publishes arm/plant/state every tick and applies the newest arm/gate/actuation. Before
/// tick 0 it waits until every reader of every service is connected.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[command(flatten)]
    stack: StackArgs,
    /// How long to wait for the other processes before tick 0, s
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    wait_readers_s: f64,
    /// Stepped clock: how long to wait for the gate to finish a tick, s
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    step_timeout_s: f64,
    /// Realtime clock: a tick that starts later than this fraction of the period is a missed deadline
    #[arg(long, default_value_t = 0.5, value_name = "FRACTION")]
    deadline_tolerance: f64,
}
