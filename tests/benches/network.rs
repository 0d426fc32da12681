//! The loop across the network against the loop on one host, measured side by side in
//! alternating rounds (the machine is shared; only figures measured together hold):
//!
//! - `zenoh-ping`: a raw Zenoh ping-pong between the two hosts (namespaces over a veth
//!   pair, loopback where they cannot be made), the plant state's 152 bytes every 1 ms,
//!   with the bridge's QoS: the anchor for what the network hop alone costs;
//! - the stack on one host, realtime 5 s;
//! - the split loop (plant on host a, controller, gate and monitor on host b), realtime
//!   5 s, with the relative rule and with the periodic rule (every tick an actuation);
//! - a fleet: 1, 2 and 4 split stacks at once through one Zenoh router (`zenoh-router`,
//!   every bridge in client mode), on loopback.
//!
//! `cargo bench -p tests --bench network` (ARM_NET_ROUNDS, default 3)

use std::process::{Command, Stdio};
use std::time::Duration;

use tests::net::Hosts;
use tests::{binaries, unique_domain, Stack};

const BOUND: Duration = Duration::from_secs(120);
const SECONDS: &str = "5";

/// What one realtime run of a stack gave: state → plant p50/p99 µs, tick jitter p99 µs,
/// missed deadlines, events, actuations taken by the plant, and the link (when split):
/// messages and bytes per second of state in and actuation out, and the two bridges' CPU
/// time as a share of the run.
#[derive(Debug, Default, Clone)]
struct Run {
    lat_p50: f64,
    lat_p99: f64,
    jitter_p99: f64,
    missed: u64,
    events: u64,
    taken: u64,
    link: Option<Link>,
}

#[derive(Debug, Default, Clone)]
struct Link {
    state_msgs_s: f64,
    state_bytes_s: f64,
    actuation_msgs_s: f64,
    actuation_bytes_s: f64,
    tick_done_msgs_s: f64,
    bridge_cpu_percent: f64,
}

fn run_of(stack: &Stack, outcome: tests::Outcome, others: &[&str]) -> Option<Run> {
    let cpu: f64 = outcome
        .stderr
        .lines()
        .chain(others.iter().flat_map(|s| s.lines()))
        .filter_map(|l| l.split("cpu ").nth(1)?.split(" % of").next()?.trim().parse::<f64>().ok())
        .sum();
    let s = stack.finish(outcome).summary?;
    let rt = s.realtime?;
    let seconds = s.ticks as f64 / 1000.0;
    let link = s.link.map(|l| Link {
        state_msgs_s: l.received_messages[0] as f64 / seconds,
        state_bytes_s: l.received_bytes[0] as f64 / seconds,
        actuation_msgs_s: l.sent_messages[4] as f64 / seconds,
        actuation_bytes_s: l.sent_bytes[4] as f64 / seconds,
        tick_done_msgs_s: l.sent_messages[5] as f64 / seconds,
        bridge_cpu_percent: cpu,
    });
    Some(Run {
        lat_p50: rt.latency_state_to_plant_us.p50_us?,
        lat_p99: rt.latency_state_to_plant_us.p99_us?,
        jitter_p99: rt.tick_jitter_us.p99_us?,
        missed: rt.missed_deadlines,
        events: s.events,
        taken: s.services?.actuation_received_by_plant?,
        link,
    })
}

fn local(hosts: &Hosts) -> Option<Run> {
    let stack = Stack::new("nbloc").ok()?.builtin_plant().within(hosts.on('a')).args(["--duration", SECONDS]);
    let out = stack.run(BOUND).ok()?;
    run_of(&stack, out.outcome, &[])
}

/// A split pair: (plant side, controller side) stacks.
fn pair(hosts: &Hosts, endpoint_a: (&str, &str), endpoint_b: (&str, &str), extra: &[&str]) -> Option<(Stack, Stack)> {
    let arm = unique_domain("nbarm");
    let a = Stack::new("nba")
        .ok()?
        .builtin_plant()
        .within(hosts.on('a'))
        .args(["--side", "plant", "--arm", &arm, endpoint_a.0, endpoint_a.1, "--duration", SECONDS])
        .args(extra.iter().copied());
    let b = Stack::new("nbb")
        .ok()?
        .within(hosts.on('b'))
        .args(["--side", "controller", "--arm", &arm, endpoint_b.0, endpoint_b.1, "--duration", SECONDS])
        .args(extra.iter().copied());
    Some((a, b))
}

fn split(hosts: &Hosts, extra: &[&str]) -> Option<Run> {
    let e = hosts.endpoint();
    let (a, b) = pair(hosts, ("--listen", &e), ("--connect", &e), extra)?;
    let (pa, pb) = (a.spawn().ok()?, b.spawn().ok()?);
    let (ra, rb) = (pa.wait(BOUND).ok()?, pb.wait(BOUND).ok()?);
    if ra.code() != Some(0) || rb.code() != Some(0) {
        eprintln!("network bench: a split run failed:\n{}\n{}", ra.stderr, rb.stderr);
        return None;
    }
    run_of(&b, rb, &[&ra.stderr])
}

/// One-way time of the raw ping-pong (round trip / 2): p50, p99 µs.
fn ping(hosts: &Hosts) -> Option<(f64, f64)> {
    let bin = binaries().ok()?.join("zenoh-ping");
    let key = format!("arm/{}/bench", unique_domain("ping"));
    let cmd = |host: char, role: &str, link: [&str; 2]| {
        let prefix = hosts.on(host);
        let mut c = match prefix.split_first() {
            Some((p, rest)) => {
                let mut c = Command::new(p);
                c.args(rest).arg(&bin);
                c
            }
            None => Command::new(&bin),
        };
        c.args(["--role", role, "--key", &key, link[0], link[1]]);
        c
    };
    let e = hosts.endpoint();
    let mut pong = cmd('b', "pong", ["--connect", &e]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().ok()?;
    let out = cmd('a', "ping", ["--listen", &e]).output().ok();
    let _ = pong.kill();
    let _ = pong.wait();
    let v: serde_json::Value = serde_json::from_slice(&out?.stdout).ok()?;
    Some((v["rtt_p50_us"].as_f64()? / 2.0, v["rtt_p99_us"].as_f64()? / 2.0))
}

/// N split stacks at once, every bridge a client of one router on loopback.
fn fleet(n: usize, port: u16) -> Option<Vec<Run>> {
    let router_at = format!("tcp/127.0.0.1:{port}");
    let mut router = Command::new(binaries().ok()?.join("zenoh-router"))
        .args(["--listen", &router_at])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .ok()?;
    let loopback = Hosts::loopback(port + 1);
    let mut pairs = Vec::new();
    for _ in 0..n {
        let c = ("--connect", router_at.as_str());
        let (a, b) = pair(&loopback, c, c, &["--zenoh-mode", "client"])?;
        let (pa, pb) = (a.spawn().ok()?, b.spawn().ok()?);
        pairs.push((a, b, pa, pb));
    }
    let mut runs = Vec::new();
    for (_a, b, pa, pb) in pairs {
        let (ra, rb) = (pa.wait(BOUND).ok()?, pb.wait(BOUND).ok()?);
        if ra.code() == Some(0) && rb.code() == Some(0) {
            runs.extend(run_of(&b, rb, &[&ra.stderr]));
        } else {
            eprintln!("network bench: a fleet stack failed:\n{}\n{}", ra.stderr, rb.stderr);
        }
    }
    let _ = router.kill();
    let _ = router.wait();
    Some(runs)
}

/// min / median / max, 1 decimal(s).
fn spread<I: IntoIterator<Item = T>, T: std::borrow::Borrow<f64>>(v: I) -> String {
    tests::spread(v.into_iter().map(|x| *x.borrow()), 1)
}

fn main() {
    let rounds: usize = std::env::var("ARM_NET_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(3);
    binaries().expect("build the release binaries");
    let hosts = Hosts::new("bench").expect("two hosts");
    println!(
        "network bench: {rounds} rounds, realtime {SECONDS} s runs, hosts: {}",
        if hosts.has_link() { "two network namespaces over a veth pair" } else { "loopback (no namespaces here)" }
    );
    let (mut pings, mut locals, mut splits, mut periodics) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for r in 0..rounds {
        eprintln!("network bench: round {} of {rounds}", r + 1);
        pings.extend(ping(&hosts));
        locals.extend(local(&hosts));
        splits.extend(split(&hosts, &[]));
        periodics.extend(split(&hosts, &["--rule", "periodic"]));
    }
    println!("min / median / max over rounds");
    println!(
        "raw zenoh one-way (rtt/2), {} B @ 1 kHz  p50 {}  p99 {} µs",
        protocol::messages::PLANT_STATE_BYTES,
        spread(pings.iter().map(|p| p.0)),
        spread(pings.iter().map(|p| p.1))
    );
    for (name, runs) in [("one host", &locals), ("split, relative rule", &splits), ("split, periodic rule", &periodics)]
    {
        println!(
            "{name:<22} state → plant p50 {}  p99 {} µs; tick jitter p99 {} µs; missed {}; events = actuations taken: {}",
            spread(runs.iter().map(|r| r.lat_p50)),
            spread(runs.iter().map(|r| r.lat_p99)),
            spread(runs.iter().map(|r| r.jitter_p99)),
            spread(runs.iter().map(|r| r.missed as f64)),
            runs.iter().all(|r| r.events == r.taken)
        );
    }
    let added: Vec<f64> = splits.iter().zip(&locals).map(|(s, l)| s.lat_p50 - l.lat_p50).collect();
    println!("added by the network hop (split − one host, p50): {} µs", spread(added));
    for (name, runs) in [("relative", &splits), ("periodic", &periodics)] {
        let l: Vec<&Link> = runs.iter().filter_map(|r| r.link.as_ref()).collect();
        println!(
            "link, {name:<8}  states {} msg/s ({} B/s); actuations {} msg/s ({} B/s); tick-done {} msg/s; bridges' CPU {} % of one core",
            spread(l.iter().map(|x| x.state_msgs_s)),
            spread(l.iter().map(|x| x.state_bytes_s)),
            spread(l.iter().map(|x| x.actuation_msgs_s)),
            spread(l.iter().map(|x| x.actuation_bytes_s)),
            spread(l.iter().map(|x| x.tick_done_msgs_s)),
            spread(l.iter().map(|x| x.bridge_cpu_percent)),
        );
    }
    // Every fleet in every round: a stack that does not finish is counted, not hidden.
    for (i, n) in [1usize, 2, 4].into_iter().enumerate() {
        let mut runs = Vec::new();
        let mut started = 0;
        for r in 0..rounds {
            let port = 27_000 + (std::process::id() % 500) as u16 * 20 + i as u16 * 6 + r as u16 * 2;
            if let Some(got) = fleet(n, port) {
                started += n;
                runs.extend(got);
            }
        }
        println!(
            "fleet of {n} through one router, {rounds} rounds: {} of {} stacks finished ({} of {rounds} rounds started); state → plant p50 {} p99 {} µs; missed {}; events = actuations taken: {}",
            runs.len(),
            n * rounds,
            started / n,
            spread(runs.iter().map(|r| r.lat_p50)),
            spread(runs.iter().map(|r| r.lat_p99)),
            spread(runs.iter().map(|r| r.missed as f64)),
            runs.iter().all(|r| r.events == r.taken)
        );
    }
}
