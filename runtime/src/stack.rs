//! A process's membership of a stack: its node, and services opened with the stack's QoS.

use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use crate::notify::Notify;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as pubsub_factory};
use iceoryx2_bb_system_types::file_name::FileName;
use protocol::messages::Sample;
use protocol::services::{self, Clock};

use crate::ports::{Reader, Writer};

/// Why joining a stack failed: what was being done, and iceoryx2's reason.
#[derive(Debug, thiserror::Error)]
#[error("{what}: {detail}")]
pub struct StackError {
    pub what: String,
    pub detail: String,
}

impl StackError {
    /// A `map_err` adapter that keeps what was being done and iceoryx2's reason:
    /// `.map_err(StackError::on("sending arm/plant/state"))`.
    pub fn on<E: std::fmt::Debug>(what: impl Into<String>) -> impl FnOnce(E) -> StackError {
        let what = what.into();
        Self::on_with(move || what)
    }

    /// [`StackError::on`] for calls made every tick: the words are formed only when the
    /// call fails, so the loop allocates nothing on success.
    /// `.map_err(StackError::on_with(|| format!("sending {}", T::SERVICE)))`.
    pub fn on_with<E: std::fmt::Debug, S: Into<String>>(what: impl FnOnce() -> S) -> impl FnOnce(E) -> StackError {
        move |e| StackError { what: what().into(), detail: format!("{e:?}") }
    }
}

/// An iceoryx2 configuration isolated to `domain`: same service names, separate memory.
pub fn domain_config(domain: &str) -> Result<Config, StackError> {
    services::validate_domain(domain)
        .map_err(|e| StackError { what: format!("--domain {domain:?}"), detail: e.to_string() })?;
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(services::domain_prefix(domain).as_bytes())
        .map_err(StackError::on(format!("--domain {domain:?}")))?;
    // A node made or dropped with iceoryx2's defaults first looks at every node of every
    // domain on the machine for dead ones: a chain of N joints makes and drops 5N nodes,
    // so its start and end looked at about 25 N² nodes (a seventh of an 8-joint chain's
    // start-up CPU). A dead node's resources are still cleaned up when a service it held
    // is opened (the service's own nodes only, `cleanup_dead_nodes_on_open`), and what a
    // killed process left is the domain's owner's to remove once no process uses it
    // (`arm run` does, launcher::domain::clean_up).
    cfg.global.node.cleanup_dead_nodes_on_creation = false;
    cfg.global.node.cleanup_dead_nodes_on_destruction = false;
    Ok(cfg)
}

/// The iceoryx2 configuration file of `domain` (TOML), for outside readers: `iox2` and
/// the Python bindings see the stack's services only with the domain's prefix.
pub fn domain_config_file(domain: &str) -> Result<String, StackError> {
    let cfg = domain_config(domain)?;
    toml::to_string(&cfg).map_err(StackError::on(format!("writing the iceoryx2 config of domain {domain:?}")))
}

impl From<services::DomainError> for StackError {
    fn from(e: services::DomainError) -> Self {
        StackError { what: format!("--domain {:?}", e.domain), detail: e.to_string() }
    }
}

/// Realtime loop processes lock their memory (`mlockall`, current and future pages, as
/// cyclictest's `-m`), before they map any shared memory: no tick then waits on a page
/// fault, the first ones included. `ARM_MLOCK=0` turns it off (to measure what it buys).
/// Once per process; a refusal (no CAP_IPC_LOCK, a low RLIMIT_MEMLOCK) is a warning.
fn lock_memory(name: &str) {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var("ARM_MLOCK").is_ok_and(|v| v == "0") {
            return;
        }
        // SAFETY: mlockall has no memory-safety preconditions.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            crate::say!(
                "{name}: warning: mlockall failed ({}): ticks may wait on page faults",
                std::io::Error::last_os_error()
            );
        }
    });
}

/// One process's node in a domain, with the stack's clock (which sets the QoS).
pub struct Stack {
    pub node: Node<ipc::Service>,
    pub clock: Clock,
    pub domain: String,
    pub config: Config,
}

impl Stack {
    /// Creates the node `name` (one of `protocol::services::NODE_*` for the stack's own
    /// processes) in `domain`.
    pub fn join(domain: &str, name: &str, clock: Clock) -> Result<Self, StackError> {
        // iceoryx2 warns when it cleans up after a peer that has just exited; our own
        // errors say what failed. IOX2_LOG_LEVEL=Info (or Debug) shows its messages again.
        set_log_level_from_env_or(LogLevel::Error);
        if clock == Clock::Realtime
            && [services::NODE_PLANT, services::NODE_CONTROLLER, services::NODE_GATE].contains(&name)
        {
            lock_memory(name);
        }
        let config = domain_config(domain)?;
        let node_name: NodeName = name.try_into().map_err(StackError::on(format!("node name {name:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(StackError::on(format!("creating node {name:?} in domain {domain:?}")))?;
        Ok(Self { node, clock, domain: domain.to_owned(), config })
    }

    /// Opens (or creates) the pub-sub service of `T` with the stack's QoS.
    pub fn pubsub<T: Sample>(&self) -> Result<pubsub_factory::PortFactory<ipc::Service, T, ()>, StackError> {
        self.pubsub_of::<T>(T::SERVICE, T::LOOP, T::HISTORY, T::PUBLISHERS)
    }

    /// Opens (or creates) the pub-sub service `name` of payload `T` with the stack's QoS
    /// for a service on the loop or off it, `history` samples kept and `publishers`
    /// writers: [`Stack::pubsub`] for the stack's samples, and a bench's payloads that are
    /// not one of them.
    pub fn pubsub_of<T: std::fmt::Debug + ZeroCopySend + 'static>(
        &self,
        name: &str,
        on_loop: bool,
        history: usize,
        publishers: usize,
    ) -> Result<pubsub_factory::PortFactory<ipc::Service, T, ()>, StackError> {
        let service_name: ServiceName = name.try_into().map_err(StackError::on(format!("service name {name}")))?;
        self.node
            .service_builder(&service_name)
            .publish_subscribe::<T>()
            // Stepped: nothing of the loop may be lost, writers wait. Realtime: the loop
            // never waits. Off the loop (live trajectories): no poster ever waits.
            .enable_safe_overflow(self.clock == Clock::Realtime || !on_loop)
            .subscriber_max_buffer_size(services::max_reader_buffer(on_loop))
            .history_size(history)
            .max_publishers(publishers)
            .max_subscribers(services::MAX_SUBSCRIBERS)
            .open_or_create()
            .map_err(StackError::on(format!("opening service {name} ({} clock)", self.clock)))
    }

    /// Opens (or creates) the event service `name`.
    pub fn event(&self, name: &str) -> Result<event_factory::PortFactory<ipc::Service>, StackError> {
        let service_name: ServiceName = name.try_into().map_err(StackError::on(format!("service name {name}")))?;
        self.node
            .service_builder(&service_name)
            .event()
            .event_id_max_value(services::EVENT_ID_MAX)
            .open_or_create()
            .map_err(StackError::on(format!("opening event service {name}")))
    }

    /// The writer of `T`'s service: the one publisher, with its notifier.
    pub fn writer<T: Sample>(&self) -> Result<Writer<T>, StackError> {
        Writer::open(self)
    }

    /// A reader of `T`'s service with a queue of `buffer` samples.
    pub fn reader<T: Sample>(&self, buffer: usize) -> Result<Reader<T>, StackError> {
        Reader::open(self, buffer)
    }

    /// A listener on `T`'s notify service: wakes when a `T` was published.
    pub fn listener_of<T: Sample>(&self) -> Result<Listener<ipc::Service>, StackError> {
        self.listener(T::NOTIFY)
    }

    /// A listener on the event service `name`.
    pub fn listener(&self, name: &str) -> Result<Listener<ipc::Service>, StackError> {
        self.event(name)?.listener_builder().create().map_err(StackError::on(format!("listening to {name}")))
    }

    /// A notifier on the event service `name`, sending `id` unless told another: made
    /// afresh when it cannot reach every listener ([`Notify`]).
    pub fn notifier(&self, name: &str, id: EventId) -> Result<Notify, StackError> {
        Notify::open(self.event(name)?, name, id)
    }
}

/// iceoryx2's own directory of node and service files (its default root path,
/// /tmp/iceoryx2): every domain keeps it, since a driver joins with iceoryx2's default
/// configuration and the domain's prefix (docs/driver-contract.md).
pub fn iceoryx2_dir() -> std::path::PathBuf {
    std::path::PathBuf::from(Config::default().global.root_path().to_string())
}

/// Removes a domain's files from /dev/shm. iceoryx2 removes a service when its last user
/// leaves, but each domain's management file stays after a clean exit; only whoever owns
/// the domain may remove it, once no process uses it (the launcher after a run, a test).
pub fn remove_domain_files(domain: &str) {
    let prefix = services::domain_prefix(domain);
    for e in std::fs::read_dir("/dev/shm").into_iter().flatten().flatten() {
        if e.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_config_file_carries_the_prefix() {
        let text = domain_config_file("run7").unwrap();
        let back: Config = toml::from_str(&text).unwrap();
        assert_eq!(back.global.prefix.as_bytes(), b"run7_");
    }

    #[test]
    fn iceoryx2s_directory_is_its_default_root_path() {
        assert_eq!(iceoryx2_dir(), std::path::Path::new("/tmp/iceoryx2"));
    }

    #[test]
    fn a_bad_domain_is_refused_with_the_rule() {
        let e = domain_config("a/b").err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("1 to 40 characters"), "{e}");
    }
}
