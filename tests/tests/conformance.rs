//! The conformance suite: what any plant (the built-in one, or the driver that
//! `ARM_PLANT_CMD` names) must do to keep the contract of docs/driver-contract.md.
//! `cargo nextest run -p tests -E 'test(conformance)'`.

use std::time::{Duration, Instant};

use tests::{field, mcap_messages, plant_command, processes_in_domain, shm_leftovers, unique_domain, Spawned, Stack};

const BOUND: Duration = Duration::from_secs(90);

/// Alone, the plant waits a bounded time and names each process that is missing.
#[test]
fn conformance_startup_wait_is_bounded_and_names_the_missing() {
    let domain = unique_domain("alone");
    let mut cmd = plant_command().unwrap();
    cmd.args(["--domain", &domain, "--wait-readers-s", "1", "--config", "config/paper-tc3.toml"])
        .current_dir(tests::root());
    let start = Instant::now();
    let out = Spawned::spawn(cmd).unwrap().wait(Duration::from_secs(30)).unwrap();
    out.expect_code(1, "a plant alone");
    assert!(start.elapsed() < Duration::from_secs(20), "the wait was not bounded: {:?}", start.elapsed());
    for needed in ["controller", "gate", "monitor", "--wait-readers-s"] {
        assert!(out.stderr.contains(needed), "the error does not name {needed:?}:\n{}", out.stderr);
    }
    // Only the domain's management file may be left: the owner (here the test) removes it.
    let left = shm_leftovers(&domain);
    assert!(left.iter().all(|f| f.ends_with(".global_mgmt")), "the failed plant left {left:?}");
    for f in left {
        let _ = std::fs::remove_file(f);
    }
}

/// Stepped: every tick published once, in order, ending with an end marker that counts
/// them; every actuation the gate sent taken by the plant; nothing lost or stale.
#[test]
fn conformance_stepped_run_is_complete_and_in_order() {
    let stack = Stack::new("cstep").unwrap().args(["--clock", "stepped", "--duration", "2"]);
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "stepped run");
    let s = run.summary.expect("summary.json");
    let sv = s.services.expect("traffic");
    assert_eq!((s.ticks, sv.state.sent, sv.state.received), (2000, 2000, 2000));
    assert_eq!(sv.actuation_received_by_plant, Some(sv.actuation.sent), "the plant took every actuation");
    assert_eq!(sv.actuation.sent, s.events);
    assert_eq!(sv.state.lost + sv.state.stale + sv.actuation.lost, 0);
    let states = mcap_messages(&stack.out.path().join("run.mcap"), "arm/plant/state").unwrap();
    assert_eq!(states.len(), 2000);
    for (k, m) in states.iter().enumerate() {
        assert_eq!((field(m, "seq"), field(m, "tick")), (k as u64, k as u64), "sample {k}");
    }
    assert!(s.final_state.is_some(), "the end marker carries the final state");
    stack.assert_clean();
}

/// Above this share of a run taken from one CPU by the VM's host (steal time in
/// /proc/stat), the run says nothing about the stack's period: on the CI host a run once
/// lost 2.4 s of CPU 0's 3.7 s (a mean period of 3.1 ms, the emulator on the other CPU
/// stalled too), which no process of the stack could have kept.
const HOST_TOOK_TOO_MUCH: f64 = 0.10;

/// Runs whose CPUs the host took too much of are run again, this many runs in all; the
/// test fails, naming what the host took, if no run was left alone.
const TRIES: usize = 3;

/// Realtime: the period is held (measured from the publication times the plant stamps,
/// not from its own lateness figures), and every actuation reaches it, in a run the
/// host left its CPUs to (at most [`TRIES`] runs).
#[test]
fn conformance_realtime_holds_the_period() {
    let mut taken = Vec::new();
    for _ in 0..TRIES {
        let stack = Stack::new("crt").unwrap().args(["--duration", "3"]);
        let before = runtime::steal::Steal::now();
        let run = stack.run(BOUND).unwrap();
        let host = before.and_then(|b| b.since());
        if let Some(t) = host.filter(|t| t.worst().is_some_and(|(_, share)| share >= HOST_TOOK_TOO_MUCH)) {
            let words = t.words();
            eprintln!("the host took {words}: this run is not judged");
            taken.push(words);
            stack.assert_clean();
            continue;
        }
        run.outcome.expect_code(0, "realtime run");
        // What the plant and its helpers said (its ticks' lateness, its bus's timeouts and
        // retries), for a failure to show.
        let said = &run.outcome.stderr;
        let s = run.summary.expect("summary.json");
        let sv = s.services.expect("traffic");
        assert_eq!((sv.state.sent, sv.state.lost, sv.actuation.lost), (3000, 0, 0), "{said}");
        assert_eq!(sv.actuation_received_by_plant, Some(sv.actuation.sent), "{said}");
        let states = mcap_messages(&stack.out.path().join("run.mcap"), "arm/plant/state").unwrap();
        let stamps: Vec<u64> = states.iter().map(|m| field(m, "publish_ns")).collect();
        assert!(stamps.windows(2).all(|w| w[1] > w[0]), "publication times must rise");
        let mean_period_s = (stamps[stamps.len() - 1] - stamps[0]) as f64 / (stamps.len() - 1) as f64 / 1e9;
        // Absolute deadlines cannot drift: over 3 s the mean period is h within 1 %, however
        // noisy the machine (a late tick is late, not a longer period).
        assert!((mean_period_s - 1e-3).abs() < 1e-5, "mean period {mean_period_s} s for h = 1 ms; the run said:\n{said}");
        stack.assert_clean();
        return;
    }
    panic!(
        "the VM's host took at least {:.0} % of a CPU in each of {TRIES} runs ({}): the period could not be judged",
        HOST_TOOK_TOO_MUCH * 100.0,
        taken.join("; ")
    );
}

/// SIGINT to the launcher mid-run: every process gone within a second or so, the monitor
/// prints what it has, nothing left in /dev/shm.
#[test]
fn conformance_ctrl_c_stops_everything_and_leaves_nothing() {
    let stack = Stack::new("sigint").unwrap();
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", Duration::from_secs(60)).unwrap();
    // The four, and the plant's own helpers if it has any (an emulated device).
    let running_now = processes_in_domain(&stack.domain);
    for binary in ["controller", "gate", "monitor"] {
        assert!(tests::pid_of(&stack.domain, binary).is_some(), "no {binary} among {running_now:?}");
    }
    assert!(running_now.len() >= 4, "all four processes run: {running_now:?}");
    stack.note_nodes();
    let stopped = Instant::now();
    running.signal(libc::SIGINT);
    let out = running.wait(Duration::from_secs(10)).unwrap();
    let took = stopped.elapsed();
    out.expect_code(130, "interrupted launcher");
    assert!(took < Duration::from_secs(3), "stopping took {took:?}");
    assert!(out.stdout.contains("INTERRUPTED"), "the monitor's report:\n{}", out.stdout);
    let run = stack.finish(out);
    let s = run.summary.expect("summary written on interrupt");
    assert!(s.interrupted && s.ticks > 0 && s.ticks < 20_000);
    stack.assert_clean();
}

/// A loop process killed mid-run: the launcher stops the rest, names it, exits 1.
fn a_dead_peer_stops_the_stack(tag: &str, binary: &str) {
    let stack = Stack::new(tag).unwrap();
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", Duration::from_secs(60)).unwrap();
    let pid = tests::pid_of(&stack.domain, binary).expect("runs");
    stack.note_nodes();
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let out = running.wait(Duration::from_secs(10)).unwrap();
    out.expect_code(1, "launcher after a death");
    assert!(out.stderr.contains(&format!("{binary} died (killed by signal 9")), "{}", out.stderr);
    stack.assert_clean();
}

#[test]
fn conformance_a_dead_controller_stops_the_stack() {
    a_dead_peer_stops_the_stack("deadc", "controller");
}

#[test]
fn conformance_a_dead_gate_stops_the_stack() {
    a_dead_peer_stops_the_stack("deadg", "gate");
}

/// The plant's own process (the outermost one when its command wraps another, as the
/// emulated servo wraps its driver): the domain's process that is not the launcher, its
/// keeper, the controller, the gate or the monitor.
fn the_plant_pid(stack: &Stack) -> i32 {
    let others = ["arm", "controller", "gate", "monitor"];
    let plant = processes_in_domain(&stack.domain)
        .into_iter()
        .filter(|(_, cmd)| {
            let program = cmd.split(' ').next().unwrap_or("");
            !others.iter().any(|o| program.ends_with(&format!("/{o}")) || program == *o)
        })
        .min_by_key(|(pid, _)| *pid);
    plant.map(|(pid, _)| pid as i32).expect("the plant's process in the domain")
}

/// SIGTERM to the plant alone, mid-run, in either clock: its safe stop and exit 130 (the
/// launcher then stops the others and says so), the records written, nothing left. (In the stepped clock a plant
/// whose peers were up when it started had never installed the handler and died of the
/// signal, torque on; the Python driver did not look at its flag while ticks flowed.)
#[test]
fn conformance_sigterm_to_the_plant_is_its_safe_stop() {
    for clock in ["realtime", "stepped"] {
        let stack = Stack::new(&format!("cterm{clock}")).unwrap().args(["--clock", clock, "--duration", "300"]);
        let mut running = stack.spawn().unwrap();
        running.wait_for_stderr("monitor: t", BOUND).unwrap();
        stack.note_nodes();
        // SAFETY: kill(2) on a process this test's stack started.
        unsafe { libc::kill(the_plant_pid(&stack), libc::SIGTERM) };
        let out = running.wait(BOUND).unwrap();
        let what = format!("{clock}: SIGTERM to the plant");
        assert!(!out.stderr.contains("killed by signal"), "{what}: the plant died of it:\n{}", out.stderr);
        // The plant's own stop (exit 130), which the launcher reports and ends the run on.
        assert!(out.stderr.contains("plant died (exit status 130)"), "{what}:\n{}", out.stderr);
        let s = stack.finish(out).summary.unwrap_or_else(|| panic!("{what}: summary.json"));
        assert!(s.ticks > 0 && s.ticks < 300_000, "{what}: {} ticks", s.ticks);
        stack.assert_clean();
    }
}
