//! The two threads that carry samples: from this host's services onto the link, and
//! from the link into this host's services, notifying their readers.

use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use protocol::live::{ReferenceNotice, TrajectoryPost};
use protocol::messages::{BridgeTraffic, ControllerCommand, GateActuation, PlantBus, PlantFault, PlantState, Sample};
use protocol::services::{
    Clock, EVENT_LAST_TICK_DONE, EVENT_TICK_DONE, GATE_TICK_DONE, LOOP_READER_BUFFER, NODE_BRIDGE, PLANT_STATE_NOTIFY,
};
use runtime::{Notify, Reader, Stack, StackError, Writer};
use zenoh::Wait;

use crate::wire::{self, Channel, Counters, Side};

use crate::{BridgeError, Flags, Ports, TRAFFIC_EVERY};

#[derive(Clone)]
pub(crate) struct Threads {
    pub(crate) domain: String,
    pub(crate) clock: Clock,
    pub(crate) side: Side,
    pub(crate) flags: Arc<Flags>,
    pub(crate) counters: Arc<Counters>,
    pub(crate) lease_ms: u64,
    /// The least time between two tick-done events handed on (realtime); zero: every one.
    pub(crate) progress_every: Duration,
}

/// The local readers of the outgoing channels.
#[derive(Default)]
pub(crate) struct Readers {
    pub(crate) state: Option<Reader<PlantState>>,
    pub(crate) fault: Option<Reader<PlantFault>>,
    pub(crate) bus: Option<Reader<PlantBus>>,
    pub(crate) command: Option<Reader<ControllerCommand>>,
    pub(crate) actuation: Option<Reader<GateActuation>>,
    pub(crate) post: Option<Reader<TrajectoryPost>>,
    pub(crate) notice: Option<Reader<ReferenceNotice>>,
}

/// The local writers of the incoming channels.
#[derive(Default)]
pub(crate) struct Writers {
    pub(crate) state: Option<Writer<PlantState>>,
    pub(crate) fault: Option<Writer<PlantFault>>,
    pub(crate) bus: Option<Writer<PlantBus>>,
    pub(crate) command: Option<Writer<ControllerCommand>>,
    pub(crate) actuation: Option<Writer<GateActuation>>,
    pub(crate) tick_done: Option<Notify>,
    pub(crate) post: Option<Writer<TrajectoryPost>>,
    pub(crate) notice: Option<Writer<ReferenceNotice>>,
}

impl Threads {
    /// Starts the from-link thread, then the to-link one, each once its ports are open.
    pub(crate) fn start(
        self,
        rx: mpsc::Receiver<(Channel, Vec<u8>)>,
        publishers: Vec<(Channel, zenoh::pubsub::Publisher<'static>)>,
    ) -> Result<Ports, BridgeError> {
        let (ready_tx, ready_rx) = mpsc::channel::<Result<(), StackError>>();
        let spawn = |name: &str, f: Box<dyn FnOnce() -> Result<(), StackError> + Send>| {
            std::thread::Builder::new()
                .name(name.into())
                .spawn(f)
                .map_err(|e| BridgeError::Refused(format!("starting a thread: {e}")))
        };
        let (t, ready) = (self.clone(), ready_tx.clone());
        let incoming = spawn("from-link", Box::new(move || t.incoming(rx, ready)))?;
        ready_rx.recv().map_err(|_| BridgeError::Refused("the from-link thread ended at start".into()))??;
        let outgoing = spawn("to-link", Box::new(move || self.outgoing(publishers, ready_tx)))?;
        ready_rx.recv().map_err(|_| BridgeError::Refused("the to-link thread ended at start".into()))??;
        Ok((incoming, outgoing))
    }

    /// Local → link. Wakes on the one notification that comes every tick on this side
    /// (the plant's state; on the controller's host the gate's tick-done), then hands on
    /// everything queued, the gate's actuation before its tick-done.
    pub(crate) fn outgoing(
        self,
        publishers: Vec<(Channel, zenoh::pubsub::Publisher<'static>)>,
        ready: mpsc::Sender<Result<(), StackError>>,
    ) -> Result<(), StackError> {
        let opened = self.open_readers();
        let (_stack, mut r, wake) = match opened {
            Ok(v) => {
                let _ = ready.send(Ok(()));
                v
            }
            Err(e) => {
                let _ = ready.send(Err(e));
                return Ok(());
            }
        };
        let mut out = Outgoing { publishers, ended: [false; 8], last_progress: None };
        let needs_end: Vec<Channel> =
            self.side.outgoing().iter().copied().filter(|c| c.has_end() || *c == Channel::TickDone).collect();
        let mut ticks: Vec<u64> = Vec::new();
        loop {
            ticks.clear();
            let stop = self.flags.stop.load(Ordering::Acquire);
            wake.timed_wait(|e| ticks.push(e.id.as_value() as u64), Duration::from_millis(10))
                .or_else(|e| match e {
                    iceoryx2::port::listener::ListenerWaitError::InterruptSignal => Ok(0),
                    other => Err(other),
                })
                .map_err(StackError::on("waiting for the local side"))?;
            self.hand_on(&mut out, r.fault.as_mut(), Channel::Fault)?;
            self.hand_on(&mut out, r.bus.as_mut(), Channel::Bus)?;
            self.hand_on(&mut out, r.state.as_mut(), Channel::State)?;
            self.hand_on(&mut out, r.command.as_mut(), Channel::Command)?;
            self.hand_on(&mut out, r.actuation.as_mut(), Channel::Actuation)?;
            self.hand_on(&mut out, r.post.as_mut(), Channel::Post)?;
            self.hand_on(&mut out, r.notice.as_mut(), Channel::Notice)?;
            if self.side.outgoing().contains(&Channel::TickDone) {
                self.hand_on_ticks(&mut out, &ticks)?;
            }
            if needs_end.iter().all(|c| out.ended[c.index()]) {
                self.flags.out_done.store(true, Ordering::Release);
            }
            if stop {
                return Ok(());
            }
        }
    }

    /// The readers of this side's outgoing channels, and what the to-link thread wakes on.
    pub(crate) fn open_readers(
        &self,
    ) -> Result<(Stack, Readers, iceoryx2::port::listener::Listener<ipc::Service>), StackError> {
        let stack = Stack::join(&self.domain, NODE_BRIDGE, self.clock)?;
        let mut r = Readers::default();
        // The state reader last: the plant starts once it exists, and every other reader
        // must be there by then.
        let mut order: Vec<Channel> = self.side.outgoing().to_vec();
        order.sort_by_key(|c| *c == Channel::State);
        for c in order {
            match c {
                Channel::State => r.state = Some(stack.reader::<PlantState>(LOOP_READER_BUFFER)?),
                Channel::Fault => r.fault = Some(stack.reader::<PlantFault>(LOOP_READER_BUFFER)?),
                Channel::Bus => r.bus = Some(stack.reader::<PlantBus>(LOOP_READER_BUFFER)?),
                Channel::Command => r.command = Some(stack.reader::<ControllerCommand>(LOOP_READER_BUFFER)?),
                Channel::Actuation => r.actuation = Some(stack.reader::<GateActuation>(LOOP_READER_BUFFER)?),
                Channel::TickDone => {}
                Channel::Post => r.post = Some(stack.reader::<TrajectoryPost>(LOOP_READER_BUFFER)?),
                Channel::Notice => r.notice = Some(stack.reader::<ReferenceNotice>(LOOP_READER_BUFFER)?),
            }
        }
        let wake = if self.side.outgoing().contains(&Channel::TickDone) {
            stack.listener(GATE_TICK_DONE)?
        } else {
            stack.listener(PLANT_STATE_NOTIFY)?
        };
        Ok((stack, r, wake))
    }

    /// Everything queued on one reader, onto the link as it came.
    pub(crate) fn hand_on<T: Sample>(
        &self,
        out: &mut Outgoing,
        reader: Option<&mut Reader<T>>,
        c: Channel,
    ) -> Result<(), StackError> {
        let Some(reader) = reader else { return Ok(()) };
        while let Some(s) = reader.take_as_is()? {
            // Counted before it goes: the far side may answer (its end marker, and with it
            // the traffic report of the other thread) before this thread runs again.
            if !s.is_end() {
                self.counters.sent(c, std::mem::size_of_val(&s));
            }
            out.put(c, wire::to_bytes(&s))?;
            if s.is_end() {
                out.ended[c.index()] = true;
                if c == Channel::State {
                    self.flags.state_ended.store(true, Ordering::Release);
                }
            }
        }
        Ok(())
    }

    /// The gate's tick-done events of this wake: realtime, progress rather than one event
    /// per tick is what the plant reads, so at most one per `progress_every`, and the
    /// last at once.
    pub(crate) fn hand_on_ticks(&self, out: &mut Outgoing, ticks: &[u64]) -> Result<(), StackError> {
        let last = EVENT_LAST_TICK_DONE.as_value() as u64;
        for &id in ticks {
            let now = Instant::now();
            if !progress_due(id, out.last_progress, now, self.progress_every) {
                continue;
            }
            out.last_progress = Some(now);
            // Counted before it goes (as in `hand_on`): the plant's end marker answers the
            // last one, and the report taken on its arrival must hold it.
            self.counters.sent(Channel::TickDone, 8);
            out.put(Channel::TickDone, &id.to_le_bytes())?;
            if id == last {
                out.ended[Channel::TickDone.index()] = true;
            }
        }
        Ok(())
    }

    /// Link → local: each message written into its local service as it came.
    pub(crate) fn incoming(
        self,
        rx: mpsc::Receiver<(Channel, Vec<u8>)>,
        ready: mpsc::Sender<Result<(), StackError>>,
    ) -> Result<(), StackError> {
        let opened = self.open_writers();
        let (_stack, w, mut traffic) = match opened {
            Ok(v) => {
                let _ = ready.send(Ok(()));
                v
            }
            Err(e) => {
                let _ = ready.send(Err(e));
                return Ok(());
            }
        };
        let needs_end: Vec<Channel> =
            self.side.incoming().iter().copied().filter(|c| c.has_end() || *c == Channel::TickDone).collect();
        let mut ended = [false; 8];
        if needs_end.is_empty() {
            self.flags.in_done.store(true, Ordering::Release);
        }
        let mut last_report = Instant::now();
        loop {
            if self.flags.stop.load(Ordering::Acquire) {
                return Ok(());
            }
            let (c, bytes) = match rx.recv_timeout(Duration::from_millis(20)) {
                Ok(m) => m,
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if last_report.elapsed() >= TRAFFIC_EVERY {
                        self.report(&mut traffic)?;
                        last_report = Instant::now();
                    }
                    continue;
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(()),
            };
            let took = match c {
                Channel::State => self.write_on(w.state.as_ref(), c, &bytes, &mut traffic)?,
                Channel::Fault => self.write_on(w.fault.as_ref(), c, &bytes, &mut traffic)?,
                Channel::Bus => self.write_on(w.bus.as_ref(), c, &bytes, &mut traffic)?,
                Channel::Command => self.write_on(w.command.as_ref(), c, &bytes, &mut traffic)?,
                Channel::Actuation => self.write_on(w.actuation.as_ref(), c, &bytes, &mut traffic)?,
                Channel::TickDone => self.notify_tick_done(w.tick_done.as_ref(), &bytes)?,
                Channel::Post => self.write_on(w.post.as_ref(), c, &bytes, &mut traffic)?,
                Channel::Notice => self.write_on(w.notice.as_ref(), c, &bytes, &mut traffic)?,
            };
            match took {
                Took::Refused => {
                    self.counters.refused.fetch_add(1, Ordering::Relaxed);
                }
                Took::End => ended[c.index()] = true,
                Took::Data => {}
            }
            if needs_end.iter().all(|c| ended[c.index()]) {
                self.flags.in_done.store(true, Ordering::Release);
            }
        }
    }

    /// The writers of this side's incoming channels, and the traffic writer when a
    /// monitor here reads what crossed the link.
    pub(crate) fn open_writers(&self) -> Result<(Stack, Writers, Option<Writer<BridgeTraffic>>), StackError> {
        let stack = Stack::join(&self.domain, NODE_BRIDGE, self.clock)?;
        let mut w = Writers::default();
        for &c in self.side.incoming() {
            match c {
                Channel::State => w.state = Some(stack.writer::<PlantState>()?),
                Channel::Fault => w.fault = Some(stack.writer::<PlantFault>()?),
                Channel::Bus => w.bus = Some(stack.writer::<PlantBus>()?),
                Channel::Command => w.command = Some(stack.writer::<ControllerCommand>()?),
                Channel::Actuation => w.actuation = Some(stack.writer::<GateActuation>()?),
                Channel::TickDone => w.tick_done = Some(stack.notifier(GATE_TICK_DONE, EVENT_TICK_DONE)?),
                Channel::Post => w.post = Some(stack.writer::<TrajectoryPost>()?),
                Channel::Notice => w.notice = Some(stack.writer::<ReferenceNotice>()?),
            }
        }
        let traffic = if self.side.local().contains(&protocol::services::NODE_MONITOR) {
            Some(stack.writer::<BridgeTraffic>()?)
        } else {
            None
        };
        Ok((stack, w, traffic))
    }

    pub(crate) fn report(&self, traffic: &mut Option<Writer<BridgeTraffic>>) -> Result<(), StackError> {
        if let Some(t) = traffic {
            t.send(self.counters.snapshot(self.lease_ms))?;
        }
        Ok(())
    }

    /// One sample from the link into its local service, as it came.
    pub(crate) fn write_on<T: Sample>(
        &self,
        writer: Option<&Writer<T>>,
        c: Channel,
        bytes: &[u8],
        traffic: &mut Option<Writer<BridgeTraffic>>,
    ) -> Result<Took, StackError> {
        let (Some(s), Some(writer)) = (wire::from_bytes::<T>(bytes), writer) else { return Ok(Took::Refused) };
        if s.is_end() {
            // The monitor's last word on the link comes before the end.
            self.report(traffic)?;
        } else {
            self.counters.received(c, bytes.len());
        }
        writer.forward(s)?;
        if s.is_end() && c == Channel::State {
            self.flags.state_ended.store(true, Ordering::Release);
        }
        Ok(if s.is_end() { Took::End } else { Took::Data })
    }

    /// A tick-done event from the link, notified here with its id.
    pub(crate) fn notify_tick_done(
        &self,
        n: Option<&Notify>,
        bytes: &[u8],
    ) -> Result<Took, StackError> {
        let (Ok(b), Some(n)) = (<[u8; 8]>::try_from(bytes), n) else { return Ok(Took::Refused) };
        let id = u64::from_le_bytes(b);
        self.counters.received(Channel::TickDone, 8);
        n.notify_with(iceoryx2::port::event_id::EventId::new(id as usize))?;
        Ok(if id == EVENT_LAST_TICK_DONE.as_value() as u64 { Took::End } else { Took::Data })
    }
}

/// Whether the gate's tick-done `id` goes on the link at `now`: the last tick's always;
/// another only when none went for `every` (since `last_sent`).
pub(crate) fn progress_due(id: u64, last_sent: Option<Instant>, now: Instant, every: Duration) -> bool {
    id == EVENT_LAST_TICK_DONE.as_value() as u64 || last_sent.is_none_or(|t| now.saturating_duration_since(t) >= every)
}

/// What the to-link thread keeps between wakes.
pub(crate) struct Outgoing {
    pub(crate) publishers: Vec<(Channel, zenoh::pubsub::Publisher<'static>)>,
    pub(crate) ended: [bool; 8],
    pub(crate) last_progress: Option<Instant>,
}

impl Outgoing {
    pub(crate) fn put(&self, c: Channel, bytes: &[u8]) -> Result<(), StackError> {
        if let Some((_, p)) = self.publishers.iter().find(|(pc, _)| *pc == c) {
            p.put(bytes.to_vec()).wait().map_err(|e| StackError {
                what: format!("putting {} on the link", c.suffix()),
                detail: e.to_string(),
            })?;
        }
        Ok(())
    }
}

/// What became of one message from the link.
pub(crate) enum Took {
    Data,
    End,
    /// Not a sample of its channel, or a channel this side does not write.
    Refused,
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::services::EVENT_TICK_DONE;

    #[test]
    fn tick_done_goes_on_at_most_once_per_interval_and_the_last_at_once() {
        let (tick, last) = (EVENT_TICK_DONE.as_value() as u64, EVENT_LAST_TICK_DONE.as_value() as u64);
        let t0 = Instant::now();
        let every = Duration::from_millis(5);
        assert!(progress_due(tick, None, t0, every), "the first one");
        assert!(!progress_due(tick, Some(t0), t0 + Duration::from_millis(4), every));
        assert!(progress_due(tick, Some(t0), t0 + every, every), "at the interval exactly");
        assert!(progress_due(last, Some(t0), t0, every), "the last tick's at once");
        assert!(progress_due(tick, Some(t0), t0, Duration::ZERO), "every one when the interval is 0");
    }
}
