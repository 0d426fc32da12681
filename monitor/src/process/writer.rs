//! The monitor's two writers: the records, on a thread of their own so file I/O never
//! delays a drain, and the live status file `arm top` reads.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use protocol::services::Clock;

use crate::records::{RecordError, RunRecorder};
use crate::state::Record;

use super::MonitorArgs;

/// How often the records reach the disk.
pub(super) const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// The record writer runs on its own thread, so file I/O never delays the monitor's
/// draining of its queues (and the queues never back up into the control loop).
pub(super) struct Records {
    pub(super) dir: PathBuf,
    /// A wake's records, in one message: one hand-over (and at most one wake-up of the
    /// writer) per wake, not one per sample (at 8 joints, 40 000 a second cost a fifth of
    /// a core in futex calls and context switches).
    pub(super) tx: mpsc::Sender<Vec<Record>>,
    pub(super) handle: std::thread::JoinHandle<Written>,
}

/// What the record writer leaves: the recorder, and the first write that failed (a full
/// or read-only disk). After a failure nothing more is written, and the monitor goes on
/// counting: the loop never waits for its disk.
pub(super) struct Written {
    pub(super) rec: RunRecorder,
    pub(super) failed: Option<RecordError>,
}

impl Records {
    pub(super) fn start(dir: &Path, h_s: f64, law: protocol::law::LawKind) -> Result<Self, RecordError> {
        let mut rec = RunRecorder::create(dir, h_s, law)?;
        let (tx, rx) = mpsc::channel::<Vec<Record>>();
        let handle = std::thread::Builder::new()
            .name("records".into())
            .spawn(move || {
                // Everything received is on disk within FLUSH_EVERY, so a monitor killed
                // with -9 loses at most that (`recover` finishes the files).
                let mut flushed = Instant::now();
                let mut failed = None;
                loop {
                    let records = match rx.recv_timeout(FLUSH_EVERY.saturating_sub(flushed.elapsed())) {
                        Ok(r) => r,
                        Err(mpsc::RecvTimeoutError::Timeout) => Vec::new(),
                        Err(mpsc::RecvTimeoutError::Disconnected) => return Written { rec, failed },
                    };
                    if failed.is_some() {
                        continue;
                    }
                    let wrote = records.into_iter().try_for_each(|record| match record {
                        Record::State(s, d) => rec.state(&s, d),
                        Record::Command(c, d) => rec.command(&c, d),
                        Record::Actuation(a, d) => rec.actuation(&a, d),
                        Record::Notice(n, d) => rec.notice(&n, d),
                        Record::Row(row) => rec.trace_row(&row),
                        Record::Batch => rec.end_of_batch(),
                    });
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

    /// Hands a wake's records to the writer (none: nothing to hand); if the writer has
    /// failed, `finish` reports why.
    pub(super) fn send(&self, records: Vec<Record>) {
        if !records.is_empty() {
            let _ = self.tx.send(records);
        }
    }

    /// Closes the records with `summary`; what could not be written is said in it
    /// (`records_lost`) and returned. A summary.json that cannot be written either is
    /// said on stderr with its path.
    pub(super) fn finish(self, summary: &mut crate::Summary) -> anyhow::Result<Option<String>> {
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

/// The live status file ([`crate::status`]), written every `every` while the run goes on.
pub(super) struct StatusWriter {
    pub(super) dir: PathBuf,
    pub(super) every: Duration,
    pub(super) at: Instant,
    pub(super) domain: String,
    pub(super) clock: Clock,
}

impl StatusWriter {
    pub(super) fn new(args: &MonitorArgs) -> Option<Self> {
        let dir = args.out.clone().filter(|_| args.status_every_s > 0.0)?;
        Some(Self {
            dir,
            every: Duration::from_secs_f64(args.status_every_s),
            at: Instant::now(),
            domain: args.stack.domain.clone(),
            clock: args.stack.clock,
        })
    }

    pub(super) fn due(&self) -> bool {
        self.at.elapsed() >= self.every
    }

    /// Writes one status; a failure is said once, and no status is written after it.
    pub(super) fn write(&mut self, summary: crate::Summary, history: crate::status::History, ended: bool) {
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
