//! A Dynamixel X-series servo (protocol 2.0) in current control as a plant driver, and an
//! emulated servo that answers on a pseudo-terminal, for tests and for users without
//! the hardware.

pub mod arm;
pub mod client;
pub mod packet;
pub mod table;

pub use arm::DynamixelArm;

/// The bus statistics as the sample the plant publishes.
pub fn bus_sample(s: &client::BusStats) -> protocol::messages::PlantBus {
    let h = &s.round_trip_us;
    let q = |p: f64| if h.is_empty() { 0.0 } else { h.value_at_quantile(p) as f64 };
    protocol::messages::PlantBus {
        state_reads: s.done[client::Kind::StateRead as usize],
        goal_writes: s.done[client::Kind::GoalWrite as usize],
        other: s.done[client::Kind::Other as usize],
        packets_written: s.packets_written,
        bytes_written: s.bytes_written,
        packets_read: s.packets_read,
        bytes_read: s.bytes_read,
        retries: s.retries,
        timeouts: s.timeouts,
        crc_errors: s.crc_errors,
        status_errors: s.status_errors,
        clamped: s.clamped,
        round_trip_p50_us: q(0.5),
        round_trip_p99_us: q(0.99),
        round_trip_max_us: if h.is_empty() { 0.0 } else { h.max() as f64 },
        ..Default::default()
    }
}
