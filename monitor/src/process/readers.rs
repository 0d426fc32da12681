//! The monitor's readers: one for every service, drained each wake into the state.

use std::time::{Duration, Instant};

use protocol::messages::{
    monotonic_ns, ControllerCommand, GateActuation, PlantBus, PlantFault, PlantState, Sample, CONTROLLER_COMMAND_BYTES,
    GATE_ACTUATION_BYTES, PLANT_STATE_BYTES,
};
use protocol::services::{MAX_READER_BUFFER, NODE_CONTROLLER, NODE_GATE, NODE_PLANT, OFF_LOOP_READER_BUFFER};
use runtime::peers::Watch;
use runtime::{LoopEnd, Reader, Stack};

use crate::state::{Effects, MonitorState, Odd};
use crate::traffic::{ServiceCount, Services};

/// How long the monitor waits to learn its peers' processes before it opens its last
/// reader (which the plant waits for) anyway: the plant's own default wait.
pub(super) const PEERS_WAIT: Duration = Duration::from_secs(10);

/// The monitor's readers.
pub(super) struct Readers {
    /// Opened once the watch knows every peer's process ([`PEERS_WAIT`]): the plant
    /// waits for this reader before tick 0, so no peer can leave before the monitor
    /// could see it go.
    pub(super) fault: Option<Reader<PlantFault>>,
    pub(super) bus: Reader<PlantBus>,
    pub(super) link: Reader<protocol::messages::BridgeTraffic>,
    pub(super) state: Reader<PlantState>,
    pub(super) command: Reader<ControllerCommand>,
    pub(super) actuation: Reader<GateActuation>,
    pub(super) notices: Reader<protocol::live::ReferenceNotice>,
    pub(super) bus_last: Option<PlantBus>,
    pub(super) link_last: Option<protocol::messages::BridgeTraffic>,
    /// When the plant's fault record arrived, CLOCK_MONOTONIC ns.
    pub(super) fault_seen_ns: Option<u64>,
    /// Command writers the reader had taken before the controller was lost.

    /// When the last drain started (CLOCK_MONOTONIC ns): silences are measured between
    /// drains, each timed as it starts.
    pub(super) drain_ns: u64,
}

impl Readers {
    /// The plant waits for the fault reader before tick 0: it opens once the watch knows
    /// every peer's process, so no peer can leave before the monitor could see it go.
    pub(super) fn open_fault_reader_once_peers_are_known(
        &mut self,
        stack: &Stack,
        watch: &Watch,
        started: Instant,
    ) -> anyhow::Result<()> {
        // Across hosts the bridge here is the writer, and opens its ports only once this
        // host's side (this reader among it) is ready: it cannot be waited for.
        let bridged = [NODE_PLANT, NODE_CONTROLLER, NODE_GATE].iter().any(|p| watch.beyond_bridge(p));
        let writers = bridged || (self.state.has_writer() && self.command.has_writer() && self.actuation.has_writer());
        if self.fault.is_some() || !((watch.all_seen() && writers) || started.elapsed() >= PEERS_WAIT) {
            return Ok(());
        }
        // Made again now that every writer is there, and before the plant may start (it
        // waits for the fault reader below): a reader made while its writer was being
        // made was seen to receive nothing from it at all (about 1 short run in 100).
        if !bridged {
            self.state.resubscribe()?;
            self.command.resubscribe()?;
            self.actuation.resubscribe()?;
        }
        if !watch.all_seen() {
            runtime::say!(
                "monitor: warning: the {} not seen within {} s: a peer that leaves before it is seen is noticed only once a sample of the run arrives",
                watch.unseen().join(", "),
                PEERS_WAIT.as_secs()
            );
        }
        self.fault = Some(stack.reader(MAX_READER_BUFFER)?);
        Ok(())
    }

    /// Takes everything queued into `m`; whether a state came.
    pub(super) fn drain(&mut self, m: &mut MonitorState, fx: &mut Effects) -> anyhow::Result<bool> {
        while let Some(b) = self.bus.take()? {
            self.bus_last = Some(b);
        }
        while let Some(l) = self.link.take()? {
            self.link_last = Some(l);
        }
        while let Some(f) = self.fault.as_mut().map(Reader::take).transpose()?.flatten() {
            self.fault_seen_ns.get_or_insert_with(monotonic_ns);
            m.on_fault(&f, fx);
        }
        self.drain_ns = monotonic_ns();
        m.begin_drain(self.drain_ns);
        // Before the commands: a notice goes out before the command of its tick.
        while let Some(n) = self.notices.take()? {
            m.on_notice(&n, self.notices.writers(), fx);
        }
        let mut got_state = false;
        while let Some(s) = self.state.take()? {
            got_state = true;
            m.on_state(&s, self.drain_ns, fx);
        }
        while let Some(c) = self.command.take()? {
            m.on_command(&c, self.command.writers(), fx);
        }
        while let Some(a) = self.actuation.take()? {
            m.on_actuation(&a, fx);
        }
        Ok(got_state)
    }

    /// The monitor's readers of every service (the fault's, once the peers are known).
    pub(super) fn open(stack: &Stack) -> anyhow::Result<Self> {
        Ok(Readers {
            fault: None,
            bus: stack.reader(16)?,
            link: stack.reader(16)?,
            state: stack.reader(MAX_READER_BUFFER)?,
            command: stack.reader(MAX_READER_BUFFER)?,
            actuation: stack.reader(MAX_READER_BUFFER)?,
            notices: stack.reader(OFF_LOOP_READER_BUFFER)?,
            bus_last: None,
            link_last: None,
            fault_seen_ns: None,
            drain_ns: 0,
        })
    }

    /// Waits up to `wait` for the plant's fault record, if none came yet.
    pub(super) fn await_fault(&mut self, m: &mut MonitorState, fx: &mut Effects, wait: Duration) -> anyhow::Result<()> {
        let until = Instant::now() + wait;
        while self.fault_seen_ns.is_none() && Instant::now() < until {
            if let Some(f) = self.fault.as_mut().map(Reader::take).transpose()?.flatten() {
                self.fault_seen_ns = Some(monotonic_ns());
                m.on_fault(&f, fx);
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(())
    }

    /// The run is over: the last bus and link reports (they go out just before the end
    /// markers), the traffic, and what never came.
    pub(super) fn close(&mut self, summary: &mut crate::Summary, end: LoopEnd) {
        while let Ok(Some(b)) = self.bus.take() {
            self.bus_last = Some(b);
        }
        while let Ok(Some(l)) = self.link.take() {
            self.link_last = Some(l);
        }
        summary.bus = self.bus_last;
        summary.link = self.link_last;
        summary.interrupted = end == LoopEnd::Interrupted;
        if let LoopEnd::PeerLost(lost) = end {
            summary.incomplete = Some(format!("{lost}; never received: {}", self.missing_ends().join(", ")));
        }
    }

    pub(super) fn services(&self, plant_received: Option<u64>, odd: &Odd) -> Services {
        Services {
            commands_rejected: odd.commands_rejected,
            safe_actions: odd.safe_actions,
            non_finite_states: odd.non_finite_states,
            state: ServiceCount::of(self.state.counts(), PLANT_STATE_BYTES),
            command: ServiceCount::of(self.command.counts(), CONTROLLER_COMMAND_BYTES),
            actuation: ServiceCount::of(self.actuation.counts(), GATE_ACTUATION_BYTES),
            actuation_received_by_plant: plant_received,
        }
    }

    /// The streams whose end marker has not arrived, with what did.
    pub(super) fn missing_ends(&self) -> Vec<String> {
        let mut v = Vec::new();
        let mut missing = |c: runtime::ReaderCounts, service: &str, what: &str| {
            if !c.ended {
                v.push(format!("the end marker of {service} ({} {what} received)", c.received));
            }
        };
        missing(self.state.counts(), PlantState::SERVICE, "states");
        missing(self.command.counts(), ControllerCommand::SERVICE, "commands");
        missing(self.actuation.counts(), GateActuation::SERVICE, "actuations");
        v
    }

    /// Whether `peer`'s stream has its end marker.
    pub(super) fn ended(&self, peer: &str) -> bool {
        match peer {
            NODE_PLANT => self.state.counts().ended,
            NODE_CONTROLLER => self.command.counts().ended,
            NODE_GATE => self.actuation.counts().ended,
            _ => false,
        }
    }

    pub(super) fn all_ended(&self) -> bool {
        self.state.counts().ended && self.command.counts().ended && self.actuation.counts().ended
    }
}
