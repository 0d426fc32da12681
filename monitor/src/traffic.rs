//! Traffic per service (counted from the publishers' `seq`) and realtime figures.

use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

/// Samples of one service: `sent` is known from the publisher's `seq` (or its end
/// marker), so `lost` = sent − received is exact even for samples never seen.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ServiceCount {
    pub sent: u64,
    pub received: u64,
    pub lost: u64,
    /// Payload bytes received.
    pub bytes: u64,
}

/// Counts data samples of one service as they arrive.
#[derive(Debug, Clone, Copy, Default)]
pub struct ServiceCounter {
    sample_bytes: u64,
    received: u64,
    /// Highest `seq` + 1 seen, or the end marker's count.
    sent: u64,
}

impl ServiceCounter {
    pub fn new(sample_bytes: u64) -> Self {
        Self { sample_bytes, ..Default::default() }
    }
    /// A data sample with publisher sequence number `seq`.
    pub fn data(&mut self, seq: u64) {
        self.received += 1;
        self.sent = self.sent.max(seq + 1);
    }
    /// The end marker: the publisher sent `count` data samples in all.
    pub fn end(&mut self, count: u64) {
        self.sent = self.sent.max(count);
    }
    pub fn count(&self) -> ServiceCount {
        ServiceCount {
            sent: self.sent,
            received: self.received,
            lost: self.sent.saturating_sub(self.received),
            bytes: self.received * self.sample_bytes,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Services {
    pub state: ServiceCount,
    pub command: ServiceCount,
    pub actuation: ServiceCount,
    /// Actuations the plant reports having received (from its end-of-run marker).
    pub actuation_received_by_plant: Option<u64>,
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
    fn counts_losses_from_seq() {
        let mut c = ServiceCounter::new(64);
        for seq in [0, 1, 2, 5, 6] {
            c.data(seq);
        }
        c.end(9);
        assert_eq!(c.count(), ServiceCount { sent: 9, received: 5, lost: 4, bytes: 320 });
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
