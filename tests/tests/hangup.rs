//! SIGHUP, what a closed terminal or a dropped ssh connection sends: the same safe stop
//! as Ctrl-C, the records complete, exit 130.

use std::path::Path;
use std::time::{Duration, Instant};

use tests::tmux::Tmux;
use tests::{binaries, processes_in_domain, Stack};

const BOUND: Duration = Duration::from_secs(60);

/// The same wider bus budget as the Dynamixel tests: a pseudo-terminal's kernel worker,
/// not the driver, is what is slow on a loaded machine (tests/tests/dynamixel.rs).
const DRIVER_ARGS: &str = "--reply-timeout-ms 20 --retries 7";

fn summary(dir: &Path) -> monitor::Summary {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json written");
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("summary.json does not parse: {e}\n{text}"))
}

/// Waits until no process of `domain` is left (they are not this test's children: the
/// terminal started them), at most `BOUND`.
fn wait_until_gone(domain: &str) {
    let until = Instant::now() + BOUND;
    loop {
        let left = processes_in_domain(domain);
        if left.is_empty() {
            return;
        }
        assert!(Instant::now() < until, "still running {BOUND:?} after the terminal closed: {left:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `./launch.sh` on the emulated servo in a terminal that is closed mid-run: the driver's
/// safe stop turns the servo's torque off over the bus (not left to its watchdog), the
/// monitor writes a complete summary.json marked interrupted, nothing is left behind.
#[test]
fn closing_the_terminal_stops_the_servo_safely_and_keeps_the_records() {
    let bin = binaries().unwrap();
    let end = tempfile::tempdir().unwrap();
    let end_json = end.path().join("servo-end.json");
    let plant = format!(
        "{} --end-json {} --run {} {DRIVER_ARGS}",
        bin.join("dxl-emulator").display(),
        end_json.display(),
        bin.join("plant-dynamixel").display()
    );
    let stack = Stack::new("hup").unwrap().plant(plant).args(["--config", "config/dynamixel-xm540.toml", "--duration", "30"]);
    let tmux = Tmux::start(&format!("{}-tmux", stack.domain), &stack.shell_line().unwrap(), 200, 50);
    // The monitor's live line: the loop runs with the torque on.
    tmux.wait_for("the run's live line", |s| s.contains("| ticks"));
    stack.note_nodes();
    tmux.close();
    wait_until_gone(&stack.domain);

    let s = summary(stack.out.path());
    assert!(s.interrupted, "summary.json is not marked interrupted: {s:?}");
    // The run's figures up to the stop: every state sent was received.
    let sv = s.services.as_ref().expect("the traffic");
    assert!(s.ticks > 0 && sv.state.sent == sv.state.received, "summary.json has no run in it: {s:?}");
    let end = tests::EmulatorEnd::read(&end_json).unwrap();
    assert_eq!(end.driver_status, 130, "the driver's exit: {end:?}");
    let servo = &end.servos[0];
    assert!(!servo.torque_on, "the driver left the torque on: {end:?}");
    assert!(!servo.watchdog_stopped, "the watchdog, not the driver, stopped the servo: {end:?}");
    stack.assert_clean();
}

/// A 30 s run on the simulated arm, stopped once its live line shows by `send` (given
/// the launcher's pid): it must end as a stop does, exit 130 and a complete summary.
fn stopped_mid_run(tag: &str, what: &str, send: impl FnOnce(i32)) -> tests::Outcome {
    let stack = Stack::new(tag).unwrap().builtin_plant().args(["--duration", "30"]);
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("| ticks", BOUND).unwrap();
    send(running.pid() as i32);
    let out = running.wait(BOUND).unwrap();
    out.expect_code(130, what);
    let s = summary(stack.out.path());
    assert!(s.interrupted, "summary.json is not marked interrupted: {s:?}");
    stack.assert_clean();
    out
}

/// SIGHUP to the launcher alone (its terminal's hang-up, the others not told): it stops
/// its processes as on SIGTERM and exits 130 with the records complete.
#[test]
fn sighup_to_the_launcher_alone_stops_the_run_as_sigterm_does() {
    // SAFETY: kill(2) on the launcher this test started.
    stopped_mid_run("hupl", "a run whose launcher got SIGHUP", |pid| unsafe {
        libc::kill(pid, libc::SIGHUP);
    });
}

/// SIGHUP to every process of the stack at once (a shell passing its hang-up to its
/// job's process group): each takes it as SIGTERM, none dies of it.
#[test]
fn sighup_to_the_whole_group_is_a_safe_stop_for_every_process() {
    // SAFETY: kill(2) on the process group the harness made for this launch.
    let out = stopped_mid_run("hupg", "a run whose processes all got SIGHUP", |pid| unsafe {
        libc::kill(-pid, libc::SIGHUP);
    });
    assert!(!out.stderr.contains("killed by signal 1"), "a process died of SIGHUP:\n{}", out.stderr);
}
