//! The figures of each move of a reference (`moves` or `waypoints`): its settling from
//! the move's start, and the events while it moves and while it holds.

use protocol::reference::MoveSpan;
use serde::{Deserialize, Serialize};

use crate::summary::{track_bands, Settling};

/// One move's figures in `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MoveSummary {
    /// When y_d starts to move, s from the run's start.
    pub start_s: f64,
    /// When y_d reaches the target, s.
    pub reached_s: f64,
    /// The target, rad.
    pub target_rad: f64,
    /// When |z1| entered each band for good (until the next move, or the end of the run),
    /// s after the move's start; null if it never did.
    pub settling_s: Settling,
    /// Events while y_d moves, and while it holds the target.
    pub events_moving: u64,
    pub events_holding: u64,
}

/// The live trajectory posts of a run in `summary.json`: how many the controller
/// accepted, refused (per rule, by the refusal's name) and never read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PostsSummary {
    pub accepted: u64,
    pub refused: std::collections::BTreeMap<String, u64>,
    /// Posts lost to the controller's full queue (a flood), counted from the writers' seq.
    pub unread: u64,
}

impl PostsSummary {
    /// None when no post came.
    pub fn of(c: &protocol::live::PostCounts) -> Option<Self> {
        if c.accepted + c.refused_total() == 0 {
            return None;
        }
        let refused = c.refused_by_name().into_iter().map(|(name, n)| (name.to_owned(), n)).collect();
        Some(Self { accepted: c.accepted, refused, unread: c.unread })
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct Acc {
    inside_since_s: [Option<f64>; 3],
    events_moving: u64,
    events_holding: u64,
}

/// The streaming accumulator of every move's figures.
#[derive(Debug, Clone, Default)]
pub struct Moves {
    spans: Vec<MoveSpan>,
    acc: Vec<Acc>,
}

impl Moves {
    pub fn new(spans: Vec<MoveSpan>) -> Self {
        let acc = vec![Acc::default(); spans.len()];
        Self { spans, acc }
    }

    /// The reference changed (a live trajectory took over): its moves are now `spans`.
    /// The moves it kept (those that started before the change, the same spans) keep
    /// their figures; the rest start afresh.
    pub fn update(&mut self, spans: Vec<MoveSpan>) {
        let kept = self.spans.iter().zip(&spans).take_while(|(a, b)| a.start_s == b.start_s).count();
        self.acc.truncate(kept);
        self.acc.resize(spans.len(), Acc::default());
        self.spans = spans;
    }

    /// The move whose window [start, next start) holds `t_s`.
    fn at(&self, t_s: f64) -> Option<usize> {
        self.spans.partition_point(|m| m.start_s <= t_s).checked_sub(1)
    }

    /// One controller sample.
    pub fn record_tick(&mut self, t_s: f64, z1_rad: f64) {
        if let Some(i) = self.at(t_s) {
            track_bands(&mut self.acc[i].inside_since_s, t_s, z1_rad);
        }
    }

    /// One event at `t_s`.
    pub fn record_event(&mut self, t_s: f64) {
        let Some(i) = self.at(t_s) else { return };
        if t_s < self.spans[i].reached_s {
            self.acc[i].events_moving += 1;
        } else {
            self.acc[i].events_holding += 1;
        }
    }

    pub fn summary(&self) -> Vec<MoveSummary> {
        self.spans
            .iter()
            .zip(&self.acc)
            .map(|(m, a)| {
                let after = |since: Option<f64>| since.map(|t| t - m.start_s);
                MoveSummary {
                    start_s: m.start_s,
                    reached_s: m.reached_s,
                    target_rad: m.target_rad,
                    settling_s: Settling {
                        deg2: after(a.inside_since_s[0]),
                        deg1: after(a.inside_since_s[1]),
                        rad0_01: after(a.inside_since_s[2]),
                    },
                    events_moving: a.events_moving,
                    events_holding: a.events_holding,
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_move_settles_from_its_own_start_and_counts_its_events_by_phase() {
        let spans = vec![
            MoveSpan { start_s: 0.0, reached_s: 1.0, target_rad: 1.0 },
            MoveSpan { start_s: 5.0, reached_s: 6.0, target_rad: 0.0 },
        ];
        let mut m = Moves::new(spans);
        // Move 1: outside 2° until 0.5 s, inside 0.01 rad from 2 s on. Move 2: an
        // excursion at 5.5 s, inside every band from 6.2 s.
        for k in 0..100 {
            let t = k as f64 * 0.1;
            let z1 = match t {
                t if t < 0.5 => 0.1,
                t if t < 2.0 => 0.02,
                t if t < 5.5 => 0.001,
                t if t < 6.2 => 0.05,
                _ => 0.0,
            };
            m.record_tick(t, z1);
        }
        for t in [0.2, 0.9, 1.5, 5.1, 7.0, 8.0] {
            m.record_event(t);
        }
        let s = m.summary();
        assert!((s[0].settling_s.deg2.unwrap() - 0.5).abs() < 1e-9, "{:?}", s[0]);
        assert!((s[0].settling_s.rad0_01.unwrap() - 2.0).abs() < 1e-9, "{:?}", s[0]);
        assert!((s[1].settling_s.deg2.unwrap() - 1.2).abs() < 1e-9, "{:?}", s[1]);
        assert_eq!((s[0].events_moving, s[0].events_holding), (2, 1));
        assert_eq!((s[1].events_moving, s[1].events_holding), (1, 2));
    }
}
