//! Resim: the simulated arm re-integrated over every interval its states recorded, and
//! each state it reached compared with the one it published, by its bits.
//!
//! A simulated plant records in each state what it integrated over the interval before
//! it ([`FLAG_INTERVAL`]): the torque held from the interval's start and every switch
//! within it (an actuation arriving mid-interval in the realtime clock, at an offset in
//! whole ns from the interval's sample). The plant's one rule, [`Arm::integrate`], run on
//! that record from the recorded state before, must give the recorded state after. Each
//! interval starts from a recorded state, so a state the monitor lost costs only the
//! intervals next to it.

use plant::arm::{Arm, ArmState, Interval};
use protocol::messages::{PlantState, FLAG_END, FLAG_INTERVAL, RECORDED_SWITCHES};
use protocol::services::PLANT_STATE;
use protocol::Scenario;

use crate::records::Recorded;
use crate::verify::{Divergence, Value};

/// How much was re-simulated.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Intervals re-integrated, each ending at its recorded state bit for bit.
    pub intervals: u64,
    /// Torque switches within them (actuations that arrived mid-interval).
    pub switches: u64,
    /// Intervals next to a state the monitor did not record: not re-integrated.
    pub unrecorded: u64,
    /// Intervals with more switches than a state holds: not re-integrated.
    pub crowded: u64,
}

/// What re-simulating the plant found.
#[derive(Debug, Clone, PartialEq)]
pub enum Resim {
    /// Every recorded state reproduced bit for bit.
    Identical(Counts),
    /// The first state that was not (the interval ending at it), and what came before.
    Diverged(Divergence, Counts),
    /// Every interval re-integrated was identical, but some could not be (why, in words).
    Incomplete(String, Counts),
    /// The states record no intervals: the plant was not a simulation (a hardware driver
    /// reads the world, which no replay can re-run).
    NotSimulated,
}

/// The first field of `got` that differs from `recorded` by its bits.
fn differs(recorded: &PlantState, got: ArmState) -> Option<(&'static str, f64, f64)> {
    [("q_rad", recorded.q_rad, got.q_rad), ("q_dot_rad_s", recorded.q_dot_rad_s, got.q_dot_rad_s)]
        .into_iter()
        .find(|(_, a, b)| a.to_bits() != b.to_bits())
}

fn diverged(tick: u64, (field, recorded, replayed): (&'static str, f64, f64), n: Counts) -> Resim {
    Resim::Diverged(
        Divergence {
            tick,
            service: PLANT_STATE,
            field,
            recorded: Value::F64(recorded),
            replayed: Value::F64(replayed),
        },
        n,
    )
}

/// The simulated arm of `scenario` re-integrated over the intervals `rec` holds.
pub fn resim(scenario: &Scenario, rec: &Recorded) -> Resim {
    let states: Vec<&PlantState> = rec.states.iter().map(|s| &s.sample).filter(|s| s.flags & FLAG_END == 0).collect();
    if !states.iter().any(|s| s.flags & FLAG_INTERVAL != 0) {
        return Resim::NotSimulated;
    }
    let mut n = Counts::default();
    let arm_at = |s: &PlantState| {
        let sim = scenario.simulation();
        Arm::with(
            *scenario.plant(),
            *scenario.disturbance(),
            sim.rk4_substeps,
            ArmState { q_rad: s.q_rad, q_dot_rad_s: s.q_dot_rad_s },
        )
    };
    if let Some(first) = states.first().filter(|s| s.tick == 0) {
        if let Some(d) = differs(first, Arm::new(scenario).state()) {
            return diverged(0, d, n);
        }
    }
    for w in states.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b.tick != a.tick + 1 || b.flags & FLAG_INTERVAL == 0 {
            n.unrecorded += b.tick.saturating_sub(a.tick).max(1);
            continue;
        }
        let Some(interval) = Interval::recorded_in(b, scenario.time_of_tick(a.tick), scenario.h_s()) else {
            n.crowded += 1;
            continue;
        };
        if let Some(d) = differs(b, arm_at(a).integrate(&interval)) {
            return diverged(b.tick, d, n);
        }
        n.intervals += 1;
        n.switches += interval.switches.len() as u64;
    }
    if n.unrecorded + n.crowded == 0 {
        return Resim::Identical(n);
    }
    let mut why = Vec::new();
    if n.unrecorded > 0 {
        why.push(format!("{} intervals lack a recorded state at one end (the monitor lost states)", n.unrecorded));
    }
    if n.crowded > 0 {
        why.push(format!(
            "{} intervals had more than {RECORDED_SWITCHES} torque switches, more than a state records",
            n.crowded
        ));
    }
    Resim::Incomplete(why.join("; "), n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::Delivered;
    use monitor::records::Delivery;
    use plant::driver::{Driver, SimulatedArm};

    /// A realtime simulated arm driven by hand, its states recorded as the host records
    /// them: a torque arrives mid-interval on some ticks, twice on one.
    fn recorded_run(scenario: &Scenario, ticks: u64) -> Recorded {
        let mut arm = SimulatedArm::new(scenario).switching_on_arrival();
        let mut rec = Recorded::default();
        let h = scenario.h_s();
        for k in 0..ticks {
            let t = scenario.time_of_tick(k);
            let x = arm.read(t).unwrap();
            let mut s = PlantState {
                seq: k,
                tick: k,
                t_s: t,
                q_rad: x.q_rad,
                q_dot_rad_s: x.q_dot_rad_s,
                ..Default::default()
            };
            if let Some(iv) = arm.interval() {
                iv.record_into(&mut s);
            }
            rec.states.push(Delivered { d: Delivery::default(), sample: s });
            arm.advance(t, h).unwrap();
            if k % 3 == 0 {
                arm.write(5.0 + k as f64).unwrap();
            }
            if k == 6 {
                arm.write(-2.0).unwrap();
            }
        }
        rec
    }

    #[test]
    fn a_realtime_arms_records_re_integrate_bit_for_bit() {
        let s = Scenario::paper();
        let rec = recorded_run(&s, 40);
        match resim(&s, &rec) {
            Resim::Identical(n) => {
                // Writes at k = 0, 3, …, 36 and a second at 6 (the one at 39 is after the
                // last sample).
                assert_eq!((n.intervals, n.switches), (39, 14));
            }
            other => panic!("{other:?}"),
        }
        // The switches matter: the same intervals with each torque held from the start
        // instead do not reproduce the states.
        let mut held = rec.clone();
        for st in &mut held.states {
            if st.sample.interval_switches > 0 {
                st.sample.interval_torque_nm = st.sample.switch_torque_nm[st.sample.interval_switches as usize - 1];
                st.sample.interval_switches = 0;
            }
        }
        assert!(matches!(resim(&s, &held), Resim::Diverged(..)));
    }

    #[test]
    fn a_changed_state_is_named_and_a_lost_one_only_costs_its_intervals() {
        let s = Scenario::paper();
        let rec = recorded_run(&s, 40);
        let mut bad = rec.clone();
        let q = &mut bad.states[20].sample.q_dot_rad_s;
        *q = f64::from_bits(q.to_bits() ^ 1);
        match resim(&s, &bad) {
            Resim::Diverged(d, n) => {
                assert_eq!((d.tick, d.field, d.ulp(), n.intervals), (20, "q_dot_rad_s", Some(1), 19), "{d}")
            }
            other => panic!("{other:?}"),
        }
        let mut lost = rec.clone();
        lost.states.remove(10);
        match resim(&s, &lost) {
            Resim::Incomplete(why, n) => assert_eq!((n.intervals, n.unrecorded), (37, 2), "{why}"),
            other => panic!("{other:?}"),
        }
        let mut hardware = rec;
        for st in &mut hardware.states {
            st.sample.flags &= !FLAG_INTERVAL;
        }
        assert_eq!(resim(&s, &hardware), Resim::NotSimulated);
    }
}
