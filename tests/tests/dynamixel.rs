//! The Dynamixel backend end to end: `plant-dynamixel` drives the emulated servo
//! (`dxl-emulator`) through a pseudo-terminal, the real serial path, with the scenario
//! `config/dynamixel-xm540.toml`.

use std::time::Duration;

use tests::{dynamixel_plant_cmd, Stack};

const BOUND: Duration = Duration::from_secs(60);

/// At the stack's own priorities (SCHED_FIFO, `--rt-priority auto`), with the emulated
/// servo above the loop's priority on the other CPU, as a real servo's own controller is
/// never held off by the host. At SCHED_OTHER beside a CPU hog on each core the whole
/// serial path was starved for 200 ms at a time and the Bus Watchdog fired (the stack
/// then failed safe, as it must, but these tests are about what the driver does).
///
/// Bytes written to a pseudo-terminal still cross a kernel worker at SCHED_OTHER, which a
/// real bus does not have, so the driver gets a wider bus budget than the scenario's 1 ms × 3
/// attempts: 20 ms × 8 attempts. Each attempt is a packet, which feeds the 100 ms Bus
/// Watchdog, so the budget may exceed it. Beside a CPU hog on each core the pty path was
/// held up for 50-70 ms at a time; the scenario's 4 ms budget, and later 10 ms × 5, ended
/// runs on a "dead bus" that was only a slow kernel worker.
const DRIVER_ARGS: &str = "--reply-timeout-ms 20 --retries 7";

fn servo_stack(tag: &str, emulator_args: &str, seconds: &str) -> Stack {
    servo_stack_of(tag, emulator_args, "config/dynamixel-xm540.toml", seconds)
}

fn servo_stack_of(tag: &str, emulator_args: &str, config: &str, seconds: &str) -> Stack {
    Stack::new(tag).unwrap().plant(dynamixel_plant_cmd(emulator_args, DRIVER_ARGS).unwrap()).args([
        "--config",
        config,
        "--duration",
        seconds,
    ])
}

/// config/dynamixel-xm540.toml with each `(from, to)` of `edits` made once, written to
/// `path`; a panic when the shipped file no longer has a `from`.
fn edited_scenario(path: &std::path::Path, edits: &[(&str, &str)]) {
    let mut text = std::fs::read_to_string(tests::root().join("config/dynamixel-xm540.toml")).unwrap();
    for (from, to) in edits {
        assert!(text.contains(from), "the shipped file changed: no {from}");
        text = text.replacen(from, to, 1);
    }
    std::fs::write(path, text).unwrap();
}

/// A realtime 5 s run: the loop closes over the bus and settles, and the bus carries a
/// read per tick and a write per event only.
#[test]
fn a_realtime_run_closes_the_loop_over_the_bus_with_writes_only_on_events() {
    let stack = servo_stack("dxlrt", "", "5");
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "a 5 s run on the emulated servo");
    let s = run.summary.expect("summary");
    let sv = s.services.as_ref().unwrap();
    let bus = s.bus.expect("the plant's bus report");
    assert_eq!(sv.state.sent, 5000);
    // One state read per tick, and one for the end marker's final state.
    assert_eq!(bus.state_reads, 5000 + 1, "{bus:?}");
    // Goal Current is written once per actuation the plant took, and the gate sent one
    // per event: nothing between events.
    assert_eq!(Some(bus.goal_writes), sv.actuation_received_by_plant);
    assert_eq!(bus.goal_writes, s.events);
    assert!(bus.goal_writes < 5000 / 2, "{} writes: the trigger saves on the bus too", bus.goal_writes);
    // A reply late past its bound on a loaded machine is retried, not a failure (how
    // often is the bus bench's to say, not a test's): the run went on through each.
    assert_eq!((bus.crc_errors, bus.status_errors), (0, 0), "{bus:?}");
    assert_eq!(bus.retries, bus.timeouts, "{bus:?}");
    // The law starts saturated (20.7 N·m asked, 10.6 given) and still tracks: |z1| < 2°
    // inside 2·Tc = 6 s (about 1 s on a quiet machine; a loaded one holds the pty path up
    // for tens of ms during the saturated start, which the wider bus budget rides out).
    // The gate saturates at safety.torque_limit_nm, so it sends the servo's own limit.
    let sat = s.saturation.expect("the scenario's torque limit is reported");
    assert!(sat.saturated_ticks > 0, "the first torques exceed the servo's: {sat:?}");
    let t2 = s.settling_time_s.deg2.expect("|z1| reached 2°");
    assert!(t2 < 6.0, "|z1| < 2° only at {t2} s, past 2·Tc");
    assert!(run.outcome.stderr.contains("dxl-emulator: the driver exited (exit status: 0)"), "{}", run.outcome.stderr);
    assert!(!run.outcome.stderr.contains("WARNING"), "the driver left the torque on:\n{}", run.outcome.stderr);
    stack.assert_clean();
}

/// Corrupted and lost replies within the retry budget are survived and counted.
#[test]
fn crc_errors_and_lost_replies_within_the_budget_are_survived_and_counted() {
    let stack = servo_stack("dxlcrc", "--seed 2 --crc-error-rate 0.02 --drop-rate 0.005", "3");
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "a run with a noisy bus");
    let bus = run.summary.expect("summary").bus.expect("bus report");
    assert!(bus.crc_errors > 10 && bus.timeouts > 0, "{bus:?}");
    // Every failed attempt was retried (the run went on), each retry counted once.
    assert_eq!(bus.retries, bus.crc_errors + bus.timeouts, "{bus:?}");
    assert_eq!(bus.state_reads, 3000 + 1);
    stack.assert_clean();
}

/// A bus that stops answering (a pulled cable): past the retry budget the plant stops on
/// a fault that names the bus, the monitor records it, the launcher exits 1; the torque
/// cannot be turned off over a dead bus, so the servo's Bus Watchdog stops it.
#[test]
fn a_dead_bus_is_a_fault_and_the_watchdog_stops_the_servo() {
    let stack = servo_stack("dxldead", "--silent-from-read 1500", "4");
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(1, "a run whose bus died");
    let err = &run.outcome.stderr;
    assert!(err.contains("no valid reply after 8 attempts"), "{err}");
    assert!(err.contains("the Bus Watchdog stopped the servo"), "{err}");
    let s = run.summary.expect("summary");
    let f = s.fault.expect("the fault record");
    assert_eq!((f.kind.as_str(), f.process.as_str()), ("driver-failed", "plant"));
    // The emulator counts the read packets it answers: a read retried on a loaded machine
    // (late past its bound) uses one more, so the silence begins up to that many ticks
    // sooner (a retried Goal Current write uses no read packet, and the count of retries
    // does not say which were reads). The dead bus's own read took 7 retries (8 attempts).
    let bus = s.bus.expect("the plant's bus report");
    let retried_before = bus.retries.saturating_sub(7);
    assert!(
        f.tick < 1500 && f.tick + retried_before >= 1495,
        "at tick {}, {retried_before} retries before the dead read, {bus:?}",
        f.tick
    );
    stack.assert_clean();
}

/// An overload shutdown (Hardware Error Status bit 5, the alert bit in every status):
/// the driver names it, the run stops on the fault, and the torque is off.
#[test]
fn a_hardware_error_is_named_and_ends_with_the_torque_off() {
    let stack = servo_stack("dxlhw", "--overload-at-read 1200", "4");
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(1, "a run whose servo overloaded");
    let err = &run.outcome.stderr;
    assert!(err.contains("overload (hardware error status 0x20)"), "{err}");
    assert!(err.contains("the servo turned its torque off"), "{err}");
    assert!(!err.contains("WARNING"), "the torque stayed on:\n{err}");
    let f = run.summary.expect("summary").fault.expect("the fault record");
    assert_eq!(f.kind, "driver-failed");
    stack.assert_clean();
}

/// kill -9 of the driver: nothing turns the torque off, so the servo's Bus Watchdog
/// (100 ms in the scenario) must stop it.
#[test]
fn a_killed_driver_leaves_the_servo_to_its_watchdog() {
    let stack = servo_stack("dxlkill", "", "6");
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", BOUND).unwrap();
    let driver = tests::pid_of(&stack.domain, "plant-dynamixel").expect("the driver runs");
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(driver, libc::SIGKILL) };
    let out = running.wait(BOUND).unwrap();
    out.expect_code(1, "launcher after the driver died");
    assert!(out.stderr.contains("the Bus Watchdog stopped the servo"), "{}", out.stderr);
    assert!(out.stderr.contains("plant died (killed by signal 9"), "{}", out.stderr);
    stack.assert_clean();
}

/// Ctrl-C mid-run: the driver's safe stop turns the torque off over the bus, so the
/// servo is not left to its watchdog.
#[test]
fn an_interrupted_run_turns_the_torque_off() {
    let stack = servo_stack("dxlint", "", "10");
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", BOUND).unwrap();
    running.signal(libc::SIGINT);
    let out = running.wait(BOUND).unwrap();
    out.expect_code(130, "an interrupted run");
    assert!(out.stderr.contains("dxl-emulator: the driver exited"), "{}", out.stderr);
    assert!(!out.stderr.contains("WARNING"), "the torque stayed on:\n{}", out.stderr);
    assert!(!out.stderr.contains("the Bus Watchdog stopped"), "the driver did not stop it:\n{}", out.stderr);
    stack.assert_clean();
}

/// A driver stopped for longer than the Bus Watchdog (SIGSTOP, 300 ms against 100 ms):
/// the servo stops by itself, and when the driver comes back its first state read finds
/// the watchdog fired, which it names; the run ends on the fault. The gate sends no event
/// after t = 0 here, so no refused Goal Current can say it: on a loaded host a saturated
/// loop sent none after the stall either, and the run ended "complete" with the servo
/// off. Nothing moves this arm (no gravity, no disturbance, at rest on a still
/// reference): the law asks −0 N·m at t = 0 and every tick after, and the fixed
/// threshold of 1e9 N·m never fires again.
#[test]
fn a_stalled_driver_is_stopped_by_the_servo_watchdog_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("servo-no-events.toml");
    edited_scenario(
        &scenario,
        &[
            ("gravity_m_s2 = 9.8", "gravity_m_s2 = 0.0"),
            ("amplitude_nm = 1.0", "amplitude_nm = 0.0"),
            ("amplitude_rad = 0.72", "amplitude_rad = 0.0"),
            ("q_rad = 1.0", "q_rad = 0.0"),
            ("q_dot_rad_s = 1.5", "q_dot_rad_s = 0.0"),
            ("rule = \"relative\"", "rule = \"fixed\""),
            ("fixed_threshold_nm = 0.5", "fixed_threshold_nm = 1e9"),
        ],
    );
    let stack = servo_stack_of("dxlstall", "", &scenario.to_string_lossy(), "6");
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", BOUND).unwrap();
    let driver = tests::pid_of(&stack.domain, "plant-dynamixel").expect("the driver runs");
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(driver, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(300)); // the stall itself is what is tested
    unsafe { libc::kill(driver, libc::SIGCONT) };
    let out = running.wait(BOUND).unwrap();
    out.expect_code(1, "a run whose servo's watchdog fired");
    assert!(out.stderr.contains("the servo's Bus Watchdog has stopped it"), "{}", out.stderr);
    assert!(out.stderr.contains("reading the state after"), "found by the read, not a write: {}", out.stderr);
    let summary = stack.finish(out).summary.expect("summary");
    assert_eq!(summary.events, 1, "the one event at t = 0, none after the stall");
    let f = summary.fault.expect("the fault record");
    assert_eq!(f.kind, "driver-failed");
    stack.assert_clean();
}

/// The driver's lifecycle across hosts: the plant's host (the emulated servo) starts, and
/// the controller's host only 3 s later. The servo's torque comes on at tick 0, after the
/// wait, never during it: the Bus Watchdog never fires, the run completes with no FAULT
/// on either host, and the servo never held torque without traffic for longer than a
/// watchdog period (a torque on during the wait would be silent for 3 s).
///
/// This test is about the lifecycle, not timing: its scenario widens the loop's stall
/// bound to 250 ms and the watchdog to 500 ms (with a bus budget of 20 ms × 9 attempts
/// inside it), because beside a CPU hog on each core the Zenoh link and the pty path
/// stalled for 20–60 ms, which the scenario's own bounds (20 ms, 100 ms) rightly turn
/// into a FAULT and the safe torque.
#[test]
fn a_servo_whose_controller_host_comes_3_s_later_holds_no_torque_meanwhile() {
    let hosts = tests::net::Hosts::new("dxl").unwrap();
    let arm = tests::unique_domain("netdxl");
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("servo-lifecycle.toml");
    edited_scenario(&scenario, &[("stall_s = 0.02 ", "stall_s = 0.25 "), ("watchdog_ms = 100 ", "watchdog_ms = 500 ")]);
    let scenario = scenario.to_string_lossy().into_owned();
    let end_json = dir.path().join("emulator-end.json");
    let end_json_arg = format!("--end-json {}", end_json.display());
    let common = ["--config", scenario.as_str(), "--duration", "2"];
    let a = Stack::new("netdxla")
        .unwrap()
        .plant(dynamixel_plant_cmd(&end_json_arg, "--reply-timeout-ms 20 --retries 8").unwrap())
        .within(hosts.on('a'))
        .args(["--side", "plant", "--arm", &arm, "--listen", &hosts.endpoint()])
        .args(common);
    let b = Stack::new("netdxlb")
        .unwrap()
        .within(hosts.on('b'))
        .args(["--side", "controller", "--arm", &arm, "--connect", &hosts.endpoint()])
        .args(common);
    let plant_host = a.spawn().unwrap();
    // The delay is the stimulus: the plant's host waits for its far side meanwhile.
    std::thread::sleep(Duration::from_secs(3));
    let controller_host = b.spawn().unwrap();
    let (ra, rb) = (plant_host.wait(BOUND).unwrap(), controller_host.wait(BOUND).unwrap());
    ra.expect_code(0, "the servo's host");
    rb.expect_code(0, "the controller's host");
    assert!(!ra.stderr.contains("FAULT") && !rb.stderr.contains("FAULT"), "{}\n{}", ra.stderr, rb.stderr);
    let end = tests::EmulatorEnd::read(&end_json).unwrap();
    let servo = end.servo(1).unwrap();
    assert_eq!((end.driver_status, servo.counts.watchdog_expiries), (0, 0), "{end:?}");
    let silence_ms = servo.counts.torque_on_silence_max_us as f64 / 1e3;
    assert!(silence_ms < 500.0, "the torque was on {silence_ms} ms without traffic: {end:?}");
    let s = b.finish(rb).summary.expect("the monitor's summary on the controller's host");
    assert!(s.fault.is_none() && s.incomplete.is_none(), "{:?} {:?}", s.fault, s.incomplete);
    assert_eq!(s.ticks, 2000);
    a.assert_clean();
    b.assert_clean();
}
