//! Faults: stalled processes, bad values, duplicates. Each ends at a safe torque with a
//! record naming the cause, or, where the rule says so, is survived and counted.

use std::time::Duration;

use tests::{python, root, Stack};

const BOUND: Duration = Duration::from_secs(60);

fn rogue_plant(mode: &str, tick: u32) -> String {
    format!("{} {} {mode} {tick}", python().unwrap().display(), root().join("tests/fixtures/rogue_plant.py").display())
}

fn pid_of(stack: &Stack, binary: &str) -> i32 {
    tests::pid_of(&stack.domain, binary).unwrap_or_else(|| panic!("no {binary} running in {}", stack.domain))
}

/// A stopped controller (SIGSTOP): its node stays alive, only the missing progress tells.
/// The plant detects the stall, takes the safe action, publishes the fault; the launcher
/// exits 1 and the summary names the controller.
#[test]
fn a_stalled_controller_ends_at_the_safe_torque_with_a_fault_record() {
    let stack = Stack::new("stall").unwrap().builtin_plant().args(["--duration", "10"]);
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", Duration::from_secs(60)).unwrap();
    let controller = pid_of(&stack, "controller");
    // The stopped controller is SIGKILLed in the end: its node's directory is the
    // launcher's to remove.
    assert!(stack.note_nodes() >= 4, "the four processes' node directories");
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(controller, libc::SIGSTOP) };
    let out = running.wait(Duration::from_secs(30)).unwrap();
    out.expect_code(1, "launcher after a stalled controller");
    assert!(
        out.stderr.contains("FAULT") && out.stderr.contains("the controller (its process is stopped)"),
        "{}",
        out.stderr
    );
    let run = stack.finish(out);
    let f = run.summary.expect("summary").fault.expect("the monitor recorded the fault");
    assert_eq!((f.kind.as_str(), f.process.as_str()), ("peer-stalled", "controller"));
    assert_eq!(f.safe_torque_nm, 0.0);
    // The bound is stall_s = 20 ms plus a tick; a loaded machine may add a few ticks
    // (the figure itself is measured by the fault bench, not asserted here).
    assert!(f.detected_after_ms >= 20.0 && f.detected_after_ms < 200.0, "detected after {} ms", f.detected_after_ms);
    stack.assert_clean();
}

/// SIGSTOP and SIGCONT of the monitor (off the loop) for a second: the run goes on and
/// completes; nothing is lost (its queue holds two seconds). The monitor saw no state for
/// as long, but the plant's stamps show it published on time: no plant stall, one late
/// monitor.
#[test]
fn a_stopped_and_resumed_monitor_does_not_end_the_run() {
    let stack = Stack::new("stopmon").unwrap().args(["--duration", "4"]);
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", Duration::from_secs(60)).unwrap();
    let monitor = pid_of(&stack, "monitor");
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(monitor, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_secs(1)); // the stall itself is what is tested
    unsafe { libc::kill(monitor, libc::SIGCONT) };
    let out = running.wait(BOUND).unwrap();
    out.expect_code(0, "a run whose monitor was stopped for 1 s");
    assert!(out.stdout.contains("LATE"), "{}", out.stdout);
    let s = stack.finish(out).summary.unwrap();
    assert!(s.plant_stalls.iter().all(|st| !st.stopped), "{:?}", s.plant_stalls);
    assert!(s.monitor_late.iter().any(|l| l.lasted_ms >= 900.0 && l.plant_gap_ms < 20.0), "{:?}", s.monitor_late);
    let sv = s.services.unwrap();
    assert_eq!((sv.state.received, sv.state.lost), (4000, 0));
    stack.assert_clean();
}

/// One NaN in the state: rejected by the controller (θ̂ untouched), never reaches the
/// gate's rule, counted and reported; the run completes with finite figures.
#[test]
fn one_nan_state_is_rejected_and_reported() {
    let stack =
        Stack::new("nan1").unwrap().plant(rogue_plant("nan-at", 300)).args(["--clock", "stepped", "--duration", "1"]);
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "a run with one NaN state");
    assert!(
        run.outcome.stdout.contains("REJECTED: 1 non-finite states seen, 1 commands rejected"),
        "{}",
        run.outcome.stdout
    );
    let s = run.summary.unwrap();
    let sv = s.services.unwrap();
    assert_eq!((sv.non_finite_states, sv.commands_rejected, sv.safe_actions), (1, 1, 0));
    assert!(s.theta_hat.last.is_some_and(f64::is_finite), "θ̂ {:?}", s.theta_hat);
    assert!(s.max_abs_u_nm.is_some_and(f64::is_finite));
    assert!(run.outcome.stderr.contains("non-finite state"), "{}", run.outcome.stderr);
    stack.assert_clean();
}

/// NaN from tick 300 on: after `safety.max_rejects` (3) rejected commands in a row the
/// gate sends the safe torque once, and no NaN torque is ever published.
#[test]
fn consecutive_rejects_bring_the_safe_torque() {
    let stack = Stack::new("nanmany").unwrap().plant(rogue_plant("nan-from", 300)).args([
        "--clock",
        "stepped",
        "--duration",
        "1",
    ]);
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "a run with NaN from tick 300");
    let sv = run.summary.unwrap().services.unwrap();
    assert_eq!((sv.commands_rejected, sv.safe_actions), (700, 1));
    let actuations = tests::mcap_messages(&stack.out.path().join("run.mcap"), "arm/gate/actuation").unwrap();
    let last = actuations.last().unwrap();
    assert_eq!((last["tick"].as_u64(), last["u_nm"].as_f64()), (Some(302), Some(0.0)), "{last}");
    assert!(actuations.iter().all(|a| a["u_nm"].as_f64().is_some_and(f64::is_finite)));
    assert!(run.outcome.stderr.contains("sending the safe torque"), "{}", run.outcome.stderr);
    stack.assert_clean();
}

/// A duplicated state sample is dropped by every reader and counted apart from losses.
#[test]
fn a_duplicate_state_is_dropped_and_counted() {
    let stack =
        Stack::new("dup").unwrap().plant(rogue_plant("dup-at", 300)).args(["--clock", "stepped", "--duration", "1"]);
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "a run with a duplicate state");
    let sv = run.summary.unwrap().services.unwrap();
    assert_eq!((sv.state.received, sv.state.stale, sv.state.lost), (1000, 1, 0));
    // The controller answered it once: one command per tick.
    assert_eq!((sv.command.sent, sv.command.received), (1000, 1000));
    assert!(run.outcome.stdout.contains("stale"), "{}", run.outcome.stdout);
    stack.assert_clean();
}

/// kill -9 of the monitor: the launcher names it, finishes the records from the disk, and
/// a standard reader opens every file, up to the monitor's last flush.
#[test]
fn a_killed_monitor_leaves_readable_records() {
    let stack = Stack::new("killmon").unwrap().args(["--duration", "6"]);
    let mut running = stack.spawn().unwrap();
    // Live lines until the monitor has received 2 500 ticks: it flushes every second of
    // its own time and holds messages 100 ms, so at least ~1 400 ticks are on disk
    // whenever the run started (a monitor that waited long for its peers counts its
    // seconds from before tick 0).
    loop {
        // The live line ("monitor: t … | ticks N | …"), not a notice that also begins
        // "monitor: t…" ("monitor: the plant is back after …").
        let line = running.wait_for_stderr("| ticks ", Duration::from_secs(60)).unwrap();
        let ticks: u64 = line
            .split("ticks")
            .nth(1)
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("a live line with a tick count: {line}"));
        if ticks >= 2500 {
            break;
        }
    }
    let monitor = pid_of(&stack, "monitor");
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(monitor, libc::SIGKILL) };
    let out = running.wait(BOUND).unwrap();
    out.expect_code(1, "launcher after the monitor died");
    assert!(out.stderr.contains("monitor died (killed by signal 9"), "{}", out.stderr);
    assert!(out.stderr.contains("recover:"), "{}", out.stderr);
    let run = stack.finish(out);
    let s = run.summary.expect("summary.json written by recover");
    assert!(s.incomplete.as_deref().is_some_and(|w| w.contains("monitor died")), "{:?}", s.incomplete);
    assert!(s.ticks >= 1000 && s.ticks < 6000, "{} ticks recovered", s.ticks);
    let counts = tests::mcap_counts(&stack.out.path().join("run.mcap")).unwrap();
    assert!(counts.get("arm/plant/state").is_some_and(|&n| n >= 1000), "{counts:?}");
    let events = tests::events_rows(&stack.out.path().join("events.csv")).unwrap();
    assert_eq!(events.len() as u64, s.events);
    // The MCAP file is as durable as the rows: both reach the disk at the same flush, the
    // MCAP file less only the 100 ms of run time it holds back to keep time order.
    let bytes = std::fs::read(stack.out.path().join("run.mcap")).unwrap();
    let last_state_s = mcap::MessageStream::new(&bytes)
        .unwrap()
        .filter_map(|m| m.ok())
        .filter(|m| m.channel.topic == "arm/plant/state")
        .map(|m| m.log_time as f64 / 1e9)
        .fold(0.0, f64::max);
    let rows = std::fs::read_to_string(&run.trace_path).unwrap();
    let last_row_s: f64 = rows.lines().last().and_then(|l| l.split(',').next()).and_then(|t| t.parse().ok()).unwrap();
    assert!(last_row_s - last_state_s <= 0.2, "rows to {last_row_s} s, run.mcap to {last_state_s} s");
    let c = s.cause.expect("the launcher's account names the death");
    assert_eq!(c.words(), "the monitor died (killed by signal 9 (KILL))");
    stack.assert_clean();
}

/// θ̂ of the restarted controller's command at `r.resumed_at_tick`, as the law makes it
/// from the checkpoint's θ̂ over the recorded states it answered before (its first
/// `commands_missed_at_resume` commands, which the monitor did not receive; none, mostly).
///
/// θ̂ goes on from the checkpoint: the new controller's first command carries the θ̂ of
/// the last command of the dead one that the gate decided (a fresh controller would start
/// from θ̂(0) = 1). The monitor's record may end a few ticks before it: what was queued
/// for the monitor from the dead writer goes when the new controller's node removes the
/// dead one's ports, and the monitor drains on an interval, the gate on each command.
/// Where the record has the checkpoint's tick, its θ̂ is the same.
fn law_from_checkpoint(dir: &std::path::Path, r: &monitor::summary::RestartSummary, cp_theta: f64) -> f64 {
    let rec = replay::Recorded::read(dir).unwrap();
    let manifest = rec.manifest.clone().expect("the run's manifest");
    let scenario = protocol::config::RawScenario::from_toml(&manifest.scenario_toml).unwrap().validate().unwrap();
    let mut law = controller::Controller::new(&scenario);
    law.set_theta_hat(cp_theta);
    let mut theta = f64::NAN;
    for k in r.resumed_at_tick - r.commands_missed_at_resume..=r.resumed_at_tick {
        let s =
            rec.states.iter().find(|s| s.sample.tick == k).unwrap_or_else(|| panic!("no state of tick {k} recorded"));
        theta = controller::process::command_for(&mut law, &s.sample, scenario.safety()).slots[2];
    }
    theta
}

/// Warm restart: kill -9 of the controller under `launch.sh --restart controller`. The
/// plant holds the safe torque, a new controller takes θ̂ from the gate's checkpoint, the
/// gate's first decision for it is an event, and the run completes (exit 0) with the gap
/// in the report.
#[test]
fn a_killed_controller_is_restarted_and_resumes_from_its_theta_hat() {
    let stack = Stack::new("restart").unwrap().builtin_plant().args([
        "--duration",
        "6",
        "--restart",
        "controller",
        "--restart-wait-s",
        "20",
    ]);
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", Duration::from_secs(60)).unwrap();
    let controller = pid_of(&stack, "controller");
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(controller, libc::SIGKILL) };
    let out = running.wait(BOUND).unwrap();
    out.expect_code(0, "a run whose controller was killed and restarted");
    assert!(out.stderr.contains("starting a new one (restart 1 of 3)"), "{}", out.stderr);
    assert!(out.stderr.contains("controller: resuming: θ̂ ="), "{}", out.stderr);
    let run = stack.finish(out);
    let s = run.summary.expect("summary");
    assert!(s.fault.is_none() && s.incomplete.is_none(), "{:?} {:?}", s.fault, s.incomplete);
    assert_eq!(s.restarts.len(), 1, "{:?}", s.restarts);
    let r = &s.restarts[0];
    assert!(r.gap_ticks > 0 && r.resumed_at_tick == r.last_command_tick + r.gap_ticks + 1, "{r:?}");
    let notice = r.plant_notice.as_ref().expect("the plant's notice of the loss");
    // "died" while its node is there to say so; "left" when the new controller's start
    // (iceoryx2 removes dead nodes when a node is created) came first.
    assert!(matches!(notice.kind.as_str(), "peer-died" | "peer-left") && notice.process == "controller", "{notice:?}");
    let sv = s.services.unwrap();
    // A realtime monitor that falls behind loses its oldest samples (counted by seq): on a
    // loaded machine some may be lost, and each is accounted for.
    assert_eq!(sv.state.sent, 6000, "the plant ran to the end");
    assert_eq!(sv.state.received + sv.state.lost, 6000, "{:?}", sv.state);
    assert_eq!(sv.command.received + sv.command.lost + r.gap_ticks, 6000, "one command per tick but the gap's");

    // θ̂ goes on from the checkpoint (law_from_checkpoint says how it is checked).
    let mcap = stack.out.path().join("run.mcap");
    let commands = tests::mcap_messages(&mcap, "arm/controller/command").unwrap();
    let theta_at = |tick: u64| {
        commands
            .iter()
            .find(|c| tests::field(c, "tick") == tick)
            .and_then(|c| c["slots"][2].as_f64())
            .unwrap_or_else(|| panic!("no command at tick {tick}"))
    };
    let resumed_line = out_line(&run.outcome.stderr, "controller: resuming: θ̂ = ");
    let (cp_theta, cp_tick) = checkpoint_of(&resumed_line);
    let from_checkpoint = law_from_checkpoint(stack.out.path(), r, cp_theta);
    assert_eq!(theta_at(r.resumed_at_tick), from_checkpoint, "{resumed_line}; {r:?}");
    assert!(cp_tick < r.resumed_at_tick && cp_tick.abs_diff(r.last_command_tick) < 50, "{resumed_line} {r:?}");
    if let Some(c) = commands.iter().find(|c| tests::field(c, "tick") == cp_tick) {
        assert_eq!(c["slots"][2].as_f64(), Some(cp_theta), "{resumed_line}");
    }
    assert_ne!(cp_theta, 1.0, "the new controller started afresh");
    // Between the lost controller's last command and the resume, the actuator held the
    // last torque (until the plant noticed: the stall and death bounds), then the safe
    // torque (0, hold_s = 0); nothing else. The resume may come at the notice itself.
    let states = tests::mcap_messages(&mcap, "arm/plant/state").unwrap();
    let torque = |v: &serde_json::Value| v["torque_applied_nm"].as_f64().unwrap_or(f64::NAN);
    let between: Vec<(u64, f64)> = states
        .iter()
        .map(|v| (tests::field(v, "tick"), torque(v)))
        .filter(|(k, _)| (r.last_command_tick + 1..=r.resumed_at_tick).contains(k))
        .collect();
    assert!(!between.is_empty());
    for &(k, u) in &between {
        let allowed = if k <= notice.tick { u == notice.torque_held_nm } else { u == 0.0 };
        assert!(allowed, "tick {k}: torque {u} (notice at {}: {notice:?})\n{}", notice.tick, run.outcome.stderr);
    }
    // The gate's first decision for the new controller is an event.
    let events = tests::events_rows(&stack.out.path().join("events.csv")).unwrap();
    assert!(events.iter().any(|e| e.tick == r.resumed_at_tick), "no event at tick {}", r.resumed_at_tick);
    stack.assert_clean();
}

/// SIGSTOP of the plant, then SIGCONT once the monitor has reported the silence: a stall
/// is not a death. The run completes, nothing is lost, and the summary records the stall.
#[test]
fn a_stopped_and_resumed_plant_is_reported_and_the_run_goes_on() {
    let stack = Stack::new("stopplant").unwrap().builtin_plant().args(["--duration", "3"]);
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", Duration::from_secs(60)).unwrap();
    let plant = pid_of(&stack, "plant");
    // The stop lasted at least from the return of kill(SIGSTOP) to the call of
    // kill(SIGCONT), and at most from just before the one to just after the other.
    let before_stop = std::time::Instant::now();
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(plant, libc::SIGSTOP) };
    let after_stop = std::time::Instant::now();
    let seen = running.wait_for_stderr("no state from the plant", Duration::from_secs(10));
    let at_least_ms = after_stop.elapsed().as_secs_f64() * 1e3;
    unsafe { libc::kill(plant, libc::SIGCONT) };
    let at_most_ms = before_stop.elapsed().as_secs_f64() * 1e3;
    let line = seen.unwrap();
    assert!(line.contains("its process is stopped"), "{line}");
    let out = running.wait(BOUND).unwrap();
    out.expect_code(0, "a run whose plant was stopped and resumed");
    assert!(out.stdout.contains("STALL"), "{}", out.stdout);
    let s = stack.finish(out).summary.unwrap();
    assert!(s.fault.is_none(), "{:?}", s.fault);
    // The stop is found, with its length as the plant's own stamps show it. A loaded
    // machine may add silences of its own: each is accounted for (a plant stall the
    // stamps show, or a late monitor), none is the stop counted twice.
    let stops: Vec<_> = s.plant_stalls.iter().filter(|st| st.stopped).collect();
    assert_eq!(stops.len(), 1, "{:?}", s.plant_stalls);
    let st = stops[0];
    assert!(st.resumed && st.lasted_ms >= 20.0, "{st:?}");
    // The plant's own stamps: the gap covers the stop (a tick of slack), and not much more.
    assert!(
        st.lasted_ms >= at_least_ms - 1.0 && st.lasted_ms <= at_most_ms + 5.0,
        "the stall {st:?} against a stop of {at_least_ms:.1}..{at_most_ms:.1} ms"
    );
    // The first tick after it was late by the stall, less the tick it had in hand; unless
    // the stop came within a tick, after its start and before its state went out: then
    // that tick started on time (its state says so) and the next one late by the stall.
    let late = st.late_ms.unwrap_or(f64::NAN);
    if (st.lasted_ms - late).abs() > 2.0 {
        let states = tests::mcap_messages(&stack.out.path().join("run.mcap"), "arm/plant/state").unwrap();
        let next = states
            .iter()
            .find(|v| tests::field(v, "tick") == st.after_tick + 2)
            .map(|v| tests::field(v, "lateness_ns"));
        let next_ms = next.map_or(f64::NAN, |ns| ns as f64 / 1e6);
        assert!(
            late < 1.0 && (st.lasted_ms - next_ms).abs() <= 3.0,
            "{st:?}: the tick after that one {next_ms} ms late"
        );
    }
    for other in s.plant_stalls.iter().filter(|st| !st.stopped) {
        assert!(other.lasted_ms > 20.0 && other.resumed, "{other:?}");
    }
    let sv = s.services.unwrap();
    assert_eq!((sv.state.sent, sv.state.received, sv.command.received), (3000, 3000, 3000));
    stack.assert_clean();
}

/// The whole stderr line that contains `needle`.
fn out_line(stderr: &str, needle: &str) -> String {
    stderr
        .lines()
        .find(|l| l.contains(needle))
        .unwrap_or_else(|| panic!("no line with {needle:?} in:\n{stderr}"))
        .to_owned()
}

/// θ̂ and the tick of the checkpoint a restarted controller says it resumed from:
/// "controller: resuming: θ̂ = V from the gate's checkpoint (last command at tick T, …)".
fn checkpoint_of(line: &str) -> (f64, u64) {
    let after = |key: &str| line.split(key).nth(1).and_then(|t| t.split([' ', ',']).next()).unwrap_or("");
    let theta = after("θ̂ = ").parse().unwrap_or_else(|_| panic!("no θ̂ in {line}"));
    let tick = after("at tick ").parse().unwrap_or_else(|_| panic!("no tick in {line}"));
    (theta, tick)
}

/// One cause per run, the same words in `summary.json`, the report's first line and the
/// launcher's last line: `victim` gets `signal` in a realtime run; the cause names it
/// and says `how`, seen by `seen_by`. The launcher's stop that follows is no
/// interruption, and what the others did because of it is no second cause.
fn one_cause_is_named_everywhere(tag: &str, victim: &str, signal: i32, how: &str, seen_by: &str) {
    one_cause_in(&["--duration", "10"], tag, victim, signal, how, seen_by);
}

fn one_cause_in(args: &[&str], tag: &str, victim: &str, signal: i32, how: &str, seen_by: &str) {
    let stack = Stack::new(tag).unwrap().builtin_plant().args(args.iter().copied());
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: t", BOUND).unwrap();
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(pid_of(&stack, victim), signal) };
    let out = running.wait(BOUND).unwrap();
    out.expect_code(1, &format!("launcher after signal {signal} to the {victim}"));
    let last = out.stderr.lines().rfind(|l| l.starts_with("arm run:")).unwrap_or_default().to_owned();
    let first = out.stdout.lines().next().unwrap_or_default().to_owned();
    let run = stack.finish(out);
    let s = run.summary.expect("summary.json");
    let c = s.cause.as_ref().unwrap_or_else(|| panic!("no cause in summary.json: {s:?}\n{}", run.outcome.stderr));
    assert_eq!((c.process.as_str(), c.seen_by.as_str()), (victim, seen_by), "{c:?}\n{}", run.outcome.stderr);
    assert!(c.how.starts_with(how), "{c:?}");
    assert!(!s.interrupted, "the launcher's stop after the {victim}'s {signal} is no interruption");
    assert_eq!(s.incomplete, None, "a consequence is not a cause: {c:?}");
    assert_eq!(first, format!("CAUSE        {} (seen by the {})", c.words(), c.seen_by), "the report's first line");
    assert!(last.contains(&c.words()), "the launcher's last line: {last}\n{}", run.outcome.stderr);
    assert!(!run.outcome.stderr.contains("monitor died"), "{}", run.outcome.stderr);
    stack.assert_clean();
}

#[test]
fn a_killed_plant_is_the_named_cause() {
    one_cause_is_named_everywhere("causep", "plant", libc::SIGKILL, "died (killed by signal 9 (KILL))", "launcher");
}

#[test]
fn a_killed_controller_is_the_named_cause() {
    one_cause_is_named_everywhere(
        "causec",
        "controller",
        libc::SIGKILL,
        "died (killed by signal 9 (KILL))",
        "launcher",
    );
}

#[test]
fn a_killed_gate_is_the_named_cause() {
    one_cause_is_named_everywhere("causeg", "gate", libc::SIGKILL, "died (killed by signal 9 (KILL))", "launcher");
}

#[test]
fn a_stopped_controller_is_the_named_cause() {
    one_cause_is_named_everywhere("causesc", "controller", libc::SIGSTOP, "stalled: no progress for", "plant");
}

#[test]
fn a_stopped_gate_is_the_named_cause() {
    one_cause_is_named_everywhere("causesg", "gate", libc::SIGSTOP, "stalled: no progress for", "plant");
}

/// A plant held stopped: no other process can judge it (the controller and the gate only
/// wait for states). The launcher, which sees its children's `/proc` state, names it after
/// 1 s and stops the run; the plant takes its TERM once the launcher resumes it.
#[test]
fn a_held_plant_is_the_named_cause() {
    one_cause_is_named_everywhere("causehp", "plant", libc::SIGSTOP, "stalled: stopped for 1.0 s", "launcher");
}

#[test]
fn a_held_monitor_is_the_named_cause() {
    one_cause_is_named_everywhere("causehm", "monitor", libc::SIGSTOP, "stalled: stopped for 1.0 s", "launcher");
}

/// The stepped clock has no deadline, so a slow gate is waited for; a stopped one (its
/// process seen stopped for half a second) is a stall the plant names, with the fault
/// record, long before the 10 s step timeout.
#[test]
fn a_stopped_gate_in_the_stepped_clock_is_the_named_cause() {
    let args = ["--clock", "stepped", "--duration", "600"];
    one_cause_in(&args, "causestg", "gate", libc::SIGSTOP, "stalled: no progress for", "plant");
}

#[test]
fn a_stopped_controller_in_the_stepped_clock_is_the_named_cause() {
    let args = ["--clock", "stepped", "--duration", "600"];
    one_cause_in(&args, "causestc", "controller", libc::SIGSTOP, "stalled: no progress for", "plant");
}
