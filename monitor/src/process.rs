//! The monitor as a stack process: reads all three services, counts the traffic,
//! computes the trigger and tracking statistics with the same code as `sim`, prints a
//! live line and a report, and writes the run's records.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::Context;
use protocol::messages::{
    monotonic_ns, ControllerCommand, GateActuation, PlantBus, PlantFault, PlantState, Sample, CONTROLLER_COMMAND_BYTES,
    GATE_ACTUATION_BYTES, PLANT_STATE_BYTES,
};
use protocol::services::{Clock, MAX_READER_BUFFER, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, NODE_PLANT};
use runtime::cli::StackArgs;
use runtime::peers::{Watch, WATCH_EVERY};
use runtime::{react, LoopEnd, Reader, Stack};

use crate::records::{RecordError, RunRecorder};
use crate::state::{Effects, MonitorState, Odd, Record};
use crate::traffic::{ServiceCount, Services};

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
    /// Seconds between live status files (live.json in --out, read by `arm top`); 0: none
    #[arg(long, env = "ARM_STATUS_EVERY_S", default_value_t = 0.25, value_name = "S")]
    pub status_every_s: f64,
}

impl MonitorArgs {
    /// The monitor's own options, checked.
    fn check(&self) -> anyhow::Result<()> {
        if !(self.poll_ms.is_finite() && self.poll_ms >= 0.1 && self.poll_ms <= 1000.0) {
            anyhow::bail!("--poll-ms = {}: must be between 0.1 and 1000 ms", self.poll_ms);
        }
        if !(self.live_every_s.is_finite() && self.live_every_s > 0.0) {
            anyhow::bail!("--live-every-s = {}: must be a positive number of seconds", self.live_every_s);
        }
        if !(self.status_every_s.is_finite() && self.status_every_s >= 0.0) {
            anyhow::bail!(
                "--status-every-s = {}: must be 0 (no status) or a positive number of seconds",
                self.status_every_s
            );
        }
        Ok(())
    }
}

/// How long the monitor waits to learn its peers' processes before it opens its last
/// reader (which the plant waits for) anyway: the plant's own default wait.
const PEERS_WAIT: Duration = Duration::from_secs(10);

/// After the plant ended the run on a fault, how long the monitor waits for the other
/// end markers.
const FAULT_GRACE: Duration = Duration::from_secs(1);

/// How often the records reach the disk.
const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// The record writer runs on its own thread, so file I/O never delays the monitor's
/// draining of its queues (and the queues never back up into the control loop).
struct Records {
    dir: PathBuf,
    tx: mpsc::Sender<Record>,
    handle: std::thread::JoinHandle<Written>,
}

/// What the record writer leaves: the recorder, and the first write that failed (a full
/// or read-only disk). After a failure nothing more is written, and the monitor goes on
/// counting: the loop never waits for its disk.
struct Written {
    rec: RunRecorder,
    failed: Option<RecordError>,
}

impl Records {
    fn start(dir: &Path, h_s: f64, law: protocol::law::LawKind) -> Result<Self, RecordError> {
        let mut rec = RunRecorder::create(dir, h_s, law)?;
        let (tx, rx) = mpsc::channel::<Record>();
        let handle = std::thread::Builder::new()
            .name("records".into())
            .spawn(move || {
                // Everything received is on disk within FLUSH_EVERY, so a monitor killed
                // with -9 loses at most that (`recover` finishes the files).
                let mut flushed = Instant::now();
                let mut failed = None;
                loop {
                    let record = match rx.recv_timeout(FLUSH_EVERY.saturating_sub(flushed.elapsed())) {
                        Ok(r) => Some(r),
                        Err(mpsc::RecvTimeoutError::Timeout) => None,
                        Err(mpsc::RecvTimeoutError::Disconnected) => return Written { rec, failed },
                    };
                    if failed.is_some() {
                        continue;
                    }
                    let wrote = match record {
                        Some(Record::State(s, d)) => rec.state(&s, d),
                        Some(Record::Command(c, d)) => rec.command(&c, d),
                        Some(Record::Actuation(a, d)) => rec.actuation(&a, d),
                        Some(Record::Notice(n, d)) => rec.notice(&n, d),
                        Some(Record::Row(row)) => rec.trace_row(&row),
                        Some(Record::Batch) => rec.end_of_batch(),
                        None => Ok(()),
                    };
                    let wrote = wrote.and_then(|()| {
                        if flushed.elapsed() >= FLUSH_EVERY {
                            flushed = Instant::now();
                            rec.flush()
                        } else {
                            Ok(())
                        }
                    });
                    if let Err(e) = wrote {
                        eprintln!("monitor: writing the records: {e}; no more records are written, the run goes on");
                        failed = Some(e);
                    }
                }
            })
            .map_err(|source| RecordError::Io { path: dir.to_owned(), error: source })?;
        Ok(Self { dir: dir.to_owned(), tx, handle })
    }

    /// Queues a record; if the writer has failed, `finish` reports why.
    fn send(&self, r: Record) {
        let _ = self.tx.send(r);
    }

    /// Closes the records with `summary`; what could not be written is said in it
    /// (`records_lost`) and returned. A summary.json that cannot be written either is
    /// said on stderr with its path.
    fn finish(self, summary: &mut crate::Summary) -> anyhow::Result<Option<String>> {
        drop(self.tx);
        let Written { rec, failed } = self.handle.join().map_err(|_| anyhow::anyhow!("the record writer panicked"))?;
        let failed = match failed {
            None => rec.finish(summary).err(),
            Some(e) => {
                drop(rec);
                Some(e)
            }
        };
        let Some(e) = failed else { return Ok(None) };
        let why = format!("writing the records failed ({e}): they stop where it failed");
        summary.records_lost = Some(why.clone());
        let path = self.dir.join(crate::records::SUMMARY_JSON);
        if let Err(e) = std::fs::write(&path, serde_json::to_string_pretty(summary)? + "\n") {
            let _ = std::fs::remove_file(&path);
            eprintln!("monitor: {}: {e}; the report below is the only copy of the run's figures", path.display());
        }
        Ok(Some(why))
    }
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
    notices: Reader<protocol::live::ReferenceNotice>,
    bus_last: Option<PlantBus>,
    link_last: Option<protocol::messages::BridgeTraffic>,
    /// When the plant's fault record arrived, CLOCK_MONOTONIC ns.
    fault_seen_ns: Option<u64>,
    /// Command writers the reader had taken before the controller was lost.

    /// When the last drain started (CLOCK_MONOTONIC ns): silences are measured between
    /// drains, each timed as it starts.
    drain_ns: u64,
}

impl Readers {
    /// The plant waits for the fault reader before tick 0: it opens once the watch knows
    /// every peer's process, so no peer can leave before the monitor could see it go.
    fn open_fault_reader_once_peers_are_known(
        &mut self,
        stack: &Stack,
        watch: &Watch,
        started: Instant,
    ) -> anyhow::Result<()> {
        // Across hosts the bridge here is the writer, and opens its ports only once this
        // host's side (this reader among it) is ready: it cannot be waited for.
        let bridged = [NODE_PLANT, NODE_CONTROLLER, NODE_GATE].iter().any(|p| watch.beyond_bridge(p));
        let writers = bridged || (self.state.has_writer() && self.command.has_writer() && self.actuation.has_writer());
        if self.fault.is_some() || !((watch.all_seen() && writers) || started.elapsed() >= PEERS_WAIT) {
            return Ok(());
        }
        // Made again now that every writer is there, and before the plant may start (it
        // waits for the fault reader below): a reader made while its writer was being
        // made was seen to receive nothing from it at all (about 1 short run in 100).
        if !bridged {
            self.state.resubscribe()?;
            self.command.resubscribe()?;
            self.actuation.resubscribe()?;
        }
        if !watch.all_seen() {
            eprintln!(
                "monitor: warning: the {} not seen within {} s: a peer that leaves before it is seen is noticed only once a sample of the run arrives",
                watch.unseen().join(", "),
                PEERS_WAIT.as_secs()
            );
        }
        self.fault = Some(stack.reader(MAX_READER_BUFFER)?);
        Ok(())
    }

    /// Takes everything queued into `m`; whether a state came.
    fn drain(&mut self, m: &mut MonitorState, fx: &mut Effects) -> anyhow::Result<bool> {
        while let Some(b) = self.bus.take()? {
            self.bus_last = Some(b);
        }
        while let Some(l) = self.link.take()? {
            self.link_last = Some(l);
        }
        while let Some(f) = self.fault.as_mut().map(Reader::take).transpose()?.flatten() {
            self.fault_seen_ns.get_or_insert_with(monotonic_ns);
            m.on_fault(&f, fx);
        }
        self.drain_ns = monotonic_ns();
        m.begin_drain(self.drain_ns);
        // Before the commands: a notice goes out before the command of its tick.
        while let Some(n) = self.notices.take()? {
            m.on_notice(&n, self.notices.writers(), fx);
        }
        let mut got_state = false;
        while let Some(s) = self.state.take()? {
            got_state = true;
            m.on_state(&s, self.drain_ns, fx);
        }
        while let Some(c) = self.command.take()? {
            m.on_command(&c, self.command.writers(), fx);
        }
        while let Some(a) = self.actuation.take()? {
            m.on_actuation(&a, fx);
        }
        Ok(got_state)
    }

    /// The monitor's readers of every service (the fault's, once the peers are known).
    fn open(stack: &Stack) -> anyhow::Result<Self> {
        Ok(Readers {
            fault: None,
            bus: stack.reader(16)?,
            link: stack.reader(16)?,
            state: stack.reader(MAX_READER_BUFFER)?,
            command: stack.reader(MAX_READER_BUFFER)?,
            actuation: stack.reader(MAX_READER_BUFFER)?,
            notices: stack.reader(MAX_READER_BUFFER)?,
            bus_last: None,
            link_last: None,
            fault_seen_ns: None,
            drain_ns: 0,
        })
    }

    /// Waits up to `wait` for the plant's fault record, if none came yet.
    fn await_fault(&mut self, m: &mut MonitorState, fx: &mut Effects, wait: Duration) -> anyhow::Result<()> {
        let until = Instant::now() + wait;
        while self.fault_seen_ns.is_none() && Instant::now() < until {
            if let Some(f) = self.fault.as_mut().map(Reader::take).transpose()?.flatten() {
                self.fault_seen_ns = Some(monotonic_ns());
                m.on_fault(&f, fx);
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(())
    }

    /// The run is over: the last bus and link reports (they go out just before the end
    /// markers), the traffic, and what never came.
    fn close(&mut self, summary: &mut crate::Summary, end: LoopEnd) {
        while let Ok(Some(b)) = self.bus.take() {
            self.bus_last = Some(b);
        }
        while let Ok(Some(l)) = self.link.take() {
            self.link_last = Some(l);
        }
        summary.bus = self.bus_last;
        summary.link = self.link_last;
        summary.interrupted = end == LoopEnd::Interrupted;
        if let LoopEnd::PeerLost(lost) = end {
            summary.incomplete = Some(format!("{lost}; never received: {}", self.missing_ends().join(", ")));
        }
    }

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

    /// Whether `peer`'s stream has its end marker.
    fn ended(&self, peer: &str) -> bool {
        match peer {
            NODE_PLANT => self.state.counts().ended,
            NODE_CONTROLLER => self.command.counts().ended,
            NODE_GATE => self.actuation.counts().ended,
            _ => false,
        }
    }

    fn all_ended(&self) -> bool {
        self.state.counts().ended && self.command.counts().ended && self.actuation.counts().ended
    }
}

/// Runs the monitor until every service's end marker, a termination signal or the loss
/// of a process; prints the report and writes the records and the summary.
pub fn run(args: &MonitorArgs) -> anyhow::Result<LoopEnd> {
    run_recording(args).map(|(end, _)| end)
}

/// [`run`], and what of the records could not be written (a full or read-only disk).
pub fn run_recording(args: &MonitorArgs) -> anyhow::Result<(LoopEnd, Option<String>)> {
    args.check()?;
    let scenario = args.stack.scenario()?;
    let clock = args.stack.clock;
    let stack = Stack::join(&args.stack.domain, NODE_MONITOR, clock)?;
    let mut r = Readers::open(&stack)?;
    let started_ns = monotonic_ns();
    let records = match &args.out {
        Some(dir) => Some(
            Records::start(dir, scenario.h_s(), scenario.controller().law)
                .with_context(|| format!("creating records in --out {}", dir.display()))?,
        ),
        None => None,
    };
    // A silent plant (realtime): reported, and the run goes on when it does.
    // At least three drains: the monitor sees states in batches, one per drain.
    let stall_after = Duration::from_secs_f64(scenario.safety().stall_s.max(3.0 * args.poll_ms / 1e3));
    let mut m = MonitorState::new(&scenario, clock, stall_after.as_nanos() as u64);
    let mut lp = Loop {
        watch: Watch::new(&[NODE_PLANT, NODE_CONTROLLER, NODE_GATE], WATCH_EVERY).listing_every(WATCH_EVERY),
        started: Instant::now(),
        last_live: Instant::now(),
        live_every: Duration::from_secs_f64(args.live_every_s.clamp(0.05, 1e6)),
        quiet: args.quiet,
        stall_s: scenario.safety().stall_s,
        // A controller loss the run may go on through (`safety.restart_wait_s`, realtime).
        restart_allowed: scenario.safety().restart_wait_s > 0.0 && clock == Clock::Realtime,
        fault_ended_at: None,
        stopped_here: None,
        status: StatusWriter::new(args),
    };
    let end = react(&[], Some(Duration::from_secs_f64(args.poll_ms / 1e3)), || {
        let mut fx = Effects::default();
        let step = lp.step(&stack, &mut r, &mut m, &mut fx);
        carry_out(fx, &mut lp.watch, &mut r, records.as_ref());
        step
    })?;

    let mut fx = Effects::default();
    // A loop peer the watch saw go: the plant saw it too, and its fault record (the
    // cause's first witness) is a moment behind.
    if matches!(&end, LoopEnd::PeerLost(l) if l.peer != NODE_PLANT) {
        r.await_fault(&mut m, &mut fx, FAULT_RECORD_WAIT)?;
    }
    let (plant_received, odd) = (m.plant_received, m.odd);
    let history = m.history().clone();
    let (mut summary, fault_kind) = m.finish(monotonic_ns(), &mut fx);
    carry_out(fx, &mut lp.watch, &mut r, records.as_ref());
    summary.services = Some(r.services(plant_received, &odd));
    r.close(&mut summary, end);
    let mut seen = witnesses(args.out.as_deref(), &end, r.fault_seen_ns, started_ns);
    seen.stopped_here = lp.stopped_here.map(str::to_owned);
    crate::cause::settle(&mut summary, seen);
    summary.manifest = args.out.as_deref().and_then(crate::manifest::Manifest::read);
    let records_lost = match records {
        Some(w) => w.finish(&mut summary)?,
        None => None,
    };
    if let Some(w) = &mut lp.status {
        w.write(summary.clone(), history, true);
    }
    if let Some(p) = &args.summary {
        let text = serde_json::to_string_pretty(&summary)?;
        std::fs::write(p, text + "\n").with_context(|| format!("writing --summary {}", p.display()))?;
    }
    print!("{}", crate::report::render(&summary));
    println!("clock        {clock}, domain {}", args.stack.domain);
    // A run that ended on the plant's fault ends the monitor on it too: its host's
    // launcher reports the FAULT and exits non-zero, whichever host the plant is on.
    let end = match (end, fault_kind) {
        (LoopEnd::Finished, Some(kind)) => LoopEnd::Fault(kind),
        (end, _) => end,
    };
    Ok((end, records_lost))
}

/// What the monitor knows of the run's cause besides its summary. The launcher's account
/// of a death is in the records directory; after a lost peer it may come a moment after
/// the monitor's own watch saw the loss, so the monitor waits for it briefly. One from
/// before this monitor started is a past run's.
fn witnesses(
    out: Option<&Path>,
    end: &LoopEnd,
    fault_seen_ns: Option<u64>,
    started_ns: u64,
) -> crate::cause::Witnesses {
    let lost = match end {
        LoopEnd::PeerLost(l) => {
            let words = l.to_string();
            let how = words.strip_prefix(&format!("the {} ", l.peer)).unwrap_or(&words).to_owned();
            Some((l.peer.to_owned(), how))
        }
        _ => None,
    };
    let wait = if lost.is_some() { Duration::from_millis(500) } else { Duration::ZERO };
    let launcher = out.and_then(|dir| crate::cause::LauncherCause::read(dir, wait)).filter(|l| l.seen_ns >= started_ns);
    crate::cause::Witnesses { fault_seen_ns, launcher, lost, stopped_here: None }
}

/// The monitor loop's own state: the peer watch and the live line.
/// How long the monitor waits for the plant's fault record after its own watch lost a
/// loop peer: the plant sees the loss within its 20 ms watch and publishes at once.
const FAULT_RECORD_WAIT: Duration = Duration::from_millis(200);

struct Loop {
    watch: Watch,
    started: Instant,
    last_live: Instant,
    live_every: Duration,
    quiet: bool,
    stall_s: f64,
    restart_allowed: bool,
    /// When the plant's end marker came after its fault record.
    fault_ended_at: Option<Instant>,
    /// After the plant's fault record: the controller or gate of this host seen stopped
    /// (the plant names "the controller or the gate" when the link hides which).
    stopped_here: Option<&'static str>,
    status: Option<StatusWriter>,
}

/// The live status file ([`crate::status`]), written every `every` while the run goes on.
struct StatusWriter {
    dir: PathBuf,
    every: Duration,
    at: Instant,
    domain: String,
    clock: Clock,
}

impl StatusWriter {
    fn new(args: &MonitorArgs) -> Option<Self> {
        let dir = args.out.clone().filter(|_| args.status_every_s > 0.0)?;
        Some(Self {
            dir,
            every: Duration::from_secs_f64(args.status_every_s),
            at: Instant::now(),
            domain: args.stack.domain.clone(),
            clock: args.stack.clock,
        })
    }

    fn due(&self) -> bool {
        self.at.elapsed() >= self.every
    }

    /// Writes one status; a failure is said once, and no status is written after it.
    fn write(&mut self, summary: crate::Summary, history: crate::status::History, ended: bool) {
        self.at = Instant::now();
        let status = crate::status::LiveStatus {
            domain: self.domain.clone(),
            clock: self.clock.to_string(),
            monitor_pid: std::process::id(),
            written_unix_ms: runtime::files::unix_ms(),
            ended,
            summary,
            history,
        };
        if let Err(e) = status.write(&self.dir) {
            eprintln!(
                "monitor: writing {} into {}: {e}; no more live status",
                crate::status::STATUS_FILE,
                self.dir.display()
            );
            self.every = Duration::MAX;
        }
    }
}

impl Loop {
    /// One wake: drain every reader into the state, say the live line, judge the silence
    /// and the peers.
    fn step(
        &mut self,
        stack: &Stack,
        r: &mut Readers,
        m: &mut MonitorState,
        fx: &mut Effects,
    ) -> anyhow::Result<Option<LoopEnd>> {
        r.open_fault_reader_once_peers_are_known(stack, &self.watch, self.started)?;
        let got_state = r.drain(m, fx)?;
        m.end_of_batch(fx);
        // The watch learns of this drain's end markers before it looks at the peers.
        watch_effects(fx, &mut self.watch, r);
        if self.last_live.elapsed() >= self.live_every && !self.quiet {
            self.last_live = Instant::now();
            let sv = r.services(None, &m.odd);
            let (t, ticks, events, saving, z1_deg, missed) = m.live();
            fx.lines.push(format!(
                "t {t:7.3} s | ticks {ticks:6} | events {events:5} (saving {saving:5.1} %) | z1 {z1_deg:+8.4}° | lost {} | stale {} | missed {missed}",
                sv.state.lost + sv.command.lost + sv.actuation.lost,
                sv.state.stale + sv.command.stale + sv.actuation.stale,
            ));
        }
        if let Some(w) = self.status.as_mut().filter(|w| w.due()) {
            let mut summary = m.snapshot();
            summary.services = Some(r.services(m.plant_received, &m.odd));
            (summary.bus, summary.link) = (r.bus_last, r.link_last);
            w.write(summary, m.history().clone(), false);
        }
        if r.fault_seen_ns.is_some() && self.stopped_here.is_none() {
            let watch = &self.watch;
            self.stopped_here =
                [NODE_CONTROLLER, NODE_GATE].into_iter().find(|p| watch.process(p).is_some_and(|p| p.stopped()));
        }
        if !got_state && !r.state.counts().ended {
            let watch = &self.watch;
            let stopped = || watch.process(NODE_PLANT).is_some_and(|p| p.stopped());
            fx.lines.extend(m.on_silence(r.drain_ns, self.stall_s, stopped));
        }
        // The plant ended the run while the controller was lost: no command end will come.
        if r.all_ended() || (m.awaiting_restart() && r.state.counts().ended) {
            return Ok(Some(LoopEnd::Finished));
        }
        // The plant ended the run on its fault: a stopped controller or gate (the fault's
        // own cause, perhaps on another host) may never send its end marker.
        if r.fault_seen_ns.is_some() && r.state.counts().ended {
            let since = *self.fault_ended_at.get_or_insert_with(Instant::now);
            if since.elapsed() >= FAULT_GRACE {
                fx.lines.push(format!(
                    "the plant ended the run on its fault; {} did not come within {} s: finishing with what arrived",
                    r.missing_ends().join(", "),
                    FAULT_GRACE.as_secs_f64()
                ));
                return Ok(Some(LoopEnd::Finished));
            }
        }
        let lost = match self.watch.check(stack)? {
            // What the peer sent before it left (its end marker among it) may have come
            // after this wake's drain: taken first, it is no loss.
            Some(lost) => {
                if drained_its_end(r, m, fx, &mut self.watch, lost.peer)? {
                    return Ok(r.all_ended().then_some(LoopEnd::Finished));
                }
                Some(lost)
            }
            None => None,
        };
        match lost {
            Some(lost) if lost.peer == NODE_CONTROLLER && self.restart_allowed => {
                // The plant waits for a restarted controller: so does the monitor, whose
                // command reader takes the new one's stream from seq 0. If none comes,
                // the plant ends the run on the fault and its end marker ends ours.
                fx.lines.push(format!("{lost}; the run may go on with a restarted controller"));
                fx.await_new_controller = true;
                m.on_controller_lost();
                Ok(None)
            }
            other => Ok(other.map(LoopEnd::PeerLost)),
        }
    }
}

/// Drains once more for a peer the watch saw go; whether its end marker was there.
fn drained_its_end(
    r: &mut Readers,
    m: &mut MonitorState,
    fx: &mut Effects,
    watch: &mut Watch,
    peer: &str,
) -> anyhow::Result<bool> {
    r.drain(m, fx)?;
    m.end_of_batch(fx);
    watch_effects(fx, watch, r);
    Ok(r.ended(peer))
}

/// Carries out what the state asked of the peer watch and the command reader.
fn watch_effects(fx: &mut Effects, watch: &mut Watch, r: &mut Readers) {
    for p in fx.heard.drain(..) {
        watch.heard(p);
    }
    for p in fx.ended.drain(..) {
        watch.ended(p);
    }
    if std::mem::take(&mut fx.await_new_controller) {
        watch.forget(NODE_CONTROLLER);
        r.command.accept_new_writer();
        r.notices.accept_new_writer();
    }
    if std::mem::take(&mut fx.rewatch_controller) {
        watch.rewatch(NODE_CONTROLLER);
    }
}

/// Carries out what the state asked for.
fn carry_out(mut fx: Effects, watch: &mut Watch, r: &mut Readers, records: Option<&Records>) {
    for line in fx.lines.drain(..) {
        eprintln!("monitor: {line}");
    }
    watch_effects(&mut fx, watch, r);
    if let Some(w) = records {
        for rec in fx.records {
            w.send(rec);
        }
    }
}
