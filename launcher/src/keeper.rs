//! The launcher's keeper: what a launcher holds for its run (the domain's files, the
//! domain lock, the loop's CPUs' idle-state hold) is released even when the launcher is
//! killed with -9 and its own clean-up never runs.
//!
//! `arm run` starts `arm keep` first, in a session of its own (so Ctrl-C and a kill of
//! the launcher's process group do not reach it), with the read end of a pipe as its
//! stdin. The launcher writes `done` into the pipe once it has cleaned up itself, at its
//! normal end. Any other end of the pipe (the kernel closes it when the launcher dies) is
//! a launcher that left its run behind: the keeper waits until the stack's processes
//! have ended (they do not depend on the launcher: they run to the run's end, or fail
//! safe on their own), then releases what the launcher held.

use std::io::{Read, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::domain;
use crate::idle;

/// What the keeper is told when the launcher has cleaned up by itself.
const DONE: &[u8] = b"done";

/// How often the keeper looks whether the stack's processes have ended.
const LOOK_EVERY: Duration = Duration::from_millis(100);

/// What `arm keep` releases for a launcher.
#[derive(Debug, Clone, clap::Args)]
pub struct KeepArgs {
    /// The launcher's process id (its idle-state holder files carry it)
    #[arg(long, value_name = "PID")]
    pub launcher: u32,
    /// The stack's iceoryx2 domain
    #[arg(long, value_name = "NAME")]
    pub domain: String,
    /// The loop's CPUs whose idle states the launcher held (none: it held none)
    #[arg(long, value_name = "CPUS", value_delimiter = ',')]
    pub idle_cpus: Vec<usize>,
}

/// The launcher's end of the pipe; dropping it tells the keeper the launcher is done.
pub struct Keeper {
    pipe: Option<std::io::PipeWriter>,
}

impl Keeper {
    /// Starts `arm keep` (the binary `bin`) for this launcher's run in `domain`.
    pub fn start(bin: &Path, domain: &str, idle_cpus: &[usize]) -> std::io::Result<Self> {
        let (reader, writer) = std::io::pipe()?;
        let mut cmd = Command::new(bin);
        cmd.args(["keep", "--launcher", &std::process::id().to_string(), "--domain", domain]);
        if !idle_cpus.is_empty() {
            let list: Vec<String> = idle_cpus.iter().map(usize::to_string).collect();
            cmd.args(["--idle-cpus", &list.join(",")]);
        }
        cmd.stdin(reader).stdout(Stdio::null());
        // SAFETY: setsid(2) only, between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                libc::setsid();
                Ok(())
            });
        }
        // The keeper is not waited for: it outlives the launcher by design, and init
        // reaps it once the launcher is gone.
        cmd.spawn()?;
        Ok(Self { pipe: Some(writer) })
    }
}

impl Drop for Keeper {
    fn drop(&mut self) {
        if let Some(mut p) = self.pipe.take() {
            let _ = p.write_all(DONE);
        }
    }
}

/// `arm keep`: waits for the launcher's word; without it, waits for the stack to end and
/// releases what the launcher held.
pub fn keep(args: &KeepArgs) -> i32 {
    let mut said = Vec::new();
    let _ = std::io::stdin().lock().take(64).read_to_end(&mut said);
    if said == DONE {
        return 0;
    }
    runtime::say!(
        "arm keep: the launcher (pid {}) is gone without cleaning up: the stack's processes in domain {} run to \
         their end, then its files, lock and idle-state hold are released",
        args.launcher, args.domain
    );
    while domain::live_nodes(&args.domain).is_ok_and(|n| !n.is_empty()) {
        std::thread::sleep(LOOK_EVERY);
    }
    let mut released = Vec::new();
    match domain::clean_up(&args.domain) {
        Ok(()) => released.push(format!("domain {}'s shared memory", args.domain)),
        Err(why) => runtime::say!("arm keep: {why}"),
    }
    if domain::release_lock(&domain::lock_path(&args.domain)) {
        released.push("the domain lock".into());
    }
    if runtime::registry::remove_if_of(&runtime::registry::dir(), &args.domain, args.launcher) {
        released.push("its entry in the registry of runs".into());
    }
    if !args.idle_cpus.is_empty() {
        match idle::release(&args.idle_cpus, args.launcher) {
            Ok(()) => released.push(format!("the idle-state hold of CPU(s) {:?}", args.idle_cpus)),
            Err(e) => runtime::say!("arm keep: releasing the idle-state hold: {e}"),
        }
    }
    runtime::say!("arm keep: released {}", released.join(", "));
    0
}

/// Where `arm keep` is: the `arm` binary that runs this launcher.
pub fn binary() -> PathBuf {
    std::env::current_exe().unwrap_or_else(|_| "arm".into())
}
