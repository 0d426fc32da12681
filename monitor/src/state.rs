//! The monitor as a state value fed samples: what it has counted and concluded, with no
//! IPC, no clock of its own and no I/O. [`crate::process`] drains the readers into it and
//! carries out the [`Effects`] it asks for (records, lines, the peer watch).

use protocol::messages::{
    ControllerCommand, FaultKind, GateActuation, PlantFault, PlantState, Sample, FLAG_AWAITING_RESTART, FLAG_LAST_TICK,
    FLAG_REJECTED, FLAG_SAFE_ACTION,
};
use protocol::services::{Clock, NODE_CONTROLLER, NODE_GATE, NODE_PLANT};
use protocol::Scenario;

use crate::join::TraceJoin;
use crate::records::{Delivery, TickRecord};
use crate::silence::{Notice, SilenceWatch};
use crate::status::History;
use crate::summary::{FaultSummary, FinalState, RestartSummary};
use crate::traffic::{Latency, RealtimeFigures};
use crate::{RunStats, Summary};

/// What the monitor hands its record writer.
#[derive(Debug, Clone)]
pub enum Record {
    State(PlantState, Delivery),
    Command(ControllerCommand, Delivery),
    Actuation(GateActuation, Delivery),
    /// Boxed: a notice is rare and four times the size of the other samples.
    Notice(Box<protocol::live::ReferenceNotice>, Delivery),
    Row(TickRecord),
    /// One drain of every service is over: the recorder may write what is old enough.
    Batch,
}

/// What the state asks its loop to do.
#[derive(Debug, Default)]
pub struct Effects {
    pub records: Vec<Record>,
    /// Lines for stderr (without the "monitor: " prefix).
    pub lines: Vec<String>,
    /// Peers whose end marker arrived.
    pub ended: Vec<&'static str>,
    /// Peers a sample of whose arrived.
    pub heard: Vec<&'static str>,
    /// The controller is lost and may be replaced: stop watching it, and let the command
    /// reader take a new writer's stream.
    pub await_new_controller: bool,
    /// A restarted controller resumed: watch it.
    pub rewatch_controller: bool,
}

/// What the monitor counts apart from the figures: samples that are not control data.
#[derive(Debug, Default, Clone, Copy)]
pub struct Odd {
    pub commands_rejected: u64,
    pub safe_actions: u64,
    pub non_finite_states: u64,
}

/// Everything the monitor accumulates over a run.
pub struct MonitorState {
    clock: Clock,
    h_s: f64,
    stats: RunStats,
    join: TraceJoin,
    silences: SilenceWatch,
    to_gate: Latency,
    to_plant: Latency,
    jitter: Latency,
    missed: u64,
    final_state: Option<FinalState>,
    law_final: Option<[f64; protocol::law::LAW_SLOTS]>,
    pub plant_received: Option<u64>,
    last_t_s: f64,
    last_z1: f64,
    pub odd: Odd,
    fault: Option<FaultSummary>,
    fault_kind: Option<FaultKind>,
    /// Waiting for a restarted controller (with the plant's notice, once it came).
    awaiting: Option<Option<FaultSummary>>,
    last_command_tick: Option<u64>,
    /// The command writers taken so far (1 for the first controller, one more per restart).
    command_writers: u64,
    restarts: Vec<RestartSummary>,
    /// When the current drain began, CLOCK_MONOTONIC ns: the samples' receive instant.
    drain_ns: u64,
    history: History,
    /// The refusal codes already said on stderr.
    refusals_seen: Vec<u32>,
}

impl MonitorState {
    /// A run of `scenario` in `clock`; a silence is one longer than `stall_ns`.
    pub fn new(scenario: &Scenario, clock: Clock, stall_ns: u64) -> Self {
        let h_s = scenario.h_s();
        Self {
            clock,
            h_s,
            stats: RunStats::new(scenario),
            join: TraceJoin::default(),
            silences: SilenceWatch::new(stall_ns, protocol::TickGrid::of_period_s(h_s, 0)),
            to_gate: Latency::default(),
            to_plant: Latency::default(),
            jitter: Latency::default(),
            missed: 0,
            final_state: None,
            law_final: None,
            plant_received: None,
            last_t_s: 0.0,
            last_z1: 0.0,
            odd: Odd::default(),
            fault: None,
            fault_kind: None,
            awaiting: None,
            last_command_tick: None,
            command_writers: 1,
            restarts: Vec::new(),
            drain_ns: 0,
            history: History::new(h_s),
            refusals_seen: Vec::new(),
        }
    }

    /// Whether the monitor waits for a restarted controller.
    pub fn awaiting_restart(&self) -> bool {
        self.awaiting.is_some()
    }

    /// The plant's fault record (or its notice that it waits for a restarted controller).
    pub fn on_fault(&mut self, f: &PlantFault, fx: &mut Effects) {
        if f.is_end() {
            return;
        }
        if f.flags & FLAG_AWAITING_RESTART != 0 {
            fx.lines.push(format!(
                "the plant lost the controller at tick {}: it holds the safe action and waits for a restarted one",
                f.tick
            ));
            // The restarted controller's first command can come before this notice: the
            // notice then belongs to that restart.
            if let Some(r) = self.restarts.last_mut().filter(|r| r.plant_notice.is_none() && r.resumed_at_tick > f.tick)
            {
                r.plant_notice = Some(FaultSummary::of(f));
                return;
            }
            // The plant's notice can come before the monitor's own watch sees the loss.
            fx.await_new_controller |= self.awaiting.is_none();
            self.awaiting = Some(Some(FaultSummary::of(f)));
        } else {
            fx.lines.push(format!("the plant reports a FAULT at tick {}", f.tick));
            self.fault = Some(FaultSummary::of(f));
            self.fault_kind = FaultKind::from_code(f.kind).or(Some(FaultKind::DriverFailed));
        }
    }

    /// The watch lost the controller, and a restarted one may resume the run.
    pub fn on_controller_lost(&mut self) {
        self.awaiting.get_or_insert(None);
    }

    /// A drain of the services begins at `drain_ns`: what it takes was received then.
    pub fn begin_drain(&mut self, drain_ns: u64) {
        self.drain_ns = drain_ns;
    }

    fn delivery(&self, writer: u64) -> Delivery {
        Delivery { received_ns: self.drain_ns, writer }
    }

    /// A state taken by the drain that started at `drain_ns`.
    pub fn on_state(&mut self, s: &PlantState, drain_ns: u64, fx: &mut Effects) {
        fx.heard.push(NODE_PLANT);
        if s.is_end() {
            self.final_state = Some(FinalState { x1_rad: s.q_rad, x2_rad_s: s.q_dot_rad_s });
            self.plant_received = Some(s.actuations_received);
            self.missed = s.missed_deadlines;
            fx.ended.push(NODE_PLANT);
            self.join.end_states();
            return;
        }
        if !(s.q_rad.is_finite() && s.q_dot_rad_s.is_finite()) {
            self.odd.non_finite_states += 1;
        }
        if self.clock == Clock::Realtime {
            let last_tick = s.flags & FLAG_LAST_TICK != 0;
            match self.silences.on_state(s.tick, s.publish_ns, s.lateness_ns, drain_ns, last_tick) {
                Some(Notice::PlantStalled(st)) => fx.lines.push(format!("the plant is back after {:.1} ms (its own stamps)", st.lasted_ms)),
                Some(Notice::MonitorLate(l)) => fx.lines.push(format!(
                    "no state reached the monitor for {:.1} ms after tick {}, but the plant published on time: the monitor was late",
                    l.lasted_ms, l.after_tick
                )),
                _ => {}
            }
            self.jitter.record(s.lateness_ns);
            if s.actuation_received_ns != 0 {
                self.to_plant.record(s.actuation_received_ns.saturating_sub(s.actuation_answers_ns));
            }
            self.missed = s.missed_deadlines;
        }
        self.join.push_state(s);
        fx.records.push(Record::State(*s, Delivery { received_ns: drain_ns, writer: 1 }));
    }

    /// A drain that started at `drain_ns` took no state; `stopped` asks whether the
    /// plant's process is stopped. Returns the line to say, once per silence.
    pub fn on_silence(&mut self, drain_ns: u64, stall_s: f64, stopped: impl FnOnce() -> bool) -> Option<String> {
        if self.clock != Clock::Realtime {
            return None;
        }
        match self.silences.on_silence(drain_ns, stopped) {
            Some(Notice::Silent { after_tick, for_ns, stopped }) => Some(format!(
                "no state from the plant for {:.1} ms after tick {after_tick}{} (safety.stall_s = {stall_s} s)",
                for_ns as f64 / 1e6,
                if stopped { ": its process is stopped" } else { "" },
            )),
            _ => None,
        }
    }

    /// A command from the `writer`-th writer the reader took (1, then 2 after a restart…)
    /// before (a restarted controller).
    pub fn on_command(&mut self, c: &ControllerCommand, writer: u64, fx: &mut Effects) {
        fx.heard.push(NODE_CONTROLLER);
        // The resume is the first command of a new writer: the lost controller's last
        // commands may still be queued when the loss is seen.
        // It may also come before the plant's notice of the loss, which is attached when
        // it arrives (`on_fault`).
        if !c.is_end() && writer > self.command_writers {
            self.command_writers = writer;
            let notice = self.awaiting.take().flatten();
            let last = self.last_command_tick.unwrap_or(0);
            let gap_ticks = c.tick.saturating_sub(last + 1);
            fx.lines.push(format!(
                "a restarted controller resumed at tick {} ({gap_ticks} ticks without a command)",
                c.tick
            ));
            self.restarts.push(RestartSummary {
                last_command_tick: last,
                resumed_at_tick: c.tick,
                commands_missed_at_resume: c.seq,
                gap_ticks,
                gap_s: gap_ticks as f64 * self.h_s,
                plant_notice: notice,
            });
            fx.rewatch_controller = true;
        }
        if c.is_end() {
            self.law_final = Some(c.slots);
            fx.ended.push(NODE_CONTROLLER);
            return;
        }
        self.last_command_tick = Some(c.tick);
        if c.flags & FLAG_REJECTED != 0 {
            // ψ = 0 by contract, not a value of the law: counted, kept out of the figures.
            self.odd.commands_rejected += 1;
        } else {
            self.stats.record_tick(c.t_s, c.z1_rad, &c.slots);
            self.stats.record_psi(c.psi_nm);
            self.history.tick(c.tick, c.t_s, c.z1_rad, c.yd_rad);
        }
        self.last_t_s = c.t_s;
        self.last_z1 = c.z1_rad;
        self.join.push_command(c);
        fx.records.push(Record::Command(*c, self.delivery(writer)));
    }

    /// The controller's answer to a live post, from its `writer`-th stream: recorded,
    /// counted, and an accepted trajectory followed by the moves' figures. Accepted ones
    /// are said on stderr, a refusal the first time its rule is broken.
    pub fn on_notice(&mut self, n: &protocol::live::ReferenceNotice, writer: u64, fx: &mut Effects) {
        let first_of_its_kind = n.verdict == 0 || !self.refusals_seen.contains(&n.verdict);
        if first_of_its_kind {
            self.refusals_seen.push(n.verdict);
            fx.lines.push(format!("live post of writer {:#x}: {}", n.post.writer, protocol::live::describe(n)));
        }
        self.stats.follow(n);
        fx.records.push(Record::Notice(Box::new(*n), self.delivery(writer)));
    }

    pub fn on_actuation(&mut self, a: &GateActuation, fx: &mut Effects) {
        fx.heard.push(NODE_GATE);
        if a.is_end() {
            fx.ended.push(NODE_GATE);
            self.join.end_actuations();
            return;
        }
        if a.flags & FLAG_SAFE_ACTION != 0 {
            self.odd.safe_actions += 1;
        } else {
            self.stats.record_event(a.tick, a.u_nm);
            self.history.event(a.t_s);
        }
        if self.clock == Clock::Realtime {
            self.to_gate.record(a.publish_ns.saturating_sub(a.state_publish_ns));
        }
        self.join.push_event(a.tick, a.u_nm);
        fx.records.push(Record::Actuation(*a, self.delivery(1)));
    }

    /// One drain is over: the trace rows that are complete go to the records.
    pub fn end_of_batch(&mut self, fx: &mut Effects) {
        self.join.drain_ready(|row| fx.records.push(Record::Row(*row)));
        fx.records.push(Record::Batch);
    }

    /// The live line's figures: t, ticks, events, saving, z1 in degrees, missed deadlines.
    pub fn live(&self) -> (f64, u64, u64, f64, f64, u64) {
        let ticks = self.stats.ticks();
        let events = self.stats.events();
        let saving = if ticks > 0 { 100.0 * (1.0 - events as f64 / ticks as f64) } else { 0.0 };
        (self.last_t_s, ticks, events, saving, self.last_z1.to_degrees(), self.missed)
    }

    /// The run is over at `now_ns`: the rows still waiting go out, and the summary.
    pub fn finish(mut self, now_ns: u64, fx: &mut Effects) -> (Summary, Option<FaultKind>) {
        // What is still waiting had no event (or state) that reached us.
        self.join.end_actuations();
        self.join.end_states();
        self.join.drain_ready(|row| fx.records.push(Record::Row(*row)));
        let mut summary = self.snapshot();
        (summary.plant_stalls, summary.monitor_late) = self.silences.finish(now_ns);
        (summary, self.fault_kind)
    }

    /// The summary so far: the figures of [`MonitorState::finish`] but the silences,
    /// which are settled at the end.
    pub fn snapshot(&self) -> Summary {
        let mut summary = self.stats.summary(self.law_final, self.final_state);
        if self.clock == Clock::Realtime {
            summary.realtime = Some(RealtimeFigures {
                latency_state_to_actuation_us: self.to_gate.percentiles(),
                latency_state_to_plant_us: self.to_plant.percentiles(),
                tick_jitter_us: self.jitter.percentiles(),
                missed_deadlines: self.missed,
            });
        }
        summary.fault = self.fault.clone();
        summary.restarts = self.restarts.clone();
        summary
    }

    /// The recent course of |z1| and of the inter-event time.
    pub fn history(&self) -> &History {
        &self.history
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state_value(clock: Clock) -> MonitorState {
        MonitorState::new(&Scenario::paper(), clock, 20_000_000)
    }

    #[test]
    fn samples_make_the_figures_and_the_end_markers_end_the_peers() {
        let mut m = state_value(Clock::Stepped);
        let mut fx = Effects::default();
        for k in 0..3u64 {
            m.on_state(&PlantState { tick: k, t_s: k as f64 * 1e-3, ..Default::default() }, 0, &mut fx);
            m.on_command(
                &ControllerCommand { tick: k, t_s: k as f64 * 1e-3, slots: [0.0, 0.0, 0.5], ..Default::default() },
                1,
                &mut fx,
            );
        }
        m.on_actuation(&GateActuation { tick: 1, u_nm: 2.0, ..Default::default() }, &mut fx);
        assert_eq!(m.live().1, 3);
        assert_eq!(m.live().2, 1);
        let mut end = PlantState { actuations_received: 1, ..Default::default() };
        protocol::messages::Sample::mark_end(&mut end);
        m.on_state(&end, 0, &mut fx);
        assert_eq!(fx.ended, vec![NODE_PLANT]);
        assert_eq!(fx.heard.iter().filter(|p| **p == NODE_CONTROLLER).count(), 3);
        assert_eq!(
            fx.records.iter().filter(|r| matches!(r, Record::State(..))).count(),
            3,
            "end markers are not records"
        );
        let (s, kind) = m.finish(0, &mut fx);
        assert_eq!((s.ticks, s.events, kind), (3, 1, None));
        assert_eq!(s.final_state.map(|f| f.x1_rad), Some(0.0));
    }

    #[test]
    fn a_rejected_command_is_counted_not_a_figure_and_a_fault_is_kept() {
        let mut m = state_value(Clock::Stepped);
        let mut fx = Effects::default();
        m.on_command(&ControllerCommand { flags: FLAG_REJECTED, ..Default::default() }, 1, &mut fx);
        assert_eq!((m.odd.commands_rejected, m.live().1), (1, 0));
        m.on_fault(&PlantFault { tick: 7, kind: FaultKind::PeerStalled as u32, ..Default::default() }, &mut fx);
        let (s, kind) = m.finish(0, &mut fx);
        assert_eq!(kind, Some(FaultKind::PeerStalled));
        assert_eq!(s.fault.map(|f| f.tick), Some(7));
    }

    #[test]
    fn a_restarted_controller_is_a_restart_with_its_gap() {
        let mut m = state_value(Clock::Realtime);
        let mut fx = Effects::default();
        for k in 0..10u64 {
            m.on_command(&ControllerCommand { tick: k, ..Default::default() }, 1, &mut fx);
        }
        m.on_fault(&PlantFault { tick: 10, flags: FLAG_AWAITING_RESTART, ..Default::default() }, &mut fx);
        assert!(fx.await_new_controller && m.awaiting_restart());
        // The lost controller's last queued command is no resume; the new writer's is.
        m.on_command(&ControllerCommand { tick: 10, ..Default::default() }, 1, &mut fx);
        assert!(m.awaiting_restart());
        m.on_command(&ControllerCommand { tick: 60, ..Default::default() }, 2, &mut fx);
        assert!(!m.awaiting_restart() && fx.rewatch_controller);
        m.on_command(&ControllerCommand { tick: 61, ..Default::default() }, 2, &mut fx);
        let (s, _) = m.finish(0, &mut fx);
        assert_eq!(s.restarts.len(), 1);
        assert_eq!(
            (s.restarts[0].last_command_tick, s.restarts[0].resumed_at_tick, s.restarts[0].gap_ticks),
            (10, 60, 49)
        );
        assert!(s.restarts[0].plant_notice.is_some());
    }

    /// The restarted controller's first command may reach the monitor before the plant's
    /// notice of the loss: it is the restart all the same, and the notice joins it.
    #[test]
    fn a_restart_seen_before_the_plants_notice_gets_the_notice() {
        let mut m = state_value(Clock::Realtime);
        let mut fx = Effects::default();
        for k in 0..10u64 {
            m.on_command(&ControllerCommand { tick: k, ..Default::default() }, 1, &mut fx);
        }
        m.on_command(&ControllerCommand { tick: 40, ..Default::default() }, 2, &mut fx);
        m.on_fault(&PlantFault { tick: 30, flags: FLAG_AWAITING_RESTART, ..Default::default() }, &mut fx);
        assert!(!m.awaiting_restart() && !fx.await_new_controller, "the restart already came");
        let (s, kind) = m.finish(0, &mut fx);
        assert_eq!(kind, None);
        assert_eq!(s.restarts.len(), 1);
        assert_eq!((s.restarts[0].resumed_at_tick, s.restarts[0].gap_ticks), (40, 30));
        assert_eq!(s.restarts[0].plant_notice.as_ref().map(|n| n.tick), Some(30));
    }
}
