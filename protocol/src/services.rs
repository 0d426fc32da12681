//! Service names, quality of service and the domain: the contract a process (or a
//! hardware driver) keeps to join a stack.
//!
//! | service | pattern | publisher | readers | when |
//! |---|---|---|---|---|
//! | [`PLANT_STATE`] | pub-sub [`PlantState`] | plant | controller, monitor | every tick, then one end marker |
//! | [`PLANT_STATE_NOTIFY`] | event | plant | controller | after each publish |
//! | [`CONTROLLER_COMMAND`] | pub-sub [`ControllerCommand`] | controller | gate, monitor | every tick, then one end marker |
//! | [`CONTROLLER_COMMAND_NOTIFY`] | event | controller | gate | after each publish |
//! | [`GATE_ACTUATION`] | pub-sub [`GateActuation`] | gate | plant, monitor | only on events, then one end marker |
//! | [`GATE_ACTUATION_NOTIFY`] | event | gate | a plant driver that applies at once (the simulated plant drains at its tick) | after each publish |
//!
//! The monitor wakes on a short interval and drains its queues instead of waking per
//! sample: it stays off the control loop's CPU, and its queues ([`MAX_READER_BUFFER`])
//! hold far more than one interval.
//! | [`GATE_TICK_DONE`] | event | gate | plant | after the gate has decided each tick (simulation infrastructure, not control traffic) |
//!
//! A plant driver's obligations: publish [`PlantState`] on [`PLANT_STATE`] once per period
//! with rising `seq` and `tick` and notify [`PLANT_STATE_NOTIFY`]; before tick 0 wait until
//! [`StackPorts::missing_peers`] is empty; take the newest [`GateActuation`] at each tick and
//! apply its `u_nm`; mark the last tick with [`FLAG_LAST_TICK`], wait (bounded) for the
//! gate's [`GATE_TICK_DONE`] of that tick, then publish one [`FLAG_END`] marker carrying the
//! final state.
//!
//! [`PlantState`]: crate::messages::PlantState
//! [`ControllerCommand`]: crate::messages::ControllerCommand
//! [`GateActuation`]: crate::messages::GateActuation
//! [`FLAG_LAST_TICK`]: crate::messages::FLAG_LAST_TICK
//! [`FLAG_END`]: crate::messages::FLAG_END

use iceoryx2::config::Config;
use iceoryx2::port::event_id::EventId;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as pubsub_factory};
use iceoryx2_bb_system_types::file_name::FileName;

use crate::messages::{ControllerCommand, GateActuation, PlantState};

pub const PLANT_STATE: &str = "arm/plant/state";
pub const PLANT_STATE_NOTIFY: &str = "arm/plant/state/notify";
pub const CONTROLLER_COMMAND: &str = "arm/controller/command";
pub const CONTROLLER_COMMAND_NOTIFY: &str = "arm/controller/command/notify";
pub const GATE_ACTUATION: &str = "arm/gate/actuation";
pub const GATE_ACTUATION_NOTIFY: &str = "arm/gate/actuation/notify";
pub const GATE_TICK_DONE: &str = "arm/gate/tick-done";

/// The event id every `*_NOTIFY` service uses for "new sample".
pub const EVENT_NEW_SAMPLE: EventId = EventId::new(1);
/// The event id of [`GATE_TICK_DONE`] for every tick but the last (stepped clock only).
pub const EVENT_TICK_DONE: EventId = EventId::new(2);
/// The event id of [`GATE_TICK_DONE`] for the last tick (both clocks).
pub const EVENT_LAST_TICK_DONE: EventId = EventId::new(3);

/// The most samples a reader may queue; a realtime reader that falls further behind
/// loses its oldest samples (counted from `seq`), a stepped writer waits for it.
pub const MAX_READER_BUFFER: usize = 2048;
/// Queue of the control-loop readers (controller, gate, plant), samples: they keep up
/// tick by tick, but after a stall the plant catches up on missed ticks back to back, and
/// every tick must still reach the controller. 256 covers a quarter-second stall at 1 kHz.
pub const LOOP_READER_BUFFER: usize = 256;

/// How the plant's tick advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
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

impl std::fmt::Display for Clock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Clock::Stepped => "stepped",
            Clock::Realtime => "realtime",
        })
    }
}

/// Why joining a stack failed: what was being done, and iceoryx2's reason.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {detail}")]
pub struct StackError {
    pub what: String,
    pub detail: String,
}

fn err(what: impl Into<String>) -> impl FnOnce(&dyn std::fmt::Debug) -> StackError {
    let what = what.into();
    move |e| StackError { what, detail: format!("{e:?}") }
}

/// Checks a domain name: 1–40 of `[A-Za-z0-9_-]`, because it becomes a file-name prefix.
pub fn validate_domain(domain: &str) -> Result<(), StackError> {
    let ok = !domain.is_empty()
        && domain.len() <= 40
        && domain.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(StackError {
            what: format!("--domain {domain:?}"),
            detail: "a domain is 1 to 40 characters of A-Z, a-z, 0-9, '_' or '-'".into(),
        })
    }
}

/// The file-name prefix of a domain's shared memory (`/dev/shm/<prefix>*`).
pub fn domain_prefix(domain: &str) -> String {
    format!("{domain}_")
}

/// An iceoryx2 configuration isolated to `domain`: same service names, separate memory.
pub fn domain_config(domain: &str) -> Result<Config, StackError> {
    validate_domain(domain)?;
    let mut cfg = Config::default();
    cfg.global.prefix =
        FileName::new(domain_prefix(domain).as_bytes()).map_err(|e| err(format!("--domain {domain:?}"))(&e))?;
    Ok(cfg)
}

/// One process's membership of a stack: its node and the stack's clock.
pub struct Stack {
    pub node: Node<ipc::Service>,
    pub clock: Clock,
    pub domain: String,
}

/// Every service of the stack, opened (or created) with the stack's quality of service.
pub struct StackPorts {
    pub state: pubsub_factory::PortFactory<ipc::Service, PlantState, ()>,
    pub state_notify: event_factory::PortFactory<ipc::Service>,
    pub command: pubsub_factory::PortFactory<ipc::Service, ControllerCommand, ()>,
    pub command_notify: event_factory::PortFactory<ipc::Service>,
    pub actuation: pubsub_factory::PortFactory<ipc::Service, GateActuation, ()>,
    pub actuation_notify: event_factory::PortFactory<ipc::Service>,
    pub tick_done: event_factory::PortFactory<ipc::Service>,
}

impl Stack {
    /// Creates the node `name` in `domain`.
    pub fn join(domain: &str, name: &str, clock: Clock) -> Result<Self, StackError> {
        // iceoryx2 warns when it cleans up after a peer that has just exited; our own
        // errors say what failed. IOX2_LOG_LEVEL=Info (or Debug) shows its messages again.
        set_log_level_from_env_or(LogLevel::Error);
        let cfg = domain_config(domain)?;
        let node_name: NodeName = name.try_into().map_err(|e| err(format!("node name {name:?}"))(&e))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&cfg)
            .create::<ipc::Service>()
            .map_err(|e| err(format!("creating node {name:?} in domain {domain:?}"))(&e))?;
        Ok(Self { node, clock, domain: domain.to_owned() })
    }

    fn pubsub<T: std::fmt::Debug + ZeroCopySend + 'static>(
        &self,
        name: &str,
    ) -> Result<pubsub_factory::PortFactory<ipc::Service, T, ()>, StackError> {
        let service_name: ServiceName = name.try_into().map_err(|e| err(format!("service name {name}"))(&e))?;
        self.node
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            // Stepped: nothing may be lost, writers wait. Realtime: the loop never waits.
            .enable_safe_overflow(self.clock == Clock::Realtime)
            .subscriber_max_buffer_size(MAX_READER_BUFFER)
            .history_size(0)
            .max_publishers(2)
            .max_subscribers(8)
            .open_or_create()
            .map_err(|e| err(format!("opening service {name} ({} clock)", self.clock))(&e))
    }

    fn event(&self, name: &str) -> Result<event_factory::PortFactory<ipc::Service>, StackError> {
        let service_name: ServiceName = name.try_into().map_err(|e| err(format!("service name {name}"))(&e))?;
        self.node
            .service_builder(&service_name)
            .event()
            .open_or_create()
            .map_err(|e| err(format!("opening event service {name}"))(&e))
    }

    /// Opens every service of the stack.
    pub fn ports(&self) -> Result<StackPorts, StackError> {
        Ok(StackPorts {
            state: self.pubsub(PLANT_STATE)?,
            state_notify: self.event(PLANT_STATE_NOTIFY)?,
            command: self.pubsub(CONTROLLER_COMMAND)?,
            command_notify: self.event(CONTROLLER_COMMAND_NOTIFY)?,
            actuation: self.pubsub(GATE_ACTUATION)?,
            actuation_notify: self.event(GATE_ACTUATION_NOTIFY)?,
            tick_done: self.event(GATE_TICK_DONE)?,
        })
    }
}

impl StackPorts {
    /// What the plant still waits for before tick 0, in words; empty when every reader of
    /// every service is connected, so no sample of the run can be lost to start-up order.
    pub fn missing_peers(&self) -> Vec<String> {
        let state = self.state.dynamic_config();
        let command = self.command.dynamic_config();
        let actuation = self.actuation.dynamic_config();
        // The controller and the gate wake on notifications; the monitor polls its queues.
        let checks = [
            ("readers of arm/plant/state (controller, monitor)", state.number_of_subscribers(), 2),
            (
                "listeners on arm/plant/state/notify (controller)",
                self.state_notify.dynamic_config().number_of_listeners(),
                1,
            ),
            ("publisher of arm/controller/command (controller)", command.number_of_publishers(), 1),
            ("readers of arm/controller/command (gate, monitor)", command.number_of_subscribers(), 2),
            (
                "listeners on arm/controller/command/notify (gate)",
                self.command_notify.dynamic_config().number_of_listeners(),
                1,
            ),
            ("publisher of arm/gate/actuation (gate)", actuation.number_of_publishers(), 1),
            ("notifier on arm/gate/tick-done (gate)", self.tick_done.dynamic_config().number_of_notifiers(), 1),
            ("readers of arm/gate/actuation (plant, monitor)", actuation.number_of_subscribers(), 2),
        ];
        checks
            .iter()
            .filter(|(_, have, need)| have < need)
            .map(|(what, have, need)| format!("{what}: {have} of {need}"))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        ];
        let set: std::collections::HashSet<_> = names.iter().collect();
        assert_eq!(set.len(), names.len());
    }
}

/// How a reactive loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopEnd {
    /// The handler said the run is over.
    Finished,
    /// SIGINT or SIGTERM.
    Interrupted,
}

/// The one loop idiom of the reacting processes: wait on `listeners` (and, with `wake_every`,
/// at least that often), drain their events, call `on_wake` (which drains the subscribers);
/// stop when it returns `Ok(true)`, fails, or a termination signal arrives.
pub fn react<E: From<StackError>>(
    listeners: &[&iceoryx2::port::listener::Listener<ipc::Service>],
    wake_every: Option<std::time::Duration>,
    mut on_wake: impl FnMut() -> Result<bool, E>,
) -> Result<LoopEnd, E> {
    use iceoryx2::waitset::WaitSetRunResult;
    let waitset = WaitSetBuilder::new().create::<ipc::Service>().map_err(|e| err("creating the wait set")(&e))?;
    let mut guards = Vec::with_capacity(listeners.len());
    for l in listeners {
        guards.push(waitset.attach_notification(*l).map_err(|e| err("attaching a listener to the wait set")(&e))?);
    }
    let _interval = match wake_every {
        Some(period) => {
            Some(waitset.attach_interval(period).map_err(|e| err("attaching an interval to the wait set")(&e))?)
        }
        None => None,
    };
    let mut outcome: Option<Result<LoopEnd, E>> = None;
    let result = waitset.wait_and_process(|_| {
        for l in listeners {
            if let Err(e) = l.try_wait(|_| {}) {
                outcome = Some(Err(err("draining a listener")(&e).into()));
                return CallbackProgression::Stop;
            }
        }
        match on_wake() {
            Ok(false) => CallbackProgression::Continue,
            Ok(true) => {
                outcome = Some(Ok(LoopEnd::Finished));
                CallbackProgression::Stop
            }
            Err(e) => {
                outcome = Some(Err(e));
                CallbackProgression::Stop
            }
        }
    });
    if let Some(o) = outcome {
        return o;
    }
    match result.map_err(|e| err("waiting in the wait set")(&e))? {
        WaitSetRunResult::Interrupt | WaitSetRunResult::TerminationRequest => Ok(LoopEnd::Interrupted),
        _ => Ok(LoopEnd::Finished),
    }
}
