//! A stack launched through `launch.sh` in a domain of its own, and what it leaves.

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use crate::*;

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

