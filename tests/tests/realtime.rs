use std::time::Duration;

use tests::{reference, Stack};

const BOUND: Duration = Duration::from_secs(60);

/// 5 s at 1 kHz on the wall clock: every sample arrives, every event reaches the plant.
#[test]
fn realtime_counts_every_sample_and_tracks() {
    let stack = Stack::new("rt5").unwrap().args(["--duration", "5"]);
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "realtime stack");
    let s = run.summary.unwrap();
    let sv = s.services.unwrap();
    assert_eq!(s.ticks, 5000);
    assert_eq!((sv.state.sent, sv.state.received), (5000, 5000), "every tick's state sent and received");
    // One command per state received by the controller.
    assert_eq!((sv.command.sent, sv.command.received), (5000, 5000));
    // Events sent by the gate == actuations received by the plant == counted by the monitor.
    assert_eq!(sv.actuation.sent, s.events);
    assert_eq!(sv.actuation_received_by_plant, Some(sv.actuation.sent));
    assert_eq!(sv.actuation.received, sv.actuation.sent);
    assert_eq!(sv.state.lost + sv.command.lost + sv.actuation.lost, 0);
    assert!(s.events > 10 && s.events < 1000, "{} events", s.events);
    // |z1| settles as in the reference (the realtime plant applies u ~0.1 ms later).
    let (r, _) = reference(&["--duration", "5"]).unwrap();
    let (ours, theirs) = (s.settling_time_s.deg2.unwrap(), r.settling_time_s.deg2.unwrap());
    assert!(ours < 6.0 && (ours - theirs).abs() < 0.2, "settled into 2° at {ours} s, reference {theirs} s");
    let rt = s.realtime.expect("realtime figures");
    assert_eq!(rt.tick_jitter_us.samples, 5000);
    assert_eq!(rt.latency_state_to_actuation_us.samples, s.events);
    stack.assert_clean();
}

/// For every interval [k, k+1] in which one actuation arrived: how far the recorded state
/// at k+1 is from the arm integrated from the recorded state at k with the torque switched
/// at the actuation's arrival (the plant's own stamps: the state's publication, the
/// intake's receipt), and how far from the arm holding the old torque through the
/// interval (a switch at the next tick), in x2, rad/s.
fn switch_errors(dir: &std::path::Path) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let rec = replay::Recorded::read(dir).unwrap();
    let m = rec.manifest.as_ref().expect("the run's manifest");
    let scenario = protocol::config::RawScenario::from_toml(&m.scenario_toml).unwrap().validate().unwrap();
    let (h, sim) = (scenario.h_s(), scenario.simulation());
    let arm_at = |q_rad, q_dot_rad_s| {
        let state = plant::ArmState { q_rad, q_dot_rad_s };
        plant::Arm::with(*scenario.plant(), *scenario.disturbance(), sim.rk4_substeps, state)
    };
    let (mut at_arrival, mut held, mut offsets) = (Vec::new(), Vec::new(), Vec::new());
    for w in rec.states.windows(2) {
        let (a, b) = (&w[0].sample, &w[1].sample);
        if b.tick != a.tick + 1 || b.actuations_received != a.actuations_received + 1 || b.actuation_received_ns == 0 {
            continue;
        }
        let offset = (b.actuation_received_ns.saturating_sub(a.publish_ns) as f64 / 1e9).min(h);
        let mut switched = arm_at(a.q_rad, a.q_dot_rad_s);
        switched.step(a.t_s, offset, a.torque_applied_nm);
        let x = switched.step(a.t_s + offset, h - offset, b.torque_applied_nm);
        let y = arm_at(a.q_rad, a.q_dot_rad_s).step(a.t_s, h, a.torque_applied_nm);
        at_arrival.push((x.q_dot_rad_s - b.q_dot_rad_s).abs());
        held.push((y.q_dot_rad_s - b.q_dot_rad_s).abs());
        offsets.push(offset * 1e6);
    }
    (at_arrival, held, offsets)
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The realtime simulated arm switches each torque when its actuation arrives, not at the
/// next tick: the recorded states say so. Every interval in which an actuation arrived is
/// re-integrated from the recorded state before it (the same arm model, the scenario the
/// manifest names) with the torque switched at the actuation's recorded arrival, and
/// again with the old torque held through it. The first lands on the recorded state
/// after it; the second is off by the torque's change times the interval.
///
/// (The event count is no test of it: it moves by 10-15 % with the delay's spread, one
/// early or late threshold crossing shifting every later one. Nor is the in-process run
/// with the p50 delay: the first actuation of a run, the largest torque, arrives
/// 400-600 µs into its interval, not at the p50 of some 50 µs.)
#[test]
fn a_realtime_run_is_the_reference_with_its_measured_delay() {
    let stack = Stack::new("rtdelay").unwrap().builtin_plant().args(["--duration", "5"]);
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "realtime stack");
    let s = run.summary.unwrap();
    let (at_arrival, held, offsets) = switch_errors(stack.out.path());
    assert!(
        at_arrival.len() as u64 >= s.events / 2,
        "{} intervals with one arrival, {} events",
        at_arrival.len(),
        s.events
    );
    let (near, far) = (median(&at_arrival), median(&held));
    eprintln!(
        "{} intervals with an arrival (offset p50 {:.0} µs, first {:.0} µs): x2 off by {near:.2e} rad/s (median) switched at arrival, {far:.2e} held",
        at_arrival.len(),
        median(&offsets),
        offsets.first().copied().unwrap_or(f64::NAN)
    );
    assert!(
        near < 0.1 * far,
        "switched at arrival: {near:.2e} rad/s off the recorded states; held to the next tick: {far:.2e}"
    );
    stack.assert_clean();
}

/// Runs `config` for 2 s on the realtime stack; fails unless it exits 0 with every one of
/// its 2000 ticks and no sample lost. Returns the summary and its traffic.
fn lossless_two_seconds(tag: &str, config: &str) -> (tests::Summary, monitor::traffic::Services) {
    let stack = Stack::new(tag).unwrap().args(["--config", config, "--duration", "2"]);
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, config);
    let summary = run.summary.unwrap();
    let sv = summary.services.unwrap();
    assert_eq!(
        (summary.ticks, sv.state.lost + sv.command.lost + sv.actuation.lost),
        (2000, 0),
        "{config}: run lost samples: {sv:?}"
    );
    stack.assert_clean();
    (summary, sv)
}

/// The periodic baseline sends every tick; the relative trigger's saving is measured
/// against it on the same stack.
#[test]
fn periodic_baseline_and_the_relative_saving() {
    let (p, pv) = lossless_two_seconds("per", "config/periodic.toml");
    assert_eq!(pv.actuation.sent, p.ticks, "periodic: one actuation per tick");
    assert_eq!(pv.actuation.received, p.ticks);
    assert_eq!(p.saving_vs_periodic, 0.0);

    let (r, rv) = lossless_two_seconds("rel", "config/paper-tc3.toml");
    let measured = 1.0 - rv.actuation.sent as f64 / pv.actuation.sent as f64;
    assert!((measured - r.saving_vs_periodic).abs() < 1e-12, "{measured} vs {}", r.saving_vs_periodic);
    assert!(measured > 0.8, "the relative trigger saved only {:.1} %", 100.0 * measured);
}
