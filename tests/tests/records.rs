//! The records as an outside tool reads them: run.mcap through the Python `mcap` package
//! (an independent reader), the CSV files through their text.

use std::process::Command;
use std::time::Duration;

use tests::{python, root, Stack};

/// What `tests/fixtures/check_mcap.py` reports about one file.
fn check_mcap(path: &std::path::Path) -> serde_json::Value {
    let out = Command::new(python().unwrap())
        .arg(root().join("tests/fixtures/check_mcap.py"))
        .arg(path)
        .output()
        .expect("running the Python mcap reader");
    assert!(out.status.success(), "check_mcap.py failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("its JSON")
}

#[test]
fn run_mcap_is_zstd_in_log_time_order_and_its_schemas_read_every_sample_for_an_independent_reader() {
    for clock in ["stepped", "realtime"] {
        let stack = Stack::new("mcap").unwrap().builtin_plant().args(["--clock", clock, "--duration", "2"]);
        let run = stack.run(Duration::from_secs(60)).unwrap();
        run.outcome.expect_code(0, clock);
        let s = run.summary.unwrap();
        let v = check_mcap(&stack.out.path().join("run.mcap"));
        assert_eq!(v["counts"]["arm/plant/state"], 2000, "{clock}: {v}");
        assert_eq!(v["counts"]["arm/controller/command"], 2000, "{clock}: {v}");
        assert_eq!(v["counts"]["arm/gate/actuation"], s.events, "{clock}: {v}");
        assert_eq!(v["counts"]["arm/records/events"], s.events, "{clock}: {v}");
        assert_eq!(v["counts"].as_object().map(|c| c.len()), Some(4), "{clock}: one channel per service, and the rows: {v}");
        assert_eq!(v["backward_steps"], 0, "{clock}: file order is log-time order: {v}");
        assert_eq!(v["compression"], serde_json::json!(["zstd"]), "{clock}: {v}");
        // Read by its schema alone: the first state's tick, and before the first
        // actuation 2^64 - 1, as the schema's comment says.
        assert_eq!(v["first_state"]["tick"], 0, "{clock}: {v}");
        assert_eq!(v["first_state"]["t_s"], 0.0, "{clock}: {v}");
        assert_eq!(v["first_state"]["actuation_seq_applied"], u64::MAX, "{clock}: {v}");
        // The last state's time, from its bytes, is the run's end.
        assert_eq!(v["last_state"]["tick"], 1999, "{clock}: {v}");
        assert_eq!(v["last_state"]["t_s"], 1.999, "{clock}: {v}");
        stack.assert_clean();
    }
}

#[test]
fn csv_times_and_intervals_are_exact_decimals_from_ticks() {
    let stack = Stack::new("csv").unwrap().builtin_plant().args(["--clock", "stepped", "--duration", "3"]);
    stack.run(Duration::from_secs(60)).unwrap().outcome.expect_code(0, "a stepped run");
    let events = std::fs::read_to_string(stack.out.path().join("events.csv")).unwrap();
    let mut prev: Option<u64> = None;
    let mut rows = 0;
    for line in events.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let tick: u64 = f[1].parse().unwrap();
        assert_eq!(f[2], format!("{:.3}", tick as f64 * 1e-3), "t_s of {line}");
        let want = prev.map(|p| format!("{:.3}", (tick - p) as f64 * 1e-3)).unwrap_or_default();
        assert_eq!(f[4], want, "interval_s of {line}");
        prev = Some(tick);
        rows += 1;
    }
    assert!(rows > 10);
    let trace = std::fs::read_to_string(stack.out.path().join("trace.csv")).unwrap();
    for (k, line) in trace.lines().skip(1).enumerate() {
        let t = line.split(',').next().unwrap();
        assert_eq!(t, format!("{:.3}", k as f64 * 1e-3), "row {k}");
    }
    stack.assert_clean();
}

/// docs/foxglove-layout.json plots fields of run.mcap: every topic and field it names is
/// in a real run's file, so the layout cannot drift from the records.
#[test]
fn the_foxglove_layout_names_only_what_run_mcap_holds() {
    let stack = Stack::new("layout").unwrap().builtin_plant().args(["--clock", "stepped", "--duration", "0.5"]);
    stack.run(Duration::from_secs(60)).unwrap().outcome.expect_code(0, "a stepped run");
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root().join("docs/foxglove-layout.json")).unwrap()).unwrap();
    let mcap = stack.out.path().join("run.mcap");
    let mut checked = 0;
    for panel in layout["configById"].as_object().unwrap().values() {
        for path in panel["paths"].as_array().unwrap() {
            let value = path["value"].as_str().unwrap();
            // "topic".field
            let (topic, field) = value.trim_start_matches('"').split_once("\".").expect("a quoted topic and a field");
            let messages = tests::mcap_messages(&mcap, topic).unwrap();
            // The first event has no interval: look at a later message.
            let m = messages.get(1).unwrap_or_else(|| panic!("{topic}: fewer than two messages"));
            // A field or an element of an array field (Foxglove's `slots[2]`).
            let v = match field.split_once('[') {
                Some((name, index)) => {
                    index.trim_end_matches(']').parse::<usize>().ok().and_then(|i| m.get(name)?.get(i))
                }
                None => m.get(field),
            };
            assert!(v.is_some_and(|v| v.is_number()), "{topic} has no number {field}: {m}");
            checked += 1;
        }
    }
    assert_eq!(checked, 6);
    stack.assert_clean();
}
