//! A Dynamixel X-series servo (protocol 2.0) in current control as a plant driver, and an
//! emulated servo that answers on a pseudo-terminal, for tests and for users without
//! the hardware.

pub mod arm;
pub mod bus;
pub mod client;
pub mod emulator;
pub mod packet;
pub mod params;
pub mod table;

pub use arm::DynamixelArm;
pub use params::DynamixelParams;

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
             Set it to 1: echo 1 > {path} (or a udev rule, docs/dynamixel.md)"
        )
    })
}
