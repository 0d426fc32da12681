//! Silences on arm/plant/state (realtime clock), told apart by who was silent.
//!
//! The monitor notices a silence by when it *received* states, but it is an ordinary
//! process (SCHED_OTHER, off the loop's CPU, with a record writer beside it): a monitor
//! that was itself late sees a silence the plant never had. So a silence is judged when
//! the states come back, by the plant's own stamps (`publish_ns`, the plant's
//! CLOCK_MONOTONIC, and `lateness_ns` against its tick deadline):
//! - the plant's stamps jump by more than the bound (beyond the nominal time of any ticks
//!   the monitor lost in between): the plant was silent, a [`PlantStall`];
//! - they do not: the plant published on time and only the monitor was late, a
//!   [`MonitorLate`].
//!
//! The monitor measures silences between its drains of the queue, each timed when it
//! starts: a monitor preempted after a drain does not take the wait for a silence.

use crate::summary::{MonitorLate, PlantStall};
use protocol::TickGrid;

/// What the watch tells the monitor.
#[derive(Debug, Clone, PartialEq)]
pub enum Notice {
    /// No state reached the monitor for `for_ns` after `after_tick` (told once per
    /// silence, while it lasts).
    Silent { after_tick: u64, for_ns: u64, stopped: bool },
    /// States came again after a silence of the plant's own.
    PlantStalled(PlantStall),
    /// States came again, and the plant's stamps show it published on time.
    MonitorLate(MonitorLate),
}

#[derive(Debug, Clone, Copy)]
struct Last {
    tick: u64,
    publish_ns: u64,
    received_ns: u64,
}

/// The silences of one run's state stream.
#[derive(Debug)]
pub struct SilenceWatch {
    bound_ns: u64,
    grid: TickGrid,
    last: Option<Last>,
    /// A silence told live and not yet judged: whether the plant's process was stopped.
    open: Option<bool>,
    stalls: Vec<PlantStall>,
    late: Vec<MonitorLate>,
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

impl SilenceWatch {
    /// A silence is one longer than `bound_ns`; the plant ticks on `grid`.
    pub fn new(bound_ns: u64, grid: TickGrid) -> Self {
        Self { bound_ns, grid, last: None, open: None, stalls: Vec::new(), late: Vec::new() }
    }

    /// A data state taken by the drain that started at `drain_ns` (the monitor's
    /// CLOCK_MONOTONIC). After the last data tick the plant stops before its end marker:
    /// no silence is counted from it.
    pub fn on_state(
        &mut self,
        tick: u64,
        publish_ns: u64,
        lateness_ns: u64,
        drain_ns: u64,
        last_tick: bool,
    ) -> Option<Notice> {
        let prev = self.last.take();
        if !last_tick {
            self.last = Some(Last { tick, publish_ns, received_ns: drain_ns });
        }
        let stopped = self.open.take();
        let prev = prev.filter(|p| tick > p.tick)?;
        let received_gap_ns = drain_ns.saturating_sub(prev.received_ns);
        // Ticks the monitor lost in between were published at the plant's pace, if the
        // plant kept it: only the excess over that is the plant's silence.
        let nominal_ns = self.grid.span_ns(tick - prev.tick - 1);
        let plant_gap_ns = publish_ns.saturating_sub(prev.publish_ns).saturating_sub(nominal_ns);
        if plant_gap_ns > self.bound_ns {
            let st = PlantStall {
                after_tick: prev.tick,
                lasted_ms: ms(plant_gap_ns),
                stopped: stopped.unwrap_or(false),
                resumed: true,
                late_ms: Some(ms(lateness_ns)),
            };
            self.stalls.push(st.clone());
            Some(Notice::PlantStalled(st))
        } else if received_gap_ns > self.bound_ns {
            let l =
                MonitorLate { after_tick: prev.tick, lasted_ms: ms(received_gap_ns), plant_gap_ms: ms(plant_gap_ns) };
            self.late.push(l.clone());
            Some(Notice::MonitorLate(l))
        } else {
            None
        }
    }

    /// A drain that started at `drain_ns` took no state. `stopped` asks whether the
    /// plant's process is stopped (asked once per silence).
    pub fn on_silence(&mut self, drain_ns: u64, stopped: impl FnOnce() -> bool) -> Option<Notice> {
        let last = self.last?;
        let for_ns = drain_ns.saturating_sub(last.received_ns);
        if self.open.is_some() || for_ns <= self.bound_ns {
            return None;
        }
        let stopped = stopped();
        self.open = Some(stopped);
        Some(Notice::Silent { after_tick: last.tick, for_ns, stopped })
    }

    /// The run is over at `now_ns`: a silence still open is a stall that did not end.
    pub fn finish(mut self, now_ns: u64) -> (Vec<PlantStall>, Vec<MonitorLate>) {
        if let (Some(stopped), Some(last)) = (self.open, self.last) {
            self.stalls.push(PlantStall {
                after_tick: last.tick,
                lasted_ms: ms(now_ns.saturating_sub(last.received_ns)),
                stopped,
                resumed: false,
                late_ms: None,
            });
        }
        (self.stalls, self.late)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    /// A watch with a 20 ms bound at 1 kHz.
    fn watch() -> SilenceWatch {
        SilenceWatch::new(20 * MS, TickGrid::new(MS, 0))
    }

    /// Ticks `from..to` published on time from `t0`, each received at the drain that
    /// starts at its publication rounded up to 10 ms, as the monitor drains.
    fn feed(w: &mut SilenceWatch, from: u64, to: u64, t0: u64, shift_ns: u64) -> Vec<Notice> {
        let mut out = Vec::new();
        for k in from..to {
            let publish = t0 + k * MS;
            let drain = (publish + shift_ns).div_ceil(10 * MS) * 10 * MS;
            out.extend(w.on_state(k, publish, 0, drain, false));
        }
        out
    }

    #[test]
    fn a_steady_stream_has_no_silence() {
        let mut w = watch();
        assert!(feed(&mut w, 0, 1000, 0, 0).is_empty());
        assert_eq!(w.on_silence(1005 * MS, || panic!("not asked")), None);
        let (stalls, late) = w.finish(1010 * MS);
        assert!(stalls.is_empty() && late.is_empty());
    }

    #[test]
    fn a_stopped_plant_is_one_stall_of_its_own_length() {
        let mut w = watch();
        feed(&mut w, 0, 100, 0, 0);
        // Stopped after tick 99 for 41 ms: the monitor notices while it lasts.
        let silent = w.on_silence(130 * MS, || true);
        assert_eq!(silent, Some(Notice::Silent { after_tick: 99, for_ns: 30 * MS, stopped: true }));
        assert_eq!(w.on_silence(140 * MS, || panic!("asked once")), None);
        // Tick 100 comes 41 ms late, then the plant catches up back to back.
        let back = w.on_state(100, 141 * MS, 41 * MS, 150 * MS, false);
        match back {
            Some(Notice::PlantStalled(st)) => {
                assert_eq!(st.after_tick, 99);
                assert!((st.lasted_ms - 42.0).abs() < 1e-9, "{st:?}");
                assert!(st.stopped && st.resumed);
                assert_eq!(st.late_ms, Some(41.0));
            }
            other => panic!("{other:?}"),
        }
        for k in 101..141 {
            assert_eq!(w.on_state(k, 141 * MS + (k - 100) * 10_000, 0, 150 * MS, false), None, "catch-up tick {k}");
        }
        assert!(feed(&mut w, 141, 300, 0, 0).is_empty());
        let (stalls, late) = w.finish(300 * MS);
        assert_eq!(stalls.len(), 1);
        assert!(late.is_empty());
    }

    #[test]
    fn a_late_monitor_is_not_a_plant_stall() {
        let mut w = watch();
        feed(&mut w, 0, 100, 0, 0);
        // The monitor itself did not run for 50 ms: its next drain takes 50 states that
        // the plant published on time.
        let notices = feed(&mut w, 100, 150, 0, 50 * MS);
        assert_eq!(notices.len(), 1, "{notices:?}");
        match &notices[0] {
            Notice::MonitorLate(l) => {
                assert_eq!(l.after_tick, 99);
                assert!(l.lasted_ms > 20.0 && l.plant_gap_ms <= 1.0, "{l:?}");
            }
            other => panic!("{other:?}"),
        }
        let (stalls, late) = w.finish(200 * MS);
        assert!(stalls.is_empty());
        assert_eq!(late.len(), 1);
    }

    #[test]
    fn states_the_monitor_lost_do_not_make_a_stall() {
        let mut w = watch();
        feed(&mut w, 0, 100, 0, 0);
        // A monitor stopped for 5 s loses the oldest states (its queue overflows): the
        // next one it takes is tick 3000, published on time.
        let n = w.on_state(3000, 3000 * MS, 0, 3010 * MS, false);
        assert!(matches!(n, Some(Notice::MonitorLate(_))), "{n:?}");
        // The same gap with the plant silent 30 ms inside it is the plant's.
        let mut w = watch();
        feed(&mut w, 0, 100, 0, 0);
        let n = w.on_state(3000, 3030 * MS, 0, 3040 * MS, false);
        assert!(matches!(n, Some(Notice::PlantStalled(ref st)) if (st.lasted_ms - 31.0).abs() < 1e-9), "{n:?}");
    }

    #[test]
    fn the_bound_itself_is_no_silence() {
        let mut w = watch();
        w.on_state(0, 0, 0, 0, false);
        assert_eq!(w.on_silence(20 * MS, || panic!("not a silence")), None);
        assert_eq!(w.on_state(1, 20 * MS, 0, 20 * MS, false), None);
        assert!(w.on_silence(40 * MS + 1, || false).is_some());
    }

    #[test]
    fn nothing_counts_after_the_last_tick_and_an_open_silence_is_a_stall_that_never_ended() {
        let mut w = watch();
        w.on_state(0, 0, 0, 0, false);
        w.on_state(1, MS, 0, 10 * MS, true);
        assert_eq!(w.on_silence(500 * MS, || panic!("no silence after the last tick")), None);
        assert_eq!(w.finish(500 * MS), (vec![], vec![]));

        let mut w = watch();
        w.on_state(0, 0, 0, 0, false);
        assert!(w.on_silence(30 * MS, || false).is_some());
        let (stalls, _) = w.finish(100 * MS);
        assert_eq!(stalls.len(), 1);
        assert!(!stalls[0].resumed && (stalls[0].lasted_ms - 100.0).abs() < 1e-9);
    }
}
