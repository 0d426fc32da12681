//! The integration harness: builds the release binaries once a run, launches a stack through
//! `launch.sh` in a unique iceoryx2 domain, waits with a bound, and returns exit status,
//! output and the parsed summary.
//!
//! Set `ARM_PLANT_CMD` to a plant driver's command line to run the stack tests against
//! it instead of the built-in plant (it receives the plant's arguments). The checks of
//! the simulated arm itself (bit-identity with `sim`) always use the built-in plant.

use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::OnceLock;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use monitor::Summary;

pub type Result<T> = std::result::Result<T, String>;

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map(Path::to_path_buf).unwrap_or_default()
}

/// Builds every release binary once per test run, so a fresh clone never runs a stale or
/// missing binary. Under nextest (a process per test) the first test to get here builds
/// (cargo's lock holds any other meanwhile) and leaves a mark named by the run's id
/// (`NEXTEST_RUN_ID`, or `ARM_TESTS_RUN_ID` from tests/run_suite.py); the others find it
/// and skip even cargo's no-op check, which costs about a second a test on this
/// workspace. Under neither: once per test process.
pub fn binaries() -> Result<PathBuf> {
    machine::claim(machine::Claim::Shared)?;
    static BUILT: OnceLock<std::result::Result<PathBuf, String>> = OnceLock::new();
    BUILT
        .get_or_init(|| {
            let release = root().join("target/release");
            let run = std::env::var("NEXTEST_RUN_ID").or_else(|_| std::env::var("ARM_TESTS_RUN_ID"));
            let mark = run.ok().map(|id| release.join(format!(".binaries-built-{id}")));
            if mark.as_ref().is_some_and(|m| m.exists()) {
                return Ok(release);
            }
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let out = Command::new(cargo)
                .args(["build", "--release", "--quiet", "--bins"])
                .current_dir(root())
                .output()
                .map_err(|e| format!("running cargo build: {e}"))?;
            if !out.status.success() {
                return Err(format!("cargo build --release failed:\n{}", String::from_utf8_lossy(&out.stderr)));
            }
            if let Some(mark) = mark {
                // Earlier runs' marks go; this run's stays.
                for old in std::fs::read_dir(&release).into_iter().flatten().flatten() {
                    if old.file_name().to_string_lossy().starts_with(".binaries-built-") {
                        let _ = std::fs::remove_file(old.path());
                    }
                }
                let _ = std::fs::write(&mark, "");
            }
            Ok(release)
        })
        .clone()
}

/// The plant command under test: `ARM_PLANT_CMD`, or None for the built-in plant.
pub fn plant_cmd() -> Option<String> {
    std::env::var("ARM_PLANT_CMD").ok().filter(|c| !c.trim().is_empty())
}

/// The plant under test as a command: `ARM_PLANT_CMD` split into words as launch.sh
/// splits it, or the built-in plant binary.
pub fn plant_command() -> Result<Command> {
    match plant_cmd() {
        Some(line) => {
            let mut words = line.split_whitespace();
            let first = words.next().ok_or("ARM_PLANT_CMD is empty")?;
            let mut cmd = Command::new(first);
            cmd.args(words);
            Ok(cmd)
        }
        None => Ok(Command::new(binaries()?.join("plant"))),
    }
}

/// A Python with the iceoryx2 (0.10) and mcap packages: a virtual environment in
/// `target/py-venv`, made once (under a file lock, so parallel tests wait for one
/// install) from the registry.
pub fn python() -> Result<PathBuf> {
    static MADE: OnceLock<std::result::Result<PathBuf, String>> = OnceLock::new();
    MADE.get_or_init(|| {
        let venv = root().join("target/py-venv");
        let python = venv.join("bin/python");
        let ready = venv.join(".ready");
        std::fs::create_dir_all(root().join("target")).map_err(|e| format!("making target/: {e}"))?;
        let lock = std::fs::File::create(root().join("target/py-venv.lock")).map_err(|e| format!("lock file: {e}"))?;
        // SAFETY: flock(2) on a file we own; released when `lock` closes.
        if unsafe { libc::flock(std::os::fd::AsRawFd::as_raw_fd(&lock), libc::LOCK_EX) } != 0 {
            return Err("locking target/py-venv.lock".into());
        }
        if !ready.exists() {
            let run = |cmd: &mut Command, what: &str| -> Result<()> {
                let out = cmd.output().map_err(|e| format!("{what}: {e}"))?;
                if out.status.success() {
                    Ok(())
                } else {
                    Err(format!("{what} failed:\n{}", String::from_utf8_lossy(&out.stderr)))
                }
            };
            run(Command::new("python3").args(["-m", "venv"]).arg(&venv), "python3 -m venv target/py-venv")?;
            run(
                Command::new(&python)
                    .args(["-m", "pip", "install", "-q", "-r"])
                    .arg(root().join("examples/python/requirements.txt")),
                "pip install -r examples/python/requirements.txt",
            )?;
            std::fs::write(&ready, "").map_err(|e| format!("{}: {e}", ready.display()))?;
        }
        Ok(python)
    })
    .clone()
}

/// `node_modules` of the official Foxglove client library (tests/fixtures/npm, installed
/// once into target/npm by `npm ci` from its lock file): for `NODE_PATH`.
pub fn npm_client_modules() -> Result<PathBuf> {
    static MADE: OnceLock<std::result::Result<PathBuf, String>> = OnceLock::new();
    MADE.get_or_init(|| {
        let dir = root().join("target/npm");
        let ready = dir.join(".ready");
        std::fs::create_dir_all(&dir).map_err(|e| format!("making target/npm: {e}"))?;
        let lock = std::fs::File::create(root().join("target/npm.lock")).map_err(|e| format!("lock file: {e}"))?;
        // SAFETY: flock(2) on a file we own; released when `lock` closes.
        if unsafe { libc::flock(std::os::fd::AsRawFd::as_raw_fd(&lock), libc::LOCK_EX) } != 0 {
            return Err("locking target/npm.lock".into());
        }
        if !ready.exists() {
            for f in ["package.json", "package-lock.json"] {
                std::fs::copy(root().join("tests/fixtures/npm").join(f), dir.join(f))
                    .map_err(|e| format!("copying tests/fixtures/npm/{f}: {e}"))?;
            }
            let out = Command::new("npm")
                .args(["ci", "--no-audit", "--no-fund", "--loglevel=error"])
                .current_dir(&dir)
                .output()
                .map_err(|e| format!("npm ci in target/npm (this test needs Node.js and npm): {e}"))?;
            if !out.status.success() {
                return Err(format!("npm ci in target/npm failed:\n{}", String::from_utf8_lossy(&out.stderr)));
            }
            std::fs::write(&ready, "").map_err(|e| format!("{}: {e}", ready.display()))?;
        }
        Ok(dir.join("node_modules"))
    })
    .clone()
}

/// The example Python driver as a plant command line.
pub fn python_driver_cmd() -> Result<String> {
    Ok(format!("{} {}", python()?.display(), root().join("examples/python/plant_driver.py").display()))
}

/// A domain no other test (or run) uses: tag, process id and a counter.
pub fn unique_domain(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    let tag: String = tag.chars().filter(|c| c.is_ascii_alphanumeric()).take(12).collect();
    format!("t{}_{}_{}", tag, std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

/// iceoryx2's directory of node directories (one per node, named by the node's id, holding
/// its tag files, which carry the domain's prefix).
const NODE_DIRS: &str = "/tmp/iceoryx2/nodes";

/// The entries of `dir` whose names start with `prefix`.
fn entries_with_prefix(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    entries.flatten().filter(|e| e.file_name().to_string_lossy().starts_with(prefix)).map(|e| e.path()).collect()
}

/// Every node's directory in [`NODE_DIRS`].
fn node_dirs() -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(NODE_DIRS) else { return Vec::new() };
    entries.flatten().map(|e| e.path()).filter(|p| p.is_dir()).collect()
}

/// Files iceoryx2 left for `domain` in /dev/shm and /tmp/iceoryx2, the nodes' own
/// directories included.
pub fn shm_leftovers(domain: &str) -> Vec<String> {
    let prefix = format!("{domain}_");
    let dirs = ["/dev/shm", "/tmp/iceoryx2", NODE_DIRS, "/tmp/iceoryx2/services"].map(PathBuf::from);
    dirs.into_iter()
        .chain(node_dirs())
        .flat_map(|dir| entries_with_prefix(&dir, &prefix))
        .map(|p| p.display().to_string())
        .collect()
}

/// The node directories that hold a file of `domain`: the nodes of that domain's live
/// processes (and of dead ones not yet cleaned up).
pub fn node_dirs_of(domain: &str) -> Vec<PathBuf> {
    let prefix = format!("{domain}_");
    node_dirs().into_iter().filter(|dir| !entries_with_prefix(dir, &prefix).is_empty()).collect()
}

/// Processes whose command line names `--domain <domain>`.
pub fn processes_in_domain(domain: &str) -> Vec<(u32, String)> {
    let mut found = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else { return found };
    for e in entries.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(raw) = std::fs::read(e.path().join("cmdline")) else { continue };
        let args: Vec<String> = raw.split(|&b| b == 0).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
        if args.windows(2).any(|w| w[0] == "--domain" && w[1] == domain)
            && !args.iter().any(|a| a.ends_with("launch.sh"))
        {
            found.push((pid, args.join(" ")));
        }
    }
    found
}

/// The process id of the stack binary `binary` (`controller`, `gate`, …) running in
/// `domain`, if it runs.
pub fn pid_of(domain: &str, binary: &str) -> Option<i32> {
    let suffix = format!("release/{binary}");
    processes_in_domain(domain)
        .into_iter()
        .find(|(_, cmd)| cmd.split(' ').next().is_some_and(|c| c.ends_with(&suffix)))
        .map(|(pid, _)| pid as i32)
}

/// What a finished process gave back.
#[derive(Debug, Clone)]
pub struct Outcome {
    pub status: ExitStatus,
    pub stdout: String,
    pub stderr: String,
}

impl Outcome {
    pub fn code(&self) -> Option<i32> {
        self.status.code()
    }
    /// Panics with the process's output unless it exited with `code`.
    pub fn expect_code(&self, code: i32, what: &str) {
        assert_eq!(
            self.status.code(),
            Some(code),
            "{what}: exit {:?} (signal {:?})\n--- stdout\n{}\n--- stderr\n{}",
            self.status.code(),
            self.status.signal(),
            self.stdout,
            self.stderr
        );
    }
}

/// A child process with its output collected by threads, waited on with a bound.
pub struct Spawned {
    child: Child,
    stdout: Option<JoinHandle<String>>,
    stderr_lines: Receiver<String>,
    stderr_seen: Vec<String>,
}

impl Spawned {
    /// Spawns `cmd` in its own process group (so a timeout can kill all it started).
    pub fn spawn(mut cmd: Command) -> Result<Self> {
        machine::claim_for(&cmd)?;
        cmd.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped()).process_group(0);
        let mut child = cmd.spawn().map_err(|e| format!("spawning {cmd:?}: {e}"))?;
        let mut out = child.stdout.take().ok_or("no stdout pipe")?;
        let err = child.stderr.take().ok_or("no stderr pipe")?;
        let stdout = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = out.read_to_string(&mut s);
            s
        });
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(std::result::Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Ok(Self { child, stdout: Some(stdout), stderr_lines: rx, stderr_seen: Vec::new() })
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Waits until a stderr line contains `needle` (an event, not a sleep), at most `timeout`.
    pub fn wait_for_stderr(&mut self, needle: &str, timeout: Duration) -> Result<String> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.stderr_lines.recv_timeout(left) {
                Ok(line) => {
                    self.stderr_seen.push(line.clone());
                    if line.contains(needle) {
                        return Ok(line);
                    }
                }
                Err(RecvTimeoutError::Timeout) => {
                    return Err(format!(
                        "no stderr line with {needle:?} within {timeout:?}; stderr so far:\n{}",
                        self.stderr_seen.join("\n")
                    ))
                }
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(format!(
                        "process closed stderr without a line containing {needle:?}; stderr:\n{}",
                        self.stderr_seen.join("\n")
                    ))
                }
            }
        }
    }

    /// Sends `signal` to the process (not its group).
    pub fn signal(&self, signal: i32) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe { libc::kill(self.child.id() as i32, signal) };
    }

    /// Waits for the exit, at most `timeout`; on timeout kills the whole process group and
    /// fails with what it printed. Stderr's end is the event waited for: it closes when the
    /// process and everything it started have exited.
    pub fn wait(mut self, timeout: Duration) -> Result<Outcome> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.stderr_lines.recv_timeout(left) {
                Ok(line) => self.stderr_seen.push(line),
                Err(RecvTimeoutError::Disconnected) => break,
                Err(RecvTimeoutError::Timeout) => {
                    // SAFETY: kill(2) on our child's process group.
                    unsafe { libc::kill(-(self.child.id() as i32), libc::SIGKILL) };
                    let _ = self.child.wait();
                    return Err(format!(
                        "still running after {timeout:?}: killed. stderr:\n{}",
                        self.stderr_seen.join("\n")
                    ));
                }
            }
        }
        let status = self.child.wait().map_err(|e| format!("waiting for the child: {e}"))?;
        let stdout = self.stdout.take().and_then(|h| h.join().ok()).unwrap_or_default();
        Ok(Outcome { status, stdout, stderr: self.stderr_seen.join("\n") })
    }
}

impl Drop for Spawned {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            // SAFETY: kill(2) on our child's process group, so a failed test leaves nothing running.
            unsafe { libc::kill(-(self.child.id() as i32), libc::SIGKILL) };
            let _ = self.child.wait();
        }
    }
}

/// One stack run through `launch.sh`, in its own domain with its own records directory.
pub struct Stack {
    pub domain: String,
    pub out: tempfile::TempDir,
    args: Vec<String>,
    plant: Option<String>,
    /// A command the launcher runs under (`ip netns exec NS`: one "host" of a test).
    within: Vec<String>,
    /// Environment variables of the launcher (and so of its processes).
    env: Vec<(String, String)>,
    /// The domain's node directories seen while it ran ([`Stack::note_nodes`]); each
    /// must be gone at [`Stack::assert_clean`], an emptied one too.
    nodes_seen: std::sync::Mutex<Vec<PathBuf>>,
}

/// A finished stack run.
pub struct StackRun {
    pub outcome: Outcome,
    pub summary: Option<Summary>,
    pub trace_path: PathBuf,
}

impl Stack {
    pub fn new(tag: &str) -> Result<Self> {
        binaries()?;
        Ok(Self {
            domain: unique_domain(tag),
            out: tempfile::tempdir().map_err(|e| format!("making a temp dir: {e}"))?,
            args: Vec::new(),
            plant: plant_cmd(),
            within: Vec::new(),
            env: Vec::new(),
            nodes_seen: std::sync::Mutex::new(Vec::new()),
        })
    }

    /// Notes the node directories of the running stack's processes, so that
    /// [`Stack::assert_clean`] checks that they went with them: a process killed
    /// before its own cleanup leaves its node's directory to whoever cleans up after it.
    /// Returns how many it noted.
    pub fn note_nodes(&self) -> usize {
        let dirs = node_dirs_of(&self.domain);
        let n = dirs.len();
        if let Ok(mut seen) = self.nodes_seen.lock() {
            seen.extend(dirs);
        }
        n
    }

    /// Runs the launcher under `prefix` (e.g. `ip netns exec NS`, from [`net::Hosts`]).
    pub fn within(mut self, prefix: Vec<String>) -> Self {
        self.within = prefix;
        self
    }

    /// Runs the built-in simulated plant whatever `ARM_PLANT_CMD` says: for checks of the
    /// simulated arm itself.
    pub fn builtin_plant(mut self) -> Self {
        self.plant = None;
        self
    }

    /// Runs `cmd` as the plant.
    pub fn plant(mut self, cmd: impl Into<String>) -> Self {
        self.plant = Some(cmd.into());
        self
    }

    /// Sets an environment variable of the launcher and its processes.
    pub fn env(mut self, key: &str, value: impl Into<String>) -> Self {
        self.env.push((key.to_owned(), value.into()));
        self
    }

    /// Adds launch.sh arguments.
    pub fn args<I: IntoIterator<Item = S>, S: Into<String>>(mut self, args: I) -> Self {
        self.args.extend(args.into_iter().map(Into::into));
        self
    }

    fn command(&self) -> Command {
        let mut cmd = match self.within.split_first() {
            Some((program, rest)) => {
                let mut c = Command::new(program);
                c.args(rest).arg(root().join("launch.sh"));
                c
            }
            None => Command::new(root().join("launch.sh")),
        };
        cmd.arg("--no-build").arg("--domain").arg(&self.domain).arg("--out").arg(self.out.path());
        if let Some(plant) = &self.plant {
            cmd.arg("--plant-cmd").arg(plant);
        }
        cmd.args(&self.args).current_dir(root());
        cmd.envs(self.env.iter().map(|(k, v)| (k, v)));
        cmd
    }

    pub fn spawn(&self) -> Result<Spawned> {
        Spawned::spawn(self.command())
    }

    /// The launch as one shell line (`cd ROOT && exec env K=V … launch.sh …`), for a
    /// terminal to run as a user would type it (tmux); claims the machine as the launch needs.
    pub fn shell_line(&self) -> Result<String> {
        let cmd = self.command();
        machine::claim_for(&cmd)?;
        let quote = |s: &std::ffi::OsStr| format!("'{}'", s.to_string_lossy().replace('\'', r"'\''"));
        let mut words = vec!["exec".to_owned(), "env".to_owned()];
        for (k, v) in cmd.get_envs() {
            if let Some(v) = v {
                words.push(quote(&std::ffi::OsString::from(format!("{}={}", k.to_string_lossy(), v.to_string_lossy()))));
            }
        }
        words.push(quote(cmd.get_program()));
        words.extend(cmd.get_args().map(quote));
        Ok(format!("cd {} && {}", quote(root().as_os_str()), words.join(" ")))
    }

    /// Runs to the end (at most `timeout`) and reads the summary.
    pub fn run(&self, timeout: Duration) -> Result<StackRun> {
        let outcome = self.spawn()?.wait(timeout)?;
        Ok(self.finish(outcome))
    }

    /// Reads the records of a finished run.
    pub fn finish(&self, outcome: Outcome) -> StackRun {
        let summary = std::fs::read_to_string(self.out.path().join("summary.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
        StackRun { outcome, summary, trace_path: self.out.path().join("trace.csv") }
    }

    /// Panics unless the domain left no shared memory and no process behind.
    pub fn assert_clean(&self) {
        let procs = processes_in_domain(&self.domain);
        assert!(procs.is_empty(), "processes left running in {}: {procs:?}", self.domain);
        let files = shm_leftovers(&self.domain);
        assert!(files.is_empty(), "iceoryx2 files left for {}: {files:?}", self.domain);
        let seen = self.nodes_seen.lock().map(|s| s.clone()).unwrap_or_default();
        let left: Vec<_> = seen.iter().filter(|d| d.exists()).collect();
        assert!(left.is_empty(), "node directories of {} left behind: {left:?}", self.domain);
    }
}

pub mod machine;
pub mod net;
pub mod tmux;

/// Runs the in-process reference `arm sim` with `args`; returns its summary and CSV trace.
pub fn reference(args: &[&str]) -> Result<(Summary, String)> {
    let bin = binaries()?.join("arm");
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let csv = dir.path().join("trace.csv");
    let json = dir.path().join("summary.json");
    let out = Command::new(bin)
        .arg("sim")
        .args(args)
        .arg("--csv")
        .arg(&csv)
        .arg("--json")
        .arg(&json)
        .arg("-q")
        .current_dir(root())
        .output()
        .map_err(|e| format!("running arm sim: {e}"))?;
    if !out.status.success() {
        return Err(format!("arm sim {args:?} failed: {}", String::from_utf8_lossy(&out.stderr)));
    }
    let summary = serde_json::from_str(&std::fs::read_to_string(&json).map_err(|e| e.to_string())?)
        .map_err(|e| format!("parsing sim's summary: {e}"))?;
    let trace = std::fs::read_to_string(&csv).map_err(|e| e.to_string())?;
    Ok((summary, trace))
}

/// Messages per topic in an MCAP file, read back with the `mcap` crate; every message
/// of a JSON channel must be a JSON object, and every sample of a service (not the
/// recorder's derived `arm/records/*` channels) must carry its `seq`. The raw channels
/// (`raw/*`, for replay) are counted as they are.
pub fn mcap_counts(path: &Path) -> Result<std::collections::BTreeMap<String, u64>> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut counts = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).map_err(|e| format!("{}: {e}", path.display()))? {
        let m = m.map_err(|e| format!("{}: {e}", path.display()))?;
        if m.channel.message_encoding == monitor::records::RAW_ENCODING {
            *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
            continue;
        }
        let v: serde_json::Value = serde_json::from_slice(&m.data).map_err(|e| format!("message not JSON: {e}"))?;
        let derived = m.channel.topic.starts_with("arm/records/");
        if !v.is_object() || (!derived && v.get("seq").is_none()) {
            return Err(format!("message on {} without seq: {v}", m.channel.topic));
        }
        if m.channel.schema.as_ref().is_none_or(|s| s.encoding != "jsonschema") {
            return Err(format!("channel {} has no JSON schema", m.channel.topic));
        }
        *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
    }
    Ok(counts)
}

/// Rows of `events.csv`.
pub fn events_rows(path: &Path) -> Result<Vec<monitor::records::EventRow>> {
    csv_rows(path)
}

/// Rows of `trace.csv`.
pub fn trace_rows(path: &Path) -> Result<Vec<monitor::records::TickRecord>> {
    csv_rows(path)
}

fn csv_rows<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<T>> {
    let mut r = csv::Reader::from_path(path).map_err(|e| format!("{}: {e}", path.display()))?;
    r.deserialize().map(|row| row.map_err(|e| format!("{}: {e}", path.display()))).collect()
}

/// The JSON messages of one topic of an MCAP file, in file order.
pub fn mcap_messages(path: &Path, topic: &str) -> Result<Vec<serde_json::Value>> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).map_err(|e| format!("{}: {e}", path.display()))? {
        let m = m.map_err(|e| format!("{}: {e}", path.display()))?;
        if m.channel.topic == topic {
            out.push(serde_json::from_slice(&m.data).map_err(|e| format!("message not JSON: {e}"))?);
        }
    }
    Ok(out)
}

/// The `u64` field `key` of a JSON message.
pub fn field(v: &serde_json::Value, key: &str) -> u64 {
    v.get(key).and_then(serde_json::Value::as_u64).unwrap_or_else(|| panic!("message without {key}: {v}"))
}

/// The Dynamixel backend over an emulated servo on a pseudo-terminal: `dxl-emulator`
/// with `emulator_args`, running `plant-dynamixel` with `driver_args`, as a plant command
/// for launch.sh.
pub fn dynamixel_plant_cmd(emulator_args: &str, driver_args: &str) -> Result<String> {
    let bin = binaries()?;
    Ok(format!(
        "{} {emulator_args} --run {} {driver_args}",
        bin.join("dxl-emulator").display(),
        bin.join("plant-dynamixel").display()
    ))
}

/// What `dxl-emulator --end-json FILE` wrote when its driver exited: the driver's exit
/// status and how each servo was left, with its counts. The one reader of the emulator's
/// closing counts in the tests (its prose line is for people).
#[derive(Debug, serde::Deserialize)]
pub struct EmulatorEnd {
    pub driver_status: i32,
    pub servos: Vec<ServoEnd>,
}

/// One servo in [`EmulatorEnd`].
#[derive(Debug, serde::Deserialize)]
pub struct ServoEnd {
    pub id: u8,
    /// The torque still on and the watchdog not fired: the driver left it driving.
    pub torque_on: bool,
    pub watchdog_stopped: bool,
    pub counts: ServoCounts,
}

/// The emulator's counts of one servo that the tests read (`dynamixel::emulator::EmulatorCounts`).
#[derive(Debug, serde::Deserialize)]
pub struct ServoCounts {
    /// Sync Writes that carried this servo's Goal Current.
    pub sync_goal_writes: u64,
    pub watchdog_expiries: u64,
    /// The longest time the torque was on with no packet for this servo, µs.
    pub torque_on_silence_max_us: u64,
}

impl EmulatorEnd {
    /// The file at `path`, parsed.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("the emulator's --end-json {}: {e}", path.display()))?;
        serde_json::from_str(&text).map_err(|e| format!("the emulator's --end-json {}: {e}\n{text}", path.display()))
    }

    /// Servo `id`'s end; an error naming the ids there are.
    pub fn servo(&self, id: u8) -> Result<&ServoEnd> {
        self.servos.iter().find(|s| s.id == id).ok_or_else(|| {
            format!("no servo {id} in the emulator's end (ids {:?})", self.servos.iter().map(|s| s.id).collect::<Vec<_>>())
        })
    }
}

/// "min / median / max" of the finite values in `v`, with `decimals` digits; "-" when
/// there is none: how the benches print a figure measured over several rounds.
pub fn spread(v: impl IntoIterator<Item = f64>, decimals: usize) -> String {
    let mut v: Vec<f64> = v.into_iter().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return "-".into();
    }
    v.sort_by(f64::total_cmp);
    format!("{:.decimals$} / {:.decimals$} / {:.decimals$}", v[0], v[v.len() / 2], v[v.len() - 1])
}

/// cyclictest's histogram (`-h`, `-q`): the wakes per µs of lateness over all its threads,
/// the ones beyond the histogram, and the largest: the machine's own anchor beside a bench.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Cyclictest {
    /// (µs, wakes), rising.
    pub bins: Vec<(u64, u64)>,
    pub overflows: u64,
    pub max_us: f64,
}

impl Cyclictest {
    /// Reads cyclictest's output: lines "<µs> <wakes per thread>…", then
    /// "# Histogram Overflows: <per thread>…" and "# Max Latencies: <per thread>…".
    pub fn parse(text: &str) -> Self {
        let numbers = |rest: &str| rest.split_whitespace().filter_map(|v| v.parse::<u64>().ok()).collect::<Vec<_>>();
        let mut c = Self::default();
        for line in text.lines() {
            if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
                c.overflows = numbers(rest).iter().sum();
            } else if let Some(rest) = line.strip_prefix("# Max Latencies:") {
                c.max_us = numbers(rest).into_iter().max().unwrap_or(0) as f64;
            } else if !line.starts_with('#') {
                let mut f = line.split_whitespace().map(|v| v.parse::<u64>().ok());
                if let Some(Some(us)) = f.next() {
                    c.bins.push((us, f.flatten().sum()));
                }
            }
        }
        c
    }

    /// The lateness at quantile `q` of every wake (the overflows counted beyond the last
    /// bin), µs; None without a wake.
    pub fn quantile_us(&self, q: f64) -> Option<f64> {
        let total: u64 = self.bins.iter().map(|b| b.1).sum::<u64>() + self.overflows;
        let want = (total as f64 * q).ceil() as u64;
        let mut seen = 0;
        for &(us, n) in &self.bins {
            seen += n;
            if seen >= want.max(1) {
                return Some(us as f64);
            }
        }
        (total > 0).then_some(self.max_us)
    }

    /// Wakes later than `us` µs, the overflows among them.
    pub fn later_than(&self, us: u64) -> u64 {
        self.bins.iter().filter(|b| b.0 > us).map(|b| b.1).sum::<u64>() + self.overflows
    }
}

#[cfg(test)]
mod cyclictest_tests {
    use super::Cyclictest;

    #[test]
    fn the_histogram_of_two_threads_is_summed_and_the_overflows_counted_beyond_it() {
        let out = "# /dev/cpu_dma_latency set to 0us\n000000 000000 000000\n000001 000090 000080\n000002 000008 000015\n000003 000001 000004\n# Total: 000099 000099\n# Histogram Overflows: 00001 00001\n# Max Latencies: 02417 00003\n";
        let c = Cyclictest::parse(out);
        assert_eq!(c.bins, [(0, 0), (1, 170), (2, 23), (3, 5)]);
        assert_eq!((c.overflows, c.max_us), (2, 2417.0));
        assert_eq!(c.quantile_us(0.5), Some(1.0));
        assert_eq!(c.quantile_us(0.95), Some(2.0));
        // 198 of 200 wakes within 3 µs: the last 1 % is beyond the histogram.
        assert_eq!(c.quantile_us(0.99), Some(3.0));
        assert_eq!(c.quantile_us(0.999), Some(2417.0));
        assert_eq!(c.later_than(1), 30);
        assert_eq!(Cyclictest::parse("").quantile_us(0.99), None);
    }
}
