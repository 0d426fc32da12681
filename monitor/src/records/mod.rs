//! The records of a run, written by `sim --out` and by the monitor alike:
//! `trace.csv` (one row per tick), `events.csv` (one row per event), `run.mcap` (one
//! channel per service, each sample's bytes as delivered under a ROS 1 schema, for
//! Foxglove or PlotJuggler, and the events' rows as JSON) and `summary.json`.
//!
//! `rows` holds the rows (a tick, an event) and their CSV writer, `recorder` the writer of
//! a whole run, `ros1` the samples' schemas, `merge` its log-time order of run.mcap's
//! messages, `salvage` the finishing of a run whose monitor died.

mod merge;
mod recorder;
pub mod ros1;
mod rows;
mod salvage;

use std::path::PathBuf;

use protocol::messages::{ControllerCommand, GateActuation, PlantState};
use protocol::services::{CONTROLLER_COMMAND, GATE_ACTUATION, PLANT_STATE};

pub use recorder::{mcap_options, RunRecorder};
pub use rows::*;
pub use salvage::{recover, Recovered};

/// A JSON channel: its topic, schema name and JSON schema.
pub type JsonChannel = (&'static str, &'static str, Vec<u8>);

/// The JSON channels of the live view, in order (state, command, actuation, events): each
/// one's topic, schema name and JSON schema. `run.mcap` holds the same topics with the
/// same field names (the samples under their ROS 1 schemas, the events' rows as this
/// JSON), so one Foxglove layout shows both.
pub fn json_channels() -> Result<[JsonChannel; 4], serde_json::Error> {
    Ok([
        (PLANT_STATE, "ArmPlantState", serde_json::to_vec(&schemars::schema_for!(PlantState))?),
        (CONTROLLER_COMMAND, "ArmControllerCommand", serde_json::to_vec(&schemars::schema_for!(ControllerCommand))?),
        (GATE_ACTUATION, "ArmGateActuation", serde_json::to_vec(&schemars::schema_for!(GateActuation))?),
        events_channel()?,
    ])
}

/// The events' rows channel, the one JSON channel of `run.mcap` too.
pub fn events_channel() -> Result<JsonChannel, serde_json::Error> {
    Ok((EVENTS_TOPIC, "ArmEventRow", serde_json::to_vec(&schemars::schema_for!(EventRow))?))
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
/// The bridge's closing link counts (`bridge --counts-json`), where `arm run` puts them.
pub const BRIDGE_JSON: &str = "bridge.json";
/// The bus host's report (its closing counts), where `arm run` puts a chain's.
pub const BUS_JSON: &str = "bus.json";

/// How a sample reached the monitor, kept beside its bytes for a replay: when the drain
/// that took it began (CLOCK_MONOTONIC ns), and from which writer of its service (1;
/// 2 for the commands of a controller restarted once, and so on).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
pub struct Delivery {
    pub received_ns: u64,
    pub writer: u64,
}

/// The samples' topics in `run.mcap`, one channel each, in the replay's order (state,
/// command, actuation, reference notices). Each message is a [`Delivery`] followed by
/// the sample's `#[repr(C)]` bytes, little-endian, as they were in shared memory (so
/// every float, a NaN's payload too, is exact). The first three are in the ROS 1
/// encoding with a schema that names those bytes ([`ros1`]); the fourth holds the
/// controller's answers to live trajectory posts, each with the post as it came (what a
/// replay needs to follow a run whose target changed while it ran), in
/// [`RAW_ENCODING`], without a schema.
pub const SAMPLE_TOPICS: [&str; 4] = [PLANT_STATE, CONTROLLER_COMMAND, GATE_ACTUATION, NOTICES_TOPIC];

/// The topic of the controller's answers to live posts.
pub const NOTICES_TOPIC: &str = "raw/arm/controller/reference";

/// Where records written before the ROS 1 channels kept the first three samples' bytes
/// (the same bytes, in [`RAW_ENCODING`]), beside a JSON copy of each on
/// [`SAMPLE_TOPICS`]. A reader takes these too, so older records still replay.
pub const OLD_RAW_TOPICS: [&str; 3] = ["raw/arm/plant/state", "raw/arm/controller/command", "raw/arm/gate/actuation"];

/// The message encoding of a channel whose messages are a [`Delivery`] and a sample's
/// bytes, without a schema.
pub const RAW_ENCODING: &str = "arm-repr-c-le";

/// Which of [`SAMPLE_TOPICS`] a channel of `run.mcap` holds, by its topic and message
/// encoding (an older file's raw channels included; its JSON copies are not samples).
pub fn sample_channel(topic: &str, encoding: &str) -> Option<usize> {
    match encoding {
        ros1::ENCODING => SAMPLE_TOPICS[..3].iter().position(|t| *t == topic),
        RAW_ENCODING if topic == NOTICES_TOPIC => Some(3),
        RAW_ENCODING => OLD_RAW_TOPICS.iter().position(|t| *t == topic),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use protocol::law::LawKind;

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
        // Up to the flush but the last 100 ms, which wait for the time order: 200 states.
        assert_eq!(got.mcap_messages, 200, "every message up to the flush but the held ones");
        assert_eq!(got.cut_rows, 1);
        assert_eq!(got.summary.ticks, 300);
        assert!(got.summary.incomplete.is_some());
        // The rewritten file is complete: the standard (strict) reader opens it.
        let bytes = std::fs::read(dir.join(RUN_MCAP)).unwrap();
        assert_eq!(mcap::MessageStream::new(&bytes).unwrap().count(), 200);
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
            let schema = m.channel.schema.as_ref().unwrap();
            if m.channel.message_encoding == ros1::ENCODING {
                assert_eq!(schema.encoding, ros1::SCHEMA_ENCODING);
                // A delivery, then the sample's bytes: 16 + 152 for a state, named by
                // the schema.
                if m.channel.topic == PLANT_STATE {
                    assert_eq!(m.data.len(), 16 + std::mem::size_of::<PlantState>());
                    let s: PlantState = bytemuck::pod_read_unaligned(&m.data[16..]);
                    assert_eq!(s.seq, s.tick);
                    let v = ros1::decode_message(&m).unwrap();
                    assert_eq!(v["tick"], s.tick);
                }
                continue;
            }
            assert_eq!((m.channel.topic.as_str(), schema.encoding.as_str()), (EVENTS_TOPIC, "jsonschema"));
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            assert!(v.get("tick").is_some() && v.get("interval_s").is_some());
        }
        assert_eq!(per_topic.get(PLANT_STATE), Some(&10));
        assert_eq!(per_topic.get(CONTROLLER_COMMAND), Some(&10));
        assert_eq!(per_topic.get(GATE_ACTUATION), Some(&3));
        assert_eq!(per_topic.get(EVENTS_TOPIC), Some(&3));
        assert_eq!(per_topic.len(), 4, "{per_topic:?}");
        assert!(dir.join(SUMMARY_JSON).exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
