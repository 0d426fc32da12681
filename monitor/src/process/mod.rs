//! The monitor as a stack process: reads all three services, counts the traffic,
//! computes the trigger and tracking statistics with the same code as `sim`, prints a
//! live line and a report, and writes the run's records.
//!
//! `writer` holds the two writers (the records thread and the live status file),
//! `readers` the monitor's readers of every service, `wake` one wake of its loop.

mod readers;
mod wake;
mod writer;

use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::{Duration, Instant};

use anyhow::Context;
use protocol::messages::monotonic_ns;
use protocol::Scenario;
use protocol::services::{Clock, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, NODE_PLANT};
use runtime::cli::StackArgs;
use runtime::peers::{Watch, WATCH_EVERY};
use runtime::{each_joint, react, LoopEnd, Stack};

use crate::state::{Effects, MonitorState};

use readers::Readers;
use wake::{carry_out, Loop};
use writer::{Records, RecordsWriter, StatusWriter};

/// The stack's monitor: counts every service's samples, computes the trigger and tracking
/// statistics (the same code as `sim`), prints a live line and a final report.
#[derive(Debug, Clone, clap::Parser)]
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
    #[command(flatten)]
    pub joints: runtime::cli::JointsArgs,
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

/// Runs the monitor until every service's end marker, a termination signal or the loss
/// of a process; prints the report and writes the records and the summary.
pub fn run(args: &MonitorArgs) -> anyhow::Result<LoopEnd> {
    run_recording(args).map(|(end, _)| end)
}

/// [`run`], and what of the records could not be written (a full or read-only disk).
pub fn run_recording(args: &MonitorArgs) -> anyhow::Result<(LoopEnd, Option<String>)> {
    args.check()?;
    let scenario = args.stack.scenario()?;
    let (records, writer) = start_records(args.out.iter().map(|dir| (dir.clone(), &scenario)))?;
    let mut m = JointMonitor::open(args, &scenario, "monitor".into(), records.into_iter().next())?;
    let end = react(&[], Some(Duration::from_secs_f64(args.poll_ms / 1e3)), || {
        let step = m.wake();
        writer.as_ref().inspect(|w| w.hand_over());
        step
    })?;
    let (end, records_lost, report) = m.finish(end)?;
    print!("{report}");
    Ok((end, records_lost))
}

/// Runs one monitor for every joint of a chain, each joint on its own domain with its
/// records in `--out`'s `joint-ID/` (its report there in `report.txt`): one wake for all
/// every `--poll-ms`. Ends once every joint has ended (the worst joint's end; what of any
/// joint's records could not be written) or on a termination signal.
pub fn run_chain(args: &MonitorArgs) -> anyhow::Result<(LoopEnd, Option<String>)> {
    args.check()?;
    let (chain, domains) = args.stack.chain(&args.joints)?;
    // One record writer for every joint's records.
    let dirs = args.out.iter().flat_map(|dir| chain.joints.iter().map(|j| (dir.join(j.dir_name()), &j.scenario)));
    let (records, writer) = start_records(dirs)?;
    let mut records = records.into_iter();
    let mut served = Vec::with_capacity(domains.len());
    for (joint, domain) in chain.joints.iter().zip(&domains) {
        let mut one = args.clone();
        one.stack.domain.clone_from(domain);
        one.out = args.out.as_ref().map(|dir| dir.join(joint.dir_name()));
        one.summary = None;
        let who = format!("monitor: {}", joint.name);
        served.push(JointMonitor::open(&one, &joint.scenario, who, records.next())?);
    }
    let mut ends: Vec<Option<LoopEnd>> = vec![None; served.len()];
    let mut records_lost = None;
    let interval = Some(Duration::from_secs_f64(args.poll_ms / 1e3));
    let end = react(&[], interval, || {
        let step = each_joint(&mut served, &mut ends, |_, _| {}, JointMonitor::wake);
        // Every joint's records of this wake, in one hand-over.
        writer.as_ref().inspect(|w| w.hand_over());
        step
    })?;
    // Each joint's records closed in the chain's order: the ones that ended, with their
    // end; the others (an interrupt) with the run's.
    for (i, m) in served.into_iter().enumerate() {
        let (_, lost, report) = m.finish(ends[i].unwrap_or(end))?;
        if let Some(dir) = &args.out {
            let path = dir.join(chain.joints[i].dir_name()).join(REPORT_TXT);
            std::fs::write(&path, report).with_context(|| format!("writing {}", path.display()))?;
        }
        records_lost = records_lost.or(lost);
    }
    Ok((end, records_lost))
}

/// The records of each (directory, scenario), and the one writer of all of them, which the
/// monitor's loop hands each wake's records once (None: no records).
fn start_records<'a>(
    runs: impl Iterator<Item = (PathBuf, &'a Scenario)>,
) -> anyhow::Result<(Vec<Records>, Option<Rc<RecordsWriter>>)> {
    let runs: Vec<_> = runs.map(|(dir, s)| (dir, s.h_s(), s.controller().law)).collect();
    if runs.is_empty() {
        return Ok((Vec::new(), None));
    }
    let records = RecordsWriter::start(&runs).with_context(|| {
        let dirs: Vec<_> = runs.iter().map(|r| r.0.display().to_string()).collect();
        format!("creating records in --out {}", dirs.join(", "))
    })?;
    let writer = records.first().map(Records::shared_writer);
    Ok((records, writer))
}

/// A chain joint's report, in its records directory.
pub const REPORT_TXT: &str = "report.txt";

/// One stack's monitor (one joint's of a chain): its node's readers, its state, its
/// records and its loop's own state.
struct JointMonitor {
    args: MonitorArgs,
    stack: Stack,
    r: Readers,
    m: MonitorState,
    lp: Loop,
    records: Option<Records>,
    started_ns: u64,
}

impl JointMonitor {
    fn open(args: &MonitorArgs, scenario: &Scenario, who: String, records: Option<Records>) -> anyhow::Result<Self> {
        let clock = args.stack.clock;
        let stack = Stack::join(&args.stack.domain, NODE_MONITOR, clock)?;
        let r = Readers::open(&stack)?;
        let started_ns = monotonic_ns();
        // A silent plant (realtime): reported, and the run goes on when it does.
        // At least three drains: the monitor sees states in batches, one per drain.
        let stall_after = Duration::from_secs_f64(scenario.safety().stall_s.max(3.0 * args.poll_ms / 1e3));
        let m = MonitorState::new(scenario, clock, stall_after.as_nanos() as u64);
        let lp = Loop {
            who,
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
        Ok(Self { args: args.clone(), stack, r, m, lp, records, started_ns })
    }

    /// One wake of the loop: drain, judge, carry out.
    fn wake(&mut self) -> anyhow::Result<Option<LoopEnd>> {
        let mut fx = Effects::default();
        let step = self.lp.step(&self.stack, &mut self.r, &mut self.m, &mut fx);
        carry_out(fx, &self.lp.who, &mut self.lp.watch, &mut self.r, self.records.as_ref());
        step
    }

    /// The run's end: the summary settled, the records and the status closed, the
    /// summary file written; the end as the launcher reads it, what of the records could
    /// not be written, and the report.
    fn finish(self, end: LoopEnd) -> anyhow::Result<(LoopEnd, Option<String>, String)> {
        let Self { args, stack: _stack, mut r, mut m, mut lp, records, started_ns } = self;
        let mut fx = Effects::default();
        // A loop peer the watch saw go: the plant saw it too, and its fault record (the
        // cause's first witness) is a moment behind.
        if matches!(&end, LoopEnd::PeerLost(l) if l.peer != NODE_PLANT) {
            r.await_fault(&mut m, &mut fx, FAULT_RECORD_WAIT)?;
        }
        let (plant_received, odd) = (m.plant_received, m.odd);
        let history = m.history().clone();
        let (mut summary, fault_kind) = m.finish(monotonic_ns(), &mut fx);
        carry_out(fx, &lp.who, &mut lp.watch, &mut r, records.as_ref());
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
        let report = format!(
            "{}clock        {}, domain {}\n",
            crate::report::render(&summary),
            args.stack.clock,
            args.stack.domain
        );
        // A run that ended on the plant's fault ends the monitor on it too: its host's
        // launcher reports the FAULT and exits non-zero, whichever host the plant is on.
        let end = match (end, fault_kind) {
            (LoopEnd::Finished, Some(kind)) => LoopEnd::Fault(kind),
            (end, _) => end,
        };
        Ok((end, records_lost, report))
    }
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
/// How long the monitor waits for the plant's fault record after its own watch lost a
/// loop peer: the plant sees the loss within its 20 ms watch and publishes at once.
const FAULT_RECORD_WAIT: Duration = Duration::from_millis(200);
