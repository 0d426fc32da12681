//! The viewer's statistics topic: what the samples read so far say about the run.

use hdrhistogram::Histogram;
use monitor::RunStats;
use protocol::messages::{ControllerCommand, GateActuation, PlantState};
use protocol::Scenario;
use runtime::ReaderCounts;
use serde::Serialize;

/// The statistics topic, published a few times a second.
pub const STATS_TOPIC: &str = "arm/view/stats";

/// A distribution's p50, p99 and maximum (None before the first value).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Percentiles {
    pub p50: Option<f64>,
    pub p99: Option<f64>,
    pub max: Option<f64>,
}

/// One count per service the viewer reads.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, schemars::JsonSchema)]
pub struct PerService {
    pub state: u64,
    pub command: u64,
    pub actuation: u64,
}

/// One message of [`STATS_TOPIC`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, schemars::JsonSchema)]
pub struct LiveStats {
    /// The newest state's tick and run time, s.
    pub tick: u64,
    pub t_s: f64,
    /// Events sent so far (actuations read), and the share of ticks without one.
    pub events: u64,
    pub saving_vs_periodic: f64,
    /// Samples the viewer read, missed (gaps in `seq`: its reader overflowed, or it
    /// joined late) and rejected as stale, per service.
    pub received: PerService,
    pub lost: PerService,
    pub stale: PerService,
    /// State publication to the plant taking the actuation that answers it, µs.
    pub to_plant_us: Percentiles,
    /// How late each tick started against its deadline, µs.
    pub lateness_us: Percentiles,
    /// The plant's count of ticks later than the tolerance.
    pub missed_deadlines: u64,
    /// Fault records the plant published.
    pub faults: u64,
    /// States and commands read but not forwarded (`--view-rate-hz`).
    pub decimated: u64,
    /// Foxglove clients connected.
    pub clients: u64,
}

/// What the viewer has read so far.
pub struct Live {
    stats: RunStats,
    to_plant_ns: Histogram<u64>,
    lateness_ns: Histogram<u64>,
    newest: Option<(u64, f64)>,
    missed: u64,
    faults: u64,
    decimated: u64,
}

fn histogram() -> Histogram<u64> {
    // 3 significant digits up to an hour in ns: a fixed size, never a reallocation.
    Histogram::new_with_bounds(1, 3_600_000_000_000, 3).unwrap_or_else(|_| unreachable!("valid bounds"))
}

fn percentiles(h: &Histogram<u64>) -> Percentiles {
    if h.is_empty() {
        return Percentiles::default();
    }
    let us = |ns: u64| Some(ns as f64 / 1e3);
    Percentiles { p50: us(h.value_at_quantile(0.5)), p99: us(h.value_at_quantile(0.99)), max: us(h.max()) }
}

impl Live {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            stats: RunStats::new(scenario),
            to_plant_ns: histogram(),
            lateness_ns: histogram(),
            newest: None,
            missed: 0,
            faults: 0,
            decimated: 0,
        }
    }

    pub fn state(&mut self, s: &PlantState) {
        self.newest = Some((s.tick, s.t_s));
        self.missed = s.missed_deadlines;
        let _ = self.lateness_ns.record(s.lateness_ns.max(1));
        if s.actuation_received_ns != 0 {
            let _ = self.to_plant_ns.record(s.actuation_received_ns.saturating_sub(s.actuation_answers_ns).max(1));
        }
    }

    /// The trigger statistics, with the same code as the monitor's and `sim`'s.
    pub fn command(&mut self, c: &ControllerCommand) {
        self.stats.record_tick(c.t_s, c.z1_rad, &c.slots);
        self.stats.record_psi(c.psi_nm);
    }

    pub fn actuation(&mut self, a: &GateActuation) {
        self.stats.record_event(a.tick, a.u_nm);
    }

    pub fn fault(&mut self) {
        self.faults += 1;
    }

    pub fn decimated(&mut self) {
        self.decimated += 1;
    }

    /// The statistics now, with the readers' counts (state, command, actuation).
    pub fn snapshot(&self, counts: [ReaderCounts; 3], clients: u64) -> LiveStats {
        let per = |f: fn(&ReaderCounts) -> u64| PerService {
            state: f(&counts[0]),
            command: f(&counts[1]),
            actuation: f(&counts[2]),
        };
        let (tick, t_s) = self.newest.unwrap_or((0, 0.0));
        let summary = self.stats.summary(None, None);
        LiveStats {
            tick,
            t_s,
            events: summary.events,
            saving_vs_periodic: summary.saving_vs_periodic,
            received: per(|c| c.received),
            lost: per(|c| c.lost),
            stale: per(|c| c.stale),
            to_plant_us: percentiles(&self.to_plant_ns),
            lateness_us: percentiles(&self.lateness_ns),
            missed_deadlines: self.missed,
            faults: self.faults,
            decimated: self.decimated,
            clients,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_statistics_count_what_was_read() {
        let s = Scenario::paper();
        let mut live = Live::new(&s);
        for k in 0..100u64 {
            let t = s.time_of_tick(k);
            let answered = if k % 10 == 1 { 1_000 + 50_000 * (k / 10 + 1) } else { 0 };
            live.state(&PlantState {
                tick: k,
                t_s: t,
                lateness_ns: 1_000 * k,
                actuation_received_ns: answered,
                actuation_answers_ns: if answered != 0 { 1_000 } else { 0 },
                missed_deadlines: k / 50,
                ..Default::default()
            });
            live.command(&ControllerCommand { tick: k, t_s: t, ..Default::default() });
            if k % 10 == 0 {
                live.actuation(&GateActuation { tick: k, t_s: t, u_nm: 1.0, ..Default::default() });
            }
        }
        let counts = ReaderCounts { received: 100, lost: 2, ..Default::default() };
        let st = live.snapshot([counts, counts, ReaderCounts::default()], 1);
        assert_eq!((st.tick, st.events, st.missed_deadlines, st.lost.state, st.clients), (99, 10, 1, 2, 1));
        assert!((st.saving_vs_periodic - 0.9).abs() < 1e-12);
        // Ten answered states, 50 µs apart: 50 … 500 µs to the plant.
        let p = st.to_plant_us;
        assert!((p.p50.unwrap() - 250.0).abs() < 1.0 && (p.max.unwrap() - 500.0).abs() < 1.0, "{p:?}");
        assert!((st.lateness_us.max.unwrap() - 99.0).abs() < 0.1, "{:?}", st.lateness_us);
    }
}
