//! Reading a run's records in a test: the reference run, the MCAP channels and the CSV rows.

use std::path::Path;
use std::process::Command;

use crate::*;

/// Runs the in-process reference `arm sim` with `args`; returns its summary and CSV trace.
pub fn reference(args: &[&str]) -> Result<(Summary, String)> {
    let bin = binaries()?.join("arm");
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let csv = dir.path().join("trace.csv");
    let json = dir.path().join("summary.json");
    let out = Command::new(bin)
        .arg("sim")
        .args(args)
        .arg("--csv")
        .arg(&csv)
        .arg("--json")
        .arg(&json)
        .arg("-q")
        .current_dir(root())
        .output()
        .map_err(|e| format!("running arm sim: {e}"))?;
    if !out.status.success() {
        return Err(format!("arm sim {args:?} failed: {}", String::from_utf8_lossy(&out.stderr)));
    }
    let summary = serde_json::from_str(&std::fs::read_to_string(&json).map_err(|e| e.to_string())?)
        .map_err(|e| format!("parsing sim's summary: {e}"))?;
    let trace = std::fs::read_to_string(&csv).map_err(|e| e.to_string())?;
    Ok((summary, trace))
}

/// Messages per topic in an MCAP file, read back with the `mcap` crate; every message
/// must read by its channel's schema ([`message`]), and every sample of a service (not
/// the recorder's derived `arm/records/*` channels) must carry its `seq`. A channel
/// without a schema (`raw/*`, for replay) is counted as it is.
pub fn mcap_counts(path: &Path) -> Result<std::collections::BTreeMap<String, u64>> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut counts = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).map_err(|e| format!("{}: {e}", path.display()))? {
        let m = m.map_err(|e| format!("{}: {e}", path.display()))?;
        if m.channel.message_encoding != monitor::records::RAW_ENCODING {
            let v = message(&m)?;
            let derived = m.channel.topic.starts_with("arm/records/");
            if !v.is_object() || (!derived && v.get("seq").is_none()) {
                return Err(format!("message on {} without seq: {v}", m.channel.topic));
            }
        }
        *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
    }
    Ok(counts)
}

/// A message as its channel's schema reads it: a sample's bytes by its ROS 1 schema, a
/// row as JSON by its JSON schema.
pub fn message(m: &mcap::Message) -> Result<serde_json::Value> {
    use monitor::records::ros1;
    let schema = m.channel.schema.as_ref().ok_or_else(|| format!("channel {} has no schema", m.channel.topic))?;
    match (m.channel.message_encoding.as_str(), schema.encoding.as_str()) {
        ("json", "jsonschema") => serde_json::from_slice(&m.data).map_err(|e| format!("message not JSON: {e}")),
        _ => ros1::decode_message(m).map(serde_json::Value::Object),
    }
}

/// Rows of `events.csv`.
pub fn events_rows(path: &Path) -> Result<Vec<monitor::records::EventRow>> {
    csv_rows(path)
}

/// Rows of `trace.csv`.
pub fn trace_rows(path: &Path) -> Result<Vec<monitor::records::TickRecord>> {
    csv_rows(path)
}

fn csv_rows<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<T>> {
    let mut r = csv::Reader::from_path(path).map_err(|e| format!("{}: {e}", path.display()))?;
    r.deserialize().map(|row| row.map_err(|e| format!("{}: {e}", path.display()))).collect()
}

/// The messages of one topic of an MCAP file, in file order, as their schema reads them
/// ([`message`]).
pub fn mcap_messages(path: &Path, topic: &str) -> Result<Vec<serde_json::Value>> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).map_err(|e| format!("{}: {e}", path.display()))? {
        let m = m.map_err(|e| format!("{}: {e}", path.display()))?;
        if m.channel.topic == topic {
            out.push(message(&m)?);
        }
    }
    Ok(out)
}

/// The `u64` field `key` of a JSON message.
pub fn field(v: &serde_json::Value, key: &str) -> u64 {
    v.get(key).and_then(serde_json::Value::as_u64).unwrap_or_else(|| panic!("message without {key}: {v}"))
}

