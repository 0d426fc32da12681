//! A notifier that keeps its connections to every listener of its service.
//!
//! iceoryx2 0.10 opens a notifier's connection to a listener when it sees the service's
//! listener list change, and if that open fails it does not try again until the list
//! changes once more; a connection whose send is refused is dropped the same way. A
//! listener the notifier is not connected to is never woken: a plant whose gate cannot
//! reach it sees no tick-done and stops on a stall the loop did not have. The subscriber
//! side has its counterpart in the reader's `reconnect_if_failed`.

use std::cell::{Cell, RefCell};
use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniqueListenerId;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event as event_factory;

use crate::StackError;

/// How long a listener that a fresh notifier could not reach is left before another
/// try: one whose process died stays registered until its node is cleaned up, and each
/// try makes a port (and its files) on the loop's thread.
const RETRY_UNREACHABLE: Duration = Duration::from_secs(1);

/// A notifier on one event service that is made afresh when a notification missed a
/// listener the service has: the listeners the old one was not connected to are woken
/// through the new one, so no notification is lost to a missing connection.
pub struct Notify {
    notifier: RefCell<Notifier<ipc::Service>>,
    service: event_factory::PortFactory<ipc::Service>,
    default_id: EventId,
    name: String,
    /// Listeners the last fresh notifier could not reach either, and when it was made:
    /// tried again only after [`RETRY_UNREACHABLE`].
    unreachable: RefCell<Vec<UniqueListenerId>>,
    made_at: Cell<Option<Instant>>,
    /// Notifiers made afresh so far.
    remade: Cell<u64>,
}

impl Notify {
    /// A notifier on the event service `service` (named `name` in errors and warnings),
    /// whose plain [`Notify::notify`] sends `default_id`.
    pub(crate) fn open(
        service: event_factory::PortFactory<ipc::Service>,
        name: &str,
        default_id: EventId,
    ) -> Result<Self, StackError> {
        let notifier = Self::make(&service, name, default_id)?;
        Ok(Self {
            notifier: RefCell::new(notifier),
            service,
            default_id,
            name: name.to_owned(),
            unreachable: RefCell::new(Vec::new()),
            made_at: Cell::new(None),
            remade: Cell::new(0),
        })
    }

    fn make(
        service: &event_factory::PortFactory<ipc::Service>,
        name: &str,
        default_id: EventId,
    ) -> Result<Notifier<ipc::Service>, StackError> {
        service
            .notifier_builder()
            .default_event_id(default_id)
            .create()
            .map_err(StackError::on(format!("creating the {name} notifier")))
    }

    /// Wakes every listener with the default event id.
    pub fn notify(&self) -> Result<(), StackError> {
        self.notify_with(self.default_id)
    }

    /// Wakes every listener with `id`.
    pub fn notify_with(&self, id: EventId) -> Result<(), StackError> {
        let reached = self
            .notifier
            .borrow()
            .notify_with_custom_event_id(id)
            .map_err(StackError::on_with(|| format!("notifying {}", self.name)))?;
        if reached >= self.service.dynamic_config().number_of_listeners() {
            return Ok(());
        }
        self.remake(id)
    }

    /// A notification reached fewer listeners than the service has (a full queue of a
    /// listener that is connected counts too): a listener the notifier is not connected
    /// to is reached by a fresh one, which connects to each listener as it is made;
    /// one that the last fresh notifier could not reach either, only after
    /// [`RETRY_UNREACHABLE`].
    fn remake(&self, id: EventId) -> Result<(), StackError> {
        let mut connected = Vec::new();
        self.notifier.borrow().for_each_listener(|_, listener| {
            connected.push(listener.listener_id);
            CallbackProgression::Continue
        });
        let mut missing = Vec::new();
        self.service.dynamic_config().list_listeners(|listener| {
            if !connected.contains(&listener.listener_id) {
                missing.push(listener.listener_id);
            }
            CallbackProgression::Continue
        });
        let retry = self.made_at.get().is_none_or(|at| at.elapsed() >= RETRY_UNREACHABLE);
        if !retry && missing.iter().all(|l| self.unreachable.borrow().contains(l)) {
            return Ok(());
        }
        let fresh = Self::make(&self.service, &self.name, self.default_id)?;
        let (mut reached, mut woken) = (Vec::new(), 0);
        fresh.for_each_listener(|listener, details| {
            reached.push(details.listener_id);
            if missing.contains(&details.listener_id) && listener.notify_with_custom_event_id(id).is_ok() {
                woken += 1;
            }
            CallbackProgression::Continue
        });
        *self.unreachable.borrow_mut() = missing.into_iter().filter(|l| !reached.contains(l)).collect();
        *self.notifier.borrow_mut() = fresh;
        self.made_at.set(Some(Instant::now()));
        self.remade.set(self.remade.get() + 1);
        if woken > 0 {
            crate::say!(
                "warning: the notifier of {} was not connected to {woken} of its listeners: made afresh, and they were woken",
                self.name
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::services::Clock;

    use crate::Stack;

    /// The listeners' sockets of `stack`'s domain (iceoryx2 names them PREFIX…ID.event).
    fn sockets(stack: &Stack) -> Vec<std::path::PathBuf> {
        let prefix = protocol::services::domain_prefix(&stack.domain);
        let dir = std::path::PathBuf::from(stack.config.global.root_path().to_string());
        std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with(&prefix) && n.ends_with(".event")))
            .collect()
    }

    fn woken(listener: &iceoryx2::port::listener::Listener<ipc::Service>) -> Vec<usize> {
        let mut got = Vec::new();
        listener.try_wait(|e| got.push(e.id.as_value())).unwrap();
        got
    }

    /// A listener whose socket could not be opened when the notifier first saw it (here:
    /// moved away for that moment) is never tried again by iceoryx2 0.10; the notifier
    /// made afresh reaches it, and the notification is not lost.
    #[test]
    fn a_listener_the_notifier_could_not_connect_to_is_woken_through_a_fresh_one() {
        let domain = format!("tnotify_{}_{}", std::process::id(), protocol::messages::monotonic_ns() % 1_000_000_000);
        let stack = Stack::join(&domain, "notifytest", Clock::Stepped).unwrap();
        let notify = Notify::open(stack.event("t/notify").unwrap(), "t/notify", EventId::new(2)).unwrap();
        let listener = stack.listener("t/notify").unwrap();
        let [socket] = sockets(&stack).try_into().expect("one listener's socket");
        let aside = socket.with_extension("aside");
        std::fs::rename(&socket, &aside).unwrap();
        let raw = |n: &Notify| n.notifier.borrow().notify_with_custom_event_id(EventId::new(5)).unwrap();
        assert_eq!(raw(&notify), 0, "the socket is away: no connection");
        std::fs::rename(&aside, &socket).unwrap();
        assert_eq!(raw(&notify), 0, "iceoryx2 does not try the listener again (the premise of Notify)");
        assert!(woken(&listener).is_empty());
        notify.notify().unwrap();
        assert_eq!(woken(&listener), vec![2], "woken once, through the fresh notifier");
        notify.notify_with(EventId::new(3)).unwrap();
        assert_eq!(woken(&listener), vec![3], "and connected from then on");
        // A listener no notifier can reach (its socket gone for good): one fresh notifier,
        // then none for it until RETRY_UNREACHABLE, however many notifications follow.
        let before = sockets(&stack);
        let lost = stack.listener("t/notify").unwrap();
        let [theirs] = sockets(&stack).into_iter().filter(|p| !before.contains(p)).collect::<Vec<_>>().try_into().expect("its socket");
        std::fs::remove_file(&theirs).unwrap();
        let made = notify.remade.get();
        for _ in 0..50 {
            notify.notify().unwrap();
        }
        assert_eq!(notify.remade.get(), made + 1, "one fresh notifier for the unreachable listener");
        assert_eq!(woken(&listener).len(), 1, "the reachable one woken all along (the events of one id merge)");
        drop((lost, listener, notify, stack));
        crate::stack::remove_domain_files(&domain);
    }
}
