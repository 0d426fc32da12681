//! The gate process's policies as pure values, beside the rule in the crate root: how it
//! screens commands (rejects and the safe action after `safety.max_rejects` in a row),
//! and what it keeps for a restarted controller (the checkpoint, the wait, the resume).
//! No ports and no clock of their own: the process feeds them and carries out their
//! answers, and the tests below drive their edges.

use std::time::{Duration, Instant};

use protocol::messages::{ControllerCheckpoint, ControllerCommand, FLAG_REJECTED, FLAG_SAFE_ACTION};

use crate::Gate;

/// What the gate does with one command before the rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Screen {
    /// A usable ψ: the rule decides.
    Decide,
    /// Rejected (by the controller, or a ψ that is not finite): the actuator keeps what it
    /// holds.
    Skip,
    /// The `max_rejects`-th rejected command in a row: send the safe torque.
    SafeAction,
}

/// Counts rejected commands and says when the safe torque is due.
#[derive(Debug, Clone, Default)]
pub struct Rejects {
    max_in_a_row: u32,
    in_a_row: u32,
    /// Rejected commands over the run.
    pub rejected: u64,
    /// Safe torques sent over the run.
    pub safe_actions: u64,
}

impl Rejects {
    pub fn new(max_in_a_row: u32) -> Self {
        Self { max_in_a_row, ..Default::default() }
    }

    /// A command that is not the end marker.
    pub fn screen(&mut self, c: &ControllerCommand) -> Screen {
        if c.flags & FLAG_REJECTED == 0 && c.psi_nm.is_finite() {
            self.in_a_row = 0;
            return Screen::Decide;
        }
        self.rejected += 1;
        self.in_a_row += 1;
        if self.in_a_row == self.max_in_a_row {
            self.safe_actions += 1;
            Screen::SafeAction
        } else {
            Screen::Skip
        }
    }

    /// How many in a row so far.
    pub fn in_a_row(&self) -> u32 {
        self.in_a_row
    }
}

/// The gate's answer to one command (not the end marker): the screen, then the rule.
/// One copy for the gate process and for a replay of its records.
#[derive(Debug)]
pub struct GateStep {
    pub gate: Gate,
    pub rejects: Rejects,
    safe_torque_nm: f64,
}

/// A torque the gate sends: the value and its flags ([`FLAG_SAFE_ACTION`] or 0; the
/// process adds the resume and last-tick flags).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Send {
    pub u_nm: f64,
    pub flags: u32,
}

impl GateStep {
    pub fn new(scenario: &protocol::Scenario) -> Self {
        let safety = scenario.safety();
        Self {
            gate: Gate::new(scenario),
            rejects: Rejects::new(safety.max_rejects),
            safe_torque_nm: safety.safe_torque_nm,
        }
    }

    /// What `c` makes the gate send, if anything: nothing for a skipped reject or a
    /// decision without an event, the safe torque after `max_rejects` in a row, else the
    /// rule's event.
    pub fn on_command(&mut self, c: &ControllerCommand) -> Option<Send> {
        match self.rejects.screen(c) {
            Screen::Skip => None,
            Screen::SafeAction => {
                self.gate.hold(self.safe_torque_nm);
                Some(Send { u_nm: self.safe_torque_nm, flags: FLAG_SAFE_ACTION })
            }
            Screen::Decide => {
                let d = self.gate.decide(c.psi_nm);
                d.event.then_some(Send { u_nm: d.u_nm, flags: 0 })
            }
        }
    }
}

/// What the gate does on a quiet wake (no command) while it may be waiting for a
/// restarted controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quiet {
    /// Not waiting.
    Idle,
    /// Waiting: hand the checkpoint to readers that connected since (a restarted
    /// controller connects late).
    HandOver,
    /// Waited past `restart_wait_s` (and a few wakes' grace): the controller is lost.
    GiveUp,
}

/// What the gate keeps for a restarted controller, and whether it is waiting for one
/// (only when `safety.restart_wait_s` > 0 on the realtime clock).
#[derive(Debug, Clone)]
pub struct Restarts {
    wait: Duration,
    /// The last command accepted from the current controller.
    last: Option<ControllerCheckpoint>,
    accepted: u64,
    /// Since when the controller is lost, while no new one has sent a command.
    waiting_since: Option<Instant>,
    /// The next event is the first after a restart.
    resume_pending: bool,
    /// Writers of the command service counted before the loss: a new one is the restart.
    writers_before_loss: u64,
}

impl Restarts {
    /// `wait`: `safety.restart_wait_s`.
    pub fn new(wait: Duration) -> Self {
        Self {
            wait,
            last: None,
            accepted: 0,
            waiting_since: None,
            resume_pending: false,
            writers_before_loss: 1,
        }
    }

    /// A command arrives while the command service has `writers` writers: `Some(lost
    /// for)` when it is the first of a restarted controller (a new writer while waiting;
    /// the lost one's queued commands are not), and the next event then carries the resume.
    pub fn on_command(&mut self, writers: u64, now: Instant) -> Option<Duration> {
        let since = self.waiting_since.filter(|_| writers > self.writers_before_loss)?;
        self.writers_before_loss = writers;
        self.waiting_since = None;
        self.resume_pending = true;
        Some(now.saturating_duration_since(since))
    }

    /// A command the rule decided: the checkpoint a restarted controller would resume from.
    pub fn on_decided(&mut self, c: &ControllerCommand) {
        self.accepted += 1;
        self.last = Some(ControllerCheckpoint {
            tick: c.tick,
            t_s: c.t_s,
            slots: c.slots,
            commands: self.accepted,
            ..Default::default()
        });
    }

    /// Whether this event is the first after a restart (asked once per event).
    pub fn take_resume(&mut self) -> bool {
        std::mem::take(&mut self.resume_pending)
    }

    /// The controller is lost: the checkpoint to publish (the last decided command's θ̂,
    /// θ̂(0) if there was none), and the wait begins.
    pub fn on_lost(&mut self, now: Instant) -> ControllerCheckpoint {
        // Lost before its first command: `commands` = 0 says so, and the restarted law
        // starts from its initial state.
        let cp = self.last.unwrap_or_default();
        let cp = ControllerCheckpoint { commands: self.accepted, ..cp };
        self.accepted = 0;
        self.waiting_since = Some(now);
        cp
    }

    /// A wake without a loss: hand over, give up or nothing. `grace`: how long past the
    /// wait the gate still hands over (its wakes are that far apart).
    pub fn on_quiet(&self, now: Instant, grace: Duration) -> Quiet {
        match self.waiting_since {
            None => Quiet::Idle,
            Some(since) if now.saturating_duration_since(since) <= self.wait + grace => Quiet::HandOver,
            Some(_) => Quiet::GiveUp,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(tick: u64, psi: f64, theta: f64) -> ControllerCommand {
        ControllerCommand { tick, t_s: tick as f64 * 1e-3, psi_nm: psi, slots: [0.0, 0.0, theta], ..Default::default() }
    }

    #[test]
    fn the_safe_action_comes_at_exactly_max_rejects_in_a_row_and_a_good_command_resets() {
        let mut r = Rejects::new(3);
        let bad = ControllerCommand { flags: FLAG_REJECTED, ..Default::default() };
        assert_eq!(r.screen(&bad), Screen::Skip);
        assert_eq!(r.screen(&cmd(1, f64::NAN, 1.0)), Screen::Skip, "a non-finite ψ is a reject too");
        assert_eq!(r.screen(&cmd(2, 1.0, 1.0)), Screen::Decide);
        assert_eq!((r.screen(&bad), r.screen(&bad), r.screen(&bad)), (Screen::Skip, Screen::Skip, Screen::SafeAction));
        assert_eq!(r.screen(&bad), Screen::Skip, "once per run of rejects");
        assert_eq!((r.rejected, r.safe_actions, r.in_a_row()), (6, 1, 4));
    }

    #[test]
    fn the_checkpoint_is_the_last_decided_command_or_theta0() {
        let t0 = Instant::now();
        let mut r = Restarts::new(Duration::from_secs(2));
        assert_eq!(r.clone().on_lost(t0).commands, 0, "lost before its first command");
        r.on_decided(&cmd(7, 0.3, 0.25));
        r.on_decided(&cmd(8, 0.3, 0.24));
        let cp = r.on_lost(t0);
        assert_eq!((cp.tick, cp.slots[2], cp.commands), (8, 0.24, 2));
    }

    #[test]
    fn only_a_new_writer_while_waiting_is_the_restart_and_its_first_event_resumes() {
        let t0 = Instant::now();
        let mut r = Restarts::new(Duration::from_secs(2));
        assert_eq!(r.on_command(2, t0), None, "not waiting: nothing to resume");
        r.on_lost(t0);
        assert_eq!(r.on_command(1, t0), None, "the lost controller's queued command");
        let later = t0 + Duration::from_millis(300);
        assert_eq!(r.on_command(2, later), Some(Duration::from_millis(300)));
        assert!(r.take_resume() && !r.take_resume(), "once");
        assert_eq!(r.on_command(2, later), None, "the same writer again");
    }

    #[test]
    fn the_wait_hands_over_until_its_bound_and_the_grace_then_gives_up() {
        let t0 = Instant::now();
        let grace = Duration::from_millis(100);
        let mut r = Restarts::new(Duration::from_secs(2));
        assert_eq!(r.on_quiet(t0, grace), Quiet::Idle);
        r.on_lost(t0);
        assert_eq!(r.on_quiet(t0 + Duration::from_millis(2100), grace), Quiet::HandOver, "at the bound exactly");
        assert_eq!(r.on_quiet(t0 + Duration::from_millis(2101), grace), Quiet::GiveUp);
        r.on_command(2, t0 + Duration::from_secs(1));
        assert_eq!(r.on_quiet(t0 + Duration::from_secs(5), grace), Quiet::Idle, "resumed");
    }
}
