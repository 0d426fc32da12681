//! The samples the processes exchange, named by who publishes them.
//!
//! Every type is `#[repr(C)]`, fixed-size and `ZeroCopySend` with an explicit
//! `#[type_name]`, so iceoryx2's C, C++ and Python bindings and the `iox2` tool can read
//! them with the same layout. Every sample carries its publisher's `seq` (0, 1, 2, … over
//! the data samples), so a reader knows how many were sent even if it missed some.
//! Timestamps are CLOCK_MONOTONIC nanoseconds ([`monotonic_ns`]), comparable across the
//! processes of one machine. The serde/JSON-schema derives are for records (MCAP), not
//! for the wire, which is the `repr(C)` layout itself.
//!
//! The loop's own samples are here; `faults` holds the plant's fault record and the
//! controller's checkpoint, `telemetry` the bus host's and the bridge's counts.

mod faults;
mod telemetry;

use iceoryx2::prelude::ZeroCopySend;

/// `flags` bit: this is the last data tick of the run.
pub const FLAG_LAST_TICK: u32 = 1;
/// `flags` bit (commands): the controller rejected the state; ψ is not to be used.
pub const FLAG_REJECTED: u32 = 4;
/// `flags` bit (actuations): the gate's safe action after `safety.max_rejects`
/// consecutive rejected commands, not a trigger event.
pub const FLAG_SAFE_ACTION: u32 = 8;
/// `flags` bit (actuations): the first actuation after a controller restart; a plant
/// waiting at the safe action for the restarted controller resumes on it.
pub const FLAG_RESUME: u32 = 16;
/// `flags` bit (faults): the plant holds the safe action and waits (at most
/// `safety.restart_wait_s`) for a restarted controller; the run goes on.
pub const FLAG_AWAITING_RESTART: u32 = 32;
/// `flags` bit: end-of-run marker, not a data sample (its `seq` is the number of data
/// samples the publisher sent; it is not counted as traffic).
pub const FLAG_END: u32 = 2;
/// `flags` bit (states): the state records what the plant integrated over the interval
/// that ended at it ([`PlantState::interval_torque_nm`] and the switches after it); a
/// simulated plant's, so that a replay can re-integrate it. A hardware driver's states
/// lack it.
pub const FLAG_INTERVAL: u32 = 64;
/// Torque switches within one interval that a state records; an interval with more
/// cannot be re-integrated from the records (its state says how many there were).
pub const RECORDED_SWITCHES: usize = 2;

/// What every sample type shares: its service, its publisher's sequence number, its
/// publication time and its flags. The runtime's typed ports stamp and check these.
pub trait Sample: Copy + std::fmt::Debug + Default + ZeroCopySend + 'static {
    /// The pub-sub service the sample travels on.
    const SERVICE: &'static str;
    /// The event service that wakes its readers.
    const NOTIFY: &'static str;
    /// Samples a reader that connects late is handed ([`crate::services::HISTORY_SIZE`]).
    const HISTORY: usize = crate::services::HISTORY_SIZE;
    /// Whether the service is the control loop's: in the stepped clock its writers wait
    /// for slow readers. A service off the loop (live trajectories) always drops a slow
    /// reader's oldest samples, so no poster can hold anything up.
    const LOOP: bool = true;
    /// Publishers the service allows ([`crate::services::MAX_PUBLISHERS`]).
    const PUBLISHERS: usize = crate::services::MAX_PUBLISHERS;
    fn seq(&self) -> u64;
    fn flags(&self) -> u32;
    /// Sets `seq` and `publish_ns` (CLOCK_MONOTONIC, ns) at publication.
    fn stamp(&mut self, seq: u64, publish_ns: u64);
    /// Marks the sample as the end-of-run marker.
    fn mark_end(&mut self);
    fn is_end(&self) -> bool {
        self.flags() & FLAG_END != 0
    }
}

macro_rules! sample {
    ($t:ty, $service:path, $notify:path) => {
        sample!($t, $service, $notify, crate::services::HISTORY_SIZE);
    };
    ($t:ty, $service:path, $notify:path, $history:expr) => {
        sample!($t, $service, $notify, $history, true, crate::services::MAX_PUBLISHERS);
    };
    ($t:ty, $service:path, $notify:path, $history:expr, $loop:expr, $publishers:expr) => {
        impl Sample for $t {
            const SERVICE: &'static str = $service;
            const NOTIFY: &'static str = $notify;
            const HISTORY: usize = $history;
            const LOOP: bool = $loop;
            const PUBLISHERS: usize = $publishers;
            fn seq(&self) -> u64 {
                self.seq
            }
            fn flags(&self) -> u32 {
                self.flags
            }
            fn stamp(&mut self, seq: u64, publish_ns: u64) {
                self.seq = seq;
                self.publish_ns = publish_ns;
            }
            fn mark_end(&mut self) {
                self.flags |= $crate::messages::FLAG_END;
            }
        }
    };
}

/// The samples of other modules ([`crate::live`]) implement [`Sample`] the same way.
pub(crate) use sample;

sample!(PlantState, crate::services::PLANT_STATE, crate::services::PLANT_STATE_NOTIFY);
sample!(ControllerCommand, crate::services::CONTROLLER_COMMAND, crate::services::CONTROLLER_COMMAND_NOTIFY);
sample!(GateActuation, crate::services::GATE_ACTUATION, crate::services::GATE_ACTUATION_NOTIFY);
sample!(PlantFault, crate::services::PLANT_FAULT, crate::services::PLANT_FAULT_NOTIFY);
sample!(PlantBus, crate::services::PLANT_BUS, crate::services::PLANT_BUS_NOTIFY);
sample!(BridgeTraffic, crate::services::BRIDGE_TRAFFIC, crate::services::BRIDGE_TRAFFIC_NOTIFY);
sample!(
    ControllerCheckpoint,
    crate::services::GATE_CHECKPOINT,
    crate::services::GATE_CHECKPOINT_NOTIFY,
    crate::services::CHECKPOINT_HISTORY_SIZE
);

pub use faults::*;
pub use telemetry::*;

/// Published by the plant (simulated or a hardware driver) every tick on
/// [`crate::services::PLANT_STATE`].
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Default,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    serde::Serialize,
    schemars::JsonSchema,
)]
#[repr(C)]
#[type_name("ArmPlantState")]
pub struct PlantState {
    /// Publisher sequence number over data samples: 0, 1, 2, …
    pub seq: u64,
    /// Tick index k; the sample is x(k·h).
    pub tick: u64,
    /// Run time t = k·h, s.
    pub t_s: f64,
    /// Joint angle x1 = q, rad.
    pub q_rad: f64,
    /// Joint velocity x2 = q', rad/s.
    pub q_dot_rad_s: f64,
    /// Torque the actuator holds from this tick on, N·m (before this tick's decision in
    /// stepped mode; the newest received actuation in realtime mode).
    pub torque_applied_nm: f64,
    /// CLOCK_MONOTONIC time of publication, ns.
    pub publish_ns: u64,
    /// Gate actuations received by the plant so far (data samples only).
    pub actuations_received: u64,
    /// `seq` of the newest actuation applied, or `u64::MAX` before the first (on the
    /// wire; records write null, which a JSON reader can hold).
    #[serde(serialize_with = "null_if_none_applied")]
    #[schemars(with = "Option<u64>")]
    pub actuation_seq_applied: u64,
    /// For an actuation received since the previous state: CLOCK_MONOTONIC time at which
    /// the plant took it, ns; 0 if none arrived. With the actuation's `state_publish_ns`
    /// this gives the sensor-to-actuation latency at the actuator.
    pub actuation_received_ns: u64,
    /// `state_publish_ns` of that actuation (the state it answers), ns; 0 if none.
    pub actuation_answers_ns: u64,
    /// How late this tick started against its wall-clock deadline, ns (realtime; 0 stepped).
    pub lateness_ns: u64,
    /// Ticks so far that started later than the tolerance (realtime; 0 stepped).
    pub missed_deadlines: u64,
    /// [`FLAG_LAST_TICK`], [`FLAG_END`], [`FLAG_INTERVAL`].
    pub flags: u32,
    /// With [`FLAG_INTERVAL`]: how many times the torque switched within the interval
    /// that ended at this sample (an actuation arriving mid-interval in the realtime
    /// clock; 0 in the stepped clock, where each interval holds one torque). The first
    /// [`RECORDED_SWITCHES`] are below. These fields are for replay: the raw records
    /// hold them, the JSON records do not.
    #[serde(skip)]
    pub interval_switches: u32,
    /// Each switch's instant, from the interval's start (the previous sample), ns.
    #[serde(skip)]
    pub switch_offset_ns: [u64; RECORDED_SWITCHES],
    /// The torque held from the interval's start, N·m.
    #[serde(skip)]
    pub interval_torque_nm: f64,
    /// The torque from each switch on, N·m.
    #[serde(skip)]
    pub switch_torque_nm: [f64; RECORDED_SWITCHES],
}

/// Published by the controller every tick on [`crate::services::CONTROLLER_COMMAND`]:
/// the continuous control signal ψ(t) and the values it was computed from.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Default,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    serde::Serialize,
    schemars::JsonSchema,
)]
#[repr(C)]
#[type_name("ArmControllerCommand")]
pub struct ControllerCommand {
    /// Publisher sequence number over data samples.
    pub seq: u64,
    /// Tick index k of the state this answers.
    pub tick: u64,
    /// Run time t = k·h, s.
    pub t_s: f64,
    /// Continuous control signal ψ(t), eq. (33), N·m.
    pub psi_nm: f64,
    /// Tracking error z1 = x1 − y_d, rad.
    pub z1_rad: f64,
    /// The law's diagnostics, named by its slot table ([`crate::law::LawKind::slots`]):
    /// for the paper's law z2 (rad/s), α1 (rad/s) and θ̂ used at this tick (before its
    /// update). In the end-of-run marker: the law's state after the last update (θ̂ after
    /// it, in slot 2, for the paper's law). A restarted controller resumes from them.
    pub slots: [f64; crate::law::LAW_SLOTS],
    /// Reference y_d(t), rad.
    pub yd_rad: f64,
    /// Reference velocity y_d'(t), rad/s.
    pub yd_dot_rad_s: f64,
    /// `publish_ns` of the plant state this answers, ns.
    pub state_publish_ns: u64,
    /// CLOCK_MONOTONIC time of publication, ns.
    pub publish_ns: u64,
    /// [`FLAG_LAST_TICK`], [`FLAG_END`], [`FLAG_REJECTED`].
    pub flags: u32,
    /// Why the controller rejected the state it answers ([`RejectReason`] code; 0 when
    /// accepted). A rejected command carries ψ = 0 and must not reach the actuator.
    pub reject_reason: u32,
}

/// Why the controller refused a plant state: the value never reaches θ̂ or the gate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum RejectReason {
    /// q or q' is NaN or infinite.
    NonFiniteState = 1,
    /// |q| or |q'| beyond the scenario's `[safety]` limits.
    StateOutOfLimits = 2,
    /// The law's ψ or the next θ̂ would not be finite.
    NonFiniteLaw = 3,
}

impl RejectReason {
    pub const ALL: [RejectReason; 3] = [Self::NonFiniteState, Self::StateOutOfLimits, Self::NonFiniteLaw];

    pub fn name(self) -> &'static str {
        match self {
            Self::NonFiniteState => "non-finite state",
            Self::StateOutOfLimits => "state out of limits",
            Self::NonFiniteLaw => "non-finite law output",
        }
    }
}

/// Published by the trigger gate on [`crate::services::GATE_ACTUATION`] only on events:
/// the new torque the actuator must hold, u = ψ(t_k).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Default,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    serde::Serialize,
    schemars::JsonSchema,
)]
#[repr(C)]
#[type_name("ArmGateActuation")]
pub struct GateActuation {
    /// Publisher sequence number over events (equals `event_index`).
    pub seq: u64,
    /// Tick index k at which the event fired.
    pub tick: u64,
    /// Run time t_k, s.
    pub t_s: f64,
    /// Torque to hold from t_k on, N·m.
    pub u_nm: f64,
    /// Event index: 0 for the first event (at t = 0), 1, 2, …
    pub event_index: u64,
    /// `state_publish_ns` of the command it answers: the plant-state publication time, ns.
    pub state_publish_ns: u64,
    /// CLOCK_MONOTONIC time of publication, ns.
    pub publish_ns: u64,
    /// [`FLAG_LAST_TICK`] (the event fired on the last tick), [`FLAG_SAFE_ACTION`],
    /// [`FLAG_RESUME`], [`FLAG_END`].
    pub flags: u32,
    #[serde(skip)]
    pub _reserved: u32,
}

/// Wire sizes, for the monitor's byte counts.
pub const PLANT_STATE_BYTES: u64 = std::mem::size_of::<PlantState>() as u64;
pub const CONTROLLER_COMMAND_BYTES: u64 = std::mem::size_of::<ControllerCommand>() as u64;
pub const GATE_ACTUATION_BYTES: u64 = std::mem::size_of::<GateActuation>() as u64;

/// `u64::MAX` (nothing applied yet) as null: a JSON number that large is not exact in a
/// double, so JavaScript tools (Foxglove) would show a wrong value.
fn null_if_none_applied<S: serde::Serializer>(seq: &u64, s: S) -> Result<S::Ok, S::Error> {
    if *seq == u64::MAX {
        s.serialize_none()
    } else {
        s.serialize_u64(*seq)
    }
}

/// CLOCK_MONOTONIC now, ns: the one clock every timestamp in a sample uses.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{align_of, offset_of, size_of};

    // The layout is the contract with foreign readers: a change here must be deliberate.
    #[test]
    fn plant_state_layout() {
        assert_eq!(size_of::<PlantState>(), 152);
        assert_eq!(align_of::<PlantState>(), 8);
        assert_eq!(offset_of!(PlantState, seq), 0);
        assert_eq!(offset_of!(PlantState, q_rad), 24);
        assert_eq!(offset_of!(PlantState, publish_ns), 48);
        assert_eq!(offset_of!(PlantState, flags), 104);
        assert_eq!(offset_of!(PlantState, interval_switches), 108);
        assert_eq!(offset_of!(PlantState, switch_offset_ns), 112);
        assert_eq!(offset_of!(PlantState, interval_torque_nm), 128);
        assert_eq!(offset_of!(PlantState, switch_torque_nm), 136);
    }

    #[test]
    fn controller_command_layout() {
        assert_eq!(size_of::<ControllerCommand>(), 104);
        assert_eq!(offset_of!(ControllerCommand, psi_nm), 24);
        assert_eq!(offset_of!(ControllerCommand, state_publish_ns), 80);
        assert_eq!(offset_of!(ControllerCommand, flags), 96);
    }

    #[test]
    fn plant_fault_layout() {
        assert_eq!(size_of::<PlantFault>(), 72);
        assert_eq!(offset_of!(PlantFault, kind), 56);
        assert_eq!(offset_of!(PlantFault, flags), 64);
        for k in [FaultKind::PeerDied, FaultKind::PeerStalled, FaultKind::DriverFailed] {
            assert_eq!(FaultKind::from_code(k as u32), Some(k));
        }
        assert_eq!(FaultKind::from_code(0), None);
    }

    #[test]
    fn controller_checkpoint_layout() {
        assert_eq!(size_of::<ControllerCheckpoint>(), 72);
        assert_eq!(offset_of!(ControllerCheckpoint, slots), 24);
        assert_eq!(offset_of!(ControllerCheckpoint, flags), 64);
        assert_eq!(ControllerCheckpoint::HISTORY, 1);
        assert_eq!(PlantState::HISTORY, 0);
    }

    #[test]
    fn plant_bus_layout() {
        assert_eq!(size_of::<PlantBus>(), 144);
        assert_eq!(size_of::<BridgeTraffic>(), 8 + 4 * 64 + 3 * 8 + 8);
        assert_eq!(offset_of!(PlantBus, round_trip_p50_us), 104);
        assert_eq!(offset_of!(PlantBus, flags), 136);
    }

    #[test]
    fn gate_actuation_layout() {
        assert_eq!(size_of::<GateActuation>(), 64);
        assert_eq!(offset_of!(GateActuation, u_nm), 24);
        assert_eq!(offset_of!(GateActuation, flags), 56);
    }

    #[test]
    fn samples_round_trip_through_bytes() {
        let s = PlantState { seq: 7, tick: 7, t_s: 0.007, q_rad: 1.25, flags: FLAG_LAST_TICK, ..Default::default() };
        // SAFETY: PlantState is repr(C), Copy, with no padding-sensitive invariants.
        let bytes: [u8; size_of::<PlantState>()] = unsafe { std::mem::transmute(s) };
        let back: PlantState = unsafe { std::mem::transmute(bytes) };
        assert_eq!(back, s);
        assert_eq!(&bytes[24..32], &1.25f64.to_ne_bytes());
    }

    #[test]
    fn monotonic_clock_advances() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0 && b >= a);
    }
}
