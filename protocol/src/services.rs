//! Service names, quality of service, event ids, node names and the domain rule: what a
//! process (or a hardware driver, in any language) must match to join a stack. The whole
//! contract, with what to do at each tick, is `docs/driver-contract.md`.
//!
//! | service | pattern | publisher | readers | when |
//! |---|---|---|---|---|
//! | [`PLANT_STATE`] | pub-sub [`PlantState`] | plant | controller, monitor | every tick, then one end marker |
//! | [`PLANT_STATE_NOTIFY`] | event | plant | controller | after each publish |
//! | [`CONTROLLER_COMMAND`] | pub-sub [`ControllerCommand`] | controller | gate, monitor | every tick, then one end marker |
//! | [`CONTROLLER_COMMAND_NOTIFY`] | event | controller | gate | after each publish |
//! | [`GATE_ACTUATION`] | pub-sub [`GateActuation`] | gate | plant, monitor | only on events, then one end marker |
//! | [`GATE_ACTUATION_NOTIFY`] | event | gate | plant | after each publish |
//! | [`GATE_TICK_DONE`] | event | gate | plant | after the gate has decided a tick (id 2, id 3 for the last): the plant's sign of the loop's progress |
//! | [`PLANT_FAULT`] | pub-sub [`PlantFault`] | plant | monitor | once, when the plant stops the run on a fault (or waits at the safe action for a restarted controller) |
//! | [`PLANT_BUS`] | pub-sub [`PlantBus`] | plant (a bus driver) | monitor | about once a second and before the end marker |
//! | [`BRIDGE_TRAFFIC`] | pub-sub [`BridgeTraffic`] | bridge | monitor | about once a second and before the last end marker it hands on |
//! | [`GATE_CHECKPOINT`] | pub-sub [`ControllerCheckpoint`], history 1 | gate | a restarted controller | once per controller loss, only when restarts are allowed (`safety.restart_wait_s` > 0) |
//! | [`TRAJECTORY_POST`] | pub-sub [`TrajectoryPost`], always safe overflow, up to [`POST_PUBLISHERS`] writers | any process (`arm goto`, `arm follow`, a script) | controller | whenever a new trajectory is wanted |
//! | [`REFERENCE_NOTICE`] | pub-sub [`ReferenceNotice`] | controller | monitor, the poster | once per post the controller took: accepted, or refused with the rule |
//!
//! The monitor wakes on a short interval and drains its queues instead of waking per
//! sample: it stays off the control loop's CPU, and its queues ([`MAX_READER_BUFFER`])
//! hold far more than one interval.
//!
//! [`PlantState`]: crate::messages::PlantState
//! [`ControllerCommand`]: crate::messages::ControllerCommand
//! [`GateActuation`]: crate::messages::GateActuation
//! [`PlantFault`]: crate::messages::PlantFault
//! [`ControllerCheckpoint`]: crate::messages::ControllerCheckpoint
//! [`PlantBus`]: crate::messages::PlantBus
//! [`BridgeTraffic`]: crate::messages::BridgeTraffic
//! [`TrajectoryPost`]: crate::live::TrajectoryPost
//! [`ReferenceNotice`]: crate::live::ReferenceNotice

use iceoryx2::port::event_id::EventId;

pub const PLANT_STATE: &str = "arm/plant/state";
pub const PLANT_STATE_NOTIFY: &str = "arm/plant/state/notify";
pub const CONTROLLER_COMMAND: &str = "arm/controller/command";
pub const CONTROLLER_COMMAND_NOTIFY: &str = "arm/controller/command/notify";
pub const GATE_ACTUATION: &str = "arm/gate/actuation";
pub const GATE_ACTUATION_NOTIFY: &str = "arm/gate/actuation/notify";
pub const GATE_TICK_DONE: &str = "arm/gate/tick-done";
pub const PLANT_FAULT: &str = "arm/plant/fault";
pub const PLANT_FAULT_NOTIFY: &str = "arm/plant/fault/notify";
pub const PLANT_BUS: &str = "arm/plant/bus";
pub const PLANT_BUS_NOTIFY: &str = "arm/plant/bus/notify";
pub const BRIDGE_TRAFFIC: &str = "arm/bridge/traffic";
pub const BRIDGE_TRAFFIC_NOTIFY: &str = "arm/bridge/traffic/notify";
pub const GATE_CHECKPOINT: &str = "arm/gate/checkpoint";
pub const GATE_CHECKPOINT_NOTIFY: &str = "arm/gate/checkpoint/notify";
pub const TRAJECTORY_POST: &str = "arm/reference/post";
pub const TRAJECTORY_POST_NOTIFY: &str = "arm/reference/post/notify";
pub const REFERENCE_NOTICE: &str = "arm/controller/reference";
pub const REFERENCE_NOTICE_NOTIFY: &str = "arm/controller/reference/notify";

/// The event id every `*_NOTIFY` service uses for "new sample".
pub const EVENT_NEW_SAMPLE: EventId = EventId::new(1);
/// The event id of [`GATE_TICK_DONE`] for every tick but the last (stepped clock only).
pub const EVENT_TICK_DONE: EventId = EventId::new(2);
/// The event id of [`GATE_TICK_DONE`] for the last tick (both clocks).
pub const EVENT_LAST_TICK_DONE: EventId = EventId::new(3);
/// The largest event id an event service of the stack carries (the ids above, with room).
/// A listener's every wait, a `try_wait` too, swaps one counter per possible id in the
/// service's shared memory: iceoryx2's default of 255 is 256 atomic swaps over 2 KiB a
/// look, where 8 counters are one cache line. A service created elsewhere with a larger
/// bound (a driver on iceoryx2's defaults) is opened as it is.
pub const EVENT_ID_MAX: usize = 7;

/// The most samples a reader may queue; a realtime reader that falls further behind
/// loses its oldest samples (counted from `seq`), a stepped writer waits for it.
pub const MAX_READER_BUFFER: usize = 2048;
/// Queue of the control-loop readers (controller, gate, plant), samples: they keep up
/// tick by tick, but after a stall the plant catches up on missed ticks back to back, and
/// every tick must still reach the controller. 256 covers a quarter-second stall at 1 kHz.
pub const LOOP_READER_BUFFER: usize = 256;
/// The most samples a reader of a service off the loop ([`TRAJECTORY_POST`],
/// [`REFERENCE_NOTICE`]) may queue. Its writers send at most 50 posts a second each
/// ([`crate::live::POST_MIN_INTERVAL_NS`]), 8 of them at most: 256 hold more than half a
/// second of all of them. Every writer's shared memory is sized for 8 readers' queues,
/// so this is what keeps the controller's segment of answers (616-byte samples) at
/// 1.3 MB where [`MAX_READER_BUFFER`] made it 10.9 MB, locked in memory, for every joint.
pub const OFF_LOOP_READER_BUFFER: usize = 256;

/// The most samples a reader of `T`'s service may queue: [`MAX_READER_BUFFER`] on the
/// loop's services, [`OFF_LOOP_READER_BUFFER`] off it.
pub const fn max_reader_buffer(on_loop: bool) -> usize {
    if on_loop {
        MAX_READER_BUFFER
    } else {
        OFF_LOOP_READER_BUFFER
    }
}
/// Publishers allowed per pub-sub service (one writer, one spare for tools).
pub const MAX_PUBLISHERS: usize = 2;
/// Writers allowed on [`TRAJECTORY_POST`]: several posters may connect at once, so a
/// second writer is refused by the controller's rule (and told so), not by iceoryx2.
pub const POST_PUBLISHERS: usize = 8;
/// Readers allowed per pub-sub service: the stack's two and room for outside readers.
pub const MAX_SUBSCRIBERS: usize = 8;
/// Samples a late reader is handed on connecting: none, a run starts only when every
/// reader is connected.
pub const HISTORY_SIZE: usize = 0;
/// History of [`GATE_CHECKPOINT`]: a restarted controller, which connects after the
/// checkpoint went out, is handed the last one. iceoryx2 keeps a publisher's history in
/// the publishing process, so a dead controller could not hand its own commands on: the
/// gate, which outlives it, keeps what the new one needs.
pub const CHECKPOINT_HISTORY_SIZE: usize = 1;

/// The iceoryx2 node name of each process. The plant's start-up wait looks for the ports
/// of these nodes, so an outside reader can neither satisfy it nor be required by it,
/// and every process watches its peers' nodes to learn that one is gone.
pub const NODE_PLANT: &str = "plant";
pub const NODE_CONTROLLER: &str = "controller";
pub const NODE_GATE: &str = "gate";
pub const NODE_MONITOR: &str = "monitor";
/// The node of a bridge to another host (`bridge`), which owns its ports.
pub const NODE_BRIDGE: &str = "bridge";
/// The node of a live viewer (`arm view`): any name but the stack's own, so no start-up
/// wait counts it; a chain's launcher waits for it before the bus host starts.
pub const NODE_VIEWER: &str = "viewer";

/// The node by which a bridge says it carries `process`, which runs on the far side: a
/// process of the stack that is not running here while this node is, is beyond the
/// bridge. The plant's start-up wait is then met by the bridge's ports (which it opens
/// only once the far side is ready), and a watch on that process watches the bridge.
pub fn bridge_for(process: &str) -> String {
    format!("bridge-for-{process}")
}

/// Exit status of a process whose run finished (its end marker sent or received).
pub const EXIT_FINISHED: i32 = 0;
/// Exit status of a process that failed; the reason is on its stderr.
pub const EXIT_FAILED: i32 = 1;
/// Exit status of a plant that stopped the run on a fault and took the safe action (the
/// fault is on its stderr and on [`PLANT_FAULT`]).
pub const EXIT_FAULT: i32 = 7;
/// Exit status of a bridge whose far side was lost mid-run (the link went down or the far
/// bridge died: its liveliness token was gone past the link lease).
pub const EXIT_LINK_LOST: i32 = 8;
/// Exit status of a monitor that saw its run to the end but could not write all of its
/// records (a full or read-only disk): its report went out, the records stop where the
/// write failed, and its stderr names the file.
pub const EXIT_RECORDS_LOST: i32 = 9;
/// Exit status of a process stopped by SIGINT/SIGTERM (128 + SIGINT, the shell's convention).
pub const EXIT_INTERRUPTED: i32 = 130;

/// Exit status of a process that stopped because the peer `node` left the stack without
/// its end-of-run marker (3 plant, 4 controller, 5 gate, 6 monitor), so the launcher can
/// name the process that broke the run.
pub fn exit_peer_lost(node: &str) -> i32 {
    match node {
        NODE_PLANT => 3,
        NODE_CONTROLLER => 4,
        NODE_GATE => 5,
        NODE_MONITOR => 6,
        _ => EXIT_FAILED,
    }
}

/// The peer named by an [`exit_peer_lost`] status.
pub fn lost_peer_of_exit(code: i32) -> Option<&'static str> {
    match code {
        3 => Some(NODE_PLANT),
        4 => Some(NODE_CONTROLLER),
        5 => Some(NODE_GATE),
        6 => Some(NODE_MONITOR),
        _ => None,
    }
}

/// How the plant's tick advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// Tick k+1 starts when the gate has finished tick k: reproducible, as fast as the
    /// processes go, bit-identical to the in-process reference. No sample is ever dropped:
    /// writers wait for slow readers.
    Stepped,
    /// The plant ticks on the wall clock; the loop never waits for a reader, a slow reader
    /// loses its oldest samples.
    Realtime,
}

impl Clock {
    /// Both clocks, as the command line names them.
    pub const NAMES: [&'static str; 2] = ["stepped", "realtime"];
}

impl std::str::FromStr for Clock {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "stepped" => Ok(Clock::Stepped),
            "realtime" => Ok(Clock::Realtime),
            _ => Err(format!("'{s}' is not a clock: stepped or realtime")),
        }
    }
}

impl std::fmt::Display for Clock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Clock::Stepped => "stepped",
            Clock::Realtime => "realtime",
        })
    }
}

/// A domain name that breaks the rule of [`validate_domain`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("--domain {domain:?}: a domain is 1 to 40 characters of A-Z, a-z, 0-9, '_' or '-'")]
pub struct DomainError {
    pub domain: String,
}

/// Checks a domain name: 1–40 of `[A-Za-z0-9_-]`, because it becomes a file-name prefix.
pub fn validate_domain(domain: &str) -> Result<(), DomainError> {
    let ok = !domain.is_empty()
        && domain.len() <= 40
        && domain.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(DomainError { domain: domain.to_owned() })
    }
}

/// The file-name prefix of a domain's shared memory (`/dev/shm/<prefix>*`).
pub fn domain_prefix(domain: &str) -> String {
    format!("{domain}_")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lost_peer_exit_codes_round_trip() {
        for node in [NODE_PLANT, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR] {
            assert_eq!(lost_peer_of_exit(exit_peer_lost(node)), Some(node));
        }
        assert_eq!(lost_peer_of_exit(EXIT_FAILED), None);
        assert_eq!(lost_peer_of_exit(EXIT_INTERRUPTED), None);
    }

    #[test]
    fn domains_are_checked() {
        assert!(validate_domain("test_42-a").is_ok());
        assert!(validate_domain("").is_err());
        assert!(validate_domain("a/b").is_err());
        assert!(validate_domain("has space").is_err());
        assert!(validate_domain(&"x".repeat(41)).is_err());
        assert_eq!(domain_prefix("run1"), "run1_");
    }

    #[test]
    fn service_names_are_distinct() {
        let names = [
            PLANT_STATE,
            PLANT_STATE_NOTIFY,
            CONTROLLER_COMMAND,
            CONTROLLER_COMMAND_NOTIFY,
            GATE_ACTUATION,
            GATE_ACTUATION_NOTIFY,
            GATE_TICK_DONE,
            PLANT_FAULT,
            PLANT_FAULT_NOTIFY,
            BRIDGE_TRAFFIC,
            BRIDGE_TRAFFIC_NOTIFY,
            TRAJECTORY_POST,
            TRAJECTORY_POST_NOTIFY,
            REFERENCE_NOTICE,
            REFERENCE_NOTICE_NOTIFY,
        ];
        let set: std::collections::HashSet<_> = names.iter().collect();
        assert_eq!(set.len(), names.len());
    }
}
