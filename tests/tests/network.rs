//! The loop across two hosts over Zenoh: two network namespaces joined by a veth pair
//! (loopback where they cannot be made, said on stderr), a domain and a launcher each,
//! a bridge on each side.

use std::time::{Duration, Instant};

use tests::net::Hosts;
use tests::{reference, Spawned, Stack};

const BOUND: Duration = Duration::from_secs(120);

/// The two launchers of a split loop: `a` runs the plant, `b` controller, gate, monitor.
fn split(hosts: &Hosts, tag: &str, args: &[&str]) -> (Stack, Stack) {
    let arm = tests::unique_domain(tag);
    let a = Stack::new(&format!("{tag}a"))
        .unwrap()
        .builtin_plant()
        .within(hosts.on('a'))
        .args(["--side", "plant", "--arm", &arm, "--listen", &hosts.endpoint()])
        .args(args.iter().copied());
    let b = Stack::new(&format!("{tag}b"))
        .unwrap()
        .within(hosts.on('b'))
        .args(["--side", "controller", "--arm", &arm, "--connect", &hosts.endpoint()])
        .args(args.iter().copied());
    (a, b)
}

fn both(a: &Stack, b: &Stack) -> (Spawned, Spawned) {
    (a.spawn().unwrap(), b.spawn().unwrap())
}

/// The split stepped run is the in-process reference bit for bit, and the link carried
/// one state per tick and one actuation per event (a tick-done per tick, apart).
#[test]
fn a_split_stepped_run_equals_the_reference_and_sends_actuations_only_on_events() {
    let hosts = Hosts::new("st").unwrap();
    let args = ["--clock", "stepped", "--config", "config/paper-tc3.toml", "--duration", "5"];
    let (expected, expected_trace) = reference(&["--config", "config/paper-tc3.toml", "--duration", "5"]).unwrap();
    let (a, b) = split(&hosts, "netst", &args);
    let (pa, pb) = both(&a, &b);
    let (ra, rb) = (pa.wait(BOUND).unwrap(), pb.wait(BOUND).unwrap());
    ra.expect_code(0, "the plant's host");
    rb.expect_code(0, "the controller's host");
    let run = b.finish(rb);
    let mut got = run.summary.expect("the monitor's summary on the controller's host");
    let services = got.services.take().expect("services");
    let link = got.link.take().expect("the bridge's link report");
    assert!(got.manifest.take().is_some(), "the controller host's summary carries the run's manifest");
    assert_eq!(got, expected, "the split run differs from the sim reference");
    let trace = std::fs::read_to_string(&run.trace_path).unwrap();
    if trace != expected_trace {
        let (line, (x, y)) = trace.lines().zip(expected_trace.lines()).enumerate().find(|(_, (x, y))| x != y).unwrap();
        panic!("trace differs from the reference at line {}:\n split {x}\n   sim {y}", line + 1);
    }
    assert_eq!(services.state.received, expected.ticks);
    assert_eq!(services.actuation_received_by_plant, Some(expected.events));
    // On the link, from the controller's host: states in, actuations and tick-dones out.
    let [state, fault, _, command, actuation, tick_done] = [0, 1, 2, 3, 4, 5];
    assert_eq!(link.received_messages[state], expected.ticks);
    assert_eq!(link.received_bytes[state], expected.ticks * protocol::messages::PLANT_STATE_BYTES);
    assert_eq!(link.sent_messages[actuation], expected.events);
    assert_eq!(link.sent_bytes[actuation], expected.events * 64);
    assert_eq!(link.sent_messages[tick_done], expected.ticks);
    assert_eq!((link.received_messages[fault], link.sent_messages[command], link.refused), (0, 0, 0));
    assert!(
        expected.events * 10 < expected.ticks,
        "the trigger saves on the link: {} of {}",
        expected.events,
        expected.ticks
    );
    // The plant's host counts the same from its end (its bridge's closing counts).
    let far = tests::bridge_end(a.out.path()).unwrap();
    assert_eq!(far.sent_messages[state], expected.ticks, "{far:?}");
    assert_eq!(far.sent_bytes[state], expected.ticks * protocol::messages::PLANT_STATE_BYTES, "{far:?}");
    assert_eq!((far.sent_messages[actuation], far.received_messages[actuation]), (0, expected.events), "{far:?}");
    assert_eq!(far.received_messages[tick_done], expected.ticks, "{far:?}");
    a.assert_clean();
    b.assert_clean();
}

/// A realtime 5 s split run: nothing lost, the plant takes every event's actuation, and
/// the monitor reports the sensor-to-actuator latency through the network hop.
#[test]
fn a_split_realtime_run_loses_nothing_and_reports_the_hop() {
    let hosts = Hosts::new("rt").unwrap();
    let (a, b) = split(&hosts, "netrt", &["--duration", "5"]);
    let (pa, pb) = both(&a, &b);
    let (ra, rb) = (pa.wait(BOUND).unwrap(), pb.wait(BOUND).unwrap());
    ra.expect_code(0, "the plant's host");
    rb.expect_code(0, "the controller's host");
    let s = b.finish(rb).summary.expect("summary");
    let sv = s.services.as_ref().unwrap();
    assert_eq!((sv.state.sent, sv.state.lost, sv.command.lost, sv.actuation.lost), (5000, 0, 0, 0));
    assert_eq!(sv.actuation_received_by_plant, Some(s.events));
    let link = s.link.expect("link report");
    assert_eq!(link.received_messages[0], 5000);
    assert_eq!(link.sent_messages[4], s.events);
    // The gate's tick-done crosses at most once per 5 ms (--progress-every-ms); the
    // plant's stall bound covers the link (20 ms + 100 ms, said at start) and never fired
    // (both hosts exited 0).
    let progress = link.sent_messages[5];
    assert!((5000 / 20..=5000 / 5 + 1).contains(&progress), "{progress} tick-done messages over the link");
    assert!(ra.stderr.contains("plant: the gate is beyond a bridge: stall bound 120 ms"), "{}", ra.stderr);
    let rt = s.realtime.expect("realtime figures");
    let p50 = rt.latency_state_to_plant_us.p50_us.expect("a latency through the hop");
    assert!(p50 > 0.0 && p50 < 1e6, "state → plant p50 {p50} µs");
    assert!(s.settling_time_s.deg2.is_some_and(|t| t < 6.0), "tracks across the link: {:?}", s.settling_time_s);
    a.assert_clean();
    b.assert_clean();
}

/// The far bridge killed mid-run (kill -9, the controller's host's bridge): the plant
/// misses the gate's tick-done and takes the safe action within safety.stall_s, both
/// hosts end on a fault and exit 1, and a new run on the same hosts works.
#[test]
fn a_killed_far_bridge_ends_both_hosts_at_the_safe_action_and_a_relaunch_works() {
    let hosts = Hosts::new("kb").unwrap();
    let (a, b) = split(&hosts, "netkb", &["--duration", "20"]);
    let (mut pa, mut pb) = both(&a, &b);
    pb.wait_for_stderr("monitor: t", BOUND).unwrap();
    pa.wait_for_stderr("linked to --side controller", BOUND).unwrap();
    let bridge = tests::pid_of(&b.domain, "bridge").expect("the controller host's bridge runs");
    let killed = Instant::now();
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(bridge, libc::SIGKILL) };
    let fault = pa.wait_for_stderr("plant: FAULT", BOUND).unwrap();
    let noticed = killed.elapsed();
    let (ra, rb) = (pa.wait(BOUND).unwrap(), pb.wait(BOUND).unwrap());
    ra.expect_code(1, "the plant's host after the far bridge died");
    rb.expect_code(1, "the controller's host after its bridge died");
    assert!(fault.contains("the safe torque 0 N·m"), "{fault}");
    assert!(noticed < Duration::from_secs(2), "the plant's safe action came {noticed:?} after the kill");
    eprintln!("net: far bridge killed → the plant's safe action after {:.1} ms: {fault}", noticed.as_secs_f64() * 1e3);
    let s = b.finish(rb).summary.expect("the monitor wrote what it had");
    // The cause is the bridge's death, which its launcher saw; the plant the monitor then
    // lost beyond it is a consequence.
    let c = s.cause.expect("the run's cause");
    assert_eq!((c.process.as_str(), c.seen_by.as_str()), ("bridge", "launcher"), "{c:?}");
    assert!(c.how.starts_with("died (killed by signal 9"), "{c:?}");
    assert!(c.then.iter().any(|w| w.contains("beyond a bridge")), "{c:?}");
    a.assert_clean();
    b.assert_clean();
    relaunch_works(&hosts);
}

/// A far gate stopped (SIGSTOP on the controller's host): the plant, which cannot see
/// that host's processes, finds no progress within its link-wide bound and stops on a
/// FAULT at the safe torque; both hosts exit 1, and the controller host's records name
/// the gate (its monitor saw which process was stopped).
#[test]
fn a_stopped_far_gate_is_a_fault_within_the_link_bound() {
    let hosts = Hosts::new("sg").unwrap();
    let (a, b) = split(&hosts, "netsg", &["--duration", "20"]);
    let (mut pa, mut pb) = both(&a, &b);
    pb.wait_for_stderr("monitor: t", BOUND).unwrap();
    pa.wait_for_stderr("linked to --side controller", BOUND).unwrap();
    let gate = tests::pid_of(&b.domain, "gate").expect("the gate runs on the controller's host");
    // SAFETY: kill(2) on a process this test's stack started.
    unsafe { libc::kill(gate, libc::SIGSTOP) };
    let fault = pa.wait_for_stderr("plant: FAULT", BOUND).unwrap();
    let (ra, rb) = (pa.wait(BOUND).unwrap(), pb.wait(BOUND).unwrap());
    ra.expect_code(1, "the plant's host after the far gate stopped");
    rb.expect_code(1, "the controller's host after its gate stopped");
    assert!(
        fault.contains("no progress from the controller or the gate") && fault.contains("the safe torque 0 N·m"),
        "{fault}"
    );
    let s = b.finish(rb).summary.expect("the controller host's summary");
    // The plant cannot tell which far process stopped; the monitor beside the gate can.
    let cause = s.cause.as_ref().unwrap_or_else(|| panic!("the controller's host names no cause: {s:?}"));
    assert_eq!((cause.process.as_str(), cause.seen_by.as_str()), ("gate", "plant"), "{cause:?}");
    assert!(cause.how.contains("its process was stopped"), "{cause:?}");
    a.assert_clean();
    b.assert_clean();
}

/// The cable pulled mid-run (the veth pair down): the plant takes the safe action within
/// safety.stall_s and ends its host's run on the fault; the controller's host loses the
/// far bridge within the lease, says so and fails safe (each launcher exits 1); with the
/// link back, a new run works.
#[test]
fn a_pulled_link_ends_both_hosts_at_the_safe_action_within_the_lease() {
    let hosts = Hosts::new("ld").unwrap();
    if !hosts.has_link() {
        eprintln!("net: SKIPPED: no network namespaces here, so no link to take down (loopback cannot be pulled)");
        return;
    }
    let (a, b) = split(&hosts, "netld", &["--duration", "20", "--lease-ms", "500"]);
    let (mut pa, mut pb) = both(&a, &b);
    pb.wait_for_stderr("monitor: t", BOUND).unwrap();
    hosts.set_link(false).unwrap();
    let pulled = Instant::now();
    let fault = pa.wait_for_stderr("plant: FAULT", BOUND).unwrap();
    let plant_safe = pulled.elapsed();
    // The plant's host ended on the plant's own fault; its bridge notes the far side's silence.
    let silent =
        pa.wait_for_stderr("bridge: the far side (--side controller) had not ended its streams", BOUND).unwrap();
    let lost_b = pb.wait_for_stderr("bridge: FAULT: the far bridge", BOUND).unwrap();
    let bridge_b_knew = pulled.elapsed();
    let (ra, rb) = (pa.wait(BOUND).unwrap(), pb.wait(BOUND).unwrap());
    assert!(fault.contains("no progress from the controller or the gate"), "{fault}");
    assert!(silent.contains("or the link is down"), "{silent}");
    assert!(lost_b.contains("500 ms lease"), "{lost_b}");
    ra.expect_code(1, "the plant's host after the link went down");
    rb.expect_code(1, "the controller's host after the link went down");
    // The cause on the controller's host, in its launcher's last line and its summary.
    let last = rb.stderr.lines().rfind(|l| l.starts_with("arm run:")).unwrap_or_default().to_owned();
    assert!(last.contains("the bridge lost the link to the far host"), "{last}\n{}", rb.stderr);
    let sb = b.finish(rb.clone()).summary.expect("the controller host's summary");
    assert_eq!(sb.cause.map(|c| (c.process, c.seen_by)), Some(("bridge".into(), "launcher".into())));
    // The lease is 500 ms: past it (and a keep-alive period) the link is closed.
    assert!(bridge_b_knew < Duration::from_secs(3), "the controller's host knew after {bridge_b_knew:?}");
    eprintln!(
        "net: link down → the plant's safe action after {:.1} ms, the controller host's bridge knew after {:.0} ms",
        plant_safe.as_secs_f64() * 1e3,
        bridge_b_knew.as_secs_f64() * 1e3
    );
    a.assert_clean();
    b.assert_clean();
    hosts.set_link(true).unwrap();
    relaunch_works(&hosts);
}

/// After a fault, the same two hosts run a new split loop to its end.
fn relaunch_works(hosts: &Hosts) {
    let (a, b) = split(hosts, "netre", &["--clock", "stepped", "--duration", "1"]);
    let (pa, pb) = both(&a, &b);
    pa.wait(BOUND).unwrap().expect_code(0, "the plant's host, relaunched");
    pb.wait(BOUND).unwrap().expect_code(0, "the controller's host, relaunched");
    a.assert_clean();
    b.assert_clean();
}

/// The whole loop on host a, a second monitor on host b fed over the link: it counts
/// what the loop's own monitor counts.
#[test]
fn a_remote_monitor_counts_what_the_local_one_counts() {
    let hosts = Hosts::new("rm").unwrap();
    let arm = tests::unique_domain("netrm");
    let common = ["--duration", "3", "--arm", arm.as_str()];
    let a = Stack::new("netrma")
        .unwrap()
        .builtin_plant()
        .within(hosts.on('a'))
        .args(["--side", "publish", "--listen", &hosts.endpoint()])
        .args(common);
    let b = Stack::new("netrmb")
        .unwrap()
        .within(hosts.on('b'))
        .args(["--side", "observe", "--connect", &hosts.endpoint()])
        .args(common);
    let (pa, pb) = both(&a, &b);
    let (ra, rb) = (pa.wait(BOUND).unwrap(), pb.wait(BOUND).unwrap());
    ra.expect_code(0, "the loop's host");
    rb.expect_code(0, "the remote monitor's host");
    let (local, remote) = (a.finish(ra).summary.expect("local summary"), b.finish(rb).summary.expect("remote summary"));
    let (l, r) = (local.services.unwrap(), remote.services.unwrap());
    for (what, x, y) in
        [("state", l.state, r.state), ("command", l.command, r.command), ("actuation", l.actuation, r.actuation)]
    {
        assert_eq!((x.sent, x.received, x.lost), (y.sent, y.received, y.lost), "{what}: local vs remote");
    }
    assert_eq!(l.state.sent, 3000);
    assert_eq!((local.events, local.final_state), (remote.events, remote.final_state));
    assert_eq!(remote.link.expect("remote link report").received_messages[0], 3000);
    a.assert_clean();
    b.assert_clean();
}

/// A target sent from the plant's host: `arm goto` there posts into the plant's domain,
/// the bridges carry the post to the controller and its answer back, and the run on the
/// controller's host follows it (its records replay identically).
#[test]
fn a_split_run_takes_its_target_from_the_plants_host() {
    let hosts = Hosts::new("lp").unwrap();
    let (a, b) = split(&hosts, "netlp", &["--duration", "5"]);
    let (pa, mut pb) = both(&a, &b);
    pb.wait_for_stderr("monitor: t", BOUND).unwrap();
    let arm = tests::binaries().unwrap().join("arm");
    let mut line: Vec<String> = hosts.on('a');
    line.push(arm.display().to_string());
    let mut goto = std::process::Command::new(&line[0]);
    goto.args(&line[1..]).args(["goto", "0.4", "--in", "1", "--domain", &a.domain]).current_dir(tests::root());
    let out = Spawned::spawn(goto).unwrap().wait(BOUND).unwrap();
    out.expect_code(0, "the post from the plant's host");
    assert!(out.stdout.starts_with("accepted at tick "), "{}\n{}", out.stdout, out.stderr);
    let (ra, rb) = (pa.wait(BOUND).unwrap(), pb.wait(BOUND).unwrap());
    ra.expect_code(0, "the plant's host");
    rb.expect_code(0, "the controller's host");
    let s = b.finish(rb).summary.expect("summary");
    assert_eq!(s.posts.as_ref().map(|p| p.accepted), Some(1), "{:?}", s.posts);
    assert_eq!(s.moves.iter().map(|m| m.target_rad).collect::<Vec<_>>(), [0.4]);
    let link = s.link.expect("link report");
    let [post, notice] = [6, 7];
    assert_eq!((link.received_messages[post], link.sent_messages[notice]), (1, 1), "{link:?}");
    let out = tests::arm(&["replay", b.out.path().to_str().unwrap()], BOUND).unwrap();
    assert!(out.stdout.contains("identical") && out.stdout.contains("1 live posts"), "{}\n{}", out.stdout, out.stderr);
    a.assert_clean();
    b.assert_clean();
}
