//! `arm top` in a real terminal: tmux runs it, send-keys types, capture-pane reads the
//! screen. Its figures for a running stack, read off the screen, equal the run's
//! summary.json once the run is over.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use tests::tmux::Tmux;
use tests::{binaries, Stack};
use top::table::COLUMNS;

const BOUND: Duration = Duration::from_secs(60);

/// The stack's row on the screen, by column name (the scenario's words joined).
fn row(screen: &str, domain: &str) -> Option<std::collections::BTreeMap<&'static str, String>> {
    let line = screen.lines().find(|l| l.split_whitespace().any(|w| w == domain))?;
    let words: Vec<&str> = line.split_whitespace().filter(|w| *w != "│").collect();
    let at = words.iter().position(|w| *w == domain)?;
    let cells = &words[at..];
    if cells.len() < COLUMNS.len() {
        return None;
    }
    let mut by: std::collections::BTreeMap<&'static str, String> =
        COLUMNS.iter().zip(cells).map(|(c, v)| (*c, v.to_string())).collect();
    by.insert("SCENARIO", cells[COLUMNS.len() - 1..].join(" "));
    Some(by)
}

fn number(row: &std::collections::BTreeMap<&'static str, String>, col: &str) -> u64 {
    row[col].parse().unwrap_or_else(|_| panic!("{col} = {:?} is not a count", row[col]))
}

fn nodes_of(domain: &str, bin: &Path) -> String {
    let out = Command::new(bin.join("arm")).args(["nodes", domain]).output().expect("arm nodes");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A realtime run watched in `arm top`: the row appears and counts up while the run
/// goes on, the selected stack shows its services and plots, enter hides and shows them,
/// top is never a node of the domain, the figures once the run is over are those of
/// summary.json, and q quits.
#[test]
fn arm_top_shows_a_running_stack_and_its_final_figures_equal_the_summary() {
    let bin = binaries().unwrap();
    let runs = tempfile::tempdir().unwrap();
    let registry = runs.path().display().to_string();
    let stack =
        Stack::new("top").unwrap().builtin_plant().env(runtime::registry::DIR_ENV, &registry).args(["--duration", "5"]);
    let socket = format!("{}-tmux", stack.domain);
    let command = format!(
        "exec env {}={registry} {} top --refresh-hz 10 --keep-ended-s 120",
        runtime::registry::DIR_ENV,
        bin.join("arm").display()
    );
    let tmux = Tmux::start(&socket, &command, 250, 50);
    tmux.wait_for("its empty table", |s| s.contains("no stack runs on this host"));
    let running = stack.spawn().unwrap();
    let domain = stack.domain.as_str();
    let first = tmux.wait_for("the stack running", |s| {
        row(s, domain).is_some_and(|r| r["STATE"] == "running" && number(&r, "TICKS") > 0)
    });
    let ticks_then = number(&row(&first, domain).unwrap(), "TICKS");
    let later = tmux.wait_for("the ticks counting up", |s| {
        row(s, domain).is_some_and(|r| r["STATE"] != "running" || number(&r, "TICKS") > ticks_then)
    });
    for part in ["services (monitor's reader)", "arm/plant/state", "|z1| (log10 of degrees)", "inter-event time (ms)"] {
        assert!(later.contains(part), "the selected stack's details have no {part:?}:\n{later}");
    }
    assert!(!nodes_of(domain, &bin).contains(&tmux.pane_pid().to_string()), "arm top joined the domain");
    tmux.keys("Enter");
    tmux.wait_for("the details hidden", |s| !s.contains("services (monitor's reader)"));
    tmux.keys("Enter");
    tmux.wait_for("the details shown again", |s| s.contains("services (monitor's reader)"));

    let run = stack.finish(running.wait(BOUND).unwrap());
    run.outcome.expect_code(0, "the watched run");
    let s = run.summary.expect("summary.json");
    let end = tmux.wait_for("the run complete", |screen| row(screen, domain).is_some_and(|r| r["STATE"] == "complete"));
    let r = row(&end, domain).unwrap();
    let rt = s.realtime.expect("realtime figures");
    let sv = s.services.expect("services");
    let one = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
    let expected = [
        ("CLOCK", "realtime".to_owned()),
        ("T_S", format!("{:.3}", s.duration_s)),
        ("TICKS", s.ticks.to_string()),
        ("EVENTS", s.events.to_string()),
        ("EV/S", format!("{:.1}", s.events_per_s)),
        ("SAVE%", format!("{:.1}", 100.0 * s.saving_vs_periodic)),
        ("LOST", format!("{}/{}/{}", sv.state.lost, sv.command.lost, sv.actuation.lost)),
        ("STALE", format!("{}/{}/{}", sv.state.stale, sv.command.stale, sv.actuation.stale)),
        (
            "PLANT_US",
            format!("{}/{}", one(rt.latency_state_to_plant_us.p50_us), one(rt.latency_state_to_plant_us.p99_us)),
        ),
        ("JIT99_US", one(rt.tick_jitter_us.p99_us)),
        ("MISSED", rt.missed_deadlines.to_string()),
        ("FAULT", "-".to_owned()),
        ("RESTARTS", s.restarts.len().to_string()),
        ("SCENARIO", s.scenario.clone()),
    ];
    for (col, want) in expected {
        assert_eq!(r[col], want, "{col} on the screen against summary.json; the screen:\n{end}");
    }
    assert!(ticks_then < s.ticks, "the live figures came before the end: {ticks_then} of {} ticks", s.ticks);
    let entries = runtime::registry::list(runs.path());
    assert!(entries.is_empty(), "the launcher removed its registry entry: {entries:?}");

    tmux.keys("q");
    let until = Instant::now() + BOUND;
    while tmux.alive() {
        assert!(Instant::now() < until, "q did not quit arm top:\n{}", tmux.screen());
        std::thread::sleep(Duration::from_millis(50));
    }
    stack.assert_clean();
}
