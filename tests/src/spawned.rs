//! A started process with a bound on its wait: its exit status and output, or a failure
//! that says it hung.

use std::io::{BufRead, BufReader, Read};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::*;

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

/// `arm ARGS…` (a replay, a post, a check) run from the workspace root, at most `bound`:
/// its outcome, or why it could not be started or did not end in time.
pub fn arm(args: &[&str], bound: Duration) -> Result<Outcome> {
    let mut cmd = Command::new(crate::binaries()?.join("arm"));
    cmd.args(args).current_dir(crate::root());
    Spawned::spawn(cmd)?.wait(bound)
}
