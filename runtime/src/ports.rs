//! Typed ports: the loan → write → send → notify sequence written once, and the reader's
//! sequence check.

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe as pubsub_factory};
use protocol::messages::{monotonic_ns, Sample};
use protocol::services::{StackError, EVENT_NEW_SAMPLE};

use crate::stack::Stack;

/// The publisher of one service with its notifier. It owns `seq`: data samples are
/// numbered 0, 1, 2, … and the end marker carries the number of data samples sent.
pub struct Writer<T: Sample> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    next_seq: u64,
    _services: (pubsub_factory::PortFactory<ipc::Service, T, ()>, event_factory::PortFactory<ipc::Service>),
}

impl<T: Sample> Writer<T> {
    pub(crate) fn open(stack: &Stack) -> Result<Self, StackError> {
        let service = stack.pubsub::<T>()?;
        let notify = stack.event(T::NOTIFY)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(StackError::on(format!("creating the {} publisher", T::SERVICE)))?;
        let notifier = notify
            .notifier_builder()
            .default_event_id(EVENT_NEW_SAMPLE)
            .create()
            .map_err(StackError::on(format!("creating the {} notifier", T::NOTIFY)))?;
        Ok(Self { publisher, notifier, next_seq: 0, _services: (service, notify) })
    }

    /// Publishes a data sample (stamped with the next `seq` and the time now) and wakes
    /// its readers. Returns the `seq` it carried.
    pub fn send(&mut self, sample: T) -> Result<u64, StackError> {
        let seq = self.next_seq;
        self.publish(sample, seq)?;
        self.next_seq += 1;
        Ok(seq)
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

    fn publish(&self, mut sample: T, seq: u64) -> Result<(), StackError> {
        sample.stamp(seq, monotonic_ns());
        let slot = self.publisher.loan_uninit().map_err(StackError::on(format!("loaning a {} sample", T::SERVICE)))?;
        slot.write_payload(sample).send().map_err(StackError::on(format!("sending {}", T::SERVICE)))?;
        self.notifier.notify().map_err(StackError::on(format!("notifying {}", T::NOTIFY)))?;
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
}

impl SeqCheck {
    pub fn check(&mut self, seq: u64, is_end: bool) -> SeqVerdict {
        let c = &mut self.counts;
        if c.ended {
            c.stale += 1;
            return SeqVerdict::Stale;
        }
        if is_end {
            c.ended = true;
            c.lost += seq.saturating_sub(self.next);
            c.sent = c.sent.max(seq);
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
        c.sent = c.sent.max(self.next);
        SeqVerdict::Fresh { lost }
    }

    pub fn counts(&self) -> ReaderCounts {
        self.counts
    }
}

/// A subscriber that hands out only fresh samples and the end marker, in order.
pub struct Reader<T: Sample> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    check: SeqCheck,
    _service: pubsub_factory::PortFactory<ipc::Service, T, ()>,
}

impl<T: Sample> Reader<T> {
    pub(crate) fn open(stack: &Stack, buffer: usize) -> Result<Self, StackError> {
        let service = stack.pubsub::<T>()?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(StackError::on(format!("subscribing to {}", T::SERVICE)))?;
        Ok(Self { subscriber, check: SeqCheck::default(), _service: service })
    }

    /// The next fresh sample or end marker, skipping (and counting) stale ones; None when
    /// the queue is empty.
    pub fn take(&mut self) -> Result<Option<T>, StackError> {
        loop {
            let Some(sample) =
                self.subscriber.receive().map_err(StackError::on(format!("receiving {}", T::SERVICE)))?
            else {
                return Ok(None);
            };
            let value: T = *sample;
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
}
