//! Reading a run's records back: the raw channels of `run.mcap` (every state, command
//! and actuation as the monitor received it, with its bytes exact), the manifest, and
//! the trace rows.

use std::path::{Path, PathBuf};

use monitor::manifest::Manifest;
use monitor::records::{Delivery, TickRecord, RAW_ENCODING, RAW_TOPICS, RUN_MCAP, TRACE_CSV};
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
    pub manifest: Option<Manifest>,
}

#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: not a readable MCAP file: {source}", path.display())]
    Mcap { path: PathBuf, source: mcap::McapError },
    #[error("{}: message {index} of {topic} has {len} bytes; a delivery and a sample are {want}", path.display())]
    Size { path: PathBuf, topic: String, index: usize, len: usize, want: usize },
    #[error(
        "{}: no raw channels ({}): these records are from before record and replay; run again to record them",
        path.display(),
        RAW_TOPICS.join(", ")
    )]
    NoRaw { path: PathBuf },
    #[error("{}: {source}", path.display())]
    Csv { path: PathBuf, source: csv::Error },
}

/// A message of a raw channel: the delivery, then the sample's bytes.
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

impl Recorded {
    /// Reads the records in `dir`: `run.mcap` (its raw channels, each in the order it
    /// was written, which is the order of delivery) and the manifest.
    pub fn read(dir: &Path) -> Result<Self, ReadError> {
        let path = dir.join(RUN_MCAP);
        let bytes = std::fs::read(&path).map_err(|source| ReadError::Io { path: path.clone(), source })?;
        let mcap_err = |source| ReadError::Mcap { path: path.clone(), source };
        let mut raw: [Vec<(u32, Vec<u8>)>; 3] = Default::default();
        let mut seen_raw = false;
        for m in mcap::MessageStream::new(&bytes).map_err(mcap_err)? {
            let m = m.map_err(mcap_err)?;
            if m.channel.message_encoding != RAW_ENCODING {
                continue;
            }
            if let Some(i) = RAW_TOPICS.iter().position(|t| *t == m.channel.topic) {
                seen_raw = true;
                raw[i].push((m.sequence, m.data.into_owned()));
            }
        }
        if !seen_raw {
            return Err(ReadError::NoRaw { path });
        }
        for channel in &mut raw {
            channel.sort_by_key(|(seq, _)| *seq);
        }
        let [s, c, a] = raw;
        let read = |i: usize, v: Vec<(u32, Vec<u8>)>| {
            v.into_iter().enumerate().map(move |(k, (_, data))| (i, k, data)).collect::<Vec<_>>()
        };
        let states =
            read(0, s).into_iter().map(|(i, k, d)| delivered(&path, RAW_TOPICS[i], k, &d)).collect::<Result<_, _>>()?;
        let commands =
            read(1, c).into_iter().map(|(i, k, d)| delivered(&path, RAW_TOPICS[i], k, &d)).collect::<Result<_, _>>()?;
        let actuations =
            read(2, a).into_iter().map(|(i, k, d)| delivered(&path, RAW_TOPICS[i], k, &d)).collect::<Result<_, _>>()?;
        let manifest = Manifest::read(dir).or_else(|| {
            let text = std::fs::read_to_string(dir.join(monitor::records::SUMMARY_JSON)).ok()?;
            serde_json::from_str::<monitor::Summary>(&text).ok()?.manifest
        });
        Ok(Self { dir: dir.to_owned(), states, commands, actuations, manifest })
    }

    /// The trace rows of ticks before `tick` (`trace.csv`, exact decimals).
    pub fn rows_before(&self, tick: u64) -> Result<Vec<TickRecord>, ReadError> {
        let path = self.dir.join(TRACE_CSV);
        let err = |source| ReadError::Csv { path: path.clone(), source };
        let mut rows = Vec::new();
        for row in csv::Reader::from_path(&path).map_err(err)?.deserialize().take(tick as usize) {
            rows.push(row.map_err(err)?);
        }
        Ok(rows)
    }
}

/// Writes `rec` back into `dir` as a records directory of its own (run.mcap with its raw
/// channels, and the manifest): for tests that change a recorded sample.
pub fn write(rec: &Recorded, dir: &Path, h_s: f64) -> Result<(), monitor::records::RecordError> {
    let mut out = monitor::records::RunRecorder::create(dir, h_s)?;
    let (mut s, mut c, mut a) =
        (rec.states.iter().peekable(), rec.commands.iter().peekable(), rec.actuations.iter().peekable());
    // Tick by tick, in the order the monitor would have seen them.
    loop {
        let next = [s.peek().map(|x| x.sample.tick), c.peek().map(|x| x.sample.tick), a.peek().map(|x| x.sample.tick)];
        let Some(tick) = next.iter().flatten().min().copied() else { break };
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
    // The original summary where it reads (a replay needs only its manifest).
    let summary = std::fs::read_to_string(rec.dir.join(monitor::records::SUMMARY_JSON))
        .ok()
        .and_then(|t| serde_json::from_str::<monitor::Summary>(&t).ok())
        .unwrap_or_else(|| monitor::RunStats::new(&protocol::Scenario::paper()).summary(None, None));
    out.finish(&monitor::Summary { manifest: rec.manifest.clone(), ..summary })?;
    if let Some(m) = &rec.manifest {
        m.write(dir).map_err(|source| monitor::records::RecordError::Io { path: dir.to_owned(), source })?;
    }
    Ok(())
}
