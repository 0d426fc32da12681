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
    // |z1| settles as in the reference (the realtime plant applies u one sample later).
    let (r, _) = reference(&["--duration", "5"]).unwrap();
    let (ours, theirs) = (s.settling_time_s.deg2.unwrap(), r.settling_time_s.deg2.unwrap());
    assert!(ours < 6.0 && (ours - theirs).abs() < 0.2, "settled into 2° at {ours} s, reference {theirs} s");
    let rt = s.realtime.expect("realtime figures");
    assert_eq!(rt.tick_jitter_us.samples, 5000);
    assert_eq!(rt.latency_state_to_actuation_us.samples, s.events);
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
