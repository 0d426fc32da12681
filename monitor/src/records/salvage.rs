//! Finishing the records of a run whose monitor died: every complete row kept, run.mcap
//! rewritten from what a streaming reader gets out of it, summary.json computed from the rows.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::summary::Summary;

use super::recorder::mcap_writer;
use super::*;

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

