//! Traffic per service (counted from the publishers' `seq`) and realtime figures.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Samples of one service: `sent` is known from the publisher's `seq` (or its end
/// marker), so `lost` is exact even for samples never seen. `stale` are duplicates,
/// replays and samples that went back: rejected, and not counted as received.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ServiceCount {
    pub sent: u64,
    pub received: u64,
    pub lost: u64,
    #[serde(default)]
    pub stale: u64,
    /// Payload bytes received.
    pub bytes: u64,
}

impl ServiceCount {
    /// The count of a reader of samples of `sample_bytes` each.
    pub fn of(c: runtime::ReaderCounts, sample_bytes: u64) -> Self {
        Self { sent: c.sent, received: c.received, lost: c.lost, stale: c.stale, bytes: c.received * sample_bytes }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Services {
    pub state: ServiceCount,
    pub command: ServiceCount,
    pub actuation: ServiceCount,
    /// Actuations the plant reports having received (from its end-of-run marker).
    pub actuation_received_by_plant: Option<u64>,
    /// Commands the controller marked rejected (a bad state never reached θ̂).
    #[serde(default)]
    pub commands_rejected: u64,
    /// Safe torques the gate sent after `safety.max_rejects` rejected commands in a row
    /// (actuations, but not trigger events).
    #[serde(default)]
    pub safe_actions: u64,
    /// States whose q or q' was NaN or infinite.
    #[serde(default)]
    pub non_finite_states: u64,
}

/// p50 / p99 / max of a latency, µs (null when nothing was measured).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Percentiles {
    pub samples: u64,
    pub p50_us: Option<f64>,
    pub p99_us: Option<f64>,
    pub max_us: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct RealtimeFigures {
    /// State publish → actuation publish by the gate.
    pub latency_state_to_actuation_us: Percentiles,
    /// State publish → actuation taken by the plant.
    pub latency_state_to_plant_us: Percentiles,
    /// How late each tick started against its wall-clock deadline.
    pub tick_jitter_us: Percentiles,
    /// Ticks that started later than the plant's tolerance.
    pub missed_deadlines: u64,
}

/// A latency histogram in ns, 1 ns to 10 s at 3 significant figures.
#[derive(Debug, Clone)]
pub struct Latency(Histogram<u64>);

impl Default for Latency {
    fn default() -> Self {
        // Fixed bounds, 3 significant figures: valid arguments, cannot fail.
        Self(Histogram::new_with_bounds(1, 10_000_000_000, 3).unwrap_or_else(|_| unreachable!("valid bounds")))
    }
}

impl Latency {
    /// Records `ns` (clamped into the histogram's range).
    pub fn record(&mut self, ns: u64) {
        self.0.saturating_record(ns.max(1));
    }
    pub fn percentiles(&self) -> Percentiles {
        let h = &self.0;
        if h.is_empty() {
            return Percentiles::default();
        }
        let us = |v: u64| Some(v as f64 / 1000.0);
        Percentiles {
            samples: h.len(),
            p50_us: us(h.value_at_quantile(0.5)),
            p99_us: us(h.value_at_quantile(0.99)),
            max_us: us(h.max()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_come_from_the_reader() {
        let mut c = runtime::SeqCheck::default();
        for seq in [0, 1, 2, 5, 6, 6] {
            c.check(seq, false);
        }
        c.check(9, true);
        assert_eq!(
            ServiceCount::of(c.counts(), 64),
            ServiceCount { sent: 9, received: 5, lost: 4, stale: 1, bytes: 320 }
        );
    }

    #[test]
    fn latency_percentiles_in_us() {
        let mut l = Latency::default();
        for ns in 1..=1000u64 {
            l.record(ns * 1000);
        }
        let p = l.percentiles();
        assert_eq!(p.samples, 1000);
        assert!((p.p50_us.unwrap() - 500.0).abs() <= 0.5);
        assert!((p.p99_us.unwrap() - 990.0).abs() <= 1.0);
        assert!((p.max_us.unwrap() - 1000.0).abs() <= 1.0);
        assert_eq!(Latency::default().percentiles().p50_us, None);
    }
}
