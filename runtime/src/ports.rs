//! Typed ports: the loan → write → send → notify sequence written once, and the reader's
//! sequence check.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{DegradationAction, DegradationCause};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe as pubsub_factory;
use protocol::messages::{monotonic_ns, Sample};
use protocol::services::EVENT_NEW_SAMPLE;

use crate::notify::Notify;
use crate::StackError;

use crate::stack::Stack;

/// The publisher of one service with its notifier. It owns `seq`: data samples are
/// numbered 0, 1, 2, … and the end marker carries the number of data samples sent.
pub struct Writer<T: Sample> {
    publisher: Publisher<ipc::Service, T, ()>,
    notify: Notify,
    next_seq: u64,
    _service: pubsub_factory::PortFactory<ipc::Service, T, ()>,
}

impl<T: Sample> Writer<T> {
    pub(crate) fn open(stack: &Stack) -> Result<Self, StackError> {
        let service = stack.pubsub::<T>()?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(StackError::on(format!("creating the {} publisher", T::SERVICE)))?;
        let notify = Notify::open(stack.event(T::NOTIFY)?, T::NOTIFY, EVENT_NEW_SAMPLE)?;
        Ok(Self { publisher, notify, next_seq: 0, _service: service })
    }

    /// Publishes a data sample (stamped with the next `seq` and the time now) and wakes
    /// its readers. Returns the `seq` it carried.
    pub fn send(&mut self, sample: T) -> Result<u64, StackError> {
        let seq = self.next_seq;
        self.publish(sample, seq)?;
        self.next_seq += 1;
        Ok(seq)
    }

    /// [`Writer::send`] without waking the readers: for a service whose readers poll
    /// (the controller's answers to live posts). A wake-up reaches each listener
    /// through its socket, and a listener that does not drain it (a poster busy
    /// posting) must not cost the loop a blocked or failing notify.
    pub fn send_unannounced(&mut self, mut sample: T) -> Result<u64, StackError> {
        let seq = self.next_seq;
        sample.stamp(seq, monotonic_ns());
        self.deliver(sample)?;
        self.next_seq += 1;
        Ok(seq)
    }

    /// Wakes the readers for what was sent unannounced: a process serving a chain's
    /// joints sends each joint's sample without a wake-up and wakes the next stage once.
    pub fn wake_readers(&self) -> Result<(), StackError> {
        self.notify.notify()
    }

    /// Publishes the end-of-run marker: `seq` is the number of data samples sent.
    pub fn send_end(&mut self, mut sample: T) -> Result<(), StackError> {
        sample.mark_end();
        self.publish(sample, self.next_seq)
    }

    /// Data samples sent so far.
    pub fn sent(&self) -> u64 {
        self.next_seq
    }

    /// Connects readers that appeared since the last publish and hands them the service's
    /// history (iceoryx2 does this on a publish; a writer that publishes rarely calls it
    /// while it waits for a reader).
    pub fn connect_new_readers(&self) -> Result<(), StackError> {
        self.publisher
            .update_connections()
            .map_err(StackError::on_with(|| format!("connecting new readers of {}", T::SERVICE)))
    }

    /// Hands a sample on as it came (its `seq` and stamps kept, the end marker too), and
    /// wakes the readers: what a bridge does with a sample from the far side, whose writer
    /// numbered it. Does not count towards [`Writer::sent`].
    pub fn forward(&self, sample: T) -> Result<(), StackError> {
        self.send_as_is(sample)
    }

    fn publish(&self, mut sample: T, seq: u64) -> Result<(), StackError> {
        sample.stamp(seq, monotonic_ns());
        self.send_as_is(sample)
    }

    fn send_as_is(&self, sample: T) -> Result<(), StackError> {
        self.deliver(sample)?;
        self.notify.notify()
    }

    /// Loan, write, send: the sample into its readers' queues, waking no one.
    fn deliver(&self, sample: T) -> Result<(), StackError> {
        let slot =
            self.publisher.loan_uninit().map_err(StackError::on_with(|| format!("loaning a {} sample", T::SERVICE)))?;
        slot.write_payload(sample).send().map_err(StackError::on_with(|| format!("sending {}", T::SERVICE)))?;
        Ok(())
    }
}

/// What the sequence check says about one sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// The next data sample (after `lost` samples that never arrived).
    Fresh { lost: u64 },
    /// A `seq` already seen or older: a duplicate, a replay or out of order. Not delivered.
    Stale,
    /// The end-of-run marker.
    End,
}

/// The counts of one reader: `lost` are samples that never arrived (gaps in `seq`, and the
/// end marker's count beyond the last seen); `stale` are duplicates, replays and samples
/// that went back, rejected and counted apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReaderCounts {
    pub received: u64,
    pub lost: u64,
    pub stale: u64,
    /// Data samples the publisher says it sent (from the end marker), once it arrived;
    /// before that the highest `seq` + 1 seen.
    pub sent: u64,
    pub ended: bool,
}

/// Checks a stream's `seq` against the contract: data samples 0, 1, 2, …, then one end
/// marker carrying the count.
#[derive(Debug, Clone, Copy, Default)]
pub struct SeqCheck {
    next: u64,
    counts: ReaderCounts,
    /// Data samples sent by the writers before the current one (a restarted process).
    sent_before: u64,
}

impl SeqCheck {
    /// A new writer took the stream over (a restarted process, whose `seq` starts at 0
    /// again): its samples are checked from 0; the counts go on.
    pub fn restart(&mut self) {
        self.sent_before = self.counts.sent;
        self.next = 0;
        self.counts.ended = false;
    }

    /// A sample that is not the stream's (a second writer): counted with the stale ones.
    pub fn reject(&mut self) {
        self.counts.stale += 1;
    }

    pub fn check(&mut self, seq: u64, is_end: bool) -> SeqVerdict {
        let c = &mut self.counts;
        if c.ended {
            c.stale += 1;
            return SeqVerdict::Stale;
        }
        if is_end {
            c.ended = true;
            c.lost += seq.saturating_sub(self.next);
            c.sent = c.sent.max(self.sent_before + seq);
            return SeqVerdict::End;
        }
        if seq < self.next {
            c.stale += 1;
            return SeqVerdict::Stale;
        }
        let lost = seq - self.next;
        c.lost += lost;
        c.received += 1;
        self.next = seq + 1;
        c.sent = c.sent.max(self.sent_before + self.next);
        SeqVerdict::Fresh { lost }
    }

    pub fn counts(&self) -> ReaderCounts {
        self.counts
    }
}

/// A subscriber that hands out only fresh samples and the end marker, in order, from one
/// writer: samples of a second publisher on the service (a rogue or stray process) are
/// rejected and counted as stale, unless the reader was told its writer is gone and may
/// be replaced ([`Reader::accept_new_writer`]).
pub struct Reader<T: Sample> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    buffer: usize,
    /// Connections to a writer that iceoryx2 failed to make (its degradation handler
    /// counts them): such a subscriber would never receive from that writer.
    failed: Arc<AtomicU64>,
    /// Failures already answered by a new subscriber.
    answered: u64,
    check: SeqCheck,
    writer: Option<u128>,
    may_switch: bool,
    writers: u64,
    _service: pubsub_factory::PortFactory<ipc::Service, T, ()>,
}

impl<T: Sample> Reader<T> {
    pub(crate) fn open(stack: &Stack, buffer: usize) -> Result<Self, StackError> {
        let service = stack.pubsub::<T>()?;
        let failed = Arc::new(AtomicU64::new(0));
        let subscriber = Self::subscribe(&service, buffer, &failed)?;
        Ok(Self {
            subscriber,
            buffer,
            failed,
            answered: 0,
            check: SeqCheck::default(),
            writer: None,
            may_switch: false,
            writers: 0,
            _service: service,
        })
    }

    fn subscribe(
        service: &pubsub_factory::PortFactory<ipc::Service, T, ()>,
        buffer: usize,
        failed: &Arc<AtomicU64>,
    ) -> Result<Subscriber<ipc::Service, T, ()>, StackError> {
        let count = failed.clone();
        service
            .subscriber_builder()
            .buffer_size(buffer)
            .set_degradation_handler(move |cause, _info| {
                if matches!(cause, DegradationCause::FailedToEstablishConnection) {
                    count.fetch_add(1, Ordering::Relaxed);
                }
                DegradationAction::Ignore
            })
            .create()
            .map_err(StackError::on(format!("subscribing to {}", T::SERVICE)))
    }

    /// A connection to a writer that could not be made is not retried by iceoryx2 until
    /// the service's writers change: a new subscriber connects afresh to every writer.
    /// What was sent to the old one meanwhile is lost, and counted from `seq`.
    fn reconnect_if_failed(&mut self) -> Result<(), StackError> {
        let failed = self.failed.load(Ordering::Relaxed);
        if failed == self.answered {
            return Ok(());
        }
        self.answered = failed;
        crate::say!("warning: a connection to the writer of {} failed: subscribing afresh", T::SERVICE);
        self.subscriber = Self::subscribe(&self._service, self.buffer, &self.failed)?;
        Ok(())
    }

    /// Whether a writer of the service is there (registered with the service).
    pub fn has_writer(&self) -> bool {
        self._service.dynamic_config().number_of_publishers() > 0
    }

    /// Subscribes afresh, before any sample of the run was sent: a subscriber made after
    /// its writers registered connects to each of them as it is created, instead of
    /// through a connection update that races with the writer's own creation.
    pub fn resubscribe(&mut self) -> Result<(), StackError> {
        self.subscriber = Self::subscribe(&self._service, self.buffer, &self.failed)?;
        Ok(())
    }

    /// Connections to a writer that failed so far (each answered by a new subscriber).
    pub fn failed_connections(&self) -> u64 {
        self.failed.load(Ordering::Relaxed)
    }

    /// The writer is gone (its process died): the next sample from another publisher
    /// starts a new stream, checked from `seq` 0 on.
    pub fn accept_new_writer(&mut self) {
        self.may_switch = true;
    }

    /// Whether the publisher `id` is still registered with the service.
    fn publisher_registered(&self, id: u128) -> bool {
        let mut found = false;
        self._service.dynamic_config().list_publishers(|p| {
            found |= p.publisher_id.value() == id;
            if found {
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        });
        found
    }

    /// Writers whose samples this reader has taken (more than 1 after a restart).
    pub fn writers(&self) -> u64 {
        self.writers
    }

    /// The next sample as it came, whoever wrote it and whatever its `seq`: what a bridge
    /// hands on to the far side, whose readers check it. None when the queue is empty.
    pub fn take_as_is(&mut self) -> Result<Option<T>, StackError> {
        self.reconnect_if_failed()?;
        let sample = self.subscriber.receive().map_err(StackError::on_with(|| format!("receiving {}", T::SERVICE)))?;
        Ok(sample.map(|s| *s))
    }

    /// The next fresh sample or end marker, skipping (and counting) stale ones; None when
    /// the queue is empty.
    pub fn take(&mut self) -> Result<Option<T>, StackError> {
        self.reconnect_if_failed()?;
        loop {
            let Some(sample) =
                self.subscriber.receive().map_err(StackError::on_with(|| format!("receiving {}", T::SERVICE)))?
            else {
                return Ok(None);
            };
            let value: T = *sample;
            let from = sample.header().publisher_id().value();
            match self.writer {
                Some(w) if w == from => {}
                // Another publisher while ours is still registered: a rogue or stray
                // writer. Once ours is gone from the service (a dead writer's ports are
                // removed when its replacement's node is made), the new one is its
                // successor even before this process's watch has seen the loss.
                Some(w) if !self.may_switch && (self.check.counts().ended || self.publisher_registered(w)) => {
                    self.check.reject();
                    continue;
                }
                Some(_) => {
                    self.check.restart();
                    self.may_switch = false;
                    self.writer = Some(from);
                    self.writers += 1;
                }
                None => {
                    self.writer = Some(from);
                    self.writers = 1;
                }
            }
            match self.check.check(value.seq(), value.is_end()) {
                SeqVerdict::Stale => continue,
                SeqVerdict::Fresh { .. } | SeqVerdict::End => return Ok(Some(value)),
            }
        }
    }

    pub fn counts(&self) -> ReaderCounts {
        self.check.counts()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_order_stream_counts_everything() {
        let mut c = SeqCheck::default();
        for s in 0..5 {
            assert_eq!(c.check(s, false), SeqVerdict::Fresh { lost: 0 });
        }
        assert_eq!(c.check(5, true), SeqVerdict::End);
        assert_eq!(c.counts(), ReaderCounts { received: 5, lost: 0, stale: 0, sent: 5, ended: true });
    }

    #[test]
    fn gaps_are_lost_duplicates_and_replays_are_stale() {
        let mut c = SeqCheck::default();
        assert_eq!(c.check(0, false), SeqVerdict::Fresh { lost: 0 });
        assert_eq!(c.check(3, false), SeqVerdict::Fresh { lost: 2 });
        assert_eq!(c.check(3, false), SeqVerdict::Stale, "a duplicate");
        assert_eq!(c.check(1, false), SeqVerdict::Stale, "going back");
        assert_eq!(c.check(4, false), SeqVerdict::Fresh { lost: 0 });
        // The end marker says 8 were sent: 5, 6 and 7 never arrived.
        assert_eq!(c.check(8, true), SeqVerdict::End);
        assert_eq!(c.check(9, false), SeqVerdict::Stale, "data after the end");
        assert_eq!(c.counts(), ReaderCounts { received: 3, lost: 5, stale: 3, sent: 8, ended: true });
    }

    #[test]
    fn a_restarted_writer_starts_from_zero_and_the_counts_go_on() {
        let mut c = SeqCheck::default();
        for s in 0..4 {
            c.check(s, false);
        }
        c.restart();
        assert_eq!(c.check(0, false), SeqVerdict::Fresh { lost: 0 }, "the new writer's first sample");
        assert_eq!(c.check(0, false), SeqVerdict::Stale);
        assert_eq!(c.check(2, false), SeqVerdict::Fresh { lost: 1 });
        c.reject();
        assert_eq!(c.check(3, true), SeqVerdict::End);
        assert_eq!(c.counts(), ReaderCounts { received: 6, lost: 1, stale: 2, sent: 7, ended: true });
    }
}
