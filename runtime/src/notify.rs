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

use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event as event_factory;

use crate::StackError;

/// The least time between two fresh notifiers of one service: a listener whose process
/// died stays registered until its node is cleaned up, and no new notifier can reach it.
const REMAKE_EVERY: Duration = Duration::from_millis(100);

/// A notifier on one event service that is made afresh when a notification reached fewer
/// listeners than the service has; the listeners the old one missed are woken through
/// the new one, so no notification is lost to a missing connection.
pub struct Notify {
    notifier: RefCell<Notifier<ipc::Service>>,
    service: event_factory::PortFactory<ipc::Service>,
    default_id: EventId,
    name: String,
    remade_at: Cell<Option<Instant>>,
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
        Ok(Self { notifier: RefCell::new(notifier), service, default_id, name: name.to_owned(), remade_at: Cell::new(None) })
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

    /// A notification reached fewer listeners than the service has: a fresh notifier
    /// connects to each of them as it is made, and wakes those the old one missed.
    fn remake(&self, id: EventId) -> Result<(), StackError> {
        if self.remade_at.get().is_some_and(|at| at.elapsed() < REMAKE_EVERY) {
            return Ok(());
        }
        self.remade_at.set(Some(Instant::now()));
        let mut reached = Vec::new();
        self.notifier.borrow().for_each_listener(|_, listener| {
            reached.push(listener.listener_id);
            CallbackProgression::Continue
        });
        let fresh = Self::make(&self.service, &self.name, self.default_id)?;
        let mut woken = 0;
        fresh.for_each_listener(|listener, details| {
            if !reached.contains(&details.listener_id) && listener.notify_with_custom_event_id(id).is_ok() {
                woken += 1;
            }
            CallbackProgression::Continue
        });
        *self.notifier.borrow_mut() = fresh;
        if woken > 0 {
            eprintln!(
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
        drop((listener, notify, stack));
        crate::stack::remove_domain_files(&domain);
    }
}
