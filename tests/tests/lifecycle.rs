use std::time::{Duration, Instant};

use tests::{python, root, Spawned, Stack};

/// The launcher rejects a bad parameter with its name and rule, before starting anything.
#[test]
fn launcher_rejects_bad_parameters() {
    let stack = Stack::new("badtc").unwrap().args(["--tc", "-3"]);
    let run = stack.run(Duration::from_secs(30)).unwrap();
    run.outcome.expect_code(2, "bad --tc");
    assert!(
        run.outcome.stderr.contains("controller.tc_s") && run.outcome.stderr.contains("Tc > 0"),
        "{}",
        run.outcome.stderr
    );
    stack.assert_clean();
}

/// The realtime timing options are checked: the launcher's before anything starts, the
/// plant's spin against the sample period before it joins the stack.
#[test]
fn launcher_rejects_bad_timing_options() {
    for (args, needle) in [
        (["--spin-us", "ten"], "--spin-us must be a whole number"),
        (["--cpu-latency-us", "-1"], "--cpu-latency-us must be a whole number"),
    ] {
        let stack = Stack::new("badtiming").unwrap().builtin_plant().args(args);
        let run = stack.run(Duration::from_secs(30)).unwrap();
        run.outcome.expect_code(2, needle);
        assert!(run.outcome.stderr.contains(needle), "{}", run.outcome.stderr);
        stack.assert_clean();
    }
    let stack = Stack::new("longspin").unwrap().builtin_plant().args(["--spin-us", "1000", "--duration", "1"]);
    let run = stack.run(Duration::from_secs(60)).unwrap();
    run.outcome.expect_code(1, "a spin as long as the period");
    assert!(
        run.outcome.stderr.contains("--spin-us = 1000: must be below the sample period h = 1000 µs"),
        "{}",
        run.outcome.stderr
    );
    stack.assert_clean();
}

fn rogue_plant(mode: &str, tick: u32) -> String {
    format!("{} {} {mode} {tick}", python().unwrap().display(), root().join("tests/fixtures/rogue_plant.py").display())
}

/// A plant that ends cleanly but never sends its end marker: the others notice that it
/// left, stop within a bound, the monitor reports the run incomplete, and the launcher
/// exits 1 naming the plant.
#[test]
fn a_plant_without_end_marker_makes_the_run_incomplete() {
    let stack = Stack::new("noend").unwrap().plant(rogue_plant("no-end-marker", 1500)).args(["--duration", "3"]);
    let start = Instant::now();
    let run = stack.run(Duration::from_secs(60)).unwrap();
    run.outcome.expect_code(1, "launcher after a plant without end marker");
    let err = &run.outcome.stderr;
    assert!(err.contains("the plant left the run without its end-of-run marker"), "{err}");
    assert!(err.contains("run INCOMPLETE"), "{err}");
    // 1.5 s of run, then the loss is seen within ~20 ms: far inside 8 s.
    assert!(start.elapsed() < Duration::from_secs(8), "took {:?}", start.elapsed());
    let s = run.summary.expect("the monitor still writes its summary");
    assert!(s.incomplete.as_deref().is_some_and(|w| w.contains("plant")), "{:?}", s.incomplete);
    assert_eq!(s.ticks, 1500, "the monitor has every tick up to the loss");
    assert!(run.outcome.stdout.contains("INCOMPLETE"), "{}", run.outcome.stdout);
    stack.assert_clean();
}

/// Peers that are gone within milliseconds, before a slow watch would have seen their
/// processes: a stepped plant that runs 3 ticks and leaves without its end marker, a
/// controller and a gate that stop on its loss. The monitor still ends within the watch
/// bound, the run INCOMPLETE, naming the plant and the end markers it never received.
#[test]
fn a_monitor_whose_peers_are_all_gone_at_once_ends_and_says_what_it_missed() {
    let stack = Stack::new("gone").unwrap().plant(rogue_plant("no-end-marker", 3)).args([
        "--clock",
        "stepped",
        "--duration",
        "1",
    ]);
    let run = stack.run(Duration::from_secs(60)).unwrap();
    run.outcome.expect_code(1, "launcher after a plant that left at once");
    let s = run.summary.expect("the monitor writes its summary");
    let why = s.incomplete.as_deref().unwrap_or_default();
    assert!(why.contains("plant") && why.contains("never received"), "{why}");
    assert!(why.contains("arm/plant/state"), "names the stream without its end marker: {why}");
    assert_eq!(s.ticks, 3, "every tick the plant ran reached the monitor");
    stack.assert_clean();
}

/// A plant that dies mid-run: the launcher names it and exits 1 within seconds.
#[test]
fn a_plant_dying_mid_run_is_named() {
    let stack = Stack::new("dieplant").unwrap().plant(rogue_plant("die-at", 800)).args(["--duration", "3"]);
    let start = Instant::now();
    let run = stack.run(Duration::from_secs(60)).unwrap();
    run.outcome.expect_code(1, "launcher after the plant died");
    assert!(run.outcome.stderr.contains("plant died (killed by signal 9"), "{}", run.outcome.stderr);
    assert!(start.elapsed() < Duration::from_secs(8), "took {:?}", start.elapsed());
    stack.assert_clean();
}

/// An outside reader (the Python example) started before the run counts exactly what
/// the monitor counts, and its presence neither blocks nor satisfies the start-up wait.
#[test]
fn an_outside_reader_counts_what_the_monitor_counts() {
    let stack = Stack::new("outside").unwrap().args(["--duration", "2"]);
    let mut reader = std::process::Command::new(python().unwrap());
    reader
        .arg(root().join("examples/python/count_samples.py"))
        .args(["--domain", &stack.domain, "--clock", "realtime", "--timeout-s", "60"])
        .current_dir(root());
    let mut reader = Spawned::spawn(reader).unwrap();
    reader.wait_for_stderr("reading domain", Duration::from_secs(30)).unwrap();
    let run = stack.run(Duration::from_secs(60)).unwrap();
    run.outcome.expect_code(0, "stack with an outside reader");
    let counted = reader.wait(Duration::from_secs(30)).unwrap();
    counted.expect_code(0, "outside reader");
    let got: serde_json::Value = serde_json::from_str(counted.stdout.trim()).unwrap();
    let sv = run.summary.unwrap().services.unwrap();
    for (service, count) in
        [("arm/plant/state", sv.state), ("arm/controller/command", sv.command), ("arm/gate/actuation", sv.actuation)]
    {
        assert_eq!(got[service]["received"].as_u64(), Some(count.received), "{service}: {got}");
        assert_eq!(got[service]["sent"].as_u64(), Some(count.sent), "{service}: {got}");
    }
    assert_eq!(sv.state.sent, 2000);
    // The launcher leaves a domain's memory alone while a reader still uses it; once the
    // reader is gone only the domain's management file is left, the owner's to remove.
    let left = tests::shm_leftovers(&stack.domain);
    assert!(left.iter().all(|f| f.ends_with(".global_mgmt")), "left behind: {left:?}");
    for f in left {
        let _ = std::fs::remove_file(f);
    }
    stack.assert_clean();
}

/// A second stack in a domain that is in use is refused at start, and the first one runs
/// on unharmed: its traffic is its own and its shared memory stays until it is done.
#[test]
fn a_second_stack_in_a_busy_domain_is_refused() {
    let first = Stack::new("busy").unwrap().args(["--duration", "3"]);
    let mut running = first.spawn().unwrap();
    running.wait_for_stderr("monitor: t", Duration::from_secs(60)).unwrap();
    let second = Stack::new("busy2").unwrap().args(["--duration", "1", "--domain", &first.domain]);
    let refused = second.run(Duration::from_secs(30)).unwrap();
    refused.outcome.expect_code(2, "a second launcher in the same domain");
    assert!(refused.outcome.stderr.contains("is in use by live processes"), "{}", refused.outcome.stderr);
    let run = first.finish(running.wait(Duration::from_secs(60)).unwrap());
    run.outcome.expect_code(0, "the first stack");
    let sv = run.summary.unwrap().services.unwrap();
    assert_eq!((sv.state.sent, sv.state.received, sv.command.received), (3000, 3000, 3000));
    first.assert_clean();
}

/// Two launchers started at the same moment in one domain: neither sees the other's nodes
/// yet, so only the domain's lock tells them apart. One runs, the other is refused.
#[test]
fn two_launchers_started_at_once_in_one_domain_run_one_stack() {
    let a = Stack::new("race").unwrap().args(["--duration", "1"]);
    let b = Stack::new("race2").unwrap().args(["--duration", "1", "--domain", &a.domain]);
    let (first, second) = (a.spawn().unwrap(), b.spawn().unwrap());
    let (first, second) = (first.wait(Duration::from_secs(60)).unwrap(), second.wait(Duration::from_secs(60)).unwrap());
    let mut codes = [first.code(), second.code()];
    codes.sort();
    assert_eq!(codes, [Some(0), Some(2)], "first:\n{}\nsecond:\n{}", first.stderr, second.stderr);
    let (stack, ran, refused) = if first.code() == Some(0) { (&a, first, second) } else { (&b, second, first) };
    assert!(refused.stderr.contains("is in use by"), "{}", refused.stderr);
    let sv = stack.finish(ran).summary.expect("the stack that ran wrote its summary").services.unwrap();
    assert_eq!((sv.state.sent, sv.state.received, sv.state.stale), (1000, 1000, 0), "its traffic is its own");
    a.assert_clean();
}

/// `arm check` reads the `[dynamixel]` table through the crate that types it: a rule of
/// the servo broken is refused with its key, the shipped servo scenario passes.
#[test]
fn arm_check_checks_the_device_table_too() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad-servo.toml");
    std::fs::write(&bad, "name = \"bad servo\"\n[dynamixel]\nwatchdog_ms = 30\n").unwrap();
    let check = |file: &std::path::Path| {
        std::process::Command::new(tests::binaries().unwrap().join("arm"))
            .arg("check")
            .arg("--config")
            .arg(file)
            .current_dir(root())
            .output()
            .unwrap()
    };
    let out = check(&bad);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("dynamixel.watchdog_ms") && err.contains("multiple of 20"), "{err}");
    let out = check(&root().join("config/dynamixel-xm540.toml"));
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// A chain file `arm check` refuses is refused by `arm run` too, before a single process
/// starts (exit 2, the joint and the key named), and so is a chain of servos with no
/// serial port; a negative value of an unsigned key is named by its key.
#[test]
fn arm_run_refuses_what_arm_check_refuses_before_starting_anything() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = std::fs::read_to_string(root().join("config/chain-xm540.toml")).unwrap();
    let with = |from: &str, to: &str| {
        assert!(shipped.contains(from), "config/chain-xm540.toml has no {from:?}");
        shipped.replace(from, to)
    };
    let cases = [
        ("baud", with("baud_rate = 1000000 ", "baud_rate = 0 "), "dynamixel.baud_rate"),
        ("negative", with("watchdog_ms = 100 ", "watchdog_ms = -100 "), "watchdog_ms: invalid value: integer `-100`"),
        ("joint", with("name = \"elbow\"", "name = \"elbow\"\ndynamixel = { watchdog_ms = 30 }"), "joint elbow (id 2)"),
        ("port", shipped.clone(), "no serial port"),
    ];
    for (tag, text, words) in cases {
        let file = dir.path().join(format!("{tag}.toml"));
        std::fs::write(&file, text).unwrap();
        let stack = Stack::new(&format!("refuse{tag}")).unwrap().builtin_plant().args(["--config", file.to_str().unwrap()]);
        // Without --plant-cmd: the chain's own bus host would drive the servos.
        let mut cmd = std::process::Command::new(tests::binaries().unwrap().join("arm"));
        cmd.args(["run", "--domain", &stack.domain, "--config"]).arg(&file).current_dir(root());
        let out = Spawned::spawn(cmd).unwrap().wait(Duration::from_secs(60)).unwrap();
        out.expect_code(2, &format!("arm run on a chain file with {tag}"));
        assert!(out.stderr.contains(words), "{tag}: {}", out.stderr);
        assert!(!out.stderr.contains("arm run: chain of"), "{tag}: the chain was started:\n{}", out.stderr);
        stack.assert_clean();
    }
}

/// kill -9 of the launcher mid-run: its processes do not depend on it and run to the
/// run's end; then its keeper (`arm keep`, in a session of its own) releases what the
/// launcher held: the domain's shared memory, the domain lock and the loop's CPU
/// idle-state hold, and its entry in the registry of runs, which `arm top` showed as
/// `launcher-gone` meanwhile. Nothing is left, without waiting for another launch.
#[test]
fn a_killed_launcher_leaves_nothing_behind() {
    let runs = tempfile::tempdir().unwrap();
    let registry = runs.path().display().to_string();
    let stack = Stack::new("killl").unwrap().builtin_plant().env("ARM_RUNS_DIR", &registry).args(["--duration", "2"]);
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", Duration::from_secs(60)).unwrap();
    let launcher = running.pid();
    running.signal(libc::SIGKILL);
    // kill(2) returns before the target is gone: wait (bounded) until it is a zombie.
    let until = Instant::now() + Duration::from_secs(10);
    while runtime::registry::process_start(launcher).is_some() {
        assert!(Instant::now() < until, "the launcher outlived SIGKILL");
        std::thread::sleep(Duration::from_millis(5));
    }
    let top = std::process::Command::new(tests::binaries().unwrap().join("arm"))
        .args(["top", "--once", "--registry", &registry])
        .output()
        .unwrap();
    let table = String::from_utf8_lossy(&top.stdout).into_owned();
    let row = table.lines().find(|l| l.starts_with(&stack.domain)).unwrap_or_default();
    assert_eq!(row.split_whitespace().nth(2), Some("launcher-gone"), "arm top --once:\n{table}");
    // Stderr closes when every process that holds it has exited: the stack and the keeper.
    let out = running.wait(Duration::from_secs(60)).unwrap();
    assert!(out.stderr.contains("arm keep: the launcher (pid"), "{}", out.stderr);
    assert!(out.stderr.contains("arm keep: released domain"), "{}", out.stderr);
    assert!(out.stderr.contains("its entry in the registry of runs"), "{}", out.stderr);
    let entries = runtime::registry::list(runs.path());
    assert!(entries.is_empty(), "the keeper removed the entry: {entries:?}");
    let run = stack.finish(out);
    let s = run.summary.expect("the monitor finished its records");
    assert_eq!((s.ticks, s.interrupted, s.cause.is_none()), (2000, false, true), "the run went to its end");
    let tmp = std::env::var_os("TMPDIR").map_or_else(|| std::path::PathBuf::from("/tmp"), Into::into);
    let lock = tmp.join(format!("arm-stack-{}.lock", stack.domain));
    assert!(!lock.exists(), "the domain lock {} is left", lock.display());
    let held: Vec<String> = std::fs::read_dir("/run/arm-cpu-idle")
        .map(|d| d.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default();
    assert!(
        !held.iter().any(|f| f.ends_with(&format!(".holder.{launcher}"))),
        "the killed launcher still holds: {held:?}"
    );
    // With no holder left, every CPU has its own value back (its saved copy is gone).
    if !held.iter().any(|f| f.contains(".holder.")) {
        assert!(!held.iter().any(|f| f.ends_with(".orig")), "a CPU's PM QoS was not restored: {held:?}");
    }
    stack.assert_clean();
}

/// With its launcher killed, a controller killed in turn is a zombie nobody reaps (this
/// test process takes the orphans and reaps them only at the end): the plant's watch reads
/// the process's state, so the zombie is dead to it within its 20 ms watch, and the run
/// ends on the plant's fault naming the controller, with nothing left behind.
#[test]
fn a_zombie_controller_is_dead_to_the_plant() {
    // SAFETY: prctl(2) on this test's own process (nextest runs each test in its own).
    unsafe { libc::prctl(libc::PR_SET_CHILD_SUBREAPER, 1) };
    let stack = Stack::new("zomb").unwrap().builtin_plant().args(["--duration", "10"]);
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", Duration::from_secs(60)).unwrap();
    let controller = tests::pid_of(&stack.domain, "controller").expect("the controller runs");
    running.signal(libc::SIGKILL);
    let state = |pid: i32| runtime::peers::proc_stat(pid).map(|s| s.state);
    let launcher = running.pid() as i32;
    let until = Instant::now() + Duration::from_secs(10);
    while state(launcher) != Some('Z') && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(1));
    }
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(controller, libc::SIGKILL) };
    let fault = running.wait_for_stderr("plant: FAULT", Duration::from_secs(10)).unwrap();
    assert_eq!(state(controller), Some('Z'), "the controller is still an unreaped zombie");
    let out = running.wait(Duration::from_secs(60)).unwrap();
    // The orphans this process took: reaped now.
    // SAFETY: waitpid(2) on any child of this test, without blocking.
    while unsafe { libc::waitpid(-1, std::ptr::null_mut(), libc::WNOHANG) } > 0 {}
    assert!(fault.contains("controller"), "{fault}");
    let s = stack.finish(out).summary.expect("the monitor wrote its records");
    let c = s.cause.expect("a cause");
    assert_eq!((c.process.as_str(), c.seen_by.as_str()), ("controller", "plant"), "{c:?}");
    assert!(c.how.ends_with("without its end-of-run marker"), "{c:?}");
    stack.assert_clean();
}

/// What docs/driver-contract.md says of the Python bindings (section 10), measured: a
/// listener gives one activation per event id with a count (ascending, arrival order
/// lost), and a Python signal handler runs however iceoryx2's signal handling is set,
/// the wait in progress raising `ListenerWaitError` (`InterruptSignal`).
#[test]
fn the_python_bindings_merge_event_ids_and_leave_signals_to_python() {
    let py = python().unwrap();
    let domain = tests::unique_domain("pyfacts");
    let mut cmd = std::process::Command::new(py);
    cmd.arg(root().join("tests/fixtures/python_facts.py")).arg(&domain).env("PYTHONPATH", root().join("examples/python"));
    let out = Spawned::spawn(cmd).unwrap().wait(Duration::from_secs(60)).unwrap();
    out.expect_code(0, "python_facts.py");
    let facts: serde_json::Value = serde_json::from_str(out.stdout.trim()).expect("its facts, JSON");
    assert_eq!(facts["ids"], serde_json::json!([[1, 1], [2, 4], [3, 1]]), "ids 2,2,2,1,3,2 notified: {facts}");
    let signals = facts["signals"].as_array().expect("signals");
    assert_eq!(signals.len(), 4, "{facts}");
    for s in signals {
        assert_eq!(s["handler_ran"], true, "the Python handler: {s}");
        assert_eq!(s["wait"], "ListenerWaitError InterruptSignal", "the wait in progress: {s}");
    }
    // iceoryx2 0.10 leaves one file per domain even after a clean exit: its owner's to remove.
    for f in tests::shm_leftovers(&domain) {
        let _ = std::fs::remove_file(&f);
    }
    assert!(tests::shm_leftovers(&domain).is_empty(), "left: {:?}", tests::shm_leftovers(&domain));
}

/// `arm NAME` runs the program arm-NAME beside it with the arguments untouched (its own
/// `--help` and errors name `arm NAME`), and where that program is not built it says which
/// command builds it (exit 1) instead of failing to start it.
#[test]
fn arm_runs_its_tools_beside_it_and_names_the_build_of_a_missing_one() {
    let release = tests::binaries().unwrap();
    let help = std::process::Command::new(release.join("arm")).args(["top", "--help"]).output().unwrap();
    let text = String::from_utf8_lossy(&help.stdout);
    assert!(help.status.success() && text.contains("Usage: arm top") && text.contains("--once"), "{text}");
    let bad = std::process::Command::new(release.join("arm")).args(["report", "--no-such-flag"]).output().unwrap();
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{err}");
    assert!(err.contains("--no-such-flag") && err.contains("arm report"), "{err}");
    // An `arm` alone in a directory has no tools beside it.
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(release.join("arm"), dir.path().join("arm")).unwrap();
    for (tool, package) in [("top", "top"), ("view", "viewer"), ("bench", "report")] {
        let out = std::process::Command::new(dir.path().join("arm")).args([tool, "--help"]).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "arm {tool}: {err}");
        assert!(err.contains(&format!("cargo build --release -p {package}")), "arm {tool}: {err}");
    }
}
