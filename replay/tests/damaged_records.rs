//! A run's `run.mcap` with one byte changed, or cut short, is refused by the reader,
//! never read as if whole, never a panic or an abort (an abort would end this test's
//! process). Deterministic trials over a recorded in-process run (the same recorder the
//! monitor writes with).

use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use replay::damage::{trial, Damage, Read};
use replay::Recorded;

const FLIPS: u32 = 1500;
const TRUNCATIONS: u32 = 300;

/// A 1 s run of the paper's scenario, recorded in-process: its directory and its bytes.
fn recorded_run() -> (tempfile::TempDir, Vec<u8>, Recorded, f64) {
    let dir = tempfile::tempdir().unwrap();
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/paper-tc3.toml");
    let scenario = runtime::cli::Overrides { duration: Some(1.0), ..Default::default() }.load(&config).unwrap();
    sim::run_recorded(&scenario, dir.path(), |_| {}).unwrap();
    let bytes = std::fs::read(dir.path().join(monitor::records::RUN_MCAP)).unwrap();
    let rec = Recorded::read(dir.path()).unwrap();
    (dir, bytes, rec, scenario.h_s())
}

fn runner(cases: u32) -> TestRunner {
    TestRunner::new_with_rng(
        Config { cases, failure_persistence: None, ..Config::default() },
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    )
}

#[test]
fn every_single_byte_flip_is_refused() {
    let (_run, bytes, original, _) = recorded_run();
    let scratch = tempfile::tempdir().unwrap();
    let n = bytes.len();
    let refused = std::cell::Cell::new(0u32);
    runner(FLIPS)
        .run(&(0..n, 1u8..=255), |(at, mask)| {
            match trial(&original, &bytes, Damage::Flip { at, mask }, scratch.path()).unwrap() {
                Read::Refused(words) => {
                    prop_assert!(words.contains("run.mcap"), "the refusal does not name the file: {}", words);
                    refused.set(refused.get() + 1);
                }
                Read::Whole { same } => {
                    prop_assert!(false, "byte {} of {} xor {:#04x} read as whole (same samples: {})", at, n, mask, same)
                }
            }
            Ok(())
        })
        .unwrap();
    assert_eq!(refused.get(), FLIPS, "every trial counted");
}

#[test]
fn every_truncation_is_refused() {
    let (_run, bytes, original, _) = recorded_run();
    let scratch = tempfile::tempdir().unwrap();
    runner(TRUNCATIONS)
        .run(&(0..bytes.len()), |len| {
            let read = trial(&original, &bytes, Damage::Truncate { len }, scratch.path()).unwrap();
            prop_assert!(matches!(read, Read::Refused(_)), "the first {} of {} bytes read as whole", len, bytes.len());
            Ok(())
        })
        .unwrap();
}

/// A sample whose `tick` or `seq` was changed and the file written again with good
/// CRCs (not a bit rot but an edit, or a bug of a writer) is damage, not a loss.
#[test]
fn a_tick_or_seq_that_steps_back_is_refused_as_damaged() {
    let (run, _, original, h_s) = recorded_run();
    for (what, edit) in [
        ("tick", (|r: &mut Recorded| r.states[10].sample.tick = 3) as fn(&mut Recorded)),
        ("seq", |r: &mut Recorded| r.commands[10].sample.seq = 2),
    ] {
        let mut rec = original.clone();
        edit(&mut rec);
        let out = tempfile::tempdir().unwrap();
        replay::records::write(&rec, out.path(), h_s).unwrap();
        let err = Recorded::read(out.path()).expect_err(what).to_string();
        assert!(err.contains("damaged") && err.contains(what), "{what}: {err}");
    }
    drop(run);
}
