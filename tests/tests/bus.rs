//! Several joints on one bus: a chain scenario (`[[joints]]`) launched by `arm run` as one
//! controller, gate and monitor for every joint and one bus host (`plant-dynamixel-bus`),
//! over simulated joints and over the emulated chain of servos (`dxl-emulator`) on one
//! pseudo-terminal.

use std::path::{Path, PathBuf};
use std::time::Duration;

use tests::{binaries, processes_in_domain, reference, shm_leftovers, BusEnd, EmulatorEnd, Stack, StackRun, Summary};

const BOUND: Duration = Duration::from_secs(90);

/// The bus host over the emulated chain, with the wider bus budget the one-servo tests
/// give their driver (a pseudo-terminal crosses a kernel worker that a real bus does not).
/// The emulator writes its end (`--end-json`) there.
fn chain_plant_cmd(emulator_args: &str, end_json: &Path) -> String {
    let bin = binaries().unwrap();
    format!(
        "{} {emulator_args} --end-json {} --run {} --reply-timeout-ms 20 --retries 7",
        bin.join("dxl-emulator").display(),
        end_json.display(),
        bin.join("plant-dynamixel-bus").display()
    )
}

/// Where [`on_emulated_chain`]'s emulator writes its end.
fn emulator_end_file(stack: &Stack) -> PathBuf {
    stack.out.path().join("emulator-end.json")
}

/// `stack` run as the chain `config` for `seconds` over the emulated chain with
/// `emulator_args`.
fn on_emulated_chain(stack: Stack, emulator_args: &str, config: &str, seconds: &str) -> Stack {
    let cmd = chain_plant_cmd(emulator_args, &emulator_end_file(&stack));
    stack.plant(cmd).args(["--config", config, "--duration", seconds])
}

fn joint_dir(stack: &Stack, id: u8) -> PathBuf {
    stack.out.path().join(format!("joint-{id}"))
}

/// Joint `id`'s summary; a panic with the chain's stderr when there is none.
fn summary_of(stack: &Stack, run: &StackRun, id: u8) -> Summary {
    let path = joint_dir(stack, id).join("summary.json");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}; the chain said:\n{}", path.display(), run.outcome.stderr));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn bus_report(stack: &Stack) -> BusEnd {
    tests::bus_end(stack.out.path()).unwrap()
}

/// Nothing left of any joint's domain: no process, no iceoryx2 file.
fn assert_chain_clean(stack: &Stack, ids: &[u8]) {
    for id in ids {
        let domain = format!("{}-j{id}", stack.domain);
        let procs = processes_in_domain(&domain);
        assert!(procs.is_empty(), "processes left running in {domain}: {procs:?}");
        let files = shm_leftovers(&domain);
        assert!(files.is_empty(), "iceoryx2 files left for {domain}: {files:?}");
    }
}

/// A chain file in the run's directory: `config` with its text changed by `edit`.
fn chain_file(stack: &Stack, config: &str, edit: impl Fn(String) -> String) -> String {
    let text = std::fs::read_to_string(tests::root().join(config)).unwrap();
    let path: PathBuf = stack.out.path().join("chain.toml");
    std::fs::write(&path, edit(text)).unwrap();
    path.display().to_string()
}

/// Over the rows of a trace from `t0_s` on: the RMS of z1, degrees, and the share of
/// ticks with |z1| < 2°.
fn z1_after(trace: &std::path::Path, t0_s: f64) -> (f64, f64) {
    let rows = tests::trace_rows(trace).unwrap();
    let (mut n, mut sq, mut inside) = (0u32, 0.0, 0u32);
    for row in rows.iter().filter(|row| row.t_s >= t0_s) {
        let z = row.z1_rad.to_degrees();
        (n, sq, inside) = (n + 1, sq + z * z, inside + u32::from(z.abs() < 2.0));
    }
    assert!(n > 0, "{}: no tick from {t0_s} s on", trace.display());
    ((sq / f64::from(n)).sqrt(), f64::from(inside) / f64::from(n))
}

/// The emulator's count of Sync Writes that carried servo `id`'s Goal Current.
fn emulated_sync_writes(stack: &Stack, id: u8) -> u64 {
    let end = EmulatorEnd::read(&emulator_end_file(stack)).unwrap();
    end.servo(id).unwrap().counts.sync_goal_writes
}

/// `arm replay ARGS…` from the workspace, bounded.
fn replay(dir: &Path) -> tests::Outcome {
    tests::arm(&["replay", dir.to_str().unwrap()], BOUND).unwrap()
}

/// The chain ran four processes, whatever the joints: one controller, one gate, one
/// monitor and the bus host (each stack process says its CPU time once, at its exit; one
/// stack per joint made 3N + 1). Counted by the words each says, not by whole lines: two
/// processes that end together may interleave their lines on the shared stderr.
fn assert_one_process_per_role(stderr: &str) {
    assert_eq!(stderr.matches(": cpu ").count(), 4, "the processes that said their CPU time:\n{stderr}");
}

/// Stepped, the chain `config` of simulated joints `ids` through one controller, gate
/// and monitor for all and the bus host: each joint equals `arm sim` of its own scenario
/// bit for bit, the summary and every row of the trace. The joints differ (their own
/// initial state or Tc), so one joint run N times would not pass.
fn stepped_chain_equals_one_sim_run_per_joint(stack: Stack, config: &str, ids: &[u8]) -> Stack {
    let stack = stack.builtin_plant().args(["--clock", "stepped", "--config", config, "--duration", "2"]);
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "a stepped chain of simulated joints");
    let mut traces = Vec::new();
    for &id in ids {
        let scenario = joint_dir(&stack, id).join("scenario.toml");
        let (expected, expected_trace) = reference(&["--config", &scenario.display().to_string()]).unwrap();
        let mut got = summary_of(&stack, &run, id);
        let services = got.services.take().expect("services");
        got.manifest = None;
        assert_eq!(got, expected, "joint {id}'s summary differs from its sim reference");
        let trace = std::fs::read_to_string(joint_dir(&stack, id).join("trace.csv")).unwrap();
        assert!(trace == expected_trace, "joint {id}'s trace differs from its sim reference");
        assert_eq!((services.state.sent, services.actuation.received), (expected.ticks, expected.events));
        assert!(!traces.contains(&trace), "joint {id} has a scenario of its own");
        traces.push(trace);
        assert!(run.outcome.stdout.contains(&format!("(id {id}): ")), "joint {id}'s report:\n{}", run.outcome.stdout);
    }
    assert_one_process_per_role(&run.outcome.stderr);
    assert_chain_clean(&stack, ids);
    stack
}

#[test]
fn a_stepped_chain_of_simulated_joints_equals_one_sim_run_per_joint() {
    let stack = Stack::new("chainsim").unwrap();
    let stack = stepped_chain_equals_one_sim_run_per_joint(stack, "config/chain-sim.toml", &[1, 2]);
    // A joint's records replay on their own, through the law and the gate, bit for bit.
    let out = replay(&joint_dir(&stack, 2));
    assert_eq!(out.code(), Some(0), "{}\n{}", out.stdout, out.stderr);
    assert!(out.stdout.contains("identical: 2000 commands"), "{}", out.stdout);
}

/// Four simulated joints, each with a scenario of its own, in one process per role.
#[test]
fn a_stepped_chain_of_four_simulated_joints_equals_four_sim_runs() {
    let stack = Stack::new("chainsim4").unwrap();
    let config = chain_file(&stack, "config/chain-sim.toml", |t| {
        t + "\n[[joints]]\nid = 3\ninitial = { q_rad = -0.5 }\n\n[[joints]]\nid = 4\ncontroller = { tc_s = 4.0 }\n"
    });
    stepped_chain_equals_one_sim_run_per_joint(stack, &config, &[1, 2, 3, 4]);
}

/// The chain file with two more joints (ids 3 and 4), in the run's directory.
fn four_joints(stack: &Stack) -> String {
    chain_file(stack, "config/chain-xm540.toml", |t| {
        t + "\n[[joints]]\nid = 3\nname = \"wrist\"\n\n[[joints]]\nid = 4\nname = \"hand\"\ninitial = { q_rad = -0.5 }\n"
    })
}

/// Realtime, `ids.len()` servos on the emulated chain for 3 s: each joint's loop closes
/// over the one bus, one Sync Read a tick serves them all, and the Sync Writes carry
/// exactly the joints whose gate had an event, counted by the bus host and by the
/// emulated servos themselves.
fn loops_close_over_one_bus(stack: Stack, config: &str, ids: &[u8]) {
    let stack = on_emulated_chain(stack, "", config, "3");
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "a 3 s run of servos on one bus");
    let bus = bus_report(&stack);
    let totals = &bus.totals;
    let mut events = 0;
    for &id in ids {
        let s = summary_of(&stack, &run, id);
        assert!(s.fault.is_none() && s.incomplete.is_none(), "joint {id}: {:?} {:?}", s.fault, s.incomplete);
        assert_eq!(s.ticks, 3000, "joint {id}");
        let b = s.bus.expect("each joint's bus counters in its summary");
        assert_eq!(b.goal_writes, s.events, "joint {id}: one goal per event, none between");
        assert!(b.goal_writes < 3000 / 2, "joint {id}: {} goals", b.goal_writes);
        // On the servo's side: each event's Goal Current, and the safe torque at the end.
        assert_eq!(emulated_sync_writes(&stack, id), s.events + 1, "joint {id}, on the servo's side");
        // Closed: over the run's second half |z1| is small. Judged by the RMS and the share
        // of ticks inside 2°, at bounds a loaded machine keeps: quiet, and beside a busy loop
        // per core by hand, 0.31–0.39° and 100 % (the plant hosts missing up to ~240
        // deadlines); in three soak runs beside the busy loops, where this test took 6 s
        // against 4.2 s quiet, 0.87–1.24° and 89–95 %. A joint whose servo fell out of
        // step with the bus (the lockstep fault of a catching-up Sync Read) had 18° and 70 %.
        let (rms_deg, inside) = z1_after(&joint_dir(&stack, id).join("trace.csv"), 1.5);
        let rt = s.realtime.unwrap_or_default();
        assert!(
            rms_deg < 2.0 && inside >= 0.80,
            "joint {id}: after 1.5 s RMS |z1| {rms_deg:.2}°, {:.1} % of ticks inside 2°; the plant host: {} \
             deadlines missed, tick lateness p99 {:?} µs max {:?} µs; the bus: {} retries, {} timeouts",
            inside * 100.0,
            rt.missed_deadlines,
            rt.tick_jitter_us.p99_us,
            rt.tick_jitter_us.max_us,
            b.retries,
            b.timeouts
        );
        events += s.events;
    }
    let n = ids.len() as u64;
    assert_eq!(totals.joints_written, events + n, "the events and each joint's safe torque: {bus:?}");
    let (reads, shared) = (totals.sync_reads, totals.shared_reads);
    // Every state is one joint's read, from a Sync Read of its own or from another joint's
    // of the same period. Four joints here shared 92–99 % of the (n - 1)·ticks reads that
    // could be, quiet and beside a CPU hog per core alike. Bounded at a quarter: a bus
    // that shared nothing fails, a late servo does not.
    assert!(reads + shared >= n * 3000, "every joint read each tick: {reads} Sync Reads, {shared} shared: {bus:?}");
    assert!(
        4 * shared >= (n - 1) * 3000,
        "one Sync Read serves several joints: {reads} Sync Reads, {shared} shared: {bus:?}"
    );
    assert_chain_clean(&stack, ids);
}

#[test]
fn two_servos_on_one_bus_close_their_loops_with_sync_writes_only_for_events() {
    loops_close_over_one_bus(Stack::new("chain2").unwrap(), "config/chain-xm540.toml", &[1, 2]);
}

#[test]
fn four_servos_on_one_bus_close_their_loops_with_sync_writes_only_for_events() {
    let stack = Stack::new("chain4rt").unwrap();
    let config = four_joints(&stack);
    loops_close_over_one_bus(stack, &config, &[1, 2, 3, 4]);
}

/// One servo of four overloads: its joint ends on that FAULT, and with the default
/// `on_joint_fault = "stop_all"` every other joint stops at its safe torque, naming it.
#[test]
fn an_overloaded_servo_faults_its_joint_and_stops_all_four() {
    let stack = Stack::new("chain4").unwrap();
    let config = four_joints(&stack);
    let stack = on_emulated_chain(stack, "--fault-id 2 --overload-at-read 800", &config, "4");
    let run = stack.run(BOUND).unwrap();
    assert_ne!(run.outcome.code(), Some(0), "a chain with a fault is no complete run");
    let err = &run.outcome.stderr;
    assert!(err.contains("overload (hardware error status 0x20)"), "{err}");
    assert!(err.contains("plant: elbow stopped:"), "{err}");
    let overloaded_ticks = summary_of(&stack, &run, 2).ticks;
    for id in [1u8, 2, 3, 4] {
        let s = summary_of(&stack, &run, id);
        // The others stop within a few ticks of the fault, not at the faulted joint's end.
        assert!(s.ticks <= overloaded_ticks + 20, "joint {id}: {} ticks, the overloaded joint {overloaded_ticks}", s.ticks);
        let f = s.fault.unwrap_or_else(|| panic!("joint {id} ended on a fault"));
        // The overloaded servo's joint failed; the others stopped with the chain, and say so.
        let kind = if id == 2 { "driver-failed" } else { "joint-stopped" };
        assert_eq!((f.kind.as_str(), f.safe_torque_nm), (kind, 0.0), "joint {id}");
        assert!(s.ticks < 4000, "joint {id} stopped early: {} ticks", s.ticks);
        if id != 2 {
            let cause = s.cause.expect("the cause").words();
            assert!(cause.contains("another joint on the bus faulted"), "joint {id}: {cause}");
        }
    }
    assert!(!err.contains("WARNING: the driver left the servo with torque on"), "{err}");
    let bus = bus_report(&stack);
    assert!(bus.first_fault.as_deref().is_some_and(|f| f.contains("elbow")), "{bus:?}");
    assert_chain_clean(&stack, &[1, 2, 3, 4]);
}

/// With `on_joint_fault = "continue"` the joint beside the overloaded one runs on to its end.
#[test]
fn with_continue_the_other_joint_runs_on_past_an_overload() {
    let stack = Stack::new("chaincont").unwrap();
    let config = chain_file(&stack, "config/chain-xm540.toml", |t| t.replace("\"stop_all\"", "\"continue\""));
    let stack = on_emulated_chain(stack, "--fault-id 2 --overload-at-read 800", &config, "3");
    let run = stack.run(BOUND).unwrap();
    let (one, two) = (summary_of(&stack, &run, 1), summary_of(&stack, &run, 2));
    assert!(one.fault.is_none() && one.ticks == 3000, "joint 1 went on: {:?}, {} ticks", one.fault, one.ticks);
    assert!(two.fault.is_some_and(|f| f.kind == "driver-failed") && two.ticks < 3000);
    assert!(run.outcome.stderr.contains("the other joints go on"), "{}", run.outcome.stderr);
    assert_chain_clean(&stack, &[1, 2]);
}

/// A pulled cable (no servo answers from the 600th read on): a dead bus, every joint at
/// its safe stop, the cause named in each.
#[test]
fn a_pulled_cable_stops_every_joint_on_a_dead_bus() {
    let stack =
        on_emulated_chain(Stack::new("chaincable").unwrap(), "--silent-from-read 600", "config/chain-xm540.toml", "3");
    let run = stack.run(BOUND).unwrap();
    assert_ne!(run.outcome.code(), Some(0));
    assert!(run.outcome.stderr.contains("the bus is dead"), "{}", run.outcome.stderr);
    // Whichever joint reads the dead bus first fails on it; the other sees the same dead
    // Sync Read or stops with the chain.
    let mut failed = 0;
    for id in [1u8, 2] {
        let s = summary_of(&stack, &run, id);
        let kind = s.fault.map(|f| f.kind).unwrap_or_default();
        assert!(["driver-failed", "joint-stopped"].contains(&kind.as_str()), "joint {id}: {kind}");
        failed += usize::from(kind == "driver-failed");
        assert!(s.ticks < 1000, "joint {id}: {} ticks", s.ticks);
    }
    assert!(failed >= 1, "a joint failed on the dead bus itself");
    assert_chain_clean(&stack, &[1, 2]);
}

/// The bus host stopped for longer than the servos' Bus Watchdog (SIGSTOP, 300 ms against
/// 100 ms): both servos stop by themselves. A Sync Write has no status to refuse with, so
/// only the host's own read of each Bus Watchdog, made after such a silence, tells it:
/// each joint ends on that fault (or stops with the chain, naming it), never "complete"
/// with its servo off.
#[test]
fn a_stalled_bus_host_finds_every_servo_stopped_by_its_watchdog() {
    let stack =
        on_emulated_chain(Stack::new("chainstall").unwrap(), "", "config/chain-xm540.toml", "6");
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: elbow: t ", BOUND).unwrap();
    let domain = format!("{}-j1", stack.domain);
    let host = tests::pid_of(&domain, "plant-dynamixel-bus").expect("the bus host runs");
    // SAFETY: kill(2) on a process this test's chain started.
    unsafe { libc::kill(host, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(300)); // the stall itself is what is tested
    unsafe { libc::kill(host, libc::SIGCONT) };
    let outcome = running.wait(BOUND).unwrap();
    assert_eq!(outcome.code(), Some(1), "{}", outcome.stderr);
    let run = stack.finish(outcome);
    let err = &run.outcome.stderr;
    assert!(err.contains("the servo's Bus Watchdog has stopped it"), "{err}");
    for id in [1u8, 2] {
        let s = summary_of(&stack, &run, id);
        let kind = s.fault.map(|f| f.kind).unwrap_or_default();
        assert!(["driver-failed", "joint-stopped"].contains(&kind.as_str()), "joint {id}: {kind}");
        assert!(s.ticks < 6000, "joint {id} stopped at the stall: {} ticks", s.ticks);
    }
    let end = EmulatorEnd::read(&emulator_end_file(&stack)).unwrap();
    assert!(end.servos.iter().all(|s| s.counts.watchdog_expiries == 1), "{end:?}");
    assert_chain_clean(&stack, &[1, 2]);
}

/// A joint whose domain is taken by a stack already running there: the chain starts no
/// process, so no joint moves and nothing is published into the other stack's domain,
/// which runs on undisturbed.
#[test]
fn a_joint_whose_stack_cannot_start_keeps_every_joint_still() {
    let stack = Stack::new("chainblk").unwrap().builtin_plant();
    let mut blocker = Stack::new("chainblk2").unwrap().builtin_plant().args(["--duration", "60"]);
    blocker.domain = format!("{}-j2", stack.domain);
    let mut running = blocker.spawn().unwrap();
    running.wait_for_stderr("monitor: t", BOUND).unwrap();
    let stack = stack.args(["--config", "config/chain-sim.toml", "--duration", "3"]);
    let run = stack.run(BOUND).unwrap();
    let err = &run.outcome.stderr;
    assert_eq!(run.outcome.code(), Some(2), "{err}");
    assert!(err.contains(&format!("--domain {} of joint 2 (id 2) is in use", blocker.domain)), "{err}");
    assert!(err.contains("no process of the chain is started and no joint moves"), "{err}");
    assert!(!err.contains("ticks published"), "no joint's plant ran: {err}");
    let one = std::fs::read_to_string(joint_dir(&stack, 1).join("summary.json")).ok();
    let ticks = one.and_then(|t| serde_json::from_str::<Summary>(&t).ok()).map_or(0, |s| s.ticks);
    assert_eq!(ticks, 0, "joint 1 never ticked: {err}");
    assert_chain_clean(&stack, &[1]);
    // The stack that held the domain was not touched: stopped now, its run is its own.
    running.signal(libc::SIGINT);
    let outcome = running.wait(BOUND).unwrap();
    let theirs = blocker.finish(outcome);
    let s = theirs.summary.expect("the other stack's summary");
    assert!(s.fault.is_none() && s.ticks > 0, "{:?} after {} ticks: {}", s.fault, s.ticks, theirs.outcome.stderr);
    blocker.assert_clean();
}

/// The shipped chain of moves: each joint follows its own list over the emulated bus, and
/// its report gives each of its moves, settled into 2° within 2·Tc.
#[test]
fn each_joint_of_a_chain_follows_its_own_moves() {
    let stack = on_emulated_chain(Stack::new("chainmoves").unwrap(), "", "config/chain-moves-xm540.toml", "10");
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "the chain of moves");
    for (id, targets) in [(1, [0.8, -0.3]), (2, [-0.6, 0.2])] {
        let s = summary_of(&stack, &run, id);
        assert_eq!(s.moves.iter().map(|m| m.target_rad).collect::<Vec<_>>(), targets, "joint {id}");
        for m in &s.moves {
            let settled = m.settling_s.deg2.unwrap_or(f64::INFINITY);
            assert!(settled <= s.settling_bound_s, "joint {id}, move to {}: {:?}", m.target_rad, m.settling_s);
        }
    }
    assert_chain_clean(&stack, &[1, 2]);
}

/// The bus host over simulated joints, joint 2's sensor reading NaN from 0.5 s on.
fn broken_sensor_bus_host() -> String {
    format!("{} --simulated --nan-from 2:0.5", binaries().unwrap().join("plant-dynamixel-bus").display())
}

/// Realtime, two simulated joints in one process per role, joint 2's sensor broken at
/// 0.5 s: joint 2 faults on its own state (its controller rejects the NaN, its plant stops
/// at the safe torque); what joint 1 does is `chain.on_joint_fault`'s.
fn a_broken_sensor(tag: &str, policy: &str) -> (Stack, StackRun) {
    let stack = Stack::new(tag).unwrap();
    let config = chain_file(&stack, "config/chain-sim.toml", |t| t.replace("\"stop_all\"", &format!("\"{policy}\"")));
    let stack = stack.plant(broken_sensor_bus_host()).args(["--config", &config, "--duration", "2"]);
    let run = stack.run(BOUND).unwrap();
    let two = summary_of(&stack, &run, 2);
    let f = two.fault.as_ref().unwrap_or_else(|| panic!("joint 2 faulted: {}", run.outcome.stderr));
    assert_eq!((f.kind.as_str(), f.tick, f.safe_torque_nm), ("state-out-of-limits", 500, 0.0), "{f:?}\n{}", run.outcome.stderr);
    assert_eq!(two.ticks, 500, "joint 2 ended at its fault");
    assert!(run.outcome.stderr.contains("controller: joint 2: rejected the state of tick 500"), "{}", run.outcome.stderr);
    assert_one_process_per_role(&run.outcome.stderr);
    assert_chain_clean(&stack, &[1, 2]);
    (stack, run)
}

#[test]
fn a_joint_whose_sensor_breaks_stops_every_joint_of_the_chain() {
    let (stack, run) = a_broken_sensor("chainnan", "stop_all");
    assert_ne!(run.outcome.code(), Some(0), "a chain with a fault is no complete run");
    let one = summary_of(&stack, &run, 1);
    let f = one.fault.unwrap_or_else(|| panic!("joint 1 stopped with the chain: {}", run.outcome.stderr));
    assert_eq!((f.kind.as_str(), f.safe_torque_nm), ("joint-stopped", 0.0), "joint 1");
    // Within a few ticks of joint 2's fault (the line learns of it at the safe torque),
    // not at its own end (2000 ticks) nor after joint 2's teardown.
    assert!(one.ticks >= 500 && one.ticks < 520, "joint 1 stopped with the chain at tick {}", one.ticks);
    assert!(one.cause.expect("joint 1's cause").words().contains("another joint on the bus faulted"));
    assert!(run.outcome.stderr.contains("plant: joint 2 stopped: fault: the joint is out of limits: q = NaN"));
}

#[test]
fn with_continue_the_other_joint_runs_on_past_a_broken_sensor() {
    let (stack, run) = a_broken_sensor("chainnanc", "continue");
    let one = summary_of(&stack, &run, 1);
    assert!(one.fault.is_none() && one.ticks == 2000, "joint 1 went on: {:?}, {} ticks", one.fault, one.ticks);
    assert!(run.outcome.stderr.contains("the other joints go on"), "{}", run.outcome.stderr);
    assert!(run.outcome.stderr.contains("arm run: joint 1 (id 1): complete"), "{}", run.outcome.stderr);
    // The joint that ran on replays on its own, its controller and gate bit for bit.
    let out = replay(&joint_dir(&stack, 1));
    assert!(matches!(out.code(), Some(0 | 3)), "{}\n{}", out.stdout, out.stderr);
    assert!(out.stdout.contains("identical: "), "{}", out.stdout);
}

/// kill -9 of the one controller of a two-joint chain: every joint's plant takes its
/// safe torque, and every joint's records name the one cause, the controller's death, as
/// the launcher saw it (and said once).
#[test]
fn a_killed_shared_controller_stops_every_joint_at_its_safe_torque() {
    let stack = Stack::new("chainkill").unwrap().builtin_plant().args(["--config", "config/chain-sim.toml", "--duration", "10"]);
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: joint 2: t ", BOUND).unwrap();
    let domain = format!("{}-j1", stack.domain);
    let controller = tests::pid_of(&domain, "controller").expect("the chain's controller");
    assert_eq!(tests::pid_of(&format!("{}-j2", stack.domain), "controller"), Some(controller), "one controller");
    // SAFETY: kill(2) on a process this test's chain started.
    unsafe { libc::kill(controller, libc::SIGKILL) };
    let outcome = running.wait(BOUND).unwrap();
    assert_eq!(outcome.code(), Some(1), "{}", outcome.stderr);
    let run = stack.finish(outcome);
    let err = &run.outcome.stderr;
    // Each joint's plant took the fault on the controller's loss and its safe torque (the
    // launcher's stop may reach the monitor before the plant's fault record does, so the
    // plant's own line is the witness): its own loop saw the loss, or (stop_all) the
    // joint that saw it first stopped it with the chain, naming the loss.
    let faults: Vec<&str> = err.lines().filter(|l| l.starts_with("plant: FAULT at tick ")).collect();
    assert_eq!(faults.len(), 2, "one fault per joint:\n{err}");
    for line in &faults {
        let own = line.ends_with("then the safe torque 0 N·m");
        let with_chain = line.contains("stopped with its chain")
            && line.ends_with("the safe torque 0 N·m and the driver's safe stop follow");
        assert!(line.contains("the controller") && (own || with_chain), "{line}");
    }
    // Both joints' loops lost the one controller at once: their faults a few ticks apart
    // (the plant judges its loop every tick, a loss within safety.stall_s = 20 ticks).
    let ticks: Vec<u64> = faults
        .iter()
        .filter_map(|l| l.strip_prefix("plant: FAULT at tick ")?.split(' ').next()?.parse().ok())
        .collect();
    assert!(ticks.len() == 2 && ticks[0].abs_diff(ticks[1]) <= 20, "the joints' fault ticks: {ticks:?}");
    for id in [1u8, 2] {
        let s = summary_of(&stack, &run, id);
        assert!(s.ticks < 10_000, "joint {id} stopped at the loss: {} ticks", s.ticks);
        let c = s.cause.unwrap_or_else(|| panic!("joint {id}'s cause: {err}"));
        assert_eq!((c.process.as_str(), c.seen_by.as_str()), ("controller", "launcher"), "joint {id}: {c:?}");
        assert!(c.how.starts_with("died (killed by signal 9 (KILL))"), "joint {id}: {c:?}");
        assert!(!s.interrupted && s.incomplete.is_none(), "joint {id}: a consequence is not a cause");
    }
    let said = err.lines().filter(|l| l.starts_with("arm run: controller died")).count();
    assert_eq!(said, 1, "the launcher names the death once:\n{err}");
    assert_chain_clean(&stack, &[1, 2]);
}

/// `arm top` lists each joint of a running chain as its own row (each joint's domain
/// registered by the launcher), running and counting its own ticks, and the launcher
/// removes every joint's entry at the end.
#[test]
fn arm_top_lists_each_joint_of_a_running_chain() {
    let bin = tests::binaries().unwrap();
    let runs = tempfile::tempdir().unwrap();
    let registry = runs.path().display().to_string();
    let stack = Stack::new("chaintop")
        .unwrap()
        .builtin_plant()
        .env(runtime::registry::DIR_ENV, &registry)
        .args(["--config", "config/chain-sim.toml", "--duration", "3"]);
    let mut running = stack.spawn().unwrap();
    running.wait_for_stderr("monitor: joint 2: t ", BOUND).unwrap();
    let top = std::process::Command::new(bin.join("arm"))
        .args(["top", "--once"])
        .env(runtime::registry::DIR_ENV, &registry)
        .output()
        .unwrap();
    let screen = String::from_utf8_lossy(&top.stdout).into_owned();
    assert!(top.status.success(), "arm top --once: {}", String::from_utf8_lossy(&top.stderr));
    for id in [1, 2] {
        let domain = format!("{}-j{id}", stack.domain);
        let row: Vec<&str> = screen
            .lines()
            .find(|l| l.split_whitespace().next() == Some(domain.as_str()))
            .unwrap_or_else(|| panic!("no row for joint {id} ({domain}):\n{screen}"))
            .split_whitespace()
            .collect();
        // DOMAIN CLOCK STATE T_S TICKS …, the scenario's words last.
        assert_eq!((row[1], row[2]), ("realtime", "running"), "joint {id}:\n{screen}");
        assert!(row[4].parse::<u64>().is_ok_and(|t| t > 0), "joint {id} counts its ticks:\n{screen}");
        let id_word = id.to_string();
        assert!(row.ends_with(&["joint", id_word.as_str()]), "joint {id}'s scenario:\n{screen}");
    }
    assert_eq!(screen.lines().filter(|l| l.contains(&stack.domain)).count(), 2, "one row per joint:\n{screen}");
    running.wait(BOUND).unwrap().expect_code(0, "the watched chain");
    let entries = runtime::registry::list(runs.path());
    assert!(entries.is_empty(), "the launcher removed every joint's entry: {entries:?}");
    assert_chain_clean(&stack, &[1, 2]);
}
