//! The monitor as a stack process: reads all three services, counts the traffic,
//! computes the trigger and tracking statistics with the same code as `sim`, prints a
//! live line and a report, and writes the run's records.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::Context;
use protocol::messages::{
    monotonic_ns, ControllerCommand, FaultKind, GateActuation, PlantBus, PlantFault, PlantState, Sample,
    CONTROLLER_COMMAND_BYTES, FLAG_AWAITING_RESTART, FLAG_LAST_TICK, FLAG_REJECTED, FLAG_SAFE_ACTION,
    GATE_ACTUATION_BYTES, PLANT_STATE_BYTES,
};
use protocol::services::{Clock, MAX_READER_BUFFER, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, NODE_PLANT};
use runtime::cli::StackArgs;
use runtime::peers::{process_stopped, Watch, WATCH_EVERY};
use runtime::{react, LoopEnd, Reader, Stack};

use crate::join::TraceJoin;
use crate::records::{RecordError, RunRecorder, TickRecord};
use crate::silence::{Notice, SilenceWatch};
use crate::summary::{FaultSummary, FinalState, RestartSummary};
use crate::traffic::{Latency, RealtimeFigures, ServiceCount, Services};
use crate::RunStats;

/// The stack's monitor: counts every service's samples, computes the trigger and tracking
/// statistics (the same code as `sim`), prints a live line and a final report.
#[derive(Debug, clap::Parser)]
#[command(version)]
pub struct MonitorArgs {
    #[command(flatten)]
    pub stack: StackArgs,
    /// Write the run summary (JSON, the schema of `sim --json` plus `services`) here
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,
    /// Write every record of the run into this directory: summary.json, trace.csv (the
    /// `sim --csv` columns), events.csv and run.mcap (what the monitor received)
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Seconds between live lines on stderr
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub live_every_s: f64,
    /// How often the monitor drains its queues, ms (it never wakes per sample)
    #[arg(long, default_value_t = 10.0, value_name = "MS")]
    pub poll_ms: f64,
    /// No live lines
    #[arg(long, short)]
    pub quiet: bool,
}

/// What the monitor hands its record writer.
enum Record {
    State(PlantState),
    Command(ControllerCommand),
    Actuation(GateActuation),
    Row(TickRecord),
    /// One drain of every service is over: the recorder may write what is old enough.
    Batch,
}

/// How long the monitor waits to learn its peers' processes before it opens its last
/// reader (which the plant waits for) anyway: the plant's own default wait.
const PEERS_WAIT: Duration = Duration::from_secs(10);

/// How often the records reach the disk.
const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// The record writer runs on its own thread, so file I/O never delays the monitor's
/// draining of its queues (and the queues never back up into the control loop).
struct Records {
    tx: mpsc::Sender<Record>,
    handle: std::thread::JoinHandle<Result<RunRecorder, RecordError>>,
}

impl Records {
    fn start(dir: &Path, h_s: f64) -> Result<Self, RecordError> {
        let mut rec = RunRecorder::create(dir, h_s)?;
        let (tx, rx) = mpsc::channel::<Record>();
        let handle = std::thread::Builder::new()
            .name("records".into())
            .spawn(move || {
                // Everything received is on disk within FLUSH_EVERY, so a monitor killed
                // with -9 loses at most that (`recover` finishes the files).
                let mut flushed = Instant::now();
                loop {
                    match rx.recv_timeout(FLUSH_EVERY.saturating_sub(flushed.elapsed())) {
                        Ok(Record::State(s)) => rec.state(&s)?,
                        Ok(Record::Command(c)) => rec.command(&c)?,
                        Ok(Record::Actuation(a)) => rec.actuation(&a)?,
                        Ok(Record::Row(row)) => rec.trace_row(&row)?,
                        Ok(Record::Batch) => rec.end_of_batch()?,
                        Err(mpsc::RecvTimeoutError::Timeout) => {}
                        Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(rec),
                    }
                    if flushed.elapsed() >= FLUSH_EVERY {
                        rec.flush()?;
                        flushed = Instant::now();
                    }
                }
            })
            .map_err(|source| RecordError::Io { path: dir.to_owned(), source })?;
        Ok(Self { tx, handle })
    }

    /// Queues a record; if the writer has failed, `finish` reports why.
    fn send(&self, r: Record) {
        let _ = self.tx.send(r);
    }

    fn finish(self, summary: &crate::Summary) -> anyhow::Result<()> {
        drop(self.tx);
        let rec = self.handle.join().map_err(|_| anyhow::anyhow!("the record writer panicked"))??;
        rec.finish(summary)?;
        Ok(())
    }
}

/// Everything the monitor accumulates.
struct Tally {
    stats: RunStats,
    to_gate: Latency,
    to_plant: Latency,
    jitter: Latency,
    missed: u64,
    final_state: Option<FinalState>,
    theta_final: Option<f64>,
    plant_received: Option<u64>,
    last_t_s: f64,
    last_z1: f64,
}

/// What the monitor counts apart from the figures: samples that are not control data.
#[derive(Debug, Default)]
struct Odd {
    commands_rejected: u64,
    safe_actions: u64,
    non_finite_states: u64,
}

/// The monitor's readers.
struct Readers {
    /// Opened once the watch knows every peer's process ([`PEERS_WAIT`]): the plant
    /// waits for this reader before tick 0, so no peer can leave before the monitor
    /// could see it go.
    fault: Option<Reader<PlantFault>>,
    bus: Reader<PlantBus>,
    link: Reader<protocol::messages::BridgeTraffic>,
    state: Reader<PlantState>,
    command: Reader<ControllerCommand>,
    actuation: Reader<GateActuation>,
}

impl Readers {
    fn services(&self, plant_received: Option<u64>, odd: &Odd) -> Services {
        Services {
            commands_rejected: odd.commands_rejected,
            safe_actions: odd.safe_actions,
            non_finite_states: odd.non_finite_states,
            state: ServiceCount::of(self.state.counts(), PLANT_STATE_BYTES),
            command: ServiceCount::of(self.command.counts(), CONTROLLER_COMMAND_BYTES),
            actuation: ServiceCount::of(self.actuation.counts(), GATE_ACTUATION_BYTES),
            actuation_received_by_plant: plant_received,
        }
    }

    /// The streams whose end marker has not arrived, with what did.
    fn missing_ends(&self) -> Vec<String> {
        let mut v = Vec::new();
        let mut missing = |c: runtime::ReaderCounts, service: &str, what: &str| {
            if !c.ended {
                v.push(format!("the end marker of {service} ({} {what} received)", c.received));
            }
        };
        missing(self.state.counts(), PlantState::SERVICE, "states");
        missing(self.command.counts(), ControllerCommand::SERVICE, "commands");
        missing(self.actuation.counts(), GateActuation::SERVICE, "actuations");
        v
    }

    fn all_ended(&self) -> bool {
        self.state.counts().ended && self.command.counts().ended && self.actuation.counts().ended
    }
}

/// Runs the monitor until every service's end marker, a termination signal or the loss
/// of a process; prints the report and writes the records and the summary.
pub fn run(args: &MonitorArgs) -> anyhow::Result<LoopEnd> {
    if !(args.poll_ms.is_finite() && args.poll_ms >= 0.1 && args.poll_ms <= 1000.0) {
        anyhow::bail!("--poll-ms = {}: must be between 0.1 and 1000 ms", args.poll_ms);
    }
    if !(args.live_every_s.is_finite() && args.live_every_s > 0.0) {
        anyhow::bail!("--live-every-s = {}: must be a positive number of seconds", args.live_every_s);
    }
    let scenario = args.stack.scenario()?;
    let clock = args.stack.clock;
    let stack = Stack::join(&args.stack.domain, NODE_MONITOR, clock)?;
    let mut r = Readers {
        fault: None,
        bus: stack.reader(16)?,
        link: stack.reader(16)?,
        state: stack.reader(MAX_READER_BUFFER)?,
        command: stack.reader(MAX_READER_BUFFER)?,
        actuation: stack.reader(MAX_READER_BUFFER)?,
    };
    let records = match &args.out {
        Some(dir) => Some(
            Records::start(dir, scenario.h_s())
                .with_context(|| format!("creating records in --out {}", dir.display()))?,
        ),
        None => None,
    };
    let record = |rec: Record| {
        if let Some(w) = &records {
            w.send(rec);
        }
    };
    let mut join = TraceJoin::default();
    let mut t = Tally {
        stats: RunStats::new(&scenario),
        to_gate: Latency::default(),
        to_plant: Latency::default(),
        jitter: Latency::default(),
        missed: 0,
        final_state: None,
        theta_final: None,
        plant_received: None,
        last_t_s: 0.0,
        last_z1: 0.0,
    };
    let mut fault = None;
    let mut fault_kind: Option<FaultKind> = None;
    let mut bus: Option<PlantBus> = None;
    let mut link: Option<protocol::messages::BridgeTraffic> = None;
    // A controller loss the run may go on through (`safety.restart_wait_s`, realtime).
    let restart_allowed = scenario.safety().restart_wait_s > 0.0 && clock == Clock::Realtime;
    let h_s = scenario.h_s();
    let mut last_command_tick: Option<u64> = None;
    let mut awaiting: Option<Option<FaultSummary>> = None;
    let mut writers_before_loss = 1u64;
    let mut restarts: Vec<RestartSummary> = Vec::new();
    // A silent plant (realtime): reported, and the run goes on when it does.
    // At least three drains: the monitor sees states in batches, one per drain.
    let stall_after = Duration::from_secs_f64(scenario.safety().stall_s.max(3.0 * args.poll_ms / 1e3));
    let mut silences = SilenceWatch::new(stall_after.as_nanos() as u64, (h_s * 1e9).round() as u64);
    let mut odd = Odd::default();
    let mut watch = Watch::new(&[NODE_PLANT, NODE_CONTROLLER, NODE_GATE], WATCH_EVERY).listing_every(WATCH_EVERY);
    let started = Instant::now();
    let mut last_live = Instant::now();
    let live_every = Duration::from_secs_f64(args.live_every_s.clamp(0.05, 1e6));

    let end = react(&[], Some(Duration::from_secs_f64(args.poll_ms / 1e3)), || -> anyhow::Result<Option<LoopEnd>> {
        while let Some(b) = r.bus.take()? {
            bus = Some(b);
        }
        while let Some(l) = r.link.take()? {
            link = Some(l);
        }
        if r.fault.is_none() && (watch.all_seen() || started.elapsed() >= PEERS_WAIT) {
            if !watch.all_seen() {
                eprintln!(
                    "monitor: warning: the {} not seen within {} s: a peer that leaves before it is seen is noticed only once a sample of the run arrives",
                    watch.unseen().join(", "),
                    PEERS_WAIT.as_secs()
                );
            }
            r.fault = Some(stack.reader(MAX_READER_BUFFER)?);
        }
        while let Some(f) = r.fault.as_mut().map(Reader::take).transpose()?.flatten() {
            if f.is_end() {
                continue;
            }
            if f.flags & FLAG_AWAITING_RESTART != 0 {
                eprintln!(
                    "monitor: the plant lost the controller at tick {}: it holds the safe action and waits for a restarted one",
                    f.tick
                );
                if awaiting.is_none() {
                    // The plant's notice can come before the monitor's own watch sees it.
                    watch.forget(NODE_CONTROLLER);
                    r.command.accept_new_writer();
                }
                awaiting = Some(Some(FaultSummary::of(&f)));
            } else {
                eprintln!("monitor: the plant reports a FAULT at tick {}", f.tick);
                fault = Some(FaultSummary::of(&f));
                fault_kind = FaultKind::from_code(f.kind).or(Some(FaultKind::DriverFailed));
            }
        }
        // Silences are measured between drains, each timed as it starts.
        let drain_ns = monotonic_ns();
        let mut got_state = false;
        while let Some(s) = r.state.take()? {
            got_state = true;
            watch.heard(NODE_PLANT);
            if clock == Clock::Realtime && !s.is_end() {
                let last_tick = s.flags & FLAG_LAST_TICK != 0;
                match silences.on_state(s.tick, s.publish_ns, s.lateness_ns, drain_ns, last_tick) {
                    Some(Notice::PlantStalled(st)) => {
                        eprintln!("monitor: the plant is back after {:.1} ms (its own stamps)", st.lasted_ms)
                    }
                    Some(Notice::MonitorLate(l)) => eprintln!(
                        "monitor: no state reached the monitor for {:.1} ms after tick {}, but the plant published on time: the monitor was late",
                        l.lasted_ms, l.after_tick
                    ),
                    _ => {}
                }
            }
            if s.is_end() {
                t.final_state = Some(FinalState { x1_rad: s.q_rad, x2_rad_s: s.q_dot_rad_s });
                t.plant_received = Some(s.actuations_received);
                t.missed = s.missed_deadlines;
                watch.ended(NODE_PLANT);
                join.end_states();
                continue;
            }
            if !(s.q_rad.is_finite() && s.q_dot_rad_s.is_finite()) {
                odd.non_finite_states += 1;
            }
            if clock == Clock::Realtime {
                t.jitter.record(s.lateness_ns);
                if s.actuation_received_ns != 0 {
                    t.to_plant.record(s.actuation_received_ns.saturating_sub(s.actuation_answers_ns));
                }
                t.missed = s.missed_deadlines;
            }
            join.push_state(&s);
            record(Record::State(s));
        }
        while let Some(c) = r.command.take()? {
            watch.heard(NODE_CONTROLLER);
            // The resume is the first command of a new writer: the lost controller's last
            // commands may still be queued when the loss is seen.
            let new_writer = r.command.writers() > writers_before_loss;
            if let (Some(notice), false, true) = (awaiting.as_ref(), c.is_end(), new_writer) {
                let last = last_command_tick.unwrap_or(0);
                let gap_ticks = c.tick.saturating_sub(last + 1);
                eprintln!(
                    "monitor: a restarted controller resumed at tick {} ({gap_ticks} ticks without a command)",
                    c.tick
                );
                restarts.push(RestartSummary {
                    last_command_tick: last,
                    resumed_at_tick: c.tick,
                    gap_ticks,
                    gap_s: gap_ticks as f64 * h_s,
                    plant_notice: notice.clone(),
                });
                awaiting = None;
                writers_before_loss = r.command.writers();
                watch.rewatch(NODE_CONTROLLER);
            }
            if !c.is_end() {
                last_command_tick = Some(c.tick);
            }
            if c.is_end() {
                t.theta_final = Some(c.theta_hat);
                watch.ended(NODE_CONTROLLER);
                continue;
            }
            if c.flags & FLAG_REJECTED != 0 {
                // ψ = 0 by contract, not a value of the law: counted, kept out of the figures.
                odd.commands_rejected += 1;
            } else {
                t.stats.record_tick(c.t_s, c.z1_rad, c.theta_hat);
            }
            t.last_t_s = c.t_s;
            t.last_z1 = c.z1_rad;
            join.push_command(&c);
            record(Record::Command(c));
        }
        while let Some(a) = r.actuation.take()? {
            watch.heard(NODE_GATE);
            if a.is_end() {
                watch.ended(NODE_GATE);
                join.end_actuations();
                continue;
            }
            if a.flags & FLAG_SAFE_ACTION != 0 {
                odd.safe_actions += 1;
            } else {
                t.stats.record_event(a.tick, a.u_nm);
            }
            if clock == Clock::Realtime {
                t.to_gate.record(a.publish_ns.saturating_sub(a.state_publish_ns));
            }
            join.push_event(a.tick, a.u_nm);
            record(Record::Actuation(a));
        }
        join.drain_ready(|row| record(Record::Row(*row)));
        record(Record::Batch);
        if last_live.elapsed() >= live_every && !args.quiet {
            last_live = Instant::now();
            let sv = r.services(None, &odd);
            let ticks = t.stats.ticks();
            let events = t.stats.events();
            eprintln!(
                "monitor: t {:7.3} s | ticks {:6} | events {:5} (saving {:5.1} %) | z1 {:+8.4}° | lost {} | stale {} | missed {}",
                t.last_t_s,
                ticks,
                events,
                if ticks > 0 { 100.0 * (1.0 - events as f64 / ticks as f64) } else { 0.0 },
                t.last_z1.to_degrees(),
                sv.state.lost + sv.command.lost + sv.actuation.lost,
                sv.state.stale + sv.command.stale + sv.actuation.stale,
                t.missed
            );
        }
        if clock == Clock::Realtime && !got_state && !r.state.counts().ended {
            let stopped = || watch.pid(NODE_PLANT).is_some_and(process_stopped);
            if let Some(Notice::Silent { after_tick, for_ns, stopped }) = silences.on_silence(drain_ns, stopped) {
                eprintln!(
                    "monitor: no state from the plant for {:.1} ms after tick {after_tick}{} (safety.stall_s = {} s)",
                    for_ns as f64 / 1e6,
                    if stopped { ": its process is stopped" } else { "" },
                    scenario.safety().stall_s
                );
            }
        }
        // The plant ended the run while the controller was lost: no command end will come.
        if r.all_ended() || (awaiting.is_some() && r.state.counts().ended) {
            return Ok(Some(LoopEnd::Finished));
        }
        match watch.check(&stack)? {
            Some(lost) if lost.peer == NODE_CONTROLLER && restart_allowed => {
                // The plant waits for a restarted controller: so does the monitor, whose
                // command reader takes the new one's stream from seq 0. If none comes,
                // the plant ends the run on the fault and its end marker ends ours.
                eprintln!("monitor: {lost}; the run may go on with a restarted controller");
                watch.forget(NODE_CONTROLLER);
                r.command.accept_new_writer();
                awaiting.get_or_insert(None);
                Ok(None)
            }
            other => Ok(other.map(LoopEnd::PeerLost)),
        }
    })?;

    // What is still waiting had no event (or state) that reached us.
    join.end_actuations();
    join.end_states();
    join.drain_ready(|row| record(Record::Row(*row)));
    let mut summary = t.stats.summary(t.theta_final, t.final_state);
    summary.services = Some(r.services(t.plant_received, &odd));
    if clock == Clock::Realtime {
        summary.realtime = Some(RealtimeFigures {
            latency_state_to_actuation_us: t.to_gate.percentiles(),
            latency_state_to_plant_us: t.to_plant.percentiles(),
            tick_jitter_us: t.jitter.percentiles(),
            missed_deadlines: t.missed,
        });
    }
    summary.interrupted = end == LoopEnd::Interrupted;
    summary.fault = fault;
    summary.restarts = restarts;
    // The plant's last bus report may still be queued (it goes out before the end marker).
    while let Ok(Some(b)) = r.bus.take() {
        bus = Some(b);
    }
    summary.bus = bus;
    // A bridge's last count goes out just before the end marker it hands on.
    while let Ok(Some(l)) = r.link.take() {
        link = Some(l);
    }
    summary.link = link;
    (summary.plant_stalls, summary.monitor_late) = silences.finish(monotonic_ns());
    if let LoopEnd::PeerLost(lost) = end {
        summary.incomplete = Some(format!("{lost}; never received: {}", r.missing_ends().join(", ")));
    }
    if let Some(w) = records {
        w.finish(&summary).context("writing the records in --out")?;
    }
    if let Some(p) = &args.summary {
        let text = serde_json::to_string_pretty(&summary)?;
        std::fs::write(p, text + "\n").with_context(|| format!("writing --summary {}", p.display()))?;
    }
    print!("{}", crate::report::render(&summary));
    println!("clock        {clock}, domain {}", args.stack.domain);
    // A run that ended on the plant's fault ends the monitor on it too: its host's
    // launcher reports the FAULT and exits non-zero, whichever host the plant is on.
    Ok(match (end, fault_kind) {
        (LoopEnd::Finished, Some(kind)) => LoopEnd::Fault(kind),
        (end, _) => end,
    })
}
