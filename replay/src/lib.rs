//! Record and replay. A run's records hold every state, command and actuation as the
//! monitor received them, their bytes exact, and a manifest of what ran on which
//! scenario. From them:
//!
//! - [`verify`]: the controller's law fed the recorded states, the gate's step fed the
//!   recorded commands, in the recorded order, with the recorded rejects and restarts:
//!   every output field equal to its record by its bits, or the first divergence named
//!   (tick, service, field, both values, ULP apart);
//! - [`resim`]: the simulated arm re-integrated over every interval its states recorded
//!   (each torque switched at the instant it arrived): every recorded state reproduced
//!   bit for bit, or the first that is not named;
//! - [`processes`]: the same verification through the real controller and gate
//!   binaries, fed by a plant that plays the recorded states back in the stepped clock;
//! - [`fork`]: the recorded run up to a tick, then the in-process loop with changed
//!   parameters to the end, recorded as a run of its own.
//!
//! Reading ([`records`]) trusts nothing the file says: a damaged `run.mcap` is refused
//! naming what is damaged ([`damage`]: the trials that show it).
//!
//! `arm replay RUN_DIR` is the command ([`cli`]).

pub mod cli;
pub mod damage;
pub mod fork;
pub mod processes;
pub mod records;
pub mod resim;
pub mod verify;

pub use records::Recorded;
pub use verify::{verify, Divergence, Verdict};

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// The in-process reference run of `seconds`, recorded and read back.
    pub(crate) fn recorded(seconds: f64) -> (protocol::Scenario, tempfile::TempDir, Recorded) {
        let mut raw = protocol::config::RawScenario::default();
        raw.simulation.duration_s = seconds;
        let scenario = raw.validate().unwrap();
        let dir = tempfile::tempdir().unwrap();
        sim::run_recorded(&scenario, dir.path(), |_| {}).unwrap();
        let rec = Recorded::read(dir.path()).unwrap();
        (scenario, dir, rec)
    }

    /// The reference's own records replay identically; one ULP of one recorded θ̂, or
    /// one recorded event dropped, is named at its tick.
    #[test]
    fn the_references_records_replay_and_a_changed_record_is_named() {
        let (s, _dir, rec) = recorded(2.0);
        let Verdict::Identical(n) = verify(&s, &rec) else { panic!("{:?}", verify(&s, &rec)) };
        assert_eq!((n.commands, n.actuations as usize), (2000, rec.actuations.len()));
        assert!(n.actuations > 10);
        let mut bad = rec.clone();
        let c = &mut bad.commands[700].sample;
        c.slots[2] = f64::from_bits(c.slots[2].to_bits() + 1);
        match verify(&s, &bad) {
            Verdict::Diverged(d, n) => {
                assert_eq!((d.tick, d.field, d.ulp(), n.commands), (700, "theta_hat", Some(1), 700), "{d}")
            }
            other => panic!("{other:?}"),
        }
        let mut bad = rec.clone();
        let dropped = bad.actuations.remove(5).sample;
        for a in &mut bad.actuations[5..] {
            a.sample.seq -= 1;
        }
        match verify(&s, &bad) {
            Verdict::Diverged(d, _) => {
                assert_eq!((d.tick, d.service, d.field), (dropped.tick, "arm/gate/actuation", "event"), "{d}")
            }
            other => panic!("{other:?}"),
        }
    }

    /// The reference's own records re-simulate: the loop's arm and the plant's rule for
    /// an interval ([`plant::Arm::integrate`]) are one, bit for bit.
    #[test]
    fn the_references_records_re_simulate() {
        let (s, _dir, rec) = recorded(2.0);
        match resim::resim(&s, &rec) {
            resim::Resim::Identical(n) => assert_eq!((n.intervals, n.switches), (1999, 0)),
            other => panic!("{other:?}"),
        }
    }

    /// A command the monitor lost (a seq gap) ends the verification there: identical so
    /// far, incomplete after.
    #[test]
    fn a_lost_command_makes_the_replay_incomplete_not_diverged() {
        let (s, _dir, mut rec) = recorded(1.0);
        rec.commands.remove(300);
        match verify(&s, &rec) {
            Verdict::Incomplete(why, n) => assert!(n.commands == 300 && why.contains("lost commands"), "{why} {n:?}"),
            other => panic!("{other:?}"),
        }
    }
}
