//! Joins the three services back into per-tick trace rows: the plant state and the
//! controller command of a tick, and the gate's decision, which is known only when the
//! next event (or the gate's end marker) shows whether this tick had one.

use std::collections::VecDeque;

use protocol::messages::{ControllerCommand, PlantState};

use crate::records::TickRecord;

/// Buffers at most the ticks since the last event (plus what a lagging stream holds).
#[derive(Debug, Default)]
pub struct TraceJoin {
    states: VecDeque<PlantState>,
    commands: VecDeque<ControllerCommand>,
    states_ended: bool,
    rows: VecDeque<(u64, TickRecord)>,
    events: VecDeque<(u64, f64)>,
    held_u: Option<f64>,
    actuations_ended: bool,
}

impl TraceJoin {
    pub fn push_state(&mut self, s: &PlantState) {
        self.states.push_back(*s);
    }

    /// The plant's end marker: a command whose state has not arrived lost it.
    pub fn end_states(&mut self) {
        self.states_ended = true;
    }

    pub fn push_command(&mut self, c: &ControllerCommand) {
        self.commands.push_back(*c);
    }

    /// Pairs each command with its tick's state; NaN position if that state was lost
    /// (a later state arrived, or the plant ended, without it). The two streams arrive on
    /// different services, so a command may come before its own state.
    fn pair(&mut self) {
        while let Some(c) = self.commands.front().copied() {
            while self.states.front().is_some_and(|s| s.tick < c.tick) {
                self.states.pop_front();
            }
            let (x1, x2) = match self.states.front() {
                Some(s) if s.tick == c.tick => (s.q_rad, s.q_dot_rad_s),
                Some(_) => (f64::NAN, f64::NAN),
                None if self.states_ended => (f64::NAN, f64::NAN),
                None => break,
            };
            self.commands.pop_front();
            self.rows.push_back((c.tick, TickRecord::new((x1, x2), &c, f64::NAN, false)));
        }
    }

    /// An event of the gate at `tick` sending `u_nm`.
    pub fn push_event(&mut self, tick: u64, u_nm: f64) {
        self.events.push_back((tick, u_nm));
    }

    /// The gate's end marker: every row still waiting had no event.
    pub fn end_actuations(&mut self) {
        self.actuations_ended = true;
    }

    /// Hands every row whose gate decision is known to `out`, in tick order.
    pub fn drain_ready(&mut self, mut out: impl FnMut(&TickRecord)) {
        self.pair();
        while let Some(&(tick, row)) = self.rows.front() {
            match self.events.front().copied() {
                Some((event_tick, u)) if event_tick == tick => {
                    self.events.pop_front();
                    self.held_u = Some(u);
                    out(&TickRecord { u_nm: u, event: 1, ..row });
                }
                // An event for a tick whose command never arrived: take its u, go on.
                Some((event_tick, u)) if event_tick < tick => {
                    self.events.pop_front();
                    self.held_u = Some(u);
                    continue;
                }
                Some(_) => out(&TickRecord { u_nm: self.held_u.unwrap_or(f64::NAN), ..row }),
                None if self.actuations_ended => out(&TickRecord { u_nm: self.held_u.unwrap_or(f64::NAN), ..row }),
                None => break,
            }
            self.rows.pop_front();
        }
    }

    /// Ticks still waiting for their state or the gate.
    pub fn pending(&self) -> usize {
        self.rows.len() + self.commands.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(tick: u64) -> PlantState {
        PlantState { tick, q_rad: tick as f64, ..Default::default() }
    }
    fn command(tick: u64) -> ControllerCommand {
        ControllerCommand { tick, t_s: tick as f64 * 1e-3, psi_nm: 10.0 + tick as f64, ..Default::default() }
    }

    #[test]
    fn rows_wait_for_the_next_event_and_hold_u() {
        let mut j = TraceJoin::default();
        let mut out = Vec::new();
        for k in 0..5 {
            j.push_state(&state(k));
            j.push_command(&command(k));
        }
        // The event of tick 0 arrives late, after commands 0..4.
        j.push_event(0, 10.0);
        j.drain_ready(|r| out.push(*r));
        assert_eq!(out.len(), 1, "ticks 1..4 cannot be known yet");
        j.push_event(3, 13.0);
        j.drain_ready(|r| out.push(*r));
        assert_eq!(out.len(), 4);
        j.end_actuations();
        j.drain_ready(|r| out.push(*r));
        let us: Vec<_> = out.iter().map(|r| (r.event, r.u_nm)).collect();
        assert_eq!(us, vec![(1, 10.0), (0, 10.0), (0, 10.0), (1, 13.0), (0, 13.0)]);
        assert_eq!(out.iter().map(|r| r.x1_rad).collect::<Vec<_>>(), vec![0.0, 1.0, 2.0, 3.0, 4.0]);
        assert_eq!(j.pending(), 0);
    }

    #[test]
    fn a_command_may_arrive_before_its_state() {
        let mut j = TraceJoin::default();
        let mut out = Vec::new();
        j.push_state(&state(0));
        j.push_command(&command(0));
        j.push_command(&command(1));
        j.push_event(0, 1.0);
        j.push_event(2, 2.0);
        j.drain_ready(|r| out.push(*r));
        assert_eq!(out.len(), 1, "tick 1 waits for its state");
        j.push_state(&state(1));
        j.drain_ready(|r| out.push(*r));
        assert_eq!(out.len(), 2);
        assert_eq!(out[1].x1_rad, 1.0);
        assert_eq!(j.pending(), 0);
    }

    #[test]
    fn lost_samples_leave_gaps_not_misalignment() {
        let mut j = TraceJoin::default();
        let mut out = Vec::new();
        j.push_state(&state(0));
        j.push_state(&state(1));
        j.push_state(&state(3));
        j.push_command(&command(0));
        j.push_command(&command(2)); // state 2 was lost
        j.push_command(&command(3));
        j.push_event(1, 5.0); // command 1 was lost
        j.end_actuations();
        j.end_states();
        j.drain_ready(|r| out.push(*r));
        assert_eq!(out.len(), 3);
        assert!(out[0].u_nm.is_nan() && out[0].x1_rad == 0.0);
        assert!(out[1].x1_rad.is_nan() && out[1].u_nm == 5.0 && out[1].event == 0);
        assert_eq!(out[2].x1_rad, 3.0);
    }
}
