//! `arm top`'s state between refreshes: the stacks it knows, which is selected, and what a
//! key does. No terminal here ([`crate::screen`] draws it).

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use monitor::status::LiveStatus;

use runtime::registry;
use crate::table::{Stack, COLUMNS};

/// What a key asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    Up,
    Down,
    Toggle,
    Quit,
    Other,
}

/// The stacks of this host, refreshed from the registry and the monitors' status files.
pub struct App {
    pub dir: PathBuf,
    pub stacks: Vec<Stack>,
    /// The registry's files that are not entries, each with what is wrong with it.
    pub bad: Vec<registry::BadEntry>,
    /// When each deregistered stack left the registry.
    gone_at: BTreeMap<String, Instant>,
    /// The selected stack's domain (kept across refreshes as rows come and go).
    selected: Option<String>,
    /// Whether the selected stack's details are shown.
    pub detail: bool,
    keep_ended: Duration,
}

impl App {
    pub fn new(dir: PathBuf, keep_ended: Duration) -> Self {
        Self { dir, stacks: Vec::new(), bad: Vec::new(), gone_at: BTreeMap::new(), selected: None, detail: true, keep_ended }
    }

    /// Reads the registry and every listed run's status again.
    pub fn refresh(&mut self, now: Instant) {
        let (listed, bad) = registry::scan(&self.dir);
        self.bad = bad;
        let mut old: BTreeMap<String, Stack> = self.stacks.drain(..).map(|s| (s.entry.domain.clone(), s)).collect();
        for (entry, liveness) in listed {
            old.remove(&entry.domain);
            self.gone_at.remove(&entry.domain);
            let (status, status_problem) = match LiveStatus::read_checked(&entry.out) {
                Ok(s) => (s, None),
                Err(why) => (None, Some(why)),
            };
            self.stacks.push(Stack { entry, liveness, status, deregistered: false, status_problem });
        }
        // Runs whose launcher ended: shown a while with the last status they left.
        for (domain, mut s) in old {
            let since = *self.gone_at.entry(domain.clone()).or_insert(now);
            if now.duration_since(since) > self.keep_ended {
                self.gone_at.remove(&domain);
                continue;
            }
            if !s.deregistered {
                s.deregistered = true;
                s.status = LiveStatus::read(&s.entry.out).or(s.status);
            }
            self.stacks.push(s);
        }
        self.stacks.sort_by(|a, b| a.entry.domain.cmp(&b.entry.domain));
        if self.selected_index().is_none() {
            self.selected = self.stacks.first().map(|s| s.entry.domain.clone());
        }
    }

    pub fn selected_index(&self) -> Option<usize> {
        let d = self.selected.as_deref()?;
        self.stacks.iter().position(|s| s.entry.domain == d)
    }

    pub fn selected(&self) -> Option<&Stack> {
        self.selected_index().map(|i| &self.stacks[i])
    }

    /// Carries out a key; whether to quit.
    pub fn on_key(&mut self, key: Key) -> bool {
        let n = self.stacks.len();
        let at = self.selected_index();
        let to = match (key, at) {
            (Key::Quit, _) => return true,
            (Key::Toggle, _) => {
                self.detail = !self.detail;
                None
            }
            (Key::Up, Some(i)) => Some(i.saturating_sub(1)),
            (Key::Down, Some(i)) => Some((i + 1).min(n.saturating_sub(1))),
            _ => None,
        };
        if let Some(i) = to.filter(|&i| i < n) {
            self.selected = Some(self.stacks[i].entry.domain.clone());
        }
        false
    }

    /// The stack table as plain text (`--once`): the header, then one line per stack,
    /// each column as wide as its widest cell.
    pub fn text(&self, now_unix_ms: u64) -> String {
        let mut rows = vec![COLUMNS.iter().map(|c| c.to_string()).collect::<Vec<_>>()];
        rows.extend(self.stacks.iter().map(|s| s.cells(now_unix_ms)));
        rows.extend(self.bad.iter().map(crate::table::bad_entry_cells));
        let widths = widths(&rows);
        let mut out = String::new();
        for r in &rows {
            let line: Vec<String> = r.iter().zip(&widths).map(|(c, w)| format!("{c:<w$}")).collect();
            out.push_str(line.join(" ").trim_end());
            out.push('\n');
        }
        out
    }
}

/// Each column's width: its widest cell, in characters.
pub fn widths(rows: &[Vec<String>]) -> Vec<usize> {
    let mut w = vec![0; COLUMNS.len()];
    for r in rows {
        for (w, c) in w.iter_mut().zip(r) {
            *w = (*w).max(c.chars().count());
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use runtime::registry::{register, Entry};

    fn entry(domain: &str, out: &std::path::Path) -> Entry {
        let pid = std::process::id();
        Entry::example(domain, pid, registry::process_start(pid).unwrap(), out)
    }

    #[test]
    fn stacks_come_and_go_with_the_registry_and_the_selection_follows_its_stack() {
        let dir = tempfile::tempdir().unwrap();
        let out = tempfile::tempdir().unwrap();
        let mut app = App::new(dir.path().into(), Duration::from_secs(5));
        let t0 = Instant::now();
        app.refresh(t0);
        assert!(app.stacks.is_empty() && app.selected().is_none());
        let b = register(dir.path(), &entry("b", out.path()), |_| false).unwrap();
        app.refresh(t0);
        assert_eq!(app.selected().map(|s| s.state(0)), Some("starting".into()));
        let a = register(dir.path(), &entry("a", out.path()), |_| false).unwrap();
        app.refresh(t0);
        // "a" sorts first, but the selection stays on "b".
        assert_eq!(app.selected().map(|s| s.entry.domain.as_str()), Some("b"));
        assert!(!app.on_key(Key::Up));
        assert_eq!(app.selected().map(|s| s.entry.domain.as_str()), Some("a"));
        assert!(!app.on_key(Key::Up), "the top stays the top");
        assert_eq!(app.selected_index(), Some(0));
        app.on_key(Key::Down);
        app.on_key(Key::Down);
        assert_eq!(app.selected_index(), Some(1));
        drop(b);
        app.refresh(t0 + Duration::from_secs(1));
        assert_eq!(app.stacks.len(), 2, "an ended run stays a while");
        assert!(app.stacks[1].deregistered && app.stacks[1].state(0) == "gone");
        app.refresh(t0 + Duration::from_secs(7));
        assert_eq!(app.stacks.iter().map(|s| s.entry.domain.as_str()).collect::<Vec<_>>(), vec!["a"]);
        assert_eq!(app.selected_index(), Some(0), "the selection moves to a stack that is there");
        drop(a);
        assert!(app.on_key(Key::Quit));
    }

    #[test]
    fn the_text_table_lines_up_its_columns() {
        let dir = tempfile::tempdir().unwrap();
        let out = tempfile::tempdir().unwrap();
        let _r = register(dir.path(), &entry("a-long-domain-name", out.path()), |_| false).unwrap();
        let mut app = App::new(dir.path().into(), Duration::ZERO);
        app.refresh(Instant::now());
        let text = app.text(0);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2, "{text}");
        assert!(lines[0].starts_with("DOMAIN             CLOCK"), "{text}");
        assert_eq!(lines[1].find("realtime"), lines[0].find("CLOCK"), "{text}");
        assert_eq!(lines[1].split_whitespace().count(), COLUMNS.len(), "{text}");
    }
}
