//! Off the tick: why the plant stopped a run (its fault record, the process that caused
//! it) and the controller's checkpoint for a warm restart.

use iceoryx2::prelude::ZeroCopySend;

/// Why the plant stopped a run. The codes travel in [`PlantFault::kind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
#[repr(u32)]
pub enum FaultKind {
    /// A peer's process died (kill -9, a crash) without its end marker.
    PeerDied = 1,
    /// A peer left (exited) without its end marker.
    PeerLeft = 2,
    /// No sign of progress from the controller and the gate for `safety.stall_s`.
    PeerStalled = 3,
    /// The joint went outside `safety.q_limit_rad` / `q_dot_limit_rad_s`, or read non-finite.
    StateOutOfLimits = 4,
    /// The driver failed.
    DriverFailed = 5,
    /// A joint of a chain (several servos on one bus) stopped because another joint on
    /// the bus faulted, as `chain.on_joint_fault = "stop_all"` says: not its own fault.
    JointStopped = 6,
    /// A joint of a chain: the gate sent its safe torque after `safety.max_rejects`
    /// rejected commands in a row (the joint's law went non-finite, or its states could
    /// not reach the law): the joint stops, and `chain.on_joint_fault` decides the others.
    CommandsRejected = 7,
}

impl FaultKind {
    pub fn from_code(code: u32) -> Option<Self> {
        [
            Self::PeerDied,
            Self::PeerLeft,
            Self::PeerStalled,
            Self::StateOutOfLimits,
            Self::DriverFailed,
            Self::JointStopped,
            Self::CommandsRejected,
        ]
        .into_iter()
        .find(|k| *k as u32 == code)
    }
}

/// The process a fault names, in [`PlantFault::process`]: 0 the plant itself (its joint
/// or its driver), 2 controller, 3 gate, 4 monitor, 5 "the controller or the gate".
pub fn fault_process_code(node: Option<&str>) -> u32 {
    match node {
        Some(crate::services::NODE_CONTROLLER) => 2,
        Some(crate::services::NODE_GATE) => 3,
        Some(crate::services::NODE_MONITOR) => 4,
        Some(_) => 5,
        None => 0,
    }
}

/// The process named by a fault's `process` code.
pub fn fault_process_name(code: u32) -> &'static str {
    match code {
        2 => crate::services::NODE_CONTROLLER,
        3 => crate::services::NODE_GATE,
        4 => crate::services::NODE_MONITOR,
        5 => "controller or gate",
        _ => crate::services::NODE_PLANT,
    }
}

/// Published by the plant on [`crate::services::PLANT_FAULT`], once, when it stops the
/// run on a fault and takes the safe action.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, serde::Serialize, schemars::JsonSchema)]
#[repr(C)]
#[type_name("ArmPlantFault")]
pub struct PlantFault {
    /// Publisher sequence number (0: one fault per run).
    pub seq: u64,
    /// Tick at which the fault was detected.
    pub tick: u64,
    /// Its run time, s.
    pub t_s: f64,
    /// How long the fault had lasted when it was detected, ns: since the first state no
    /// one answered (a stall), since the peer was last seen (a loss); 0 for the plant's own.
    pub detected_after_ns: u64,
    /// Torque held from the fault until the safe torque, N·m.
    pub torque_held_nm: f64,
    /// The safe torque applied after `safety.hold_s`, N·m.
    pub safe_torque_nm: f64,
    /// CLOCK_MONOTONIC time of publication, ns.
    pub publish_ns: u64,
    /// A [`FaultKind`] code.
    pub kind: u32,
    /// The process at fault ([`fault_process_name`]).
    pub process: u32,
    /// [`FLAG_AWAITING_RESTART`](super::FLAG_AWAITING_RESTART): the run goes on if the controller comes back.
    pub flags: u32,
    #[serde(skip)]
    pub _reserved: u32,
}

/// Published by the gate on [`crate::services::GATE_CHECKPOINT`] when it has lost the
/// controller and restarts are allowed: what a restarted controller resumes from.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, serde::Serialize, schemars::JsonSchema)]
#[repr(C)]
#[type_name("ArmControllerCheckpoint")]
pub struct ControllerCheckpoint {
    /// Publisher sequence number (one per controller loss).
    pub seq: u64,
    /// Tick of the last command the gate accepted from the lost controller.
    pub tick: u64,
    /// Its run time, s.
    pub t_s: f64,
    /// The slots of that command (for the paper's law θ̂ in slot 2, the value its ψ used):
    /// what the restarted law resumes from.
    pub slots: [f64; crate::law::LAW_SLOTS],
    /// Commands the gate had accepted from the lost controller.
    pub commands: u64,
    /// CLOCK_MONOTONIC time of publication, ns.
    pub publish_ns: u64,
    pub flags: u32,
    #[serde(skip)]
    pub _reserved: u32,
}
