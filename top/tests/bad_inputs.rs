//! `arm top --once` over registries nobody planned for: every one gives a table, rows that
//! say what is wrong, and nothing raw from a file reaches the terminal.

use std::path::Path;
use std::time::{Duration, Instant};

use top::app::App;
use runtime::registry::Entry;

/// An entry of this process (a live launcher), its records in `out`.
fn entry(domain: &str, scenario: &str, out: &Path) -> Entry {
    let pid = std::process::id();
    Entry {
        domain: domain.into(),
        launcher_pid: pid,
        launcher_start: runtime::registry::process_start(pid).unwrap(),
        out: out.into(),
        scenario: scenario.into(),
        clock: "realtime".into(),
        side: None,
        started_unix_ms: runtime::files::unix_ms(),
        tick_phase_ns: None,
        period_ns: 0,
        loop_cpus: Vec::new(),
    }
}

fn write_entry(dir: &Path, e: &Entry) {
    std::fs::write(dir.join(format!("{}.json", e.domain)), serde_json::to_vec(e).unwrap()).unwrap();
}

fn table(dir: &Path) -> String {
    let mut app = App::new(dir.to_owned(), Duration::from_secs(10));
    app.refresh(Instant::now());
    app.text(runtime::files::unix_ms())
}

fn line_of<'a>(text: &'a str, word: &str) -> &'a str {
    text.lines().find(|l| l.split_whitespace().next() == Some(word)).unwrap_or_else(|| panic!("no row {word}:\n{text}"))
}

#[test]
fn a_scenario_name_of_any_length_is_cut_for_the_screen() {
    let reg = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    write_entry(reg.path(), &entry("long", &"x".repeat(70_000), out.path()));
    let text = table(reg.path());
    let row = line_of(&text, "long");
    assert!(row.ends_with('…') && row.chars().count() < 400, "{row}");
}

#[test]
fn control_characters_from_an_entry_are_shown_escaped() {
    let reg = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    write_entry(reg.path(), &entry("esc", "evil\u{1b}]0;title\u{7}\u{1b}[2J", out.path()));
    let text = table(reg.path());
    assert!(!text.chars().any(|c| c.is_control() && c != '\n'), "a raw control character: {text:?}");
    assert!(line_of(&text, "esc").contains("evil\\u{1b}]0;title\\u{7}"), "{text}");
}

#[test]
fn a_fifo_or_a_broken_entry_is_a_row_that_says_so_and_nothing_hangs() {
    let reg = tempfile::tempdir().unwrap();
    let fifo = reg.path().join("fifo.json");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo(3) on a path in our own temporary directory.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    std::fs::write(reg.path().join("empty.json"), "").unwrap();
    std::fs::write(reg.path().join("typed.json"), r#"{"domain": 5}"#).unwrap();
    let text = table(reg.path());
    for (file, why) in [("fifo.json", "not a regular file"), ("empty.json", "not a registry entry"), ("typed.json", "not a registry entry")] {
        let row = line_of(&text, file);
        assert!(row.contains("bad-entry") && row.contains(why), "{file}: {row}");
    }
}

#[test]
fn a_live_status_that_does_not_read_is_not_taken_for_a_starting_run() {
    let reg = tempfile::tempdir().unwrap();
    let cases = [("garbage", Some("not json at all")), ("empty", Some("{}")), ("cut", Some(r#"{"domain": "cut", "clo"#))];
    let outs: Vec<_> = cases.iter().map(|_| tempfile::tempdir().unwrap()).collect();
    for ((domain, text), out) in cases.iter().zip(&outs) {
        if let Some(t) = text {
            std::fs::write(out.path().join(monitor::status::STATUS_FILE), t).unwrap();
        }
        write_entry(reg.path(), &entry(domain, "paper", out.path()));
    }
    // No status at all from a run registered long ago: its monitor never wrote one.
    let silent = tempfile::tempdir().unwrap();
    let mut old = entry("silent", "paper", silent.path());
    old.started_unix_ms -= 60_000;
    write_entry(reg.path(), &old);
    // And one just registered: starting.
    let fresh = tempfile::tempdir().unwrap();
    write_entry(reg.path(), &entry("fresh", "paper", fresh.path()));
    let text = table(reg.path());
    for (domain, _) in cases {
        let row = line_of(&text, domain);
        assert!(row.contains("bad-status") && row.contains("live.json: not a live status"), "{domain}: {row}");
    }
    assert!(line_of(&text, "silent").contains("no-status"), "{text}");
    assert!(line_of(&text, "fresh").contains("starting"), "{text}");
}
