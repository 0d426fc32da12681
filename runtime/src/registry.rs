//! The runs of this host: each `arm run` writes one entry (a small JSON file named after
//! its domain) while it runs and removes it at its end, so `arm top` finds every stack
//! without being told where. A launcher killed with -9 leaves its entry; its keeper
//! removes it once the stack is gone, and until then [`Liveness`] tells it apart.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The environment variable that moves the registry (tests, several users' views).
pub const DIR_ENV: &str = "ARM_RUNS_DIR";

/// One run, as its launcher registered it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    pub domain: String,
    pub launcher_pid: u32,
    /// The launcher's start time (field 22 of /proc/PID/stat, clock ticks since boot):
    /// with the pid, it cannot be taken for a later process that reuses the pid.
    pub launcher_start: u64,
    /// The run's records directory, absolute: the monitor's live status is there.
    pub out: PathBuf,
    pub scenario: String,
    pub clock: String,
    /// `--side` of a split run (this host's part), None for a whole stack.
    pub side: Option<String>,
    pub started_unix_ms: u64,
    /// Realtime: the phase of the plant's ticks on CLOCK_MONOTONIC and the period, ns
    /// (what `arm run` staggers a new stack against), and the loop's CPUs (empty: not
    /// pinned).
    #[serde(default)]
    pub tick_phase_ns: Option<u64>,
    #[serde(default)]
    pub period_ns: u64,
    #[serde(default)]
    pub loop_cpus: Vec<usize>,
}

/// Whether an entry's launcher is still there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Liveness {
    Running,
    /// Its launcher is gone without removing the entry (killed): its stack may still run
    /// to its end, and its keeper removes the entry after it.
    LauncherGone,
}

/// The registry's directory: `$ARM_RUNS_DIR`, else `$XDG_RUNTIME_DIR/arm/runs`, else
/// `/tmp/arm-runs-UID`.
pub fn dir() -> PathBuf {
    if let Some(d) = std::env::var_os(DIR_ENV).filter(|d| !d.is_empty()) {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_RUNTIME_DIR").filter(|d| !d.is_empty()) {
        return Path::new(&d).join("arm/runs");
    }
    // SAFETY: getuid(2) cannot fail.
    PathBuf::from(format!("/tmp/arm-runs-{}", unsafe { libc::getuid() }))
}

fn entry_path(dir: &Path, domain: &str) -> PathBuf {
    dir.join(format!("{domain}.json"))
}

/// The start time of process `pid` (clock ticks since boot), if it lives: a zombie (dead,
/// not yet reaped by its parent) does not.
pub fn process_start(pid: u32) -> Option<u64> {
    let stat = crate::peers::proc_stat(i32::try_from(pid).ok()?)?;
    (!matches!(stat.state, 'Z' | 'X')).then_some(stat.start)
}

impl Entry {
    pub fn liveness(&self) -> Liveness {
        if process_start(self.launcher_pid) == Some(self.launcher_start) {
            Liveness::Running
        } else {
            Liveness::LauncherGone
        }
    }
}

impl Entry {
    /// A realtime paper run of `domain` by launcher `pid` started at `start`, records in
    /// `out` (for tests: this crate's and `arm top`'s).
    #[doc(hidden)]
    pub fn example(domain: &str, pid: u32, start: u64, out: &Path) -> Self {
        Entry {
            domain: domain.into(),
            launcher_pid: pid,
            launcher_start: start,
            out: out.into(),
            scenario: "paper".into(),
            clock: "realtime".into(),
            side: None,
            started_unix_ms: 0,
            tick_phase_ns: None,
            period_ns: 0,
            loop_cpus: Vec::new(),
        }
    }
}

/// A registered run; dropping it removes the entry.
#[derive(Debug)]
pub struct Registration {
    path: PathBuf,
}

impl Drop for Registration {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Registers `entry` in `dir` (made if missing, readable by this user only). Entries of
/// launchers that are gone and whose stacks `is_over` are removed on the way.
pub fn register(dir: &Path, entry: &Entry, is_over: impl Fn(&Entry) -> bool) -> std::io::Result<Registration> {
    use std::os::unix::fs::DirBuilderExt;
    std::fs::DirBuilder::new().recursive(true).mode(0o700).create(dir)?;
    for (old, liveness) in list(dir) {
        if liveness == Liveness::LauncherGone && old.domain != entry.domain && is_over(&old) {
            let _ = std::fs::remove_file(entry_path(dir, &old.domain));
        }
    }
    let path = entry_path(dir, &entry.domain);
    crate::files::write_whole(&path, &serde_json::to_vec_pretty(entry)?)?;
    Ok(Registration { path })
}

/// Runs `f` holding the registry's lock (made with the directory if missing), so that
/// what a launcher reads of the others and the entry it writes are one step.
pub fn locked<T>(dir: &Path, f: impl FnOnce() -> std::io::Result<T>) -> std::io::Result<T> {
    use std::os::fd::AsRawFd;
    use std::os::unix::fs::DirBuilderExt;
    std::fs::DirBuilder::new().recursive(true).mode(0o700).create(dir)?;
    let lock = std::fs::File::create(dir.join(".lock"))?;
    // SAFETY: flock(2) on a descriptor we own; released when `lock` is closed.
    if unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    let r = f();
    drop(lock);
    r
}

/// Removes the entry of `domain` if launcher `pid` registered it (a keeper's clean-up
/// after its launcher was killed). Whether it removed one.
pub fn remove_if_of(dir: &Path, domain: &str, pid: u32) -> bool {
    let path = entry_path(dir, domain);
    let ours = std::fs::read(&path)
        .ok()
        .and_then(|t| serde_json::from_slice::<Entry>(&t).ok())
        .is_some_and(|e| e.launcher_pid == pid);
    ours && std::fs::remove_file(&path).is_ok()
}

/// Every entry in `dir` that reads, by domain, with its launcher's liveness.
pub fn list(dir: &Path) -> Vec<(Entry, Liveness)> {
    scan(dir).0
}

/// A file of the registry that is not an entry: its name, and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadEntry {
    pub file: String,
    pub why: String,
}

/// The most bytes an entry has (a few hundred; a scenario name of any length fits).
const ENTRY_LIMIT: u64 = 1 << 20;

/// Every `*.json` file in `dir`: the entries that read (by domain, with their launcher's
/// liveness), and the files that do not, each with the reason. A FIFO or a device in the
/// registry is refused without being opened for a blocking read.
pub fn scan(dir: &Path) -> (Vec<(Entry, Liveness)>, Vec<BadEntry>) {
    let (mut good, mut bad) = (Vec::new(), Vec::new());
    let Ok(files) = std::fs::read_dir(dir) else { return (good, bad) };
    for f in files.flatten() {
        let name = f.file_name().to_string_lossy().into_owned();
        if !name.ends_with(".json") || name.starts_with('.') {
            continue;
        }
        let read = crate::files::read_small_file(&f.path(), ENTRY_LIMIT)
            .map_err(|e| e.to_string())
            .and_then(|b| serde_json::from_slice::<Entry>(&b).map_err(|e| format!("not a registry entry: {e}")));
        match read {
            Ok(e) => {
                let l = e.liveness();
                good.push((e, l));
            }
            Err(why) => bad.push(BadEntry { file: name, why }),
        }
    }
    good.sort_by(|a, b| a.0.domain.cmp(&b.0.domain));
    bad.sort_by(|a, b| a.file.cmp(&b.file));
    (good, bad)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(domain: &str, pid: u32, start: u64) -> Entry {
        Entry::example(domain, pid, start, Path::new("/tmp/x"))
    }

    fn me() -> Entry {
        let pid = std::process::id();
        entry("mine", pid, process_start(pid).unwrap())
    }

    #[test]
    fn an_entry_lives_as_long_as_its_registration_and_its_launcher() {
        let dir = tempfile::tempdir().unwrap();
        let runs = dir.path().join("runs");
        let reg = register(&runs, &me(), |_| true).unwrap();
        assert_eq!(list(&runs), vec![(me(), Liveness::Running)]);
        drop(reg);
        assert_eq!(list(&runs), vec![]);
    }

    #[test]
    fn a_gone_launcher_is_told_apart_even_when_its_pid_is_reused() {
        let pid = std::process::id();
        let start = process_start(pid).unwrap();
        // This very pid, but started at another instant: another process.
        assert_eq!(entry("a", pid, start + 1).liveness(), Liveness::LauncherGone);
        assert_eq!(entry("b", pid, start).liveness(), Liveness::Running);
        // A pid past the kernel's largest.
        assert_eq!(entry("c", u32::MAX, 0).liveness(), Liveness::LauncherGone);
    }

    #[test]
    fn a_zombie_launcher_is_gone() {
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        // Not reaped yet: a zombie once it has exited (bounded wait on its state).
        let until = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while !std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default().contains(") Z ") {
            assert!(std::time::Instant::now() < until, "`true` did not exit");
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(process_start(pid), None);
        child.wait().unwrap();
    }

    #[test]
    fn a_new_registration_sweeps_only_gone_launchers_whose_stacks_are_over() {
        let dir = tempfile::tempdir().unwrap();
        let runs = dir.path();
        let (over, still) = (entry("over", u32::MAX, 0), entry("still", u32::MAX, 0));
        for e in [&over, &still] {
            std::fs::write(entry_path(runs, &e.domain), serde_json::to_vec(e).unwrap()).unwrap();
        }
        let _reg = register(runs, &me(), |e| e.domain == "over").unwrap();
        let names: Vec<String> = list(runs).into_iter().map(|(e, _)| e.domain).collect();
        assert_eq!(names, vec!["mine", "still"]);
        assert!(!remove_if_of(runs, "still", 1), "another launcher's entry stays");
        assert!(remove_if_of(runs, "still", u32::MAX));
        assert_eq!(list(runs).len(), 1);
    }
}
