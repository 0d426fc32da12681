use std::process::Command;
use std::time::{Duration, Instant};

use tests::{binaries, processes_in_domain, shm_leftovers, unique_domain, Spawned, Stack};

/// A plant whose readers never come waits a bounded time and names what is missing.
#[test]
fn plant_without_readers_fails_clearly() {
    let domain = unique_domain("alone");
    let mut cmd = Command::new(binaries().unwrap().join("plant"));
    cmd.args(["--domain", &domain, "--wait-readers-s", "1"]).current_dir(tests::root());
    let start = Instant::now();
    let out = Spawned::spawn(cmd).unwrap().wait(Duration::from_secs(20)).unwrap();
    out.expect_code(1, "lonely plant");
    assert!(start.elapsed() < Duration::from_secs(15));
    assert!(out.stderr.contains("still missing"), "{}", out.stderr);
    assert!(out.stderr.contains("controller"), "{}", out.stderr);
    assert!(out.stderr.contains("--wait-readers-s"), "{}", out.stderr);
    // The plant released its ports on the way out; only the domain's management file is
    // left, and that is the owner's (launch.sh's, here this test's) to remove.
    let left = shm_leftovers(&domain);
    assert!(left.iter().all(|f| f.ends_with(".global_mgmt")), "the failed plant left {left:?}");
    for f in left {
        let _ = std::fs::remove_file(f);
    }
    assert!(shm_leftovers(&domain).is_empty());
}

/// SIGINT to the launcher mid-run: every process gone within a second or so, the monitor
/// prints what it has, nothing left in /dev/shm.
#[test]
fn sigint_stops_everything_and_leaves_nothing() {
    let stack = Stack::new("sigint").unwrap();
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", Duration::from_secs(60)).unwrap();
    assert_eq!(processes_in_domain(&stack.domain).len(), 4, "all four processes run");
    let stopped = Instant::now();
    running.signal(libc::SIGINT);
    let out = running.wait(Duration::from_secs(10)).unwrap();
    let took = stopped.elapsed();
    out.expect_code(130, "interrupted launcher");
    assert!(took < Duration::from_secs(3), "stopping took {took:?}");
    assert!(out.stdout.contains("INTERRUPTED"), "the monitor's report:\n{}", out.stdout);
    assert!(out.stdout.contains("traffic"), "{}", out.stdout);
    let run = stack.finish(out);
    let s = run.summary.expect("summary written on interrupt");
    assert!(s.interrupted && s.ticks > 0 && s.ticks < 20_000);
    stack.assert_clean();
}

/// A process that dies: the launcher stops the others, says who died and how, exits 1.
#[test]
fn a_dead_controller_stops_the_stack() {
    let stack = Stack::new("dead").unwrap();
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", Duration::from_secs(60)).unwrap();
    let procs = processes_in_domain(&stack.domain);
    let (pid, _) = procs.iter().find(|(_, cmd)| cmd.contains("release/controller")).expect("controller runs");
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(*pid as i32, libc::SIGKILL) };
    let out = running.wait(Duration::from_secs(10)).unwrap();
    out.expect_code(1, "launcher after a death");
    assert!(out.stderr.contains("controller died (killed by signal 9"), "{}", out.stderr);
    stack.assert_clean();
}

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
