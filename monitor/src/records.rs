//! The records of a run, written by `sim --out` and by the monitor alike:
//! `trace.csv` (one row per tick), `events.csv` (one row per event), `run.mcap` (one
//! channel per service, JSON messages with JSON schemas, for Foxglove or PlotJuggler) and
//! `summary.json`.

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use protocol::law::{LawKind, LAW_SLOTS};
use protocol::messages::{ControllerCommand, GateActuation, PlantState};
use protocol::services::{CONTROLLER_COMMAND, GATE_ACTUATION, PLANT_STATE};
use serde::{Deserialize, Serialize};

use crate::summary::Summary;

/// The CSV header, in column order (serde writes the fields in declaration order).
pub const TRACE_HEADER: &str =
    "t_s,x1_rad,x2_rad_s,yd_rad,yd_dot_rad_s,z1_rad,z2_rad_s,alpha1_rad_s,psi_nm,u_nm,theta_hat,event";

/// The trace's header for `law`: [`TRACE_HEADER`] with the law's slot names in the columns
/// of z2, α1 and θ̂ (the paper's law: [`TRACE_HEADER`] itself). The psi_nm column sits
/// between slots 1 and 2, where it always has.
pub fn trace_header(law: LawKind) -> [&'static str; 12] {
    let [a, b, c] = law.slots().map(|s| s.name);
    ["t_s", "x1_rad", "x2_rad_s", "yd_rad", "yd_dot_rad_s", "z1_rad", a, b, "psi_nm", "u_nm", c, "event"]
}

/// A trace row as its columns read, by position (the slot columns are named by the law).
type TraceColumns = (f64, f64, f64, f64, f64, f64, f64, f64, f64, f64, f64, u8);

/// One tick: values at the tick, the law's slots (θ̂ before its update for the paper's
/// law), u after the gate's decision.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(from = "TraceColumns")]
pub struct TickRecord {
    pub t_s: f64,
    pub x1_rad: f64,
    pub x2_rad_s: f64,
    pub yd_rad: f64,
    pub yd_dot_rad_s: f64,
    pub z1_rad: f64,
    /// The law's diagnostics ([`LawKind::slots`]).
    pub slots: [f64; LAW_SLOTS],
    pub psi_nm: f64,
    pub u_nm: f64,
    /// 1 on ticks where the gate sent, else 0.
    pub event: u8,
}

impl From<TraceColumns> for TickRecord {
    fn from(c: TraceColumns) -> Self {
        let (t_s, x1_rad, x2_rad_s, yd_rad, yd_dot_rad_s, z1_rad, s0, s1, psi_nm, u_nm, s2, event) = c;
        Self { t_s, x1_rad, x2_rad_s, yd_rad, yd_dot_rad_s, z1_rad, slots: [s0, s1, s2], psi_nm, u_nm, event }
    }
}

impl TickRecord {
    /// The row of one tick: the state `x` the command answered, the command's values, the
    /// torque held after the gate's decision. The one constructor of a row, for the
    /// monitor's join and the in-process reference alike.
    pub fn new(x: (f64, f64), c: &ControllerCommand, u_nm: f64, event: bool) -> Self {
        Self {
            t_s: c.t_s,
            x1_rad: x.0,
            x2_rad_s: x.1,
            yd_rad: c.yd_rad,
            yd_dot_rad_s: c.yd_dot_rad_s,
            z1_rad: c.z1_rad,
            slots: c.slots,
            psi_nm: c.psi_nm,
            u_nm,
            event: event as u8,
        }
    }
}

/// Decimals that write every multiple of `h_s` exactly: 3 for 1 ms, 5 for 0.25 ms (at
/// most 9, a nanosecond).
pub fn time_decimals(h_s: f64) -> usize {
    (0..=9)
        .find(|&d| {
            let scaled = h_s * 10f64.powi(d as i32);
            (scaled - scaled.round()).abs() < 1e-6 * scaled.max(1.0)
        })
        .unwrap_or(9)
}

/// A time in the records: fixed decimals (no float noise: `0.004`, never
/// `0.003999999999997783`).
fn fixed(t_s: f64, decimals: usize) -> String {
    format!("{t_s:.decimals$}")
}

fn shortest(v: f64) -> String {
    ryu::Buffer::new().format(v).to_owned()
}

/// Writes trace rows as CSV with the law's [`trace_header`]: `t_s` in fixed decimals chosen from
/// the sample period, every other float in shortest round-trip form (bit for bit).
pub struct TraceWriter<W: std::io::Write> {
    csv: csv::Writer<W>,
    decimals: usize,
    header: Option<[&'static str; 12]>,
}

impl<W: std::io::Write> TraceWriter<W> {
    /// A trace of a run of `law` with sample period `h_s`.
    pub fn new(w: W, h_s: f64, law: LawKind) -> Self {
        Self {
            csv: csv::WriterBuilder::new().has_headers(false).from_writer(w),
            decimals: time_decimals(h_s),
            header: Some(trace_header(law)),
        }
    }
    pub fn write(&mut self, r: &TickRecord) -> Result<(), csv::Error> {
        if let Some(header) = self.header.take() {
            self.csv.write_record(header)?;
        }
        self.csv.write_record([
            fixed(r.t_s, self.decimals),
            shortest(r.x1_rad),
            shortest(r.x2_rad_s),
            shortest(r.yd_rad),
            shortest(r.yd_dot_rad_s),
            shortest(r.z1_rad),
            shortest(r.slots[0]),
            shortest(r.slots[1]),
            shortest(r.psi_nm),
            shortest(r.u_nm),
            shortest(r.slots[2]),
            r.event.to_string(),
        ])
    }
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.csv.flush()
    }
}

/// One row of `events.csv`, and one message of the records' derived channel
/// [`EVENTS_TOPIC`] in run.mcap.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct EventRow {
    /// 0 for the first event (at t = 0).
    pub event_index: u64,
    pub tick: u64,
    pub t_s: f64,
    /// The torque sent, N·m.
    pub u_nm: f64,
    /// t_k − t_(k−1) = (k − k_prev)·h, s; empty for the first event.
    pub interval_s: Option<f64>,
}

impl EventRow {
    /// The row of event `a`, which came after the event at tick `previous` (None: it is
    /// the first), in a run with sample period `h_s`.
    pub fn of(a: &GateActuation, previous: Option<u64>, h_s: f64) -> Self {
        Self {
            event_index: a.event_index,
            tick: a.tick,
            t_s: a.t_s,
            u_nm: a.u_nm,
            interval_s: previous.map(|k| a.tick.saturating_sub(k) as f64 * h_s),
        }
    }
}

/// A JSON channel of the records: its topic, schema name and JSON schema.
pub type JsonChannel = (&'static str, &'static str, Vec<u8>);

/// The JSON channels of the records, in order (state, command, actuation, events): each
/// one's topic, schema name and JSON schema. `run.mcap` holds them, and the live viewer
/// serves the same, so one Foxglove layout shows both.
pub fn json_channels() -> Result<[JsonChannel; 4], serde_json::Error> {
    Ok([
        (PLANT_STATE, "ArmPlantState", serde_json::to_vec(&schemars::schema_for!(PlantState))?),
        (CONTROLLER_COMMAND, "ArmControllerCommand", serde_json::to_vec(&schemars::schema_for!(ControllerCommand))?),
        (GATE_ACTUATION, "ArmGateActuation", serde_json::to_vec(&schemars::schema_for!(GateActuation))?),
        (EVENTS_TOPIC, "ArmEventRow", serde_json::to_vec(&schemars::schema_for!(EventRow))?),
    ])
}

/// The MCAP channel of the events as rows (with their interval), derived by the
/// recorder from arm/gate/actuation, so a viewer can plot the inter-event time.
pub const EVENTS_TOPIC: &str = "arm/records/events";

/// The header of `events.csv`.
pub const EVENTS_HEADER: &str = "event_index,tick,t_s,u_nm,interval_s";

/// Why a record could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Creating or writing a file.
    #[error("{path}: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    /// Writing a CSV row.
    #[error("{path}: {error}")]
    Csv { path: PathBuf, error: csv::Error },
    /// Writing the MCAP file.
    #[error("{path}: {error}")]
    Mcap { path: PathBuf, error: mcap::McapError },
    /// Encoding a message or the summary as JSON.
    #[error("encoding JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// File names inside a records directory.
pub const TRACE_CSV: &str = "trace.csv";
pub const EVENTS_CSV: &str = "events.csv";
pub const RUN_MCAP: &str = "run.mcap";
pub const SUMMARY_JSON: &str = "summary.json";

/// How a sample reached the monitor, kept beside its bytes for a replay: when the drain
/// that took it began (CLOCK_MONOTONIC ns), and from which writer of its service (1;
/// 2 for the commands of a controller restarted once, and so on).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Delivery {
    pub received_ns: u64,
    pub writer: u64,
}

/// The raw channels' topics: each message is a [`Delivery`] followed by the sample's
/// `#[repr(C)]` bytes, little-endian, as they were in shared memory (so every float,
/// a NaN's payload too, is exact). No schema: [`RAW_ENCODING`] says how to read them.
/// The fourth holds the controller's answers to live trajectory posts, each with the post
/// as it came: what a replay needs to follow a run whose target changed while it ran.
pub const RAW_TOPICS: [&str; 4] =
    ["raw/arm/plant/state", "raw/arm/controller/command", "raw/arm/gate/actuation", "raw/arm/controller/reference"];

/// The raw channels' message encoding.
pub const RAW_ENCODING: &str = "arm-repr-c-le";

/// Writes every record of one run into a directory.
pub struct RunRecorder {
    dir: PathBuf,
    trace: TraceWriter<BufWriter<File>>,
    events: csv::Writer<BufWriter<File>>,
    h_s: f64,
    mcap: mcap::Writer<BufWriter<File>>,
    /// The JSON channels (state, command, actuation, events), then the raw ones.
    channels: [u16; 8],
    sequences: [u32; 8],
    last_event_tick: Option<u64>,
    /// Messages waiting to go out in log-time order (they arrive a service at a time).
    pending: BinaryHeap<Reverse<Pending>>,
    /// The newest log time seen on the state and the command channels, ns (None: none yet).
    newest: [Option<u64>; 2],
}

/// A message held for the log-time merge.
#[derive(Debug, PartialEq, Eq, PartialOrd, Ord)]
struct Pending {
    log_time: u64,
    channel: usize,
    sequence: u32,
    publish_time: u64,
    data: Vec<u8>,
}

/// How long (run time) a message is held before it is written: the three services reach
/// the monitor a drain at a time, an actuation a little after the command it answers.
const MERGE_HOLD_NS: u64 = 100_000_000;

/// The MCAP writer of every record: zstd chunks (about a fifth of the JSON's size),
/// compressed on the writing thread.
fn mcap_writer(w: BufWriter<File>) -> mcap::McapResult<mcap::Writer<BufWriter<File>>> {
    mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)).compression_threads(0).create(w)
}

/// The rows' buffer: large enough (about 20 s of rows at 1 kHz) that rows reach the disk
/// only when the recorder flushes, at the same moment as the MCAP file's chunk. After a
/// crash the two files then hold the same run time, the MCAP file less only its last
/// [`MERGE_HOLD_NS`].
const ROWS_BUFFER_BYTES: usize = 4 << 20;

fn create(dir: &Path, name: &str) -> Result<BufWriter<File>, RecordError> {
    let path = dir.join(name);
    File::create(&path)
        .map(|f| BufWriter::with_capacity(ROWS_BUFFER_BYTES, f))
        .map_err(|source| RecordError::Io { path, error: source })
}

impl RunRecorder {
    /// Creates `dir` (if needed) and the record files of a run of `law` with sample
    /// period `h_s`.
    pub fn create(dir: &Path, h_s: f64, law: LawKind) -> Result<Self, RecordError> {
        std::fs::create_dir_all(dir).map_err(|source| RecordError::Io { path: dir.to_owned(), error: source })?;
        let mcap_path = dir.join(RUN_MCAP);
        let mcap_err = |source| RecordError::Mcap { path: mcap_path.clone(), error: source };
        let mut mcap = mcap_writer(create(dir, RUN_MCAP)?).map_err(mcap_err)?;
        let mut channels = [0u16; 8];
        for (i, (topic, name, schema)) in json_channels()?.iter().enumerate() {
            let schema_id = mcap.add_schema(name, "jsonschema", schema).map_err(mcap_err)?;
            channels[i] = mcap.add_channel(schema_id, topic, "json", &BTreeMap::new()).map_err(mcap_err)?;
        }
        for (i, topic) in RAW_TOPICS.iter().enumerate() {
            channels[4 + i] = mcap.add_channel(0, topic, RAW_ENCODING, &BTreeMap::new()).map_err(mcap_err)?;
        }
        Ok(Self {
            dir: dir.to_owned(),
            trace: TraceWriter::new(create(dir, TRACE_CSV)?, h_s, law),
            events: {
                let mut w = csv::WriterBuilder::new().has_headers(false).from_writer(create(dir, EVENTS_CSV)?);
                w.write_record(EVENTS_HEADER.split(','))
                    .map_err(|source| RecordError::Csv { path: dir.join(EVENTS_CSV), error: source })?;
                w
            },
            h_s,
            mcap,
            channels,
            sequences: [0; 8],
            last_event_tick: None,
            pending: BinaryHeap::new(),
            newest: [None; 2],
        })
    }

    fn csv_err(&self, name: &str) -> impl Fn(csv::Error) -> RecordError {
        let path = self.dir.join(name);
        move |source| RecordError::Csv { path: path.clone(), error: source }
    }

    pub fn trace_row(&mut self, r: &TickRecord) -> Result<(), RecordError> {
        let err = self.csv_err(TRACE_CSV);
        self.trace.write(r).map_err(err)
    }

    /// Log time is the run time t (so a stepped and a realtime run line up); publish time
    /// is the sample's CLOCK_MONOTONIC stamp.
    /// Messages are written in log-time order across channels: each is held until a
    /// batch ends with the state and command channels [`MERGE_HOLD_NS`] past it.
    fn message<T: Serialize>(&mut self, i: usize, t_s: f64, publish_ns: u64, msg: &T) -> Result<(), RecordError> {
        let log_time = (t_s * 1e9).round() as u64;
        if i < 2 {
            self.newest[i] = Some(self.newest[i].map_or(log_time, |n| n.max(log_time)));
        }
        self.hold(i, log_time, publish_ns, serde_json::to_vec(msg)?);
        Ok(())
    }

    /// A sample's bytes as delivered, on raw channel `i` (0 state, 1 command, 2 actuation,
    /// 3 reference notice).
    fn raw<T: bytemuck::Pod>(&mut self, i: usize, t_s: f64, publish_ns: u64, d: Delivery, sample: &T) {
        let mut data = bytemuck::bytes_of(&d).to_vec();
        data.extend_from_slice(bytemuck::bytes_of(sample));
        self.hold(4 + i, (t_s * 1e9).round() as u64, publish_ns, data);
    }

    fn hold(&mut self, i: usize, log_time: u64, publish_ns: u64, data: Vec<u8>) {
        self.pending.push(Reverse(Pending {
            log_time,
            channel: i,
            sequence: self.sequences[i],
            publish_time: publish_ns,
            data,
        }));
        self.sequences[i] = self.sequences[i].wrapping_add(1);
    }

    /// The writer of the messages has handed over everything it had (the monitor: one
    /// drain of every service): what is old enough goes out, in log-time order.
    pub fn end_of_batch(&mut self) -> Result<(), RecordError> {
        self.write_pending(Some(self.watermark()))
    }

    /// Held messages at or before this log time can go out: the slower of the state and
    /// command channels (of those that have any) is [`MERGE_HOLD_NS`] past it.
    fn watermark(&self) -> u64 {
        self.newest.iter().flatten().min().map_or(0, |n| n.saturating_sub(MERGE_HOLD_NS))
    }

    /// Writes the held messages up to `until` (all of them for None), oldest first.
    fn write_pending(&mut self, until: Option<u64>) -> Result<(), RecordError> {
        while self.pending.peek().is_some_and(|Reverse(p)| until.is_none_or(|u| p.log_time <= u)) {
            let Some(Reverse(p)) = self.pending.pop() else { break };
            let header = mcap::records::MessageHeader {
                channel_id: self.channels[p.channel],
                sequence: p.sequence,
                log_time: p.log_time,
                publish_time: p.publish_time,
            };
            let path = self.dir.join(RUN_MCAP);
            self.mcap.write_to_known_channel(&header, &p.data).map_err(|source| RecordError::Mcap { path, error: source })?;
        }
        Ok(())
    }

    /// A state as delivered: its JSON message and its raw bytes.
    pub fn state(&mut self, s: &PlantState, d: Delivery) -> Result<(), RecordError> {
        self.raw(0, s.t_s, s.publish_ns, d, s);
        self.message(0, s.t_s, s.publish_ns, s)
    }

    pub fn command(&mut self, c: &ControllerCommand, d: Delivery) -> Result<(), RecordError> {
        self.raw(1, c.t_s, c.publish_ns, d, c);
        self.message(1, c.t_s, c.publish_ns, c)
    }

    /// The controller's answer to a live post (raw only: the post's points are for the
    /// replay; the trace's y_d shows what they did).
    pub fn notice(&mut self, n: &protocol::live::ReferenceNotice, d: Delivery) -> Result<(), RecordError> {
        self.raw(3, n.t_s, n.publish_ns, d, n);
        Ok(())
    }

    /// An event: into the MCAP file (JSON and raw) and `events.csv`.
    pub fn actuation(&mut self, a: &GateActuation, d: Delivery) -> Result<(), RecordError> {
        self.raw(2, a.t_s, a.publish_ns, d, a);
        self.message(2, a.t_s, a.publish_ns, a)?;
        // The interval from ticks, not from differences of floats.
        let d = self.trace.decimals;
        let ticks_since = self.last_event_tick.map(|k| a.tick.saturating_sub(k));
        let interval = ticks_since.map(|n| fixed(n as f64 * self.h_s, d));
        let row = EventRow::of(a, self.last_event_tick, self.h_s);
        self.last_event_tick = Some(a.tick);
        self.message(3, a.t_s, a.publish_ns, &row)?;
        let err = self.csv_err(EVENTS_CSV);
        self.events
            .write_record([
                a.event_index.to_string(),
                a.tick.to_string(),
                fixed(a.t_s, d),
                shortest(a.u_nm),
                interval.unwrap_or_default(),
            ])
            .map_err(err)
    }

    /// Puts everything written so far on disk: the CSV rows, and the MCAP file's open
    /// chunk, closed, so a streaming reader gets every message up to here (but the last
    /// [`MERGE_HOLD_NS`] of run time, still held for the time order) even if the process
    /// dies next (`recover` then finishes the file).
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.end_of_batch()?;
        // The MCAP chunk first: a crash between the two leaves the MCAP file ahead of the
        // rows, never a flush period behind them.
        let mcap_path = self.dir.join(RUN_MCAP);
        self.mcap.flush().map_err(|source| RecordError::Mcap { path: mcap_path, error: source })?;
        let io = |path: PathBuf| move |source| RecordError::Io { path: path.clone(), error: source };
        self.trace.flush().map_err(io(self.dir.join(TRACE_CSV)))?;
        self.events.flush().map_err(io(self.dir.join(EVENTS_CSV)))
    }

    /// Writes `summary.json` and closes every file.
    pub fn finish(mut self, summary: &Summary) -> Result<(), RecordError> {
        let io = |path: PathBuf| move |source| RecordError::Io { path: path.clone(), error: source };
        self.trace.flush().map_err(io(self.dir.join(TRACE_CSV)))?;
        self.events.flush().map_err(io(self.dir.join(EVENTS_CSV)))?;
        self.write_pending(None)?;
        let mcap_path = self.dir.join(RUN_MCAP);
        if let Some(m) = &summary.manifest {
            let metadata =
                mcap::records::Metadata { name: crate::manifest::MCAP_METADATA.into(), metadata: m.metadata() };
            self.mcap
                .write_metadata(&metadata)
                .map_err(|source| RecordError::Mcap { path: mcap_path.clone(), error: source })?;
        }
        self.mcap.finish().map_err(|source| RecordError::Mcap { path: mcap_path, error: source })?;
        let path = self.dir.join(SUMMARY_JSON);
        let text = serde_json::to_string_pretty(summary)? + "\n";
        std::fs::write(&path, text).map_err(io(path))
    }
}

/// What `recover` found in a records directory.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    pub summary: Summary,
    /// MCAP messages kept (every complete chunk up to the monitor's last flush).
    pub mcap_messages: u64,
    /// A trailing row cut in the middle, dropped from trace.csv or events.csv.
    pub cut_rows: u64,
}

/// Finishes the records of a run whose monitor died (kill -9): keeps every complete row
/// of trace.csv and events.csv (a row cut in the middle is dropped), rewrites run.mcap
/// from the messages a streaming reader gets out of it so a standard reader opens it,
/// and computes summary.json from the rows with the monitor's own statistics, marked
/// incomplete.
pub fn recover(dir: &Path, scenario: &protocol::Scenario) -> Result<Recovered, RecordError> {
    let io = |path: PathBuf| move |source| RecordError::Io { path: path.clone(), error: source };
    let mut cut_rows = 0;
    for name in [TRACE_CSV, EVENTS_CSV] {
        let path = dir.join(name);
        let text = std::fs::read_to_string(&path).map_err(io(path.clone()))?;
        if !text.is_empty() && !text.ends_with('\n') {
            let keep = text.rfind('\n').map_or(0, |i| i + 1);
            std::fs::write(&path, &text[..keep]).map_err(io(path.clone()))?;
            cut_rows += 1;
        }
    }
    let mut stats = crate::RunStats::new(scenario);
    let csv_err = |path: PathBuf| move |source| RecordError::Csv { path: path.clone(), error: source };
    let trace_path = dir.join(TRACE_CSV);
    let mut last: Option<TickRecord> = None;
    for row in csv::Reader::from_path(&trace_path).map_err(csv_err(trace_path.clone()))?.deserialize() {
        let r: TickRecord = row.map_err(csv_err(trace_path.clone()))?;
        stats.record_tick(r.t_s, r.z1_rad, &r.slots);
        stats.record_psi(r.psi_nm);
        last = Some(r);
    }
    let events_path = dir.join(EVENTS_CSV);
    for row in csv::Reader::from_path(&events_path).map_err(csv_err(events_path.clone()))?.deserialize() {
        let e: EventRow = row.map_err(csv_err(events_path.clone()))?;
        stats.record_event(e.tick, e.u_nm);
    }
    let mut summary = stats.summary(last.map(|r| r.slots), None);
    summary.incomplete = Some("the monitor died: records recovered up to its last flush".into());
    summary.manifest = crate::manifest::Manifest::read(dir);
    // The launcher's account of the death, when it wrote one, is the run's cause.
    if let Some(l) = crate::cause::LauncherCause::read(dir, std::time::Duration::ZERO) {
        crate::cause::settle(&mut summary, crate::cause::Witnesses { launcher: Some(l), ..Default::default() });
        // The monitor's own death leaves the run incomplete, not merely a consequence.
        if let Some(c) = summary.cause.as_mut() {
            summary.incomplete = c.then.pop();
        }
    }

    // The MCAP file: every message a lenient streaming read gets, into a complete file.
    let mcap_path = dir.join(RUN_MCAP);
    let bytes = std::fs::read(&mcap_path).map_err(io(mcap_path.clone()))?;
    let mcap_err = |source| RecordError::Mcap { path: mcap_path.clone(), error: source };
    let tmp = dir.join("run.mcap.recovering");
    let rewrite = || -> Result<u64, RecordError> {
        let mut out = mcap_writer(BufWriter::new(File::create(&tmp).map_err(io(tmp.clone()))?)).map_err(mcap_err)?;
        let mut n = 0;
        if let Ok(stream) = mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into()) {
            // A chunk cut by the crash ends the stream with an error: what came before stays.
            for m in stream.map_while(Result::ok) {
                out.write(&m).map_err(mcap_err)?;
                n += 1;
            }
        }
        out.finish().map_err(mcap_err)?;
        drop(out);
        std::fs::rename(&tmp, &mcap_path).map_err(io(mcap_path.clone()))?;
        Ok(n)
    };
    // A failed rewrite (a full disk) leaves the original file as it was, and no litter.
    let mcap_messages = rewrite().inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })?;
    let path = dir.join(SUMMARY_JSON);
    std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n").map_err(io(path))?;
    Ok(Recovered { summary, mcap_messages, cut_rows })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The records' decimals read back as the same doubles: serde_json's exact parser (its
    /// `float_roundtrip` feature, on in the workspace). The default one is an ULP off for
    /// some values, which a test comparing a record with a value printed elsewhere sees.
    #[test]
    fn recorded_decimals_read_back_exactly() {
        for x in [0.018566593301268534, -1.3281419060379183, 0.1, 1e-300, f64::MAX, -0.0] {
            let text = serde_json::to_string(&x).unwrap();
            let back: f64 = serde_json::from_str(&text).unwrap();
            assert_eq!(back.to_bits(), x.to_bits(), "{text}");
        }
    }

    #[test]
    fn a_killed_recorder_is_recovered_up_to_its_last_flush() {
        let dir = std::env::temp_dir().join(format!("arm-recover-{}", std::process::id()));
        let mut rec = RunRecorder::create(&dir, 1e-3, LawKind::Paper).unwrap();
        let write_ticks = |rec: &mut RunRecorder, ticks: std::ops::Range<u64>| {
            for k in ticks {
                let t = k as f64 * 1e-3;
                rec.state(&PlantState { seq: k, tick: k, t_s: t, ..Default::default() }, Delivery::default()).unwrap();
                rec.trace_row(&TickRecord { t_s: t, z1_rad: 0.01, slots: [0.0, 0.0, 0.5], ..Default::default() }).unwrap();
            }
        };
        write_ticks(&mut rec, 0..300);
        rec.flush().unwrap();
        write_ticks(&mut rec, 300..350);
        // The process dies here: nothing after the flush is on disk but what the buffers
        // happened to write, and a row may be cut.
        std::mem::forget(rec);
        let trace = dir.join(TRACE_CSV);
        let mut text = std::fs::read_to_string(&trace).unwrap();
        text.push_str("0.3000,1.0"); // half a row, as a crash leaves it
        std::fs::write(&trace, text).unwrap();
        let got = recover(&dir, &protocol::Scenario::paper()).unwrap();
        // Up to the flush but the last 100 ms, which wait for the time order: 200 states,
        // each as JSON and as raw bytes.
        assert_eq!(got.mcap_messages, 400, "every message up to the flush but the held ones");
        assert_eq!(got.cut_rows, 1);
        assert_eq!(got.summary.ticks, 300);
        assert!(got.summary.incomplete.is_some());
        // The rewritten file is complete: the standard (strict) reader opens it.
        let bytes = std::fs::read(dir.join(RUN_MCAP)).unwrap();
        assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 400);
        assert!(dir.join(SUMMARY_JSON).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn header_and_round_trip() {
        let r = TickRecord { t_s: 0.001, x1_rad: 1.0 / 3.0, psi_nm: -1e-17, event: 1, ..Default::default() };
        let mut w = TraceWriter::new(Vec::new(), 1e-3, LawKind::Paper);
        w.write(&r).unwrap();
        w.flush().unwrap();
        let text = String::from_utf8(w.csv.into_inner().unwrap()).unwrap();
        assert_eq!(text.lines().next(), Some(TRACE_HEADER));
        let back: TickRecord = csv::Reader::from_reader(text.as_bytes()).deserialize().next().unwrap().unwrap();
        assert_eq!(back, r, "floats must survive the CSV bit for bit");
    }

    #[test]
    fn recorder_writes_every_file() {
        let dir = std::env::temp_dir().join(format!("arm-records-{}", std::process::id()));
        let mut rec = RunRecorder::create(&dir, 1e-3, LawKind::Paper).unwrap();
        for k in 0..10u64 {
            let t = k as f64 * 1e-3;
            rec.state(&PlantState { seq: k, tick: k, t_s: t, ..Default::default() }, Delivery::default()).unwrap();
            rec.command(&ControllerCommand { seq: k, tick: k, t_s: t, ..Default::default() }, Delivery::default())
                .unwrap();
            rec.trace_row(&TickRecord { t_s: t, ..Default::default() }).unwrap();
            if k % 4 == 0 {
                rec.actuation(
                    &GateActuation { seq: k / 4, tick: k, t_s: t, event_index: k / 4, u_nm: 1.0, ..Default::default() },
                    Delivery::default(),
                )
                .unwrap();
            }
        }
        let summary = crate::RunStats::new(&protocol::Scenario::paper()).summary(None, None);
        rec.finish(&summary).unwrap();
        let events: Vec<EventRow> =
            csv::Reader::from_path(dir.join(EVENTS_CSV)).unwrap().deserialize().map(|r| r.unwrap()).collect();
        assert_eq!(events.len(), 3);
        assert_eq!(events[0].interval_s, None);
        assert!((events[2].interval_s.unwrap() - 0.004).abs() < 1e-15);
        let bytes = std::fs::read(dir.join(RUN_MCAP)).unwrap();
        let mut per_topic = BTreeMap::<String, usize>::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            *per_topic.entry(m.channel.topic.clone()).or_default() += 1;
            if m.channel.message_encoding == RAW_ENCODING {
                // A delivery, then the sample's bytes: 16 + 152 for a state.
                if m.channel.topic == RAW_TOPICS[0] {
                    assert_eq!(m.data.len(), 16 + std::mem::size_of::<PlantState>());
                    let s: PlantState = bytemuck::pod_read_unaligned(&m.data[16..]);
                    assert_eq!(s.seq, s.tick);
                }
                continue;
            }
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            assert!(v.get("tick").is_some() && v.get("_reserved").is_none());
        }
        assert_eq!(per_topic.get(PLANT_STATE), Some(&10));
        assert_eq!(per_topic.get(GATE_ACTUATION), Some(&3));
        assert_eq!(per_topic.get(RAW_TOPICS[0]), Some(&10));
        assert_eq!(per_topic.get(RAW_TOPICS[2]), Some(&3));
        assert!(dir.join(SUMMARY_JSON).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
