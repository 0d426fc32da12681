//! `arm-ring`: the timing anchor for the stack's loop. Three processes pass one sample
//! around a ring, A → B → C → A, over the stack's own services, sample types, QoS and
//! typed ports (arm/plant/state, arm/controller/command, arm/gate/actuation), with no
//! control work. Paced, A publishes at absolute deadlines of `--period-us`; unpaced, it
//! publishes as soon as the previous sample came back. A prints what it measured.
//!
//!     arm-ring --domain D --role b & arm-ring --domain D --role c &
//!     arm-ring --domain D --role a --rounds 10000 --period-us 1000

use std::time::{Duration, Instant};

use clap::Parser;
use iceoryx2::prelude::*;
use protocol::messages::{monotonic_ns, ControllerCommand, GateActuation, PlantState, Sample};
use protocol::services::{Clock, LOOP_READER_BUFFER};
use runtime::{react, LoopEnd, Stack, StackError};

#[derive(Debug, Parser)]
#[command(version, about = "Three processes passing one sample around the stack's services: the latency anchor")]
struct Args {
    /// iceoryx2 domain (a fresh one: the ring uses the stack's service names)
    #[arg(long)]
    domain: String,
    /// a: publishes and measures; b and c: forward
    #[arg(long)]
    role: char,
    /// Rounds (role a)
    #[arg(long, default_value_t = 10_000)]
    rounds: u64,
    /// Period between rounds, µs; 0: back to back (role a)
    #[arg(long, default_value_t = 1000)]
    period_us: u64,
    /// How long role a waits for b and c, s
    #[arg(long, default_value_t = 10.0)]
    wait_s: f64,
}

fn main() {
    let args = Args::parse();
    let outcome = match args.role {
        'a' => measure(&args),
        'b' => forward::<PlantState, ControllerCommand>(&args.domain, "ring-b", |s| ControllerCommand {
            tick: s.tick,
            state_publish_ns: s.publish_ns,
            ..Default::default()
        }),
        'c' => forward::<ControllerCommand, GateActuation>(&args.domain, "ring-c", |c| GateActuation {
            tick: c.tick,
            state_publish_ns: c.state_publish_ns,
            ..Default::default()
        }),
        other => Err(StackError::on("--role")(format!("{other:?}: one of a, b, c"))),
    };
    if let Err(e) = outcome {
        runtime::say!("arm-ring: error: {e}");
        std::process::exit(1);
    }
}

/// B and C: every sample in is one sample out (end markers too), woken by the listener.
fn forward<In: Sample, Out: Sample>(domain: &str, name: &str, make: fn(&In) -> Out) -> Result<(), StackError> {
    let stack = Stack::join(domain, name, Clock::Realtime)?;
    let mut reader = stack.reader::<In>(LOOP_READER_BUFFER)?;
    let wake = stack.listener_of::<In>()?;
    let mut writer = stack.writer::<Out>()?;
    react(&[&wake], Some(Duration::from_millis(100)), || -> Result<Option<LoopEnd>, StackError> {
        while let Some(s) = reader.take()? {
            if s.is_end() {
                writer.send_end(make(&s))?;
                return Ok(Some(LoopEnd::Finished));
            }
            writer.send(make(&s))?;
        }
        Ok(None)
    })?;
    Ok(())
}

fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec { tv_sec: (deadline_ns / 1_000_000_000) as _, tv_nsec: (deadline_ns % 1_000_000_000) as _ };
    // SAFETY: a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
    while unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) } != 0 {
    }
}

fn percentiles(mut v: Vec<u64>) -> String {
    if v.is_empty() {
        return "n/a".into();
    }
    v.sort_unstable();
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize] as f64 / 1e3;
    format!("{:.1} {:.1} {:.1}", q(0.5), q(0.99), v[v.len() - 1] as f64 / 1e3)
}

/// A: waits for B and C, then publishes a state per round and waits for its actuation.
fn measure(args: &Args) -> Result<(), StackError> {
    let stack = Stack::join(&args.domain, "ring-a", Clock::Realtime)?;
    let mut states = stack.writer::<PlantState>()?;
    let mut back = stack.reader::<GateActuation>(LOOP_READER_BUFFER)?;
    let wake = stack.listener_of::<GateActuation>()?;
    let (state_service, command_service) = (stack.pubsub::<PlantState>()?, stack.pubsub::<ControllerCommand>()?);
    let waited = Instant::now();
    while state_service.dynamic_config().number_of_subscribers() == 0
        || command_service.dynamic_config().number_of_subscribers() == 0
        || stack.pubsub::<GateActuation>()?.dynamic_config().number_of_publishers() == 0
    {
        if waited.elapsed().as_secs_f64() > args.wait_s {
            return Err(StackError::on("waiting for roles b and c")(format!("not there after {} s", args.wait_s)));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let (mut latency, mut lateness) = (Vec::with_capacity(args.rounds as usize), Vec::new());
    let period = args.period_us * 1000;
    let start = monotonic_ns() + 10 * period.max(1_000_000);
    let began = Instant::now();
    let mut missed = 0u64;
    for k in 0..args.rounds {
        if period > 0 {
            let deadline = start + k * period;
            sleep_until(deadline);
            let late = monotonic_ns().saturating_sub(deadline);
            if late > period / 2 {
                missed += 1;
            }
            lateness.push(late);
        }
        let sent = states.send(PlantState { tick: k, t_s: k as f64 * 1e-3, ..Default::default() });
        sent?;
        loop {
            wake.timed_wait(|_| {}, Duration::from_secs(1)).map_err(StackError::on("waiting for the ring"))?;
            if let Some(a) = back.take()? {
                latency.push(monotonic_ns().saturating_sub(a.state_publish_ns));
                break;
            }
        }
    }
    let total = began.elapsed();
    states.send_end(PlantState::default())?;
    println!("rounds {}", args.rounds);
    println!("period_us {}", args.period_us);
    println!("latency_us {}", percentiles(latency));
    println!("lateness_us {}", percentiles(lateness));
    println!("missed {missed}");
    println!("round_us_mean {:.2}", total.as_secs_f64() * 1e6 / args.rounds.max(1) as f64);
    Ok(())
}
