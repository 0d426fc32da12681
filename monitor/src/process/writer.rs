//! The monitor's two writers: the records, on a thread of their own so file I/O never
//! delays a drain, and the live status file `arm top` reads.

use std::cell::RefCell;
use std::path::PathBuf;
use std::rc::Rc;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use protocol::services::Clock;

use crate::records::{RecordError, RunRecorder};
use crate::state::Record;

use super::MonitorArgs;

/// How often the records reach the disk.
pub(super) const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// What the monitor's thread hands the record writer.
enum ToWriter {
    /// A wake's records, each joint's (its index, its records in order).
    Records(Vec<(usize, Vec<Record>)>),
    /// Close a joint's records with this summary; the answer is the first write that
    /// failed, if one did.
    Finish(usize, Box<crate::Summary>, mpsc::Sender<Option<RecordError>>),
}

/// The record writer of one run, or of every joint of a chain: one thread of its own, so
/// file I/O never delays a drain (and the queues never back up into the control loop),
/// fed once a wake for every joint (at 8 joints a thread and a hand-over per joint cost
/// the monitor a futex wake-up and the writers a context switch each, every wake).
pub(super) struct RecordsWriter {
    tx: Option<mpsc::Sender<ToWriter>>,
    /// This wake's records, handed over at its end ([`RecordsWriter::hand_over`]).
    pending: RefCell<Vec<(usize, Vec<Record>)>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

/// One joint's records: the shared writer, and which of its recorders is this joint's.
pub(super) struct Records {
    pub(super) dir: PathBuf,
    joint: usize,
    writer: Rc<RecordsWriter>,
}

impl RecordsWriter {
    /// The records of each run in `runs` (its directory, its sample period and law), one
    /// thread writing all of them; each run's [`Records`], in their order.
    pub(super) fn start(runs: &[(PathBuf, f64, protocol::law::LawKind)]) -> Result<Vec<Records>, RecordError> {
        let mut recs = Vec::with_capacity(runs.len());
        for (dir, h_s, law) in runs {
            recs.push(RunRecorder::create(dir, *h_s, *law)?);
        }
        let (tx, rx) = mpsc::channel::<ToWriter>();
        let handle = std::thread::Builder::new()
            .name("records".into())
            .spawn(move || write(recs, &rx))
            .map_err(|source| RecordError::Io { path: runs.first().map(|r| r.0.clone()).unwrap_or_default(), error: source })?;
        let writer = Rc::new(Self { tx: Some(tx), pending: RefCell::new(Vec::new()), handle: Some(handle) });
        Ok(runs.iter().enumerate().map(|(joint, r)| Records { dir: r.0.clone(), joint, writer: writer.clone() }).collect())
    }

    /// Hands this wake's records of every joint to the writer, in one message (none: nothing
    /// to hand).
    pub(super) fn hand_over(&self) {
        let batch = std::mem::take(&mut *self.pending.borrow_mut());
        if let (false, Some(tx)) = (batch.is_empty(), &self.tx) {
            let _ = tx.send(ToWriter::Records(batch));
        }
    }
}

impl Drop for RecordsWriter {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// The writer's thread. Everything received is on disk within [`FLUSH_EVERY`], so a
/// monitor killed with -9 loses at most that (`recover` finishes the files). After a
/// joint's first failed write (a full or read-only disk) nothing more of it is written,
/// and the monitor goes on counting: the loop never waits for its disk.
fn write(recs: Vec<RunRecorder>, rx: &mpsc::Receiver<ToWriter>) {
    let mut recs: Vec<Option<RunRecorder>> = recs.into_iter().map(Some).collect();
    let mut failed: Vec<Option<RecordError>> = recs.iter().map(|_| None).collect();
    let mut flushed = Instant::now();
    loop {
        match rx.recv_timeout(FLUSH_EVERY.saturating_sub(flushed.elapsed())) {
            Ok(ToWriter::Records(batch)) => {
                for (joint, records) in batch {
                    if let (Some(rec), None) = (recs.get_mut(joint).and_then(Option::as_mut), failed.get(joint).and_then(Option::as_ref)) {
                        if let Err(e) = records.into_iter().try_for_each(|r| put(rec, r)) {
                            said_failed(&e);
                            failed[joint] = Some(e);
                        }
                    }
                }
            }
            Ok(ToWriter::Finish(joint, summary, answer)) => {
                let rec = recs.get_mut(joint).and_then(Option::take);
                let fail = failed.get_mut(joint).and_then(Option::take);
                let fail = match (rec, fail) {
                    (Some(rec), None) => rec.finish(&summary).err(),
                    (_, fail) => fail,
                };
                let _ = answer.send(fail);
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => return,
        }
        if flushed.elapsed() >= FLUSH_EVERY {
            flushed = Instant::now();
            for (rec, fail) in recs.iter_mut().zip(failed.iter_mut()) {
                if let (Some(r), None) = (rec.as_mut(), fail.as_ref()) {
                    if let Err(e) = r.flush() {
                        said_failed(&e);
                        *fail = Some(e);
                    }
                }
            }
        }
    }
}

fn put(rec: &mut RunRecorder, record: Record) -> Result<(), RecordError> {
    match record {
        Record::State(s, d) => rec.state(&s, d),
        Record::Command(c, d) => rec.command(&c, d),
        Record::Actuation(a, d) => rec.actuation(&a, d),
        Record::Notice(n, d) => rec.notice(&n, d),
        Record::Row(row) => rec.trace_row(&row),
        Record::Batch => rec.end_of_batch(),
    }
}

fn said_failed(e: &RecordError) {
    runtime::say!("monitor: writing the records: {e}; no more records are written, the run goes on");
}

impl Records {
    /// Queues a wake's records of this joint for the writer ([`RecordsWriter::hand_over`]
    /// at the wake's end); if the writer has failed, `finish` reports why.
    pub(super) fn send(&self, records: Vec<Record>) {
        if !records.is_empty() {
            self.writer.pending.borrow_mut().push((self.joint, records));
        }
    }

    /// The writer this joint's records go through (every joint's of a chain).
    pub(super) fn shared_writer(&self) -> Rc<RecordsWriter> {
        self.writer.clone()
    }

    /// Closes the records with `summary`; what could not be written is said in it
    /// (`records_lost`) and returned. A summary.json that cannot be written either is
    /// said on stderr with its path.
    pub(super) fn finish(self, summary: &mut crate::Summary) -> anyhow::Result<Option<String>> {
        self.writer.hand_over();
        let (answer, reply) = mpsc::channel();
        let asked = self.writer.tx.as_ref().map(|tx| tx.send(ToWriter::Finish(self.joint, Box::new(summary.clone()), answer)));
        let failed = match (asked, reply.recv()) {
            (Some(Ok(())), Ok(failed)) => failed,
            _ => return Err(anyhow::anyhow!("the record writer ended before the records were closed")),
        };
        let Some(e) = failed else { return Ok(None) };
        let why = format!("writing the records failed ({e}): they stop where it failed");
        summary.records_lost = Some(why.clone());
        let path = self.dir.join(crate::records::SUMMARY_JSON);
        if let Err(e) = std::fs::write(&path, serde_json::to_string_pretty(summary)? + "\n") {
            let _ = std::fs::remove_file(&path);
            runtime::say!("monitor: {}: {e}; the report below is the only copy of the run's figures", path.display());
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
            runtime::say!(
                "monitor: writing {} into {}: {e}; no more live status",
                crate::status::STATUS_FILE,
                self.dir.display()
            );
            self.every = Duration::MAX;
        }
    }
}
