//! The writer of a whole run's records: trace.csv, events.csv, run.mcap (every sample as
//! delivered, the events as rows, merged in time order) and summary.json.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use protocol::law::LawKind;
use protocol::messages::{ControllerCommand, GateActuation, PlantState};

use crate::summary::Summary;

use super::merge::{Held, Merge};
use super::*;

/// Writes every record of one run into a directory.
pub struct RunRecorder {
    dir: PathBuf,
    trace: TraceWriter<BufWriter<File>>,
    events: csv::Writer<BufWriter<File>>,
    h_s: f64,
    mcap: mcap::Writer<BufWriter<File>>,
    /// The samples' channels (state, command, actuation), the events' rows, the reference
    /// notices ([`CHANNELS`]).
    channels: [u16; CHANNELS],
    sequences: [u32; CHANNELS],
    last_event_tick: Option<u64>,
    /// Messages waiting to go out in log-time order (they arrive a service at a time).
    pending: Merge<CHANNELS>,
    /// The newest log time seen on the state and the command channels, ns (None: none yet).
    newest: [Option<u64>; 2],
    /// Buffers of messages written, emptied, for the next messages to fill: a chain's
    /// monitor holds about two a tick a joint, which would be as many allocations.
    spare: Vec<Vec<u8>>,
    /// The log time up to which held messages were written, ns.
    written_until: u64,
}

/// The channels of run.mcap: the three services' samples ([`ros1`]), the events' rows
/// (JSON), the controller's answers to live posts (raw).
const CHANNELS: usize = 5;
const EVENTS_CHANNEL: usize = 3;
const NOTICES_CHANNEL: usize = 4;

/// How long (run time) a message is held before it is written: the three services reach
/// the monitor a drain at a time, an actuation a little after the command it answers.
const MERGE_HOLD_NS: u64 = 100_000_000;

/// How much run time of messages is written at once, ns: a batch writes nothing until
/// the held messages old enough to go out span this much. A chain's writer then works on
/// one joint's MCAP file (its chunk buffer, its zstd stream) for 20 ms of messages before
/// the next joint's, not for one wake's. The messages and their order are the same (a
/// message later than [`MERGE_HOLD_NS`] is, if anything, more often in its place), and a
/// [`RunRecorder::flush`] writes everything due, so a streaming reader and the salvage
/// see what they saw before.
const WRITE_BURST_NS: u64 = 20_000_000;

/// How every record's MCAP file is written: zstd chunks at level 1, compressed on the
/// writing thread. Level 1 writes a run's messages in about half the CPU of zstd's
/// default level 3, at about the same size (docs/records.md, `mcap_cost`): at 8 joints
/// the records are the monitor's largest cost.
pub fn mcap_options() -> mcap::WriteOptions {
    mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)).compression_level(1).compression_threads(0)
}

/// The MCAP writer of every record ([`mcap_options`]).
pub(super) fn mcap_writer(w: BufWriter<File>) -> mcap::McapResult<mcap::Writer<BufWriter<File>>> {
    mcap_options().create(w)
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

/// A message's log time: its run time, ns (so a stepped and a realtime run line up; the
/// publish time is the sample's CLOCK_MONOTONIC stamp).
fn log_time(t_s: f64) -> u64 {
    (t_s * 1e9).round() as u64
}

impl RunRecorder {
    /// Creates `dir` (if needed) and the record files of a run of `law` with sample
    /// period `h_s`.
    pub fn create(dir: &Path, h_s: f64, law: LawKind) -> Result<Self, RecordError> {
        std::fs::create_dir_all(dir).map_err(|source| RecordError::Io { path: dir.to_owned(), error: source })?;
        let mcap_path = dir.join(RUN_MCAP);
        let mcap_err = |source| RecordError::Mcap { path: mcap_path.clone(), error: source };
        let mut mcap = mcap_writer(create(dir, RUN_MCAP)?).map_err(mcap_err)?;
        let mut channels = [0u16; CHANNELS];
        for (i, (name, schema)) in ros1::schemas().iter().enumerate() {
            let schema_id = mcap.add_schema(name, ros1::SCHEMA_ENCODING, schema.as_bytes()).map_err(mcap_err)?;
            channels[i] = mcap.add_channel(schema_id, SAMPLE_TOPICS[i], ros1::ENCODING, &BTreeMap::new()).map_err(mcap_err)?;
        }
        let (topic, name, schema) = events_channel()?;
        let schema_id = mcap.add_schema(name, "jsonschema", &schema).map_err(mcap_err)?;
        channels[EVENTS_CHANNEL] = mcap.add_channel(schema_id, topic, "json", &BTreeMap::new()).map_err(mcap_err)?;
        channels[NOTICES_CHANNEL] = mcap.add_channel(0, SAMPLE_TOPICS[3], RAW_ENCODING, &BTreeMap::new()).map_err(mcap_err)?;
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
            sequences: [0; CHANNELS],
            last_event_tick: None,
            pending: Merge::default(),
            newest: [None; 2],
            spare: Vec::new(),
            written_until: 0,
        })
    }

    /// The error of CSV file `name` (its path made only when there is one).
    fn csv_err(dir: &Path, name: &str, source: csv::Error) -> RecordError {
        RecordError::Csv { path: dir.join(name), error: source }
    }

    pub fn trace_row(&mut self, r: &TickRecord) -> Result<(), RecordError> {
        self.trace.write(r).map_err(|e| Self::csv_err(&self.dir, TRACE_CSV, e))
    }

    /// An empty buffer for a message: one written before, or a new one.
    fn buffer(&mut self) -> Vec<u8> {
        self.spare.pop().unwrap_or_default()
    }

    /// The events' row, JSON, on its channel.
    fn row(&mut self, t_s: f64, publish_ns: u64, row: &EventRow) -> Result<(), RecordError> {
        let mut data = self.buffer();
        serde_json::to_writer(&mut data, row)?;
        self.hold(EVENTS_CHANNEL, log_time(t_s), publish_ns, data);
        Ok(())
    }

    /// A sample's bytes as delivered, after its delivery, on channel `i` (0 state,
    /// 1 command, 2 actuation, [`NOTICES_CHANNEL`]).
    /// Messages are written in log-time order across channels: each is held until a
    /// batch ends with the state and command channels [`MERGE_HOLD_NS`] past it.
    fn sample<T: bytemuck::Pod>(&mut self, i: usize, t_s: f64, publish_ns: u64, d: Delivery, sample: &T) {
        let log_time = log_time(t_s);
        if i < 2 {
            self.newest[i] = Some(self.newest[i].map_or(log_time, |n| n.max(log_time)));
        }
        let mut data = self.buffer();
        data.extend_from_slice(bytemuck::bytes_of(&d));
        data.extend_from_slice(bytemuck::bytes_of(sample));
        self.hold(i, log_time, publish_ns, data);
    }

    fn hold(&mut self, i: usize, log_time: u64, publish_ns: u64, data: Vec<u8>) {
        self.pending.push(i, Held { log_time, sequence: self.sequences[i], publish_time: publish_ns, data });
        self.sequences[i] = self.sequences[i].wrapping_add(1);
    }

    /// The writer of the messages has handed over everything it had (the monitor: one
    /// drain of every service): what is old enough goes out, in log-time order, once it
    /// spans [`WRITE_BURST_NS`].
    pub fn end_of_batch(&mut self) -> Result<(), RecordError> {
        if self.watermark() >= self.written_until.saturating_add(WRITE_BURST_NS) {
            self.write_due()?;
        }
        Ok(())
    }

    /// Writes every held message old enough to go out ([`Self::watermark`]).
    fn write_due(&mut self) -> Result<(), RecordError> {
        let until = self.watermark();
        self.write_pending(Some(until))?;
        self.written_until = self.written_until.max(until);
        Ok(())
    }

    /// Held messages at or before this log time can go out: the slower of the state and
    /// command channels (of those that have any) is [`MERGE_HOLD_NS`] past it.
    fn watermark(&self) -> u64 {
        self.newest.iter().flatten().min().map_or(0, |n| n.saturating_sub(MERGE_HOLD_NS))
    }

    /// Writes the held messages up to `until` (all of them for None), oldest first.
    fn write_pending(&mut self, until: Option<u64>) -> Result<(), RecordError> {
        while let Some((channel, p)) = self.pending.pop(until) {
            let header = mcap::records::MessageHeader {
                channel_id: self.channels[channel],
                sequence: p.sequence,
                log_time: p.log_time,
                publish_time: p.publish_time,
            };
            self.mcap
                .write_to_known_channel(&header, &p.data)
                .map_err(|source| RecordError::Mcap { path: self.dir.join(RUN_MCAP), error: source })?;
            let mut data = p.data;
            data.clear();
            self.spare.push(data);
        }
        Ok(())
    }

    /// A state as delivered.
    pub fn state(&mut self, s: &PlantState, d: Delivery) -> Result<(), RecordError> {
        self.sample(0, s.t_s, s.publish_ns, d, s);
        Ok(())
    }

    pub fn command(&mut self, c: &ControllerCommand, d: Delivery) -> Result<(), RecordError> {
        self.sample(1, c.t_s, c.publish_ns, d, c);
        Ok(())
    }

    /// The controller's answer to a live post (raw, no schema: the post's points are for
    /// the replay; the trace's y_d shows what they did).
    pub fn notice(&mut self, n: &protocol::live::ReferenceNotice, d: Delivery) -> Result<(), RecordError> {
        self.sample(NOTICES_CHANNEL, n.t_s, n.publish_ns, d, n);
        Ok(())
    }

    /// An event: into the MCAP file (the sample and its row) and `events.csv`.
    pub fn actuation(&mut self, a: &GateActuation, d: Delivery) -> Result<(), RecordError> {
        self.sample(2, a.t_s, a.publish_ns, d, a);
        // The interval from ticks, not from differences of floats.
        let d = self.trace.decimals;
        let ticks_since = self.last_event_tick.map(|k| a.tick.saturating_sub(k));
        let interval = ticks_since.map(|n| fixed(n as f64 * self.h_s, d));
        let row = EventRow::of(a, self.last_event_tick, self.h_s);
        self.last_event_tick = Some(a.tick);
        self.row(a.t_s, a.publish_ns, &row)?;
        self.events
            .write_record([
                a.event_index.to_string(),
                a.tick.to_string(),
                fixed(a.t_s, d),
                shortest(a.u_nm),
                interval.unwrap_or_default(),
            ])
            .map_err(|e| Self::csv_err(&self.dir, EVENTS_CSV, e))
    }

    /// Puts everything written so far on disk: the CSV rows, and the MCAP file's open
    /// chunk, closed, so a streaming reader gets every message up to here (but the last
    /// [`MERGE_HOLD_NS`] of run time, still held for the time order) even if the process
    /// dies next (`recover` then finishes the file).
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.write_due()?;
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

