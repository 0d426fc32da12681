use std::time::Duration;

use tests::{events_rows, mcap_counts, reference, Stack};

const BOUND: Duration = Duration::from_secs(120);

/// The stepped stack's trace and summary must be the `sim` reference's, bit for bit: a
/// check of the simulated arm, so it always runs the built-in plant (`sim_plant_*`).
fn equals_reference(tag: &str, config: &str, extra: &[&str]) -> (tests::Summary, String) {
    let mut args = vec!["--config", config];
    args.extend_from_slice(extra);
    let (expected, expected_trace) = reference(&args).unwrap();
    let stack = Stack::new(tag)
        .unwrap()
        .builtin_plant()
        .args(["--clock", "stepped", "--config", config])
        .args(extra.iter().copied());
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "stepped stack");
    let mut got = run.summary.expect("the monitor wrote summary.json");
    let services = got.services.take().expect("the monitor reports its services");
    assert!(got.manifest.take().is_some_and(|m| m.clock == "stepped"), "the summary carries the run's manifest");
    assert_eq!(got, expected, "stack summary differs from the sim reference");
    let trace = std::fs::read_to_string(&run.trace_path).unwrap();
    assert_eq!(trace.lines().count() as u64, expected.ticks + 1);
    if trace != expected_trace {
        let (line, (a, b)) = trace.lines().zip(expected_trace.lines()).enumerate().find(|(_, (a, b))| a != b).unwrap();
        panic!("trace differs from the reference at line {}:\n stack {a}\n   sim {b}", line + 1);
    }
    // Nothing is lost in stepped mode, and the saving is real traffic not sent.
    assert_eq!(services.state.sent, expected.ticks);
    assert_eq!(services.state.lost + services.command.lost + services.actuation.lost, 0);
    assert_eq!(services.command.received, expected.ticks);
    assert_eq!(services.actuation.received, expected.events);
    assert_eq!(services.actuation_received_by_plant, Some(expected.events));
    // The records: the MCAP file holds what the monitor received, events.csv one row per event.
    let counts = mcap_counts(&stack.out.path().join("run.mcap")).unwrap();
    assert_eq!(counts.get("arm/plant/state").copied(), Some(services.state.received));
    assert_eq!(counts.get("arm/controller/command").copied(), Some(services.command.received));
    assert_eq!(counts.get("arm/gate/actuation").copied(), Some(services.actuation.received));
    let events = events_rows(&stack.out.path().join("events.csv")).unwrap();
    assert_eq!(events.len() as u64, expected.events);
    assert!(events.iter().enumerate().all(|(i, e)| e.event_index == i as u64));
    stack.assert_clean();
    (expected, expected_trace)
}

#[test]
fn sim_plant_tc3_equals_the_reference() {
    let (s, _) = equals_reference("steptc3", "config/paper-tc3.toml", &[]);
    assert_eq!(s.saturation, None, "the paper's actuator has no limit");
}

/// With a torque limit (the XM540 scenario's 10.6 N·m, started at q = 2 rad so ψ lies
/// beyond it for a while), the stack still equals the reference, the gate sends only
/// torques the actuator can hold, and the summary counts the saturated ticks.
#[test]
fn sim_plant_saturated_at_the_torque_limit_equals_the_reference() {
    let (s, trace) = equals_reference("stepsat", "config/dynamixel-xm540.toml", &["--duration", "3", "--q0", "2.0"]);
    let sat = s.saturation.expect("a torque limit is reported");
    assert_eq!(sat.limit_nm, 10.6);
    let mut rows = csv::Reader::from_reader(trace.as_bytes());
    let header = rows.headers().unwrap().clone();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let (psi, u, event) = (col("psi_nm"), col("u_nm"), col("event"));
    let (mut beyond, mut pinned_events) = (0, 0);
    for row in rows.records() {
        let row = row.unwrap();
        let (p, u, e): (f64, f64, bool) = (row[psi].parse().unwrap(), row[u].parse().unwrap(), &row[event] == "1");
        assert!(u.abs() <= 10.6, "u = {u} N·m beyond the limit");
        if p.abs() > 10.6 {
            beyond += 1;
            pinned_events += u64::from(e);
        }
    }
    assert_eq!(sat.saturated_ticks, beyond, "every tick with |ψ| beyond the limit is counted");
    assert!(beyond > 100, "the scenario saturates: {beyond} ticks");
    // Pinned at the limit, the gate does not fire every tick: an event changes the actuator.
    assert!(pinned_events * 10 < beyond, "{pinned_events} events in {beyond} saturated ticks");
}

#[test]
fn sim_plant_fixed_threshold_equals_the_reference() {
    equals_reference("stepfix", "config/fixed-threshold.toml", &[]);
}

/// Two stacks at once in two domains: each equals its own reference, so neither saw the other.
#[test]
fn sim_plant_two_domains_do_not_cross_talk() {
    let a = Stack::new("crossa").unwrap().builtin_plant().args([
        "--clock",
        "stepped",
        "--config",
        "config/paper-tc3.toml",
        "--duration",
        "5",
    ]);
    let b = Stack::new("crossb").unwrap().builtin_plant().args([
        "--clock",
        "stepped",
        "--config",
        "config/paper-tc6.toml",
        "--duration",
        "4",
    ]);
    let (ra, rb) = (a.spawn().unwrap(), b.spawn().unwrap());
    let (ra, rb) = (a.finish(ra.wait(BOUND).unwrap()), b.finish(rb.wait(BOUND).unwrap()));
    ra.outcome.expect_code(0, "stack A");
    rb.outcome.expect_code(0, "stack B");
    for (run, config, duration) in [(ra, "config/paper-tc3.toml", "5"), (rb, "config/paper-tc6.toml", "4")] {
        let (expected, expected_trace) = reference(&["--config", config, "--duration", duration]).unwrap();
        let mut got = run.summary.unwrap();
        let services = got.services.take().unwrap();
        assert_eq!(services.state.received, expected.ticks, "{config}: a stack received another's samples");
        // Each stack's manifest names its own scenario file.
        assert!(got.manifest.take().is_some_and(|m| m.scenario_file == config), "{config}: the manifest");
        assert_eq!(got, expected, "{config}");
        assert_eq!(std::fs::read_to_string(&run.trace_path).unwrap(), expected_trace, "{config}");
    }
    a.assert_clean();
    b.assert_clean();
}

/// The start-up cannot lose a reader's samples: many short stepped runs, two at a time
/// (the start-up race between a new writer and a waiting reader is likeliest when the
/// run is over in milliseconds), and in every one each state, command and actuation the
/// writers sent reached the monitor, end markers included.
#[test]
fn many_short_stepped_runs_deliver_every_sample_to_the_monitor() {
    const RUNS: usize = 16;
    let one = |i: usize| {
        let stack =
            Stack::new(&format!("short{i}")).unwrap().builtin_plant().args(["--clock", "stepped", "--duration", "0.2"]);
        let run = stack.run(BOUND).unwrap();
        run.outcome.expect_code(0, &format!("short stepped run {i}"));
        let s = run.summary.expect("the monitor wrote summary.json");
        let sv = s.services.expect("the monitor reports its services");
        assert!(s.incomplete.is_none(), "run {i}: {:?}", s.incomplete);
        assert_eq!((sv.state.sent, sv.state.received), (200, 200), "run {i}: states {:?}", sv.state);
        assert_eq!((sv.command.sent, sv.command.received), (200, 200), "run {i}: commands {:?}", sv.command);
        assert_eq!(sv.actuation.received, sv.actuation.sent, "run {i}: actuations {:?}", sv.actuation);
        assert_eq!(sv.actuation_received_by_plant, Some(sv.actuation.sent), "run {i}: the plant's end marker");
        assert_eq!(sv.state.lost + sv.command.lost + sv.actuation.lost, 0, "run {i}");
        stack.assert_clean();
    };
    std::thread::scope(|scope| {
        for lane in 0..2 {
            scope.spawn(move || (lane..RUNS).step_by(2).for_each(one));
        }
    });
}

/// A moves reference (config/moves.toml, three minimum-jerk moves with holds) through the
/// four processes equals `arm sim` bit for bit, its per-move figures included.
#[test]
fn sim_plant_moves_equal_the_reference() {
    let (s, _) = equals_reference("stepmoves", "config/moves.toml", &[]);
    let targets: Vec<f64> = s.moves.iter().map(|m| m.target_rad).collect();
    assert_eq!(targets.len(), 3, "the three moves: {targets:?}");
    for (got, want) in targets.iter().zip([1.0, -0.5, 0.3]) {
        assert!((got - want).abs() < 1e-12, "{targets:?}");
    }
}
