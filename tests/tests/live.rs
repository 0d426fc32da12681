//! Live trajectories: `arm goto` and `arm follow` post to a running stack, the controller
//! answers by its rules, the records hold the answers and `arm replay` reproduces the run.

use std::process::Command;
use std::time::Duration;

use protocol::live::Refusal;
use tests::{root, Outcome, Spawned, Stack};

const BOUND: Duration = Duration::from_secs(60);

/// `arm ARGS…` (a post, a replay), bounded.
fn arm(args: &[&str]) -> Outcome {
    tests::arm(args, BOUND).unwrap()
}

/// A realtime run of `duration` s, started and running (its monitor's first live line).
fn running(tag: &str, duration: &str) -> (Stack, Spawned) {
    let stack = Stack::new(tag).unwrap().builtin_plant().args(["--duration", duration]);
    let mut run = stack.spawn().unwrap();
    run.wait_for_stderr("monitor: t", Duration::from_secs(30)).unwrap();
    (stack, run)
}

fn summary(stack: &Stack) -> monitor::Summary {
    let text = std::fs::read_to_string(stack.out.path().join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary.json parses")
}

/// y_d of every row before `tick` is the scenario's sine (the trace's exact decimals).
fn assert_sine_until(rows: &[monitor::records::TickRecord], tick: usize) {
    for (k, r) in rows.iter().enumerate().take(tick) {
        let want = 0.72 * r.t_s.sin();
        assert!((r.yd_rad - want).abs() < 1e-12, "tick {k}: y_d = {} but the sine gives {want}", r.yd_rad);
    }
}

#[test]
fn a_goto_changes_the_target_smoothly_and_the_run_replays_identically() {
    let (stack, run) = running("live", "5");
    let d = stack.domain.clone();
    let out = arm(&["goto", "0.5", "--in", "1.5", "--domain", &d]);
    out.expect_code(0, "the post");
    assert!(out.stdout.starts_with("accepted at tick "), "{}", out.stdout);
    run.wait(BOUND).unwrap().expect_code(0, "the run");

    let s = summary(&stack);
    let posts = s.posts.as_ref().expect("the summary counts the posts");
    assert_eq!((posts.accepted, posts.refused.len(), posts.unread), (1, 0, 0), "{posts:?}");
    assert_eq!(s.moves.len(), 1, "the post is one move: {:?}", s.moves);
    assert_eq!(s.moves[0].target_rad, 0.5);

    let rec = replay::Recorded::read(stack.out.path()).unwrap();
    assert_eq!(rec.notices.len(), 1, "the answer is in run.mcap");
    let n = rec.notices[0].sample;
    let rows = tests::trace_rows(&stack.out.path().join("trace.csv")).unwrap();
    assert_sine_until(&rows, n.tick as usize);
    // From the post on: no jump of y_d (its rate is at most ~1 rad/s here: 1 mrad a tick),
    // at the target once reached and held.
    for w in rows.windows(2) {
        assert!(
            (w[1].yd_rad - w[0].yd_rad).abs() < 2e-3,
            "y_d jumps at t = {}: {} → {}",
            w[1].t_s,
            w[0].yd_rad,
            w[1].yd_rad
        );
    }
    for r in rows.iter().filter(|r| r.t_s >= n.end_s) {
        assert!((r.yd_rad - 0.5).abs() < 1e-12 && r.yd_dot_rad_s.abs() < 1e-12, "held at t = {}: {r:?}", r.t_s);
    }
    let out = arm(&["replay", stack.out.path().to_str().unwrap()]);
    assert!(matches!(out.code(), Some(0 | 3)), "{}\n{}", out.stdout, out.stderr);
    assert!(out.stdout.contains("identical") && out.stdout.contains("1 live posts answered again"), "{}", out.stdout);
    // A fork before the post answers it again at its tick: y_d is the run's, row for row.
    // With the sine changed, y_d is the new sine until the post and the post's after it.
    let dir = stack.out.path().to_str().unwrap();
    let (same, changed) = (stack.out.path().join("fork-same"), stack.out.path().join("fork-changed"));
    arm(&["replay", dir, "--fork-at", "0.5", "--out", same.to_str().unwrap()]).expect_code(0, "the fork");
    let forked = tests::trace_rows(&same.join("trace.csv")).unwrap();
    assert_eq!(forked.len(), rows.len());
    for (f, r) in forked.iter().zip(&rows) {
        assert_eq!(f.yd_rad.to_bits(), r.yd_rad.to_bits(), "the fork's y_d at t = {}", r.t_s);
    }
    let set = ["--set", "reference.amplitude_rad=0.3", "--out", changed.to_str().unwrap()];
    arm(&[&["replay", dir, "--fork-at", "0.5"][..], &set].concat()).expect_code(0, "the changed fork");
    let forked = tests::trace_rows(&changed.join("trace.csv")).unwrap();
    let at = |t: f64| forked.iter().find(|r| r.t_s >= t).map(|r| r.yd_rad).unwrap_or(f64::NAN);
    assert!((at(0.6) - 0.3 * 0.6f64.sin()).abs() < 1e-9, "the new sine after the fork: {}", at(0.6));
    assert!((at(n.end_s + 0.5) - 0.5).abs() < 1e-12, "the post's target after it: {}", at(n.end_s + 0.5));
    stack.assert_clean();
}

/// Each kind of bad post is refused by its rule (exit 2, the rule's name) and leaves the
/// reference as it was; then a flood, of which only the first post can be taken, and a
/// second writer while the flood's trajectory is in progress.
#[test]
fn bad_posts_and_a_flood_are_refused_by_rule_and_the_reference_is_kept() {
    let (stack, run) = running("livebad", "6");
    let d = stack.domain.clone();
    let dir = tempfile::tempdir().unwrap();
    let many = dir.path().join("many.csv");
    let rows: String = (1..=17).map(|i| format!("{},0.1\n", i as f64 * 0.1)).collect();
    std::fs::write(&many, format!("t_s,q_rad\n{rows}")).unwrap();
    let moving = dir.path().join("moving.csv");
    std::fs::write(&moving, "t_s,q_rad,q_dot_rad_s,q_ddot_rad_s2\n1.0,0.3,0.5,0.0\n").unwrap();
    let (many, moving) = (many.to_str().unwrap(), moving.to_str().unwrap());
    let bad: [(&[&str], Refusal); 6] = [
        (&["goto", "NaN", "--in", "1"], Refusal::NonFinite),
        (&["goto", "0.3", "--in", "0"], Refusal::TimesNotIncreasing),
        (&["goto", "0.3", "--in", "1", "--at", "0.01"], Refusal::InThePast),
        (&["goto", "9", "--in", "1"], Refusal::OutOfLimits),
        (&["follow", many], Refusal::PointCount),
        (&["follow", moving], Refusal::NotAtRest),
    ];
    for (args, why) in bad {
        let out = arm(&[args, &["--domain", &d]].concat());
        out.expect_code(2, &format!("{args:?} refused"));
        assert!(out.stdout.contains(&format!(": {}: ", why.name())), "{args:?}: {}", out.stdout);
    }
    let out = arm(&["goto", "0.2", "--in", "2", "--repeat", "2000", "--rate-hz", "10000", "--domain", &d]);
    out.expect_code(2, "the flood");
    assert!(out.stdout.contains("1 accepted") && out.stdout.contains("too-often"), "{}", out.stdout);
    assert!(out.stdout.contains(" 0 unaccounted"), "every post answered or counted lost: {}", out.stdout);
    let out = arm(&["goto", "-0.2", "--in", "1", "--domain", &d]);
    out.expect_code(2, "a second writer");
    assert!(out.stdout.contains(": second-writer: "), "{}", out.stdout);
    run.wait(BOUND).unwrap().expect_code(0, "the run");

    let s = summary(&stack);
    let posts = s.posts.expect("the summary counts the posts");
    assert_eq!(posts.accepted, 1, "{posts:?}");
    for r in [Refusal::NonFinite, Refusal::TimesNotIncreasing, Refusal::InThePast, Refusal::OutOfLimits] {
        assert_eq!(posts.refused.get(r.name()), Some(&1), "{posts:?}");
    }
    for r in [Refusal::PointCount, Refusal::NotAtRest, Refusal::SecondWriter] {
        assert_eq!(posts.refused.get(r.name()), Some(&1), "{posts:?}");
    }
    let flood = posts.refused.get(Refusal::TooOften.name()).copied().unwrap_or(0);
    assert_eq!(1 + flood + posts.unread, 2000, "the flood's posts: answered or lost, {posts:?}");
    // The reference was the sine until the one accepted post.
    let rec = replay::Recorded::read(stack.out.path()).unwrap();
    let first = rec.notices.iter().find(|n| n.sample.verdict == 0).expect("the accepted post");
    assert_sine_until(&tests::trace_rows(&stack.out.path().join("trace.csv")).unwrap(), first.sample.tick as usize);
    let out = arm(&["replay", stack.out.path().to_str().unwrap()]);
    assert!(matches!(out.code(), Some(0 | 3)), "{}\n{}", out.stdout, out.stderr);
    assert!(out.stdout.contains("identical"), "{}", out.stdout);
    stack.assert_clean();
}

#[test]
fn a_post_to_a_domain_without_a_stack_says_so_and_leaves_nothing() {
    let d = tests::unique_domain("livenone");
    let out = arm(&["goto", "0.5", "--in", "1", "--domain", &d]);
    out.expect_code(1, "no stack");
    assert!(out.stderr.contains("no controller is running in domain"), "{}", out.stderr);
    assert!(tests::shm_leftovers(&d).is_empty(), "{:?}", tests::shm_leftovers(&d));
}

/// The example Python poster (the iceoryx2 Python bindings, `arm_stack.py`'s layouts)
/// changes the target of a running stack as `arm goto` does.
#[test]
fn a_python_poster_changes_the_target_through_the_bindings() {
    let python = tests::python().unwrap();
    let (stack, run) = running("livepy", "4");
    let mut cmd = Command::new(python);
    cmd.arg(root().join("examples/python/post_trajectory.py"))
        .args(["--domain", &stack.domain, "--to", "0.4", "--in", "1"])
        .current_dir(root());
    let out = Spawned::spawn(cmd).unwrap().wait(BOUND).unwrap();
    out.expect_code(0, "the Python post");
    assert!(out.stdout.starts_with("accepted at tick "), "{}\n{}", out.stdout, out.stderr);
    run.wait(BOUND).unwrap().expect_code(0, "the run");
    let s = summary(&stack);
    assert_eq!(s.posts.map(|p| p.accepted), Some(1));
    assert_eq!(s.moves.iter().map(|m| m.target_rad).collect::<Vec<_>>(), [0.4]);
    stack.assert_clean();
}
