//! Replay through the processes: the real `controller`, `gate` and `monitor` binaries, fed
//! by a plant that publishes the recorded states ([`Replaying`], the `replay-plant`
//! binary) in the stepped clock, where nothing is lost; the new run's commands and
//! actuations compared with the recorded ones by every field the laws compute.
//!
//! The stepped clock delivers every state, so the replay runs over the span where the
//! records are whole: from tick 0 up to the first state or command the monitor lost, the
//! first controller restart (one controller process runs here), or the first state a
//! plant host refuses (out of the safety limits or not finite: the host's fault).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plant::driver::{Driver, DriverError, JointState, StopReason};
use protocol::messages::{ControllerCommand, GateActuation, PlantState, FLAG_END, FLAG_LAST_TICK};
use protocol::services::{CONTROLLER_COMMAND, GATE_ACTUATION};
use protocol::Scenario;

use crate::records::Recorded;
use crate::verify::{actuation_fields, command_fields, first_difference, gap, Counts, Divergence, Value, Verdict};

/// A plant that plays the recorded joint states back, one per tick: the driver of
/// `replay-plant`. Torques are taken and dropped (the records already hold what followed).
#[derive(Debug, Clone)]
pub struct Replaying {
    states: Vec<JointState>,
    h_s: f64,
}

impl Replaying {
    /// The states of ticks 0, 1, … of `rec`, over `ticks` ticks.
    pub fn new(rec: &Recorded, ticks: u64, h_s: f64) -> Result<Self, DriverError> {
        let by_tick: BTreeMap<u64, JointState> = rec
            .states
            .iter()
            .filter(|s| s.sample.flags & FLAG_END == 0)
            .map(|s| (s.sample.tick, JointState { q_rad: s.sample.q_rad, q_dot_rad_s: s.sample.q_dot_rad_s }))
            .collect();
        let states = (0..ticks)
            .map(|k| {
                by_tick
                    .get(&k)
                    .copied()
                    .ok_or_else(|| DriverError::stop(format!("the records lack the state of tick {k}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        if states.is_empty() {
            return Err(DriverError::stop("the records hold no state to replay"));
        }
        Ok(Self { states, h_s })
    }
}

impl Driver for Replaying {
    fn name(&self) -> String {
        "recorded states".into()
    }
    fn read(&mut self, t_s: f64) -> Result<JointState, DriverError> {
        // The end-of-run sample after the last tick repeats the last state.
        let k = (t_s / self.h_s).round() as usize;
        Ok(self.states.get(k).or(self.states.last()).copied().unwrap_or(JointState { q_rad: 0.0, q_dot_rad_s: 0.0 }))
    }
    fn write(&mut self, _torque_nm: f64) -> Result<(), DriverError> {
        Ok(())
    }
    fn safe_stop(&mut self, _reason: &StopReason) {}
}

/// The ticks a process replay can run: `ticks` from 0, and if fewer than the run had,
/// why it stops there.
#[derive(Debug, Clone, PartialEq)]
pub struct Span {
    pub ticks: u64,
    pub why: Option<String>,
}

/// Where the records of `rec` stop being whole for a replay through the processes.
pub fn span(scenario: &Scenario, rec: &Recorded) -> Span {
    let mut ends: Vec<(u64, String)> = Vec::new();
    let states: Vec<_> = rec.states.iter().map(|s| &s.sample).filter(|s| s.flags & FLAG_END == 0).collect();
    let whole = states.iter().enumerate().take_while(|(i, s)| s.tick == *i as u64).count();
    if whole < states.len() {
        ends.push((whole as u64, format!("the monitor did not record the state of tick {whole}")));
    }
    let safety = scenario.safety();
    let within = |s: &&PlantState| {
        s.q_rad.is_finite()
            && s.q_rad.abs() <= safety.q_limit_rad
            && s.q_dot_rad_s.is_finite()
            && s.q_dot_rad_s.abs() <= safety.q_dot_limit_rad_s
    };
    if let Some(s) = states.iter().find(|s| !within(s)) {
        ends.push((
            s.tick,
            format!(
                "the state of tick {} is out of the safety limits or not finite, which a plant host refuses",
                s.tick
            ),
        ));
    }
    if let Some((i, ..)) = gap(&rec.commands, |c| c.seq) {
        let k = rec.commands[i - 1].sample.tick + 1;
        ends.push((k, format!("the monitor lost the command of tick {k}")));
    }
    if let Some(c) = rec.commands.windows(2).find(|w| w[0].d.writer != w[1].d.writer).map(|w| &w[1]) {
        ends.push((
            c.sample.tick,
            format!("the controller restarted at tick {} (one controller runs here)", c.sample.tick),
        ));
    }
    if let Some((i, ..)) = gap(&rec.actuations, |a| a.seq) {
        let k = rec.actuations[i - 1].sample.tick + 1;
        ends.push((k, format!("the monitor lost actuations after tick {}", k - 1)));
    }
    let all = (states.len() as u64).min(scenario.ticks());
    match ends.into_iter().filter(|(k, _)| *k < all).min_by_key(|(k, _)| *k) {
        Some((ticks, why)) => Span { ticks, why: Some(why) },
        None => Span { ticks: all, why: None },
    }
}

/// The law's fields only: the publication stamps (`state_publish_ns`) are the new run's
/// own, and a shortened run's last tick is not the recorded run's.
fn command_law(c: &ControllerCommand, last_tick: bool) -> ControllerCommand {
    ControllerCommand { state_publish_ns: 0, flags: c.flags & !(FLAG_LAST_TICK * u32::from(!last_tick)), ..*c }
}

fn actuation_law(a: &GateActuation, last_tick: bool) -> GateActuation {
    GateActuation { state_publish_ns: 0, flags: a.flags & !(FLAG_LAST_TICK * u32::from(!last_tick)), ..*a }
}

/// The replayed run's commands and actuations (`got`) against the recorded ones over the
/// first `ticks` ticks; `whole`: the replay ran the whole run (its last tick is the run's).
pub fn compare(rec: &Recorded, got: &Recorded, ticks: u64, whole: bool, law: protocol::law::LawKind) -> Verdict {
    let mut n = Counts::default();
    let recorded: Vec<_> = rec.commands.iter().map(|c| c.sample).filter(|c| c.tick < ticks).collect();
    let replayed: BTreeMap<u64, ControllerCommand> = got.commands.iter().map(|c| (c.sample.tick, c.sample)).collect();
    let mut recorded_events = rec.actuations.iter().map(|a| a.sample).filter(|a| a.tick < ticks).peekable();
    let mut replayed_events = got.actuations.iter().map(|a| a.sample).filter(|a| a.tick < ticks).peekable();
    for c in &recorded {
        let Some(r) = replayed.get(&c.tick) else {
            let d = Divergence {
                tick: c.tick,
                service: CONTROLLER_COMMAND,
                field: "command",
                recorded: Value::U64(c.tick),
                replayed: Value::None,
            };
            return Verdict::Diverged(d, n);
        };
        if let Some((field, a, b)) =
            first_difference(command_fields(&command_law(c, whole), law), command_fields(&command_law(r, whole), law))
        {
            return Verdict::Diverged(
                Divergence { tick: c.tick, service: CONTROLLER_COMMAND, field, recorded: a, replayed: b },
                n,
            );
        }
        n.commands += 1;
        n.rejects += u64::from(c.reject_reason != 0);
        let (a, b) = (recorded_events.next_if(|a| a.tick == c.tick), replayed_events.next_if(|a| a.tick == c.tick));
        let difference = match (a, b) {
            (None, None) => None,
            (Some(a), None) => Some(("event", Value::F64(a.u_nm), Value::None)),
            (None, Some(b)) => Some(("event", Value::None, Value::F64(b.u_nm))),
            (Some(a), Some(b)) => first_difference(
                actuation_fields(&actuation_law(&a, whole)),
                actuation_fields(&actuation_law(&b, whole)),
            ),
        };
        if let Some((field, a, b)) = difference {
            return Verdict::Diverged(
                Divergence { tick: c.tick, service: GATE_ACTUATION, field, recorded: a, replayed: b },
                n,
            );
        }
        n.actuations += u64::from(a.is_some());
    }
    if (recorded.len() as u64) < ticks {
        return Verdict::Incomplete(
            format!("the records hold {} commands of the {ticks} ticks replayed", recorded.len()),
            n,
        );
    }
    Verdict::Identical(n)
}

/// The `replay-plant` command line for the launcher's `--plant-cmd`: the binary beside
/// `bin`, playing back `records` over the scenario file it is given.
pub fn plant_cmd(bin: &Path, records: &Path) -> String {
    format!("{} --records {}", bin.join("replay-plant").display(), records.display())
}

/// Where a process replay writes its records by default.
pub fn default_out(dir: &Path) -> PathBuf {
    dir.join("replay-processes")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::recorded;

    #[test]
    fn the_span_ends_where_the_records_stop_being_whole() {
        let (s, _dir, rec) = recorded(1.0);
        assert_eq!(span(&s, &rec), Span { ticks: 1000, why: None });
        let mut lost = rec.clone();
        lost.states.remove(400);
        assert_eq!(span(&s, &lost).ticks, 400);
        let mut nan = rec.clone();
        nan.states[250].sample.q_dot_rad_s = f64::NAN;
        let sp = span(&s, &nan);
        assert!(sp.ticks == 250 && sp.why.as_ref().is_some_and(|w| w.contains("not finite")), "{sp:?}");
        let mut restarted = rec;
        for c in &mut restarted.commands[600..] {
            c.d.writer = 2;
        }
        assert_eq!(span(&s, &restarted).ticks, 600);
    }

    #[test]
    fn a_replayed_run_is_compared_by_the_laws_fields_only() {
        let (_s, _dir, rec) = recorded(1.0);
        let mut got = rec.clone();
        // New stamps, and a shortened run's last tick: not differences.
        for c in &mut got.commands {
            c.sample.state_publish_ns += 12345;
            c.sample.publish_ns += 777;
        }
        got.commands[499].sample.flags |= FLAG_LAST_TICK;
        match compare(&rec, &got, 500, false, protocol::law::LawKind::Paper) {
            Verdict::Identical(n) => assert_eq!(n.commands, 500),
            other => panic!("{other:?}"),
        }
        // One ULP of one θ̂ is.
        let c = &mut got.commands[321].sample;
        c.slots[2] = f64::from_bits(c.slots[2].to_bits() + 1);
        match compare(&rec, &got, 500, false, protocol::law::LawKind::Paper) {
            Verdict::Diverged(d, n) => assert_eq!((d.tick, d.field, n.commands), (321, "theta_hat", 321)),
            other => panic!("{other:?}"),
        }
        // An event missing.
        let mut missing = rec.clone();
        let gone = missing.actuations.remove(3).sample.tick;
        match compare(&rec, &missing, 1000, true, protocol::law::LawKind::Paper) {
            Verdict::Diverged(d, _) => assert_eq!((d.tick, d.service, d.field), (gone, GATE_ACTUATION, "event")),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_replaying_plant_reads_the_recorded_states_tick_by_tick() {
        let (s, _dir, rec) = recorded(0.1);
        let mut p = Replaying::new(&rec, 100, s.h_s()).unwrap();
        for k in [0u64, 1, 57, 99] {
            let x = p.read(s.time_of_tick(k)).unwrap();
            let want = rec.states[k as usize].sample;
            assert_eq!(
                (x.q_rad.to_bits(), x.q_dot_rad_s.to_bits()),
                (want.q_rad.to_bits(), want.q_dot_rad_s.to_bits())
            );
        }
        assert_eq!(p.read(s.time_of_tick(100)).unwrap().q_rad, rec.states[99].sample.q_rad);
        assert!(Replaying::new(&rec, 101, s.h_s()).is_err());
    }
}
