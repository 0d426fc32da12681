//! The counts beside the loop: the bus host's (its transactions, its retries) and the
//! bridge's (each link channel's traffic over the network).

use iceoryx2::prelude::ZeroCopySend;

/// Published by a plant whose driver talks to a device over a bus (the Dynamixel
/// backend) on [`crate::services::PLANT_BUS`], about once a second and before its end
/// marker: the bus traffic so far, so the trigger's saving shows on the bus too.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[repr(C)]
#[type_name("ArmPlantBus")]
pub struct PlantBus {
    pub seq: u64,
    /// Answered state reads (one per tick).
    pub state_reads: u64,
    /// Answered goal writes (one per applied actuation).
    pub goal_writes: u64,
    /// Answered other transactions (set-up, safe stop).
    pub other: u64,
    pub packets_written: u64,
    pub bytes_written: u64,
    pub packets_read: u64,
    pub bytes_read: u64,
    pub retries: u64,
    pub timeouts: u64,
    pub crc_errors: u64,
    /// Status packets that refused an instruction.
    pub status_errors: u64,
    /// Goal values clamped to the device's limit.
    pub clamped: u64,
    /// Round trip per transaction, µs.
    pub round_trip_p50_us: f64,
    pub round_trip_p99_us: f64,
    pub round_trip_max_us: f64,
    /// CLOCK_MONOTONIC time of publication, ns.
    pub publish_ns: u64,
    pub flags: u32,
    #[serde(skip)]
    pub _reserved: u32,
}

/// The link channels a bridge counts, in this order in [`BridgeTraffic`]'s arrays:
/// state, fault, bus, command, actuation, tick-done, then the live trajectories' post and
/// the controller's answers.
pub const LINK_CHANNELS: [&str; 8] = [
    "plant/state",
    "plant/fault",
    "plant/bus",
    "controller/command",
    "gate/actuation",
    "gate/tick-done",
    "reference/post",
    "controller/reference",
];

/// Published by a bridge (`bridge`, a local iceoryx2 domain joined to a Zenoh session) on
/// [`crate::services::BRIDGE_TRAFFIC`] about once a second and before it hands the last
/// end marker on: what crossed the network link, per channel ([`LINK_CHANNELS`]), data
/// samples and tick-done events only (end markers are not counted, as on the services).
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
#[repr(C)]
#[type_name("ArmBridgeTraffic")]
pub struct BridgeTraffic {
    pub seq: u64,
    /// Messages this bridge put on the link, per channel.
    pub sent_messages: [u64; 8],
    /// Their payload bytes (the samples' `repr(C)` bytes; 8 per tick-done).
    pub sent_bytes: [u64; 8],
    /// Messages this bridge took from the link, per channel.
    pub received_messages: [u64; 8],
    pub received_bytes: [u64; 8],
    /// Messages from the link refused: a payload whose size is not its type's.
    pub refused: u64,
    /// The Zenoh link lease, ms: a dead link or far bridge is noticed within it.
    pub lease_ms: u64,
    /// CLOCK_MONOTONIC time of publication, ns.
    pub publish_ns: u64,
    pub flags: u32,
    #[serde(skip)]
    pub _reserved: u32,
}
