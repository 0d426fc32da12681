//! The monitor's live status: the summary so far, written into the records directory a
//! few times a second (and once more, final, at the end) for outside readers such as
//! `arm top`. A file, so a reader never joins the stack's domain.

use std::collections::VecDeque;
use std::path::Path;

use serde::{Deserialize, Serialize};

use runtime::files::read_small_file;

use crate::Summary;

/// The live status file in a run's records directory.
pub const STATUS_FILE: &str = "live.json";

/// How many points each history keeps (the newest).
pub const HISTORY_POINTS: usize = 300;

/// One |z1| point of the history every this long of run time, s.
pub const Z1_EVERY_S: f64 = 0.1;

/// What the monitor says about its run while it runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LiveStatus {
    pub domain: String,
    pub clock: String,
    pub monitor_pid: u32,
    /// When this status was written, ms since the Unix epoch.
    pub written_unix_ms: u64,
    /// The monitor's last status: `summary` is the one in summary.json.
    pub ended: bool,
    /// The summary so far (the final one once `ended`). While the run goes on it has no
    /// stalls, cause or manifest yet: those are settled at the end.
    pub summary: Summary,
    pub history: History,
}

/// The recent course of the run, for a small plot.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct History {
    /// (t, |z1|) in (s, degrees), one every [`Z1_EVERY_S`].
    pub z1_abs_deg: VecDeque<[f64; 2]>,
    /// (t of the event, time since the event before it), (s, s).
    pub inter_event_s: VecDeque<[f64; 2]>,
    /// (t, y_d) in (s, rad), at the pace of `z1_abs_deg`: where the joint is sent.
    #[serde(default)]
    pub yd_rad: VecDeque<[f64; 2]>,
    #[serde(skip)]
    z1_every_ticks: u64,
    #[serde(skip)]
    last_event_t_s: Option<f64>,
}

fn push(q: &mut VecDeque<[f64; 2]>, p: [f64; 2]) {
    if q.len() == HISTORY_POINTS {
        q.pop_front();
    }
    q.push_back(p);
}

impl History {
    /// The history of a run sampled every `h_s`.
    pub fn new(h_s: f64) -> Self {
        Self { z1_every_ticks: ((Z1_EVERY_S / h_s).round() as u64).max(1), ..Self::default() }
    }

    /// One controller tick: its error z1 and its reference y_d.
    pub fn tick(&mut self, tick: u64, t_s: f64, z1_rad: f64, yd_rad: f64) {
        if tick.is_multiple_of(self.z1_every_ticks.max(1)) {
            push(&mut self.z1_abs_deg, [t_s, z1_rad.abs().to_degrees()]);
            push(&mut self.yd_rad, [t_s, yd_rad]);
        }
    }

    /// One trigger event at run time `t_s`.
    pub fn event(&mut self, t_s: f64) {
        if let Some(prev) = self.last_event_t_s {
            push(&mut self.inter_event_s, [t_s, t_s - prev]);
        }
        self.last_event_t_s = Some(t_s);
    }
}

impl LiveStatus {
    /// Writes the status into `dir` whole: a reader sees the old file or the new one.
    pub fn write(&self, dir: &Path) -> std::io::Result<()> {
        runtime::files::write_whole(&dir.join(STATUS_FILE), &serde_json::to_vec(self)?)
    }

    /// The status in `dir`, if there is one that reads.
    pub fn read(dir: &Path) -> Option<Self> {
        Self::read_checked(dir).ok().flatten()
    }

    /// The status in `dir`: None when there is none (yet), or what is wrong with the file
    /// (not a regular file, unreadable, not a status), in words.
    pub fn read_checked(dir: &Path) -> Result<Option<Self>, String> {
        let bytes = match read_small_file(&dir.join(STATUS_FILE), STATUS_LIMIT) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("{STATUS_FILE}: {e}")),
        };
        serde_json::from_slice(&bytes).map(Some).map_err(|e| format!("{STATUS_FILE}: not a live status: {e}"))
    }
}

/// The most bytes a live status may have (its histories are bounded: a few tens of kB).
const STATUS_LIMIT: u64 = 4 << 20;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_history_keeps_the_newest_points_at_its_pace() {
        let mut h = History::new(1e-3);
        for k in 0..100_000u64 {
            h.tick(k, k as f64 * 1e-3, -0.5, 0.25);
            if k % 250 == 0 {
                h.event(k as f64 * 1e-3);
            }
        }
        assert_eq!((h.z1_abs_deg.len(), h.yd_rad.len()), (HISTORY_POINTS, HISTORY_POINTS));
        assert_eq!(h.yd_rad.back().map(|p| p[1]), Some(0.25));
        // One point every 100 ticks, the newest last: tick 99 900.
        let last = h.z1_abs_deg.back().copied().unwrap();
        assert!((last[0] - 99.9).abs() < 1e-9 && (last[1] - 0.5f64.to_degrees()).abs() < 1e-12, "{last:?}");
        let first = h.z1_abs_deg.front().copied().unwrap();
        assert!((first[0] - (99.9 - 0.1 * (HISTORY_POINTS - 1) as f64)).abs() < 1e-9, "{first:?}");
        // 400 events, 399 intervals, the newest 300 kept, each 0.25 s.
        assert_eq!(h.inter_event_s.len(), HISTORY_POINTS);
        assert!(h.inter_event_s.iter().all(|p| (p[1] - 0.25).abs() < 1e-9));
    }

    #[test]
    fn a_status_is_written_whole_and_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(LiveStatus::read(dir.path()), None);
        let mut history = History::new(1e-3);
        history.tick(0, 0.0, 0.25, 0.1);
        let s = LiveStatus {
            domain: "d".into(),
            clock: "realtime".into(),
            monitor_pid: 7,
            written_unix_ms: runtime::files::unix_ms(),
            ended: false,
            summary: crate::RunStats::new(&protocol::Scenario::paper()).summary(None, None),
            history,
        };
        s.write(dir.path()).unwrap();
        let back = LiveStatus::read(dir.path()).unwrap();
        assert_eq!(back.summary, s.summary);
        assert_eq!(back.history.z1_abs_deg, s.history.z1_abs_deg);
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names, vec![std::ffi::OsString::from(STATUS_FILE)], "no temporary file left");
    }
}
