//! The domain a stack runs in: one stack per domain (its nodes and a lock), the config
//! file outside readers use, and the removal of what the domain leaves in /dev/shm and
//! /tmp/iceoryx2 once every process of it has exited.

use std::fs::{self, File};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

use protocol::services::{NODE_BRIDGE, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, NODE_PLANT};
use runtime::peers::NodeTable;
use runtime::{domain_config, domain_config_file};

/// The live nodes of `domain`, as (name, pid).
pub fn live_nodes(domain: &str) -> anyhow::Result<Vec<(String, i32)>> {
    let nodes = NodeTable::read_config(&domain_config(domain)?)?;
    Ok(nodes
        .alive_names()
        .into_iter()
        .flat_map(|n| nodes.pids(&n).iter().map(move |&p| (n.clone(), p)).collect::<Vec<_>>())
        .collect())
}

/// The stack's own processes among `nodes`: outside readers may wait for a run, the
/// stack's own may not be there.
pub fn stack_nodes(nodes: &[(String, i32)]) -> Vec<String> {
    let own = [NODE_PLANT, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, NODE_BRIDGE];
    nodes.iter().filter(|(n, _)| own.contains(&n.as_str())).map(|(n, p)| format!("{n} {p}")).collect()
}

/// The domain's lock: two launchers started at once would both pass the node check
/// before either stack's nodes exist; the one that holds the lock runs.
pub struct DomainLock {
    path: PathBuf,
    _file: File,
}

/// The lock file of `domain`: `$TMPDIR/arm-stack-DOMAIN.lock`.
pub fn lock_path(domain: &str) -> PathBuf {
    let dir = std::env::var_os("TMPDIR").map_or_else(|| PathBuf::from("/tmp"), PathBuf::from);
    dir.join(format!("arm-stack-{domain}.lock"))
}

/// Removes a dead launcher's lock file, unless another launcher holds it now; whether
/// it was removed.
pub fn release_lock(path: &Path) -> bool {
    let Ok(file) = File::open(path) else { return false };
    // SAFETY: flock(2) on the file just opened; released when it closes.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        return false;
    }
    fs::remove_file(path).is_ok()
}

impl DomainLock {
    pub fn take(domain: &str) -> Result<Self, String> {
        let path = lock_path(domain);
        let file = fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| format!("cannot open the domain lock {}: {e}", path.display()))?;
        // SAFETY: flock(2) on the file just opened.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let holder = fs::read_to_string(&path).unwrap_or_default();
            return Err(format!(
                "--domain {domain} is in use by another launcher (pid {}, lock {}): choose another --domain",
                holder.trim(),
                path.display()
            ));
        }
        let _ = fs::write(&path, std::process::id().to_string());
        Ok(Self { path, _file: file })
    }
}

impl Drop for DomainLock {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.path);
    }
}

/// Writes `out/config/iceoryx2.toml`: `cd out && iox2 service list` then sees the stack.
pub fn write_config_file(domain: &str, out: &Path) -> anyhow::Result<PathBuf> {
    let dir = out.join("config");
    fs::create_dir_all(&dir)?;
    let path = dir.join("iceoryx2.toml");
    let text = format!(
        "# iceoryx2 configuration of the stack domain {domain}: the prefix its shared memory uses.\n{}",
        domain_config_file(domain)?
    );
    fs::write(&path, text)?;
    Ok(path)
}

/// Removes the domain's files once no process uses it: iceoryx2 removes a service when
/// its last user leaves, but the domain's management file (and whatever a killed process
/// left, its node's directory among it) is the owner's to remove, and only then.
pub fn clean_up(domain: &str) -> Result<(), String> {
    let live = live_nodes(domain).map_err(|e| e.to_string())?;
    if !live.is_empty() {
        let who: Vec<String> = live.iter().map(|(n, p)| format!("{n} {p}")).collect();
        return Err(format!("left domain {domain}'s shared memory alone: still used by {}", who.join(", ")));
    }
    runtime::remove_domain_files(domain);
    remove_prefixed(&runtime::iceoryx2_dir(), &protocol::services::domain_prefix(domain));
    Ok(())
}

/// Removes every entry under `dir` whose name starts with `prefix`, then the
/// directories that this left empty (a killed process's node directory).
fn remove_prefixed(dir: &Path, prefix: &str) -> bool {
    let Ok(entries) = fs::read_dir(dir) else { return false };
    let mut emptied = false;
    for e in entries.flatten() {
        let path = e.path();
        let is_dir = e.file_type().is_ok_and(|t| t.is_dir());
        if e.file_name().to_string_lossy().starts_with(prefix) {
            let _ = if is_dir { fs::remove_dir_all(&path) } else { fs::remove_file(&path) };
            emptied = true;
        } else if is_dir && remove_prefixed(&path, prefix) && fs::read_dir(&path).is_ok_and(|mut d| d.next().is_none())
        {
            let _ = fs::remove_dir(&path);
        }
    }
    emptied
}
