//! Verify: the recorded states fed to the controller's law and the recorded commands fed
//! to the gate's step, in the order they were delivered, with the recorded rejects and
//! restarts; every output field compared with what was recorded, by its bits.
//!
//! The commands drive the replay: each names the state it answers (its tick and that
//! state's publication stamp), so a state the controller never got (a realtime reader
//! that overflowed) is not fed to it either.

use std::collections::HashMap;

use controller::process::command_for;
use controller::Law;
use protocol::law::LawKind;
use protocol::live::{LiveInput, ReferenceNotice};
use protocol::messages::{ControllerCommand, GateActuation, PlantState, FLAG_LAST_TICK, FLAG_RESUME};
use protocol::services::{CONTROLLER_COMMAND, GATE_ACTUATION, REFERENCE_NOTICE};
use protocol::Scenario;
use trigger::policy::GateStep;

use crate::records::{Delivered, Recorded};

/// A field's recorded and replayed values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    F64(f64),
    U64(u64),
    /// No sample where the other side has one (an event replayed but not recorded).
    None,
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::F64(x) => write!(f, "{x:e} (bits {:#018x})", x.to_bits()),
            Value::U64(n) => write!(f, "{n}"),
            Value::None => write!(f, "none"),
        }
    }
}

/// The first place where the replay and the records differ.
#[derive(Debug, Clone, PartialEq)]
pub struct Divergence {
    pub tick: u64,
    pub service: &'static str,
    pub field: &'static str,
    pub recorded: Value,
    pub replayed: Value,
}

impl Divergence {
    /// How many representable doubles apart the two values are (floats only).
    pub fn ulp(&self) -> Option<u64> {
        match (self.recorded, self.replayed) {
            (Value::F64(a), Value::F64(b)) => Some(ulp_distance(a, b)),
            _ => None,
        }
    }
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "tick {}, {} field {}: recorded {}, replayed {}",
            self.tick, self.service, self.field, self.recorded, self.replayed
        )?;
        if let Some(u) = self.ulp() {
            write!(f, " ({u} ULP apart)")?;
        }
        Ok(())
    }
}

/// The distance in units in the last place: the count of doubles between `a` and `b`
/// (0 for the same bits; +0 and −0 are 1 apart; a NaN is as far as its bits say).
pub fn ulp_distance(a: f64, b: f64) -> u64 {
    // Doubles ordered as integers: negative ones mirrored below zero, −0 just below +0.
    let key = |x: f64| {
        let i = x.to_bits() as i64;
        if i < 0 {
            i64::MIN - i - 1
        } else {
            i
        }
    };
    (i128::from(key(a)) - i128::from(key(b))).unsigned_abs().min(u128::from(u64::MAX)) as u64
}

/// What a verification found.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Every replayed output equals its record, bit for bit.
    Identical(Counts),
    Diverged(Divergence, Counts),
    /// The records lack what the replay needs from here on (the monitor's reader lost
    /// samples): everything before was identical.
    Incomplete(String, Counts),
}

/// How much was verified.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    pub commands: u64,
    pub actuations: u64,
    pub rejects: u64,
    pub restarts: u64,
    /// Live trajectory posts answered again as the controller did.
    pub posts: u64,
}

/// The fields of a command the law makes (not the writer's stamps `seq`, `publish_ns`),
/// in the order the paper's law computes them: the first that differs is the first wrong
/// step. The slots are named by `law`'s table.
pub(crate) fn command_fields(c: &ControllerCommand, law: LawKind) -> [(&'static str, Value); 12] {
    let [a, b, theta] = law.slots().map(|s| s.name);
    [
        ("tick", Value::U64(c.tick)),
        ("t_s", Value::F64(c.t_s)),
        ("state_publish_ns", Value::U64(c.state_publish_ns)),
        ("flags", Value::U64(c.flags.into())),
        ("reject_reason", Value::U64(c.reject_reason.into())),
        (theta, Value::F64(c.slots[2])),
        ("yd_rad", Value::F64(c.yd_rad)),
        ("yd_dot_rad_s", Value::F64(c.yd_dot_rad_s)),
        ("z1_rad", Value::F64(c.z1_rad)),
        (b, Value::F64(c.slots[1])),
        (a, Value::F64(c.slots[0])),
        ("psi_nm", Value::F64(c.psi_nm)),
    ]
}

/// The fields of a notice the rules decide.
fn notice_fields(n: &ReferenceNotice) -> [(&'static str, Value); 6] {
    [
        ("tick", Value::U64(n.tick)),
        ("t_s", Value::F64(n.t_s)),
        ("verdict", Value::U64(n.verdict.into())),
        ("start_s", Value::F64(n.start_s)),
        ("end_s", Value::F64(n.end_s)),
        ("unread", Value::U64(n.unread)),
    ]
}

pub(crate) fn actuation_fields(a: &GateActuation) -> [(&'static str, Value); 6] {
    [
        ("tick", Value::U64(a.tick)),
        ("t_s", Value::F64(a.t_s)),
        ("u_nm", Value::F64(a.u_nm)),
        ("event_index", Value::U64(a.event_index)),
        ("state_publish_ns", Value::U64(a.state_publish_ns)),
        ("flags", Value::U64(a.flags.into())),
    ]
}

/// The first field that differs, by bits.
pub(crate) fn first_difference<const N: usize>(
    recorded: [(&'static str, Value); N],
    replayed: [(&'static str, Value); N],
) -> Option<(&'static str, Value, Value)> {
    let same = |a: Value, b: Value| match (a, b) {
        (Value::F64(x), Value::F64(y)) => x.to_bits() == y.to_bits(),
        _ => a == b,
    };
    recorded.into_iter().zip(replayed).find(|((_, a), (_, b))| !same(*a, *b)).map(|((k, a), (_, b))| (k, a, b))
}

/// Samples of one writer whose `seq` skips: the monitor's reader lost some.
pub(crate) fn gap<T>(v: &[Delivered<T>], seq: impl Fn(&T) -> u64) -> Option<(usize, u64, u64)> {
    v.windows(2).enumerate().find_map(|(i, w)| {
        let (a, b) = (seq(&w[0].sample), seq(&w[1].sample));
        (w[0].d.writer == w[1].d.writer && b != a + 1).then_some((i + 1, a, b))
    })
}

/// The gate's answer to command `c` against the actuation recorded at its tick (with
/// its index): whether there was one and it was identical, or the field that was not.
/// `resume`: the next event of the rule is the first after a restart.
fn compare_actuation(
    c: &ControllerCommand,
    sent: Option<trigger::policy::Send>,
    recorded: Option<(usize, &Delivered<GateActuation>)>,
    resume: &mut bool,
) -> Result<bool, (&'static str, Value, Value)> {
    match (sent, recorded) {
        (None, None) => Ok(false),
        (Some(s), None) => Err(("event", Value::None, Value::F64(s.u_nm))),
        (None, Some((_, a))) => Err(("event", Value::F64(a.sample.u_nm), Value::None)),
        (Some(s), Some((i, a))) => {
            // The resume goes with the rule's first event after a restart.
            let resumed = if *resume && s.flags == 0 { FLAG_RESUME } else { 0 };
            *resume &= resumed == 0;
            let replayed = GateActuation {
                tick: c.tick,
                t_s: c.t_s,
                u_nm: s.u_nm,
                event_index: i as u64,
                state_publish_ns: c.state_publish_ns,
                flags: (c.flags & FLAG_LAST_TICK) | s.flags | resumed,
                ..a.sample
            };
            match first_difference(actuation_fields(&a.sample), actuation_fields(&replayed)) {
                Some(d) => Err(d),
                None => Ok(true),
            }
        }
    }
}

/// A recorded post answered again by the rules, the law's reference following it as the
/// controller's did; where the answer differs, the first field that does.
fn answer_again(live: &mut LiveInput, law: &mut dyn Law, p: &ReferenceNotice) -> Result<(), Divergence> {
    let again = live.decide(law.reference_mut(), &p.post, p.tick, p.t_s);
    match first_difference(notice_fields(p), notice_fields(&again)) {
        None => Ok(()),
        Some((field, recorded, replayed)) => {
            Err(Divergence { tick: p.tick, service: REFERENCE_NOTICE, field, recorded, replayed })
        }
    }
}

/// The controller and the gate of `scenario` replayed over `rec`.
pub fn verify(scenario: &Scenario, rec: &Recorded) -> Verdict {
    let mut n = Counts::default();
    // Where the records are whole: up to the first command or actuation the monitor lost.
    let command_gap = gap(&rec.commands, |c| c.seq);
    let actuation_gap = gap(&rec.actuations, |a| a.seq);
    let commands = &rec.commands[..command_gap.map_or(rec.commands.len(), |g| g.0)];
    let states: HashMap<u64, &PlantState> = rec.states.iter().map(|s| (s.sample.tick, &s.sample)).collect();
    let safety = *scenario.safety();
    let (mut law, mut live) = (controller::for_scenario(scenario), LiveInput::new(scenario));
    let kind = scenario.controller().law;
    // The slots of the last command the gate decided: what a restarted controller resumes
    // from (the gate's checkpoint); None while the current one decided nothing.
    let mut last_decided: Option<[f64; protocol::law::LAW_SLOTS]> = None;
    let mut notices = rec.notices.iter().peekable();
    let mut gate = GateStep::new(scenario);
    let mut writer = commands.first().map_or(1, |c| c.d.writer);
    let mut resume = false;
    let mut actuations = rec.actuations.iter().enumerate().peekable();
    // The gate is verified up to the last actuation before one the monitor lost.
    let gate_until = actuation_gap.map(|(i, ..)| rec.actuations[i - 1].sample.tick);
    for rc in commands {
        if gate_until.is_some_and(|t| rc.sample.tick > t) {
            break;
        }
        let c = &rc.sample;
        if rc.d.writer != writer {
            // A restarted controller: a new law from the gate's checkpoint (the slots of
            // the last command it decided; the law's initial state if none); the gate's
            // next decision is an event, flagged as the resume.
            writer = rc.d.writer;
            law = restarted(scenario, last_decided.take());
            live = LiveInput::new(scenario);
            gate.gate.restart();
            resume = true;
            n.restarts += 1;
        }
        let Some(state) = states.get(&c.tick) else {
            return Verdict::Incomplete(
                format!("the records lack the state of tick {} that a recorded command answers", c.tick),
                n,
            );
        };
        // The posts the controller took up to this tick, answered again before its law.
        while let Some(p) = notices.next_if(|p| p.sample.tick <= c.tick) {
            if let Err(d) = answer_again(&mut live, law.as_mut(), &p.sample) {
                return Verdict::Diverged(d, n);
            }
            n.posts += 1;
        }
        let replayed = command_for(law.as_mut(), state, &safety);
        if let Some((field, recorded, replayed)) =
            first_difference(command_fields(c, kind), command_fields(&replayed, kind))
        {
            return Verdict::Diverged(
                Divergence { tick: c.tick, service: CONTROLLER_COMMAND, field, recorded, replayed },
                n,
            );
        }
        n.commands += 1;
        n.rejects += u64::from(c.reject_reason != 0);
        let sent = gate.on_command(c);
        if gate.rejects.in_a_row() == 0 {
            last_decided = Some(c.slots);
        }
        let recorded = actuations.next_if(|(_, a)| a.sample.tick == c.tick);
        match compare_actuation(c, sent, recorded, &mut resume) {
            Ok(true) => n.actuations += 1,
            Ok(false) => {}
            Err((field, recorded, replayed)) => {
                let d = Divergence { tick: c.tick, service: GATE_ACTUATION, field, recorded, replayed };
                return Verdict::Diverged(d, n);
            }
        }
    }
    after_the_gaps(command_gap, actuation_gap, n)
}

/// A restarted controller's law: from the gate's checkpoint, the slots of the last command
/// the gate decided (the law's initial state if it decided none).
fn restarted(scenario: &Scenario, last_decided: Option<[f64; protocol::law::LAW_SLOTS]>) -> Box<dyn Law> {
    let mut law = controller::for_scenario(scenario);
    if let Some(slots) = last_decided {
        law.restore(&slots);
    }
    law
}

/// The verdict of a replay that agreed up to the first sample the monitor lost, if any.
fn after_the_gaps(command_gap: Option<(usize, u64, u64)>, actuation_gap: Option<(usize, u64, u64)>, n: Counts) -> Verdict {
    let lost = |what: &str, (i, a, b): (usize, u64, u64)| {
        format!("the monitor lost {what} after #{i} (seq {a} then {b}): the rest is not verified")
    };
    match (command_gap, actuation_gap) {
        (Some(g), _) => Verdict::Incomplete(lost("commands", g), n),
        (None, Some(g)) => Verdict::Incomplete(lost("actuations", g), n),
        (None, None) => Verdict::Identical(n),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ulp_counts_the_doubles_between() {
        assert_eq!(ulp_distance(1.0, 1.0), 0);
        assert_eq!(ulp_distance(1.0, f64::from_bits(1.0f64.to_bits() + 3)), 3);
        assert_eq!(ulp_distance(0.0, -0.0), 1);
        assert_eq!(ulp_distance(-f64::MIN_POSITIVE, f64::MIN_POSITIVE), 2 * f64::MIN_POSITIVE.to_bits() + 1);
        assert_eq!(ulp_distance(-1.0, f64::from_bits((-1.0f64).to_bits() + 1)), 1);
    }

    #[test]
    fn the_first_differing_field_is_named_by_its_bits() {
        let a = ControllerCommand { psi_nm: 1.0, z1_rad: 0.5, ..Default::default() };
        assert_eq!(first_difference(command_fields(&a, LawKind::Paper), command_fields(&a, LawKind::Paper)), None);
        let b = ControllerCommand { z1_rad: f64::from_bits(0.5f64.to_bits() + 1), ..a };
        let (field, r, p) = first_difference(command_fields(&a, LawKind::Paper), command_fields(&b, LawKind::Paper)).unwrap();
        assert_eq!((field, r, p), ("z1_rad", Value::F64(0.5), Value::F64(b.z1_rad)));
        // NaN equals NaN when the bits do.
        let nan = ControllerCommand { psi_nm: f64::NAN, ..a };
        assert_eq!(first_difference(command_fields(&nan, LawKind::Paper), command_fields(&nan, LawKind::Paper)), None);
    }
}
