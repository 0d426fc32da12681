//! A Dynamixel X-series servo (protocol 2.0) in current control as a plant driver, and an
//! emulated servo that answers on a pseudo-terminal, for tests and for users without
//! the hardware.

pub mod arm;
pub mod client;
pub mod emulator;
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

/// A USB serial adapter's latency timer above 1 ms (FTDI's default is 16 ms, the U2D2's
/// too) holds every reply that long: a 1 kHz loop needs 1. The kernel shows it at
/// /sys/bus/usb-serial/devices/<tty>/latency_timer; None when it is 1 or not exposed.
pub fn latency_timer_warning(port: &str) -> Option<String> {
    let real = std::fs::canonicalize(port).ok()?;
    let tty = real.file_name()?.to_str()?.to_owned();
    let path = format!("/sys/bus/usb-serial/devices/{tty}/latency_timer");
    let ms: u32 = std::fs::read_to_string(&path).ok()?.trim().parse().ok()?;
    (ms > 1).then(|| {
        format!(
            "{port}: the USB serial latency timer is {ms} ms ({path}); every reply waits that long. \
             Set it to 1: echo 1 > {path} (or a udev rule, README \"Running on a Dynamixel\")"
        )
    })
}
