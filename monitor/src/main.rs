//! `monitor`: reads all three services, counts the traffic, computes the trigger and
//! tracking statistics with the same code as `sim`, prints a live line and a report.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use monitor::join::TraceJoin;
use monitor::records::{RecordError, RunRecorder, TickRecord};
use monitor::summary::FinalState;
use monitor::traffic::{Latency, RealtimeFigures, ServiceCounter, Services};
use monitor::RunStats;
use protocol::cli::StackArgs;
use protocol::messages::{
    ControllerCommand, GateActuation, PlantState, CONTROLLER_COMMAND_BYTES, FLAG_END, GATE_ACTUATION_BYTES,
    PLANT_STATE_BYTES,
};
use protocol::services::{self, LoopEnd, Stack};
use protocol::Clock;

fn main() {
    let args = Args::parse();
    protocol::cli::exit("monitor", run(&args));
}

/// What the monitor hands its record writer.
enum Record {
    State(PlantState),
    Command(ControllerCommand),
    Actuation(GateActuation),
    Row(TickRecord),
}

/// The record writer runs on its own thread, so file I/O never delays the monitor's
/// draining of its queues (and the queues never back up into the control loop).
struct Records {
    tx: mpsc::Sender<Record>,
    handle: std::thread::JoinHandle<Result<RunRecorder, RecordError>>,
}

impl Records {
    fn start(dir: &Path) -> Result<Self, RecordError> {
        let mut rec = RunRecorder::create(dir)?;
        let (tx, rx) = mpsc::channel::<Record>();
        let handle = std::thread::Builder::new()
            .name("records".into())
            .spawn(move || {
                for r in rx {
                    match r {
                        Record::State(s) => rec.state(&s)?,
                        Record::Command(c) => rec.command(&c)?,
                        Record::Actuation(a) => rec.actuation(&a)?,
                        Record::Row(row) => rec.trace_row(&row)?,
                    }
                }
                Ok(rec)
            })
            .map_err(|source| RecordError::Io { path: dir.to_owned(), source })?;
        Ok(Self { tx, handle })
    }

    /// Queues a record; if the writer has failed, `finish` reports why.
    fn send(&self, r: Record) {
        let _ = self.tx.send(r);
    }

    fn finish(self, summary: &monitor::Summary) -> anyhow::Result<()> {
        drop(self.tx);
        let rec = self.handle.join().map_err(|_| anyhow::anyhow!("the record writer panicked"))??;
        rec.finish(summary)?;
        Ok(())
    }
}

/// Everything the monitor accumulates.
struct Tally {
    stats: RunStats,
    state: ServiceCounter,
    command: ServiceCounter,
    actuation: ServiceCounter,
    to_gate: Latency,
    to_plant: Latency,
    jitter: Latency,
    missed: u64,
    final_state: Option<FinalState>,
    theta_final: Option<f64>,
    plant_received: Option<u64>,
    ends: [bool; 3],
    last_t_s: f64,
    last_z1: f64,
}

impl Tally {
    fn summary(&self, clock: Clock, interrupted: bool) -> monitor::Summary {
        let mut s = self.stats.summary(self.theta_final, self.final_state);
        s.services = Some(Services {
            state: self.state.count(),
            command: self.command.count(),
            actuation: self.actuation.count(),
            actuation_received_by_plant: self.plant_received,
        });
        if clock == Clock::Realtime {
            s.realtime = Some(RealtimeFigures {
                latency_state_to_actuation_us: self.to_gate.percentiles(),
                latency_state_to_plant_us: self.to_plant.percentiles(),
                tick_jitter_us: self.jitter.percentiles(),
                missed_deadlines: self.missed,
            });
        }
        s.interrupted = interrupted;
        s
    }
}

fn run(args: &Args) -> anyhow::Result<LoopEnd> {
    if !(args.poll_ms.is_finite() && args.poll_ms >= 0.1 && args.poll_ms <= 1000.0) {
        anyhow::bail!("--poll-ms = {}: must be between 0.1 and 1000 ms", args.poll_ms);
    }
    if !(args.live_every_s.is_finite() && args.live_every_s > 0.0) {
        anyhow::bail!("--live-every-s = {}: must be a positive number of seconds", args.live_every_s);
    }
    let scenario = args.stack.scenario()?;
    let clock = args.stack.clock;
    let stack = Stack::join(&args.stack.domain, "monitor", clock)?;
    let ports = stack.ports()?;
    let sub = |what: &str| format!("subscribing to {what}");
    let state_sub = ports
        .state
        .subscriber_builder()
        .buffer_size(services::MAX_READER_BUFFER)
        .create()
        .context(sub("arm/plant/state"))?;
    let command_sub = ports
        .command
        .subscriber_builder()
        .buffer_size(services::MAX_READER_BUFFER)
        .create()
        .context(sub("arm/controller/command"))?;
    let actuation_sub = ports
        .actuation
        .subscriber_builder()
        .buffer_size(services::MAX_READER_BUFFER)
        .create()
        .context(sub("arm/gate/actuation"))?;

    let records = match &args.out {
        Some(dir) => Some(Records::start(dir).with_context(|| format!("creating records in --out {}", dir.display()))?),
        None => None,
    };
    let mut join = TraceJoin::default();
    let mut t = Tally {
        stats: RunStats::new(&scenario),
        state: ServiceCounter::new(PLANT_STATE_BYTES),
        command: ServiceCounter::new(CONTROLLER_COMMAND_BYTES),
        actuation: ServiceCounter::new(GATE_ACTUATION_BYTES),
        to_gate: Latency::default(),
        to_plant: Latency::default(),
        jitter: Latency::default(),
        missed: 0,
        final_state: None,
        theta_final: None,
        plant_received: None,
        ends: [false; 3],
        last_t_s: 0.0,
        last_z1: 0.0,
    };
    let mut last_live = Instant::now();
    let live_every = Duration::from_secs_f64(args.live_every_s.clamp(0.05, 1e6));

    let end = services::react(&[], Some(Duration::from_secs_f64(args.poll_ms / 1e3)), || -> anyhow::Result<bool> {
        while let Some(s) = state_sub.receive().context("receiving arm/plant/state")? {
            if s.flags & FLAG_END != 0 {
                t.state.end(s.seq);
                t.final_state = Some(FinalState { x1_rad: s.q_rad, x2_rad_s: s.q_dot_rad_s });
                t.plant_received = Some(s.actuations_received);
                t.missed = s.missed_deadlines;
                t.ends[0] = true;
                join.end_states();
                continue;
            }
            t.state.data(s.seq);
            if clock == Clock::Realtime {
                t.jitter.record(s.lateness_ns);
                if s.actuation_received_ns != 0 {
                    t.to_plant.record(s.actuation_received_ns.saturating_sub(s.actuation_answers_ns));
                }
                t.missed = s.missed_deadlines;
            }
            join.push_state(&s);
            if let Some(r) = &records {
                r.send(Record::State(*s));
            }
        }
        while let Some(c) = command_sub.receive().context("receiving arm/controller/command")? {
            if c.flags & FLAG_END != 0 {
                t.command.end(c.seq);
                t.theta_final = Some(c.theta_hat);
                t.ends[1] = true;
                continue;
            }
            t.command.data(c.seq);
            t.stats.record_tick(c.t_s, c.z1_rad, c.theta_hat);
            t.last_t_s = c.t_s;
            t.last_z1 = c.z1_rad;
            join.push_command(&c);
            if let Some(r) = &records {
                r.send(Record::Command(*c));
            }
        }
        while let Some(a) = actuation_sub.receive().context("receiving arm/gate/actuation")? {
            if a.flags & FLAG_END != 0 {
                t.actuation.end(a.seq);
                t.ends[2] = true;
                join.end_actuations();
                continue;
            }
            t.actuation.data(a.seq);
            t.stats.record_event(a.tick, a.u_nm);
            if clock == Clock::Realtime {
                t.to_gate.record(a.publish_ns.saturating_sub(a.state_publish_ns));
            }
            join.push_event(a.tick, a.u_nm);
            if let Some(r) = &records {
                r.send(Record::Actuation(*a));
            }
        }
        join.drain_ready(|row| {
            if let Some(r) = &records {
                r.send(Record::Row(*row));
            }
        });
        if last_live.elapsed() >= live_every && !args.quiet {
            last_live = Instant::now();
            let lost = t.state.count().lost + t.command.count().lost + t.actuation.count().lost;
            let ticks = t.stats.ticks();
            let events = t.stats.events();
            eprintln!(
                "monitor: t {:7.3} s | ticks {:6} | events {:5} (saving {:5.1} %) | z1 {:+8.4}° | lost {} | missed {}",
                t.last_t_s,
                ticks,
                events,
                if ticks > 0 { 100.0 * (1.0 - events as f64 / ticks as f64) } else { 0.0 },
                t.last_z1.to_degrees(),
                lost,
                t.missed
            );
        }
        Ok(t.ends.iter().all(|&e| e))
    })?;

    let interrupted = end == LoopEnd::Interrupted;
    // What is still waiting had no event (or state) that reached us.
    join.end_actuations();
    join.end_states();
    join.drain_ready(|row| {
        if let Some(r) = &records {
            r.send(Record::Row(*row));
        }
    });
    let summary = t.summary(clock, interrupted);
    if let Some(r) = records {
        r.finish(&summary).context("writing the records in --out")?;
    }
    if let Some(p) = &args.summary {
        let text = serde_json::to_string_pretty(&summary)?;
        std::fs::write(p, text + "\n").with_context(|| format!("writing --summary {}", p.display()))?;
    }
    print!("{}", monitor::report::render(&summary));
    println!("clock        {clock}, domain {}", args.stack.domain);
    Ok(end)
}

/// The stack's monitor: counts every service's samples, computes the trigger and tracking
/// statistics (the same code as `sim`), prints a live line and a final report.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[command(flatten)]
    stack: StackArgs,
    /// Write the run summary (JSON, the schema of `sim --json` plus `services`) here
    #[arg(long, value_name = "FILE")]
    summary: Option<PathBuf>,
    /// Write every record of the run into this directory: summary.json, trace.csv (the
    /// `sim --csv` columns), events.csv and run.mcap (what the monitor received)
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Seconds between live lines on stderr
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    live_every_s: f64,
    /// How often the monitor drains its queues, ms (it never wakes per sample)
    #[arg(long, default_value_t = 10.0, value_name = "MS")]
    poll_ms: f64,
    /// No live lines
    #[arg(long, short)]
    quiet: bool,
}
