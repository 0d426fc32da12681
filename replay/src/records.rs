//! Reading a run's records back: the samples' channels of `run.mcap` (every state,
//! command and actuation as the monitor received it, with its bytes exact; an older
//! file's raw channels too), the manifest, and the trace rows.

use std::path::{Path, PathBuf};

use monitor::manifest::Manifest;
use monitor::records::{sample_channel, Delivery, TickRecord, RUN_MCAP, SAMPLE_TOPICS, TRACE_CSV};
use protocol::live::ReferenceNotice;
use protocol::messages::{ControllerCommand, GateActuation, PlantState};

/// One sample as delivered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Delivered<T> {
    pub d: Delivery,
    pub sample: T,
}

/// What a run recorded, each service in the order the monitor received it.
#[derive(Debug, Clone, Default)]
pub struct Recorded {
    pub dir: PathBuf,
    pub states: Vec<Delivered<PlantState>>,
    pub commands: Vec<Delivered<ControllerCommand>>,
    pub actuations: Vec<Delivered<GateActuation>>,
    /// The controller's answers to live trajectory posts (none in most runs).
    pub notices: Vec<Delivered<ReferenceNotice>>,
    pub manifest: Option<Manifest>,
}

#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{}: {error}", path.display())]
    Io { path: PathBuf, error: std::io::Error },
    #[error("{}: damaged or not an MCAP file: {error}", path.display())]
    Mcap { path: PathBuf, error: mcap::McapError },
    #[error("damaged: {what}")]
    Damaged { what: String },
    #[error("{}: damaged: {topic} message {index}: {what}", path.display())]
    Inconsistent { path: PathBuf, topic: String, index: usize, what: String },
    #[error("{}: message {index} of {topic} has {len} bytes; a delivery and a sample are {want}", path.display())]
    Size { path: PathBuf, topic: String, index: usize, len: usize, want: usize },
    #[error(
        "{}: no samples' channels ({}): these records are from before record and replay; run again to record them",
        path.display(),
        SAMPLE_TOPICS.join(", ")
    )]
    NoSamples { path: PathBuf },
    #[error("{}: {error}", path.display())]
    Csv { path: PathBuf, error: csv::Error },
}

/// A message of a samples' channel: the delivery, then the sample's bytes.
fn delivered<T: bytemuck::Pod>(path: &Path, topic: &str, index: usize, data: &[u8]) -> Result<Delivered<T>, ReadError> {
    let head = std::mem::size_of::<Delivery>();
    let want = head + std::mem::size_of::<T>();
    if data.len() != want {
        return Err(ReadError::Size { path: path.to_owned(), topic: topic.to_owned(), index, len: data.len(), want });
    }
    Ok(Delivered {
        d: bytemuck::pod_read_unaligned(&data[..head]),
        sample: bytemuck::pod_read_unaligned(&data[head..]),
    })
}

/// The most bytes one record of `run.mcap` may claim, a chunk's compressed or
/// decompressed size included. The recorder writes chunks of under a MiB; a length field
/// past this is damage, refused before anything is allocated for it.
pub const RECORD_LENGTH_LIMIT: usize = 64 << 20;

/// Reading that trusts nothing the file says: every chunk's CRC is checked before its
/// messages are used, the data section's and the summary section's CRCs too, no length
/// field is believed past [`RECORD_LENGTH_LIMIT`], and nothing may follow the end magic.
fn checked_reading() -> mcap::sans_io::LinearReaderOptions {
    mcap::sans_io::LinearReaderOptions::default()
        .with_prevalidate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_record_length_limit(RECORD_LENGTH_LIMIT)
        .with_check_finishes_after_end_magic(true)
}

/// One samples' channel's messages (`(mcap sequence, publish time, bytes)`, in sequence
/// order) as samples, checked for the consistency no law recomputes: per writer, `seq`
/// and `tick` only go up (a skip is a loss the replay reports; a step back is damage), and
/// the message's publish time is the sample's own stamp.
fn channel<T: bytemuck::Pod>(
    path: &Path,
    i: usize,
    messages: Vec<(u32, u64, Vec<u8>)>,
    stamps: impl Fn(&T) -> (u64, u64, u64),
) -> Result<Vec<Delivered<T>>, ReadError> {
    let topic = SAMPLE_TOPICS[i];
    let mut last: std::collections::HashMap<u64, (u64, u64)> = std::collections::HashMap::new();
    let mut out = Vec::with_capacity(messages.len());
    for (k, (_, publish_time, data)) in messages.into_iter().enumerate() {
        let x: Delivered<T> = delivered(path, topic, k, &data)?;
        let (seq, tick, publish_ns) = stamps(&x.sample);
        let damaged = |what: String| ReadError::Inconsistent { path: path.to_owned(), topic: topic.to_owned(), index: k, what };
        if publish_time != publish_ns {
            return Err(damaged(format!("the message's publish time {publish_time} ns is not its sample's {publish_ns} ns")));
        }
        if let Some((seq0, tick0)) = last.insert(x.d.writer, (seq, tick)) {
            if seq <= seq0 {
                return Err(damaged(format!("seq {seq} after seq {seq0} of the same writer: seq only goes up")));
            }
            if tick < tick0 {
                return Err(damaged(format!("tick {tick} after tick {tick0} of the same writer: ticks only go up")));
            }
        }
        out.push(x);
    }
    Ok(out)
}

impl Recorded {
    /// Reads the records in `dir`: `run.mcap` (its samples' channels, each in the order
    /// it was written, which is the order of delivery) and the manifest.
    pub fn read(dir: &Path) -> Result<Self, ReadError> {
        let path = dir.join(RUN_MCAP);
        let bytes = std::fs::read(&path).map_err(|source| ReadError::Io { path: path.clone(), error: source })?;
        let mcap_err = |source| ReadError::Mcap { path: path.clone(), error: source };
        let mut by_channel: [Vec<(u32, u64, Vec<u8>)>; 4] = Default::default();
        let mut seen = false;
        for m in mcap::io::MessageReader::new_with_options(std::io::Cursor::new(&bytes), checked_reading()) {
            let m = m.map_err(mcap_err)?;
            if let Some(i) = sample_channel(&m.channel.topic, &m.channel.message_encoding) {
                seen = true;
                by_channel[i].push((m.sequence, m.publish_time, m.data.into_owned()));
            }
        }
        if !seen {
            return Err(ReadError::NoSamples { path });
        }
        for channel in &mut by_channel {
            channel.sort_by_key(|(seq, ..)| *seq);
        }
        let [s, c, a, n] = by_channel;
        let states = channel(&path, 0, s, |x: &PlantState| (x.seq, x.tick, x.publish_ns))?;
        let commands = channel(&path, 1, c, |x: &ControllerCommand| (x.seq, x.tick, x.publish_ns))?;
        let actuations = channel(&path, 2, a, |x: &GateActuation| (x.seq, x.tick, x.publish_ns))?;
        let notices = channel(&path, 3, n, |x: &ReferenceNotice| (x.seq, x.tick, x.publish_ns))?;
        let manifest = Manifest::read_checked(dir).map_err(|what| ReadError::Damaged { what })?.or_else(|| {
            let text = std::fs::read_to_string(dir.join(monitor::records::SUMMARY_JSON)).ok()?;
            serde_json::from_str::<monitor::Summary>(&text).ok()?.manifest
        });
        Ok(Self { dir: dir.to_owned(), states, commands, actuations, notices, manifest })
    }

    /// The trace rows of ticks before `tick` (`trace.csv`, exact decimals).
    pub fn rows_before(&self, tick: u64) -> Result<Vec<TickRecord>, ReadError> {
        let path = self.dir.join(TRACE_CSV);
        let err = |source| ReadError::Csv { path: path.clone(), error: source };
        let mut rows = Vec::new();
        for row in csv::Reader::from_path(&path).map_err(err)?.deserialize().take(tick as usize) {
            rows.push(row.map_err(err)?);
        }
        Ok(rows)
    }
}

/// Writes `rec` back into `dir` as a records directory of its own (run.mcap with its
/// samples' channels, and the manifest): for tests that change a recorded sample.
pub fn write(rec: &Recorded, dir: &Path, h_s: f64) -> Result<(), monitor::records::RecordError> {
    // The original summary where it reads (a replay needs only its manifest); its law
    // names the trace's slot columns.
    let summary = std::fs::read_to_string(rec.dir.join(monitor::records::SUMMARY_JSON))
        .ok()
        .and_then(|t| serde_json::from_str::<monitor::Summary>(&t).ok())
        .unwrap_or_else(|| monitor::RunStats::new(&protocol::Scenario::paper()).summary(None, None));
    let mut out = monitor::records::RunRecorder::create(dir, h_s, summary.law)?;
    let (mut s, mut c, mut a) =
        (rec.states.iter().peekable(), rec.commands.iter().peekable(), rec.actuations.iter().peekable());
    let mut n = rec.notices.iter().peekable();
    // Tick by tick, in the order the monitor would have seen them.
    loop {
        let next = [
            s.peek().map(|x| x.sample.tick),
            c.peek().map(|x| x.sample.tick),
            a.peek().map(|x| x.sample.tick),
            n.peek().map(|x| x.sample.tick),
        ];
        let Some(tick) = next.iter().flatten().min().copied() else { break };
        while let Some(x) = n.next_if(|x| x.sample.tick == tick) {
            out.notice(&x.sample, x.d)?;
        }
        while let Some(x) = s.next_if(|x| x.sample.tick == tick) {
            out.state(&x.sample, x.d)?;
        }
        while let Some(x) = c.next_if(|x| x.sample.tick == tick) {
            out.command(&x.sample, x.d)?;
        }
        while let Some(x) = a.next_if(|x| x.sample.tick == tick) {
            out.actuation(&x.sample, x.d)?;
        }
        out.end_of_batch()?;
    }
    out.finish(&monitor::Summary { manifest: rec.manifest.clone(), ..summary })?;
    if let Some(m) = &rec.manifest {
        m.write(dir).map_err(|source| monitor::records::RecordError::Io { path: dir.to_owned(), error: source })?;
    }
    Ok(())
}
