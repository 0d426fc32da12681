//! Record and replay: a run's records re-run through the controller's law and the gate's
//! step (`arm replay RUN_DIR`), compared with what the processes sent, bit for bit.

use std::path::Path;
use std::time::Duration;

use tests::net::Hosts;
use tests::{dynamixel_plant_cmd, pid_of, python, root, Outcome, Stack};

const BOUND: Duration = Duration::from_secs(60);

/// `arm replay ARGS…`, bounded.
fn replay(args: &[&str]) -> Outcome {
    tests::arm(&[&["replay"][..], args].concat(), BOUND).unwrap()
}

fn dir_of(stack: &Stack) -> &str {
    stack.out.path().to_str().unwrap()
}

/// The replay's verdict line says everything was identical, with at least `commands`
/// commands replayed. A realtime monitor that lost samples (exit 3) is accepted only if
/// it verified that many before the loss: a wrong law would have diverged by then.
fn assert_identical(out: &Outcome, commands: u64) {
    let line = out.stdout.lines().find(|l| l.starts_with("arm replay:")).unwrap_or_default();
    assert!(matches!(out.code(), Some(0 | 3)), "exit {:?}: {}\n{}", out.code(), out.stdout, out.stderr);
    let n: u64 = line
        .split_once(": ")
        .and_then(|(_, rest)| rest.split_whitespace().find_map(|w| w.trim_start_matches('(').parse().ok()))
        .unwrap_or(0);
    assert!(n >= commands, "{commands} commands or more replayed: {line}");
}

#[test]
fn a_realtime_run_replays_bit_for_bit_and_forks_at_0_into_the_reference() {
    let stack = Stack::new("rpl").unwrap().builtin_plant().args(["--duration", "3"]);
    stack.run(BOUND).unwrap().outcome.expect_code(0, "the recorded run");
    let out = replay(&[dir_of(&stack)]);
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    assert!(out.stdout.contains("identical: 3000 commands"), "{}", out.stdout);
    // The plant re-simulated: every state, each interval with its mid-interval switches.
    // A realtime monitor that lost states (exit 3) costs the intervals next to them only.
    let out = replay(&[dir_of(&stack), "--resim"]);
    assert!(matches!(out.code(), Some(0 | 3)), "{}\n{}", out.stdout, out.stderr);
    let line = out.stdout.lines().find(|l| l.starts_with("arm replay --resim: identical")).unwrap_or_default();
    let intervals: u64 =
        line.split(" intervals").next().and_then(|h| h.rsplit(' ').next()).and_then(|n| n.parse().ok()).unwrap_or(0);
    assert!(intervals >= 2900, "of 2999 intervals: {}", out.stdout);
    let switches: u64 = line
        .split(" torque switches")
        .next()
        .and_then(|h| h.rsplit('(').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(switches > 10, "the realtime run's torques switched mid-interval: {line}");
    // Through the processes: the controller and gate binaries fed the recorded states.
    let out = replay(&[dir_of(&stack), "--processes"]);
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    assert!(out.stdout.contains("arm replay --processes: identical: 3000 commands"), "{}", out.stdout);
    // A fork at 0 with nothing changed is the in-process reference, row for row.
    let fork = stack.out.path().join("fork");
    let out = replay(&[dir_of(&stack), "--fork-at", "0", "--out", fork.to_str().unwrap()]);
    out.expect_code(0, "the fork");
    let (_, expected) = tests::reference(&["--duration", "3"]).unwrap();
    let got = std::fs::read_to_string(fork.join("trace.csv")).unwrap();
    assert!(got == expected, "the fork at 0 differs from `arm sim`");
    stack.assert_clean();
}

/// One bit of one recorded state flipped: the replay names that tick and the first field
/// the law computes from it; records of another build are refused, naming the field.
#[test]
fn a_flipped_bit_is_named_to_the_tick_and_field_and_another_build_is_refused() {
    let stack = Stack::new("rplmut").unwrap().builtin_plant().args(["--clock", "stepped", "--duration", "1"]);
    stack.run(BOUND).unwrap().outcome.expect_code(0, "the recorded run");
    let mut rec = replay::Recorded::read(stack.out.path()).unwrap();
    let s = &mut rec.states[500].sample;
    assert_eq!(s.tick, 500);
    // A mantissa bit high enough that z1 = q − y_d cannot round it away (the lowest one
    // can vanish in z1 and show first in ψ).
    s.q_rad = f64::from_bits(s.q_rad.to_bits() ^ (1 << 30));
    let mutated = tempfile::tempdir().unwrap();
    replay::records::write(&rec, mutated.path(), 1e-3).unwrap();
    let out = replay(&[mutated.path().to_str().unwrap()]);
    assert_eq!(out.code(), Some(1), "{}\n{}", out.stdout, out.stderr);
    assert!(out.stdout.contains("DIVERGED at tick 500, arm/controller/command field z1_rad"), "{}", out.stdout);
    assert!(out.stdout.contains("ULP apart"), "{}", out.stdout);
    assert!(
        out.stdout.contains("the 500 commands"),
        "everything before the flipped state was identical: {}",
        out.stdout
    );
    // Another commit in the manifest: refused, and said which.
    let mut m = rec.manifest.clone().unwrap();
    m.build.commit = "0123456789abcdef".into();
    m.write(mutated.path()).unwrap();
    let out = replay(&[mutated.path().to_str().unwrap()]);
    assert_eq!(out.code(), Some(2), "{}\n{}", out.stdout, out.stderr);
    assert!(out.stderr.contains("another build: commit 0123456789abcdef"), "{}", out.stderr);
    // Another scenario file: refused with the difference named.
    let out = replay(&[dir_of(&stack), "--config", "config/paper-tc6.toml"]);
    assert_eq!(out.code(), Some(2), "{}\n{}", out.stdout, out.stderr);
    assert!(out.stderr.contains("not the scenario the run ran"), "{}", out.stderr);
}

/// NaN states from tick 300 on: the controller rejected them, the gate took the safe
/// action; the replay rejects them the same way, bit for bit.
#[test]
fn rejected_nan_states_replay_as_rejects() {
    let plant = format!(
        "{} {} nan-from 300",
        python().unwrap().display(),
        root().join("tests/fixtures/rogue_plant.py").display()
    );
    let stack = Stack::new("rplnan").unwrap().plant(plant).args(["--clock", "stepped", "--duration", "1"]);
    let run = stack.run(BOUND).unwrap();
    assert!(run.summary.as_ref().is_some_and(|s| s.services.as_ref().is_some_and(|v| v.commands_rejected > 0)));
    let out = replay(&[dir_of(&stack)]);
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    assert!(!out.stdout.contains(" 0 rejected states"), "{}", out.stdout);
    // Through the processes up to the first NaN, which a plant host refuses (a fault).
    let out = replay(&[dir_of(&stack), "--processes"]);
    assert_eq!(out.code(), Some(3), "{}\n{}", out.stdout, out.stderr);
    assert!(
        out.stdout.contains("identical: 300 commands") && out.stdout.contains("replayed up to tick 300"),
        "{}",
        out.stdout
    );
}

/// kill -9 of the controller under --restart: the replay starts a new law from the θ̂
/// the new controller resumed with, and the gate's resume event matches.
#[test]
fn a_warm_restart_replays_across_the_new_controller() {
    let stack = Stack::new("rplrs").unwrap().builtin_plant().args(["--duration", "3", "--restart", "controller"]);
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", BOUND).unwrap();
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(pid_of(&stack.domain, "controller").unwrap(), libc::SIGKILL) };
    running.wait(BOUND).unwrap().expect_code(0, "the restarted run");
    let out = replay(&[dir_of(&stack)]);
    assert_identical(&out, 1000);
    assert!(out.stdout.contains("1 restarts"), "{}", out.stdout);
}

/// The Dynamixel backend on the emulated servo: the plant is hardware to the replay, so
/// the controller and the gate are verified against what the servo reported.
#[test]
fn a_dynamixel_run_replays_its_controller_and_gate() {
    let plant = dynamixel_plant_cmd("", "--reply-timeout-ms 20 --retries 7").unwrap();
    let stack =
        Stack::new("rpldxl").unwrap().plant(plant).args(["--config", "config/dynamixel-xm540.toml", "--duration", "2"]);
    stack.run(BOUND).unwrap().outcome.expect_code(0, "the servo run");
    assert_identical(&replay(&[dir_of(&stack)]), 1000);
    // The servo is not a simulation: said, and the controller and gate verified only.
    let out = replay(&[dir_of(&stack), "--resim"]);
    assert_identical(&out, 1000);
    assert!(out.stdout.contains("record no integration intervals"), "{}", out.stdout);
}

/// A split run over Zenoh: the controller host's records replay.
#[test]
fn a_split_run_replays_from_the_controller_hosts_records() {
    let hosts = Hosts::new("rp").unwrap();
    let arm = tests::unique_domain("rplnet");
    let a = Stack::new("rplneta").unwrap().builtin_plant().within(hosts.on('a')).args([
        "--side",
        "plant",
        "--arm",
        &arm,
        "--listen",
        &hosts.endpoint(),
        "--duration",
        "2",
    ]);
    let b = Stack::new("rplnetb").unwrap().within(hosts.on('b')).args([
        "--side",
        "controller",
        "--arm",
        &arm,
        "--connect",
        &hosts.endpoint(),
        "--duration",
        "2",
    ]);
    let (pa, pb) = (a.spawn().unwrap(), b.spawn().unwrap());
    pa.wait(BOUND).unwrap().expect_code(0, "the plant's host");
    pb.wait(BOUND).unwrap().expect_code(0, "the controller's host");
    assert!(Path::new(dir_of(&b)).join("run.mcap").exists());
    assert_identical(&replay(&[dir_of(&b)]), 1000);
}
