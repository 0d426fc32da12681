//! The live view: `arm run --view` serves the run to Foxglove over its WebSocket
//! protocol, read here by a client written to the published protocol
//! (tests/fixtures/foxglove_client.py, over Python's `websockets` alone).

use std::process::Command;
use std::time::Duration;

use monitor::records::{TickRecord, EVENTS_TOPIC};
use protocol::services::{CONTROLLER_COMMAND, GATE_ACTUATION, PLANT_STATE};
use serde_json::Value;
use tests::{python, root, Spawned, Stack};

const BOUND: Duration = Duration::from_secs(60);

/// The run's stderr line where the viewer says where it serves: its URL.
fn url_of(line: &str) -> String {
    line.split_whitespace().find(|w| w.starts_with("ws://")).unwrap_or_default().to_owned()
}

/// The client's lines: (topic, schema name, message).
fn read_lines(path: &std::path::Path) -> Vec<(String, String, Value)> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .map(|v| {
            let s = |k: &str| v.get(k).and_then(Value::as_str).unwrap_or_default().to_owned();
            (s("topic"), s("schema_name"), v.get("message").cloned().unwrap_or(Value::Null))
        })
        .collect()
}

fn client(url: &str, out: &std::path::Path, extra: &[&str]) -> Spawned {
    let mut cmd = Command::new(python().unwrap());
    cmd.arg(root().join("tests/fixtures/foxglove_client.py")).arg(url).arg(out).args(extra);
    Spawned::spawn(cmd).unwrap()
}

fn f(v: &Value, key: &str) -> f64 {
    v.get(key).and_then(Value::as_f64).unwrap_or_else(|| panic!("no {key} in {v}"))
}

/// Two clients: one reads the whole run, one aborts its connection mid-stream. The first
/// receives every topic of run.mcap with its schema, and the statistics; the values it
/// got equal the run's trace.csv rows at the same ticks; the run itself lost nothing.
#[test]
fn a_foxglove_client_sees_the_run_live_and_a_vanishing_one_changes_nothing() {
    let stack = Stack::new("view").unwrap().builtin_plant().args([
        "--duration",
        "4",
        "--view",
        "127.0.0.1:0",
        "--view-rate-hz",
        "100",
    ]);
    let mut running = stack.spawn().unwrap();
    let url = url_of(&running.wait_for_stderr("arm view: domain", BOUND).unwrap());
    assert!(url.starts_with("ws://127.0.0.1:"), "{url}");
    let dir = tempfile::tempdir().unwrap();
    let (whole, dropped) = (dir.path().join("whole.jsonl"), dir.path().join("dropped.jsonl"));
    let a = client(&url, &whole, &["--timeout-s", "50"]);
    let b = client(&url, &dropped, &["--timeout-s", "50", "--drop-after", "40"]);
    b.wait(BOUND).unwrap().expect_code(0, "the client that drops its connection");
    let run = stack.finish(running.wait(BOUND).unwrap());
    run.outcome.expect_code(0, "the viewed run");
    a.wait(BOUND).unwrap().expect_code(0, "the client (all channels ended)");
    assert_eq!(read_lines(&dropped).len(), 40, "the dropping client read 40 messages first");

    // The run: nothing lost on the loop's services, every event at the plant.
    let summary = run.summary.expect("summary.json");
    let s = summary.services.expect("services");
    assert_eq!((s.state.lost, s.command.lost, s.actuation.lost), (0, 0, 0), "{s:?}");
    assert_eq!(s.actuation_received_by_plant, Some(summary.events));

    let lines = read_lines(&whole);
    let rows: Vec<TickRecord> =
        csv::Reader::from_path(&run.trace_path).unwrap().deserialize().collect::<Result<_, _>>().unwrap();
    let last = check_stats(&lines);
    check_samples(&lines, &last, &rows);
    check_events(&lines, &last, &rows, stack.out.path(), summary.events);
    stack.assert_clean();
}

/// The official client library (`@foxglove/ws-protocol` 0.8.0's `FoxgloveClient`, what
/// Lichtblick connects with) offers only `foxglove.websocket.v1`: it connects, is
/// advertised every topic and receives the run on each.
#[test]
fn the_official_foxglove_client_library_connects_and_receives_every_topic() {
    let modules = tests::npm_client_modules().unwrap();
    let stack = Stack::new("viewnpm").unwrap().builtin_plant().args(["--duration", "3", "--view", "127.0.0.1:0"]);
    let mut running = stack.spawn().unwrap();
    let url = url_of(&running.wait_for_stderr("arm view: domain", BOUND).unwrap());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("npm.jsonl");
    let mut cmd = Command::new("node");
    cmd.arg(root().join("tests/fixtures/foxglove_npm_client.cjs")).arg(&url).arg(&out).args(["--timeout-s", "50"]);
    cmd.env("NODE_PATH", &modules);
    let client = Spawned::spawn(cmd).unwrap();
    let run = stack.finish(running.wait(BOUND).unwrap());
    run.outcome.expect_code(0, "the viewed run");
    client.wait(BOUND).unwrap().expect_code(0, "the npm client (all channels ended)");
    let lines = read_lines(&out);
    let summary = run.summary.expect("summary.json");
    for t in [PLANT_STATE, CONTROLLER_COMMAND, GATE_ACTUATION, EVENTS_TOPIC, viewer::live::STATS_TOPIC] {
        let n = topic(&lines, t).len();
        assert!(n > 0, "no message on {t} of {} received", lines.len());
    }
    // The states at the view rate (100 Hz) from the client's subscription on: the last
    // second of the 3 s run at least, whatever the start-up took.
    let states = topic(&lines, PLANT_STATE).len();
    assert!(states >= 100, "{states} states of a 3 s run at 100 Hz");
    assert!(topic(&lines, GATE_ACTUATION).len() as u64 <= summary.events);
    eprintln!("the npm client received {} messages ({states} states)", lines.len());
    stack.assert_clean();
}

/// The messages of one topic.
fn topic<'a>(lines: &'a [(String, String, Value)], t: &str) -> Vec<&'a (String, String, Value)> {
    lines.iter().filter(|(x, ..)| x == t).collect()
}

/// A count of the statistics message `last`, as `[group, service]`.
fn count(last: &Value, path: [&str; 2]) -> u64 {
    last[path[0]][path[1]].as_u64().unwrap_or(0)
}

/// The last statistics count what the viewer read: all of it but what it missed by
/// joining (a subscriber receives from its creation on) or by falling behind.
fn check_stats(lines: &[(String, String, Value)]) -> Value {
    let stats = topic(lines, viewer::live::STATS_TOPIC);
    assert!(stats.len() >= 8, "{} statistics messages in 4 s", stats.len());
    let last = stats[stats.len() - 1].2.clone();
    let n = |path| count(&last, path);
    assert_eq!(n(["received", "state"]) + n(["lost", "state"]), 4000, "{last}");
    assert!(n(["received", "state"]) >= 2000, "the viewer read from 2 s on at the latest: {last}");
    assert_eq!(last["events"].as_u64(), Some(n(["received", "actuation"])), "{last}");
    last
}

/// States and commands at 100 Hz of the 1 kHz: every tenth tick from the client's
/// subscription on (a live connection has no history), values as recorded.
fn check_samples(lines: &[(String, String, Value)], last: &Value, rows: &[TickRecord]) {
    let n = |path| count(last, path);
    let (states, commands) = (topic(lines, PLANT_STATE), topic(lines, CONTROLLER_COMMAND));
    for (what, msgs, lost) in
        [("states", &states, n(["lost", "state"])), ("commands", &commands, n(["lost", "command"]))]
    {
        let ticks: Vec<u64> = msgs.iter().map(|(_, _, m)| f(m, "tick") as u64).collect();
        let first = ticks.first().copied().unwrap_or(4000);
        assert!(first < 2000, "the client's first of the {what} came by 2 s: tick {first}");
        assert!(ticks.iter().all(|k| k % 10 == 0) && ticks.windows(2).all(|w| w[0] < w[1]), "{what}: {ticks:?}");
        let due = (first..4000).step_by(10).count() as u64;
        assert!(
            ticks.len() as u64 + lost >= due,
            "{} {what} of the {due} due from tick {first} ({lost} lost)",
            ticks.len()
        );
    }
    for (_, schema, m) in &states {
        assert_eq!(schema, "ArmPlantState");
        let r = &rows[f(m, "tick") as usize];
        assert_eq!((f(m, "q_rad"), f(m, "q_dot_rad_s")), (r.x1_rad, r.x2_rad_s), "state {m}");
    }
    for (_, _, m) in &commands {
        let r = &rows[f(m, "tick") as usize];
        assert_eq!(
            (f(m, "psi_nm"), f(m, "z1_rad"), m["slots"][2].as_f64()),
            (r.psi_nm, r.z1_rad, Some(r.slots[2])),
            "command {m}"
        );
    }
}

/// Every event from the client's first on, none decimated; the derived events topic
/// message for message as run.mcap holds it.
fn check_events(
    lines: &[(String, String, Value)],
    last: &Value,
    rows: &[TickRecord],
    out: &std::path::Path,
    events_run: u64,
) {
    let n = |path| count(last, path);
    let recorded = tests::events_rows(&out.join("events.csv")).unwrap();
    let events: Vec<_> = topic(lines, GATE_ACTUATION);
    let got: Vec<u64> = events.iter().map(|(_, _, m)| f(m, "tick") as u64).collect();
    let first = got.first().copied().unwrap_or(4000);
    assert!(first < 2000, "the client's first event came by 2 s: tick {first}");
    let due: Vec<u64> = recorded.iter().map(|e| e.tick).filter(|k| *k >= first).collect();
    if n(["lost", "actuation"]) == 0 {
        assert_eq!(got, due, "every event from tick {first} on");
    } else {
        assert!(
            got.len() as u64 + n(["lost", "actuation"]) >= due.len() as u64,
            "{} of {} events",
            got.len(),
            due.len()
        );
    }
    for (_, _, m) in &events {
        let r = &rows[f(m, "tick") as usize];
        assert_eq!((r.event, f(m, "u_nm")), (1, r.u_nm), "event {m}");
    }
    let derived = topic(lines, EVENTS_TOPIC);
    assert!(derived.len() + 2 >= events.len(), "{} event rows, {} events", derived.len(), events.len());
    let in_mcap = tests::mcap_messages(&out.join("run.mcap"), EVENTS_TOPIC).unwrap();
    for (_, schema, m) in &derived {
        assert_eq!(schema, "ArmEventRow");
        assert!(in_mcap.contains(m), "{m} is not a message of run.mcap's {EVENTS_TOPIC}");
    }
    assert!(got.len() as u64 <= events_run);
}

/// A stepped run is refused a viewer (its writers wait for every reader).
#[test]
fn a_stepped_run_is_refused_a_live_view() {
    let stack = Stack::new("viewstep").unwrap().builtin_plant().args(["--clock", "stepped", "--view"]);
    let out = stack.run(BOUND).unwrap().outcome;
    out.expect_code(2, "a stepped run with --view");
    assert!(out.stderr.contains("--view needs --clock realtime"), "{}", out.stderr);
}

/// `--view` on a chain: one viewer per joint, each on its own port and serving its own
/// joint: a client of each receives that joint's states, equal to its own trace.csv at
/// the same ticks (the joints start from different angles, so a mix-up shows).
#[test]
fn each_joint_of_a_viewed_chain_has_its_own_viewer() {
    let stack = Stack::new("viewchain")
        .unwrap()
        .builtin_plant()
        .args(["--config", "config/chain-sim.toml", "--duration", "3", "--view", "127.0.0.1:0"]);
    let mut running = stack.spawn().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut clients: Vec<(u8, Spawned, std::path::PathBuf)> = Vec::new();
    // The viewers start together and say where they serve in either order.
    for _ in [1, 2] {
        let line = running.wait_for_stderr("arm view: domain ", BOUND).unwrap();
        let id = [1, 2]
            .into_iter()
            .find(|id| line.contains(&format!("domain {}-j{id} on ", stack.domain)))
            .unwrap_or_else(|| panic!("a viewer of no joint: {line}"));
        assert!(clients.iter().all(|(other, ..)| *other != id), "two viewers of joint {id}");
        let out = dir.path().join(format!("joint-{id}.jsonl"));
        clients.push((id, client(&url_of(&line), &out, &["--timeout-s", "50"]), out));
    }
    clients.sort_by_key(|(id, ..)| *id);
    let run = stack.finish(running.wait(BOUND).unwrap());
    run.outcome.expect_code(0, "the viewed chain");
    let mut first_q = Vec::new();
    for (id, c, out) in clients {
        c.wait(BOUND).unwrap().expect_code(0, &format!("joint {id}'s client (all channels ended)"));
        let lines = read_lines(&out);
        let states = topic(&lines, PLANT_STATE);
        assert!(states.len() >= 100, "joint {id}: {} states of a 3 s run at 100 Hz", states.len());
        let trace = stack.out.path().join(format!("joint-{id}")).join("trace.csv");
        let rows: Vec<TickRecord> = csv::Reader::from_path(&trace).unwrap().deserialize().collect::<Result<_, _>>().unwrap();
        for (_, _, m) in &states {
            let r = &rows[f(m, "tick") as usize];
            assert_eq!((f(m, "q_rad"), f(m, "q_dot_rad_s")), (r.x1_rad, r.x2_rad_s), "joint {id}'s state {m}");
        }
        first_q.push(rows[0].x1_rad);
    }
    assert_ne!(first_q[0], first_q[1], "the two joints start apart");
    stack.assert_clean();
}
