//! A test's iceoryx2 domain: a unique name, and what of it is left on the machine (its
//! files in /dev/shm, its node directories, its processes).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, Ordering};

/// A domain no other test (or run) uses: tag, process id and a counter.
pub fn unique_domain(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    let tag: String = tag.chars().filter(|c| c.is_ascii_alphanumeric()).take(12).collect();
    format!("t{}_{}_{}", tag, std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

/// iceoryx2's directory of node directories (one per node, named by the node's id, holding
/// its tag files, which carry the domain's prefix).
fn node_dirs_dir() -> PathBuf {
    runtime::iceoryx2_dir().join("nodes")
}

/// The entries of `dir` whose names start with `prefix`.
fn entries_with_prefix(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else { return Vec::new() };
    entries.flatten().filter(|e| e.file_name().to_string_lossy().starts_with(prefix)).map(|e| e.path()).collect()
}

/// Every node's directory in [`node_dirs_dir`].
fn node_dirs() -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(node_dirs_dir()) else { return Vec::new() };
    entries.flatten().map(|e| e.path()).filter(|p| p.is_dir()).collect()
}

/// Files iceoryx2 left for `domain` in /dev/shm and /tmp/iceoryx2, the nodes' own
/// directories included.
pub fn shm_leftovers(domain: &str) -> Vec<String> {
    let prefix = protocol::services::domain_prefix(domain);
    let iox2 = runtime::iceoryx2_dir();
    let dirs = [PathBuf::from("/dev/shm"), iox2.clone(), node_dirs_dir(), iox2.join("services")];
    dirs.into_iter()
        .chain(node_dirs())
        .flat_map(|dir| entries_with_prefix(&dir, &prefix))
        .map(|p| p.display().to_string())
        .collect()
}

/// The node directories that hold a file of `domain`: the nodes of that domain's live
/// processes (and of dead ones not yet cleaned up).
pub fn node_dirs_of(domain: &str) -> Vec<PathBuf> {
    let prefix = protocol::services::domain_prefix(domain);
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
        // One stack's process (`--domain D`), or a chain's, serving D among its joints'
        // domains (`--domains D1,D2,…`).
        let serves = |w: &[String]| match w[0].as_str() {
            "--domain" => w[1] == domain,
            "--domains" => w[1].split(',').any(|d| d == domain),
            _ => false,
        };
        if args.windows(2).any(serves)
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

