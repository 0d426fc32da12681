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

/// The realtime simulated arm switches each torque when its actuation arrives, so a
/// realtime run is the reference with the transport delay it measured: the in-process
/// run with that delay (`sim --actuation-delay-us`, the run's own state → plant p50) has
/// the same events and settling, and the one-sample hold (1 000 µs, what a zero-order
/// hold from the next tick would give) is far off.
#[test]
fn a_realtime_run_is_the_reference_with_its_measured_delay() {
    let stack = Stack::new("rtdelay").unwrap().builtin_plant().args(["--duration", "5"]);
    let run = stack.run(BOUND).unwrap();
    run.outcome.expect_code(0, "realtime stack");
    let s = run.summary.unwrap();
    let p50 = s.realtime.as_ref().and_then(|r| r.latency_state_to_plant_us.p50_us).expect("a measured delay");
    let delayed = |us: f64| reference(&["--duration", "5", "--actuation-delay-us", &format!("{us:.1}")]).unwrap().0;
    let (measured, one_sample) = (delayed(p50), delayed(1000.0));
    let off = |r: &tests::Summary| (s.events as f64 - r.events as f64).abs();
    // The delay is a distribution, not the one p50: on a loaded machine its spread moves
    // the event count by several per cent (a 6 % gap was seen beside a second suite).
    // What sets the realtime arm apart is where it switches the torque: its count is
    // near the measured-delay reference, and nearer to it than to the next-tick hold.
    // (Twice as near was asked once; a quiet soak run gave 246 events against 258 and
    // 225: the two references are only ~13 % apart, and the spread is a few per cent.)
    assert!(
        off(&measured) <= 0.10 * measured.events as f64,
        "{} events; the reference with {p50:.0} µs of delay {}",
        s.events,
        measured.events
    );
    assert!(
        off(&measured) < off(&one_sample),
        "{} events: the {p50:.0} µs reference has {}, the one-sample one {}",
        s.events,
        measured.events,
        one_sample.events
    );
    let (a, b) = (s.settling_time_s, measured.settling_time_s);
    for (band, x, y) in [("2°", a.deg2, b.deg2), ("1°", a.deg1, b.deg1)] {
        let (x, y) = (x.expect("settled"), y.expect("settled"));
        assert!((x - y).abs() <= 0.01, "|z1| < {band} at {x} s, the reference with the measured delay at {y} s");
    }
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
