//! A run's manifest: what ran, built how, on which scenario, so that a replay can say
//! whether it replays the same thing. The launcher (and `sim --out`) writes it into the
//! records directory before the run; the monitor copies it into `run.mcap`'s metadata
//! and `summary.json`.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The manifest's file in a records directory.
pub const MANIFEST_JSON: &str = "manifest.json";

/// The name of the manifest's metadata record in `run.mcap`.
pub const MCAP_METADATA: &str = "arm.manifest";

/// How the records hold floats, in words.
pub const FLOATS: &str = "the samples' channels of run.mcap (ROS 1 schemas, and raw/*): each sample's \
                          #[repr(C)] bytes, little-endian, exact (NaN payloads too); the events' JSON \
                          channel, trace.csv and events.csv: shortest round-trip decimals (a non-finite \
                          float is null in JSON)";

/// What this build is: the stack's version, its commit, the compiler, the target and
/// its CPU features (no `-C target-cpu` is set: the baseline of the target, so FMA is
/// never fused in; Rust never contracts a * b + c on its own).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Build {
    pub version: String,
    pub commit: String,
    pub rustc: String,
    pub target: String,
    pub target_features: String,
}

impl Build {
    /// The build of this binary.
    pub fn this() -> Self {
        Self {
            version: env!("CARGO_PKG_VERSION").into(),
            commit: env!("ARM_BUILD_COMMIT").into(),
            rustc: env!("ARM_BUILD_RUSTC").into(),
            target: env!("ARM_BUILD_TARGET").into(),
            target_features: env!("ARM_BUILD_TARGET_FEATURES").into(),
        }
    }

    /// The first field in which `other` differs from this build, as (field, this, other).
    pub fn difference(&self, other: &Build) -> Option<(&'static str, String, String)> {
        let pairs = [
            ("version", &self.version, &other.version),
            ("commit", &self.commit, &other.commit),
            ("rustc", &self.rustc, &other.rustc),
            ("target", &self.target, &other.target),
            ("target_features", &self.target_features, &other.target_features),
        ];
        pairs.into_iter().find(|(_, a, b)| a != b).map(|(k, a, b)| (k, a.clone(), b.clone()))
    }
}

/// A run's manifest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Manifest {
    pub build: Build,
    /// `stepped` or `realtime`.
    pub clock: String,
    /// The launcher's command line, as it was given.
    pub command_line: Vec<String>,
    /// The scenario file as given, its text and that text's SHA-256.
    pub scenario_file: String,
    pub scenario_file_text: String,
    pub scenario_file_sha256: String,
    /// The scenario the processes ran (the file with the command line's overrides), as
    /// TOML, and its SHA-256: what a replay runs.
    pub scenario_toml: String,
    pub scenario_sha256: String,
    /// SHA-256 of each binary that ran, by process name.
    pub binaries: BTreeMap<String, String>,
    pub floats: String,
}

/// The SHA-256 of `bytes`, in hex.
pub fn sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// The SHA-256 of the file at `path`, kept for the rest of the process while the file's
/// key ([`file_key`]) stays what it was: a chain's launcher writes a manifest for every
/// joint, each naming the same binaries (tens of MB each with their debug info), and
/// hashing them again for every joint took most of its start-up. Beneath that, a hash is
/// kept across runs in the user's cache directory ([`kept_hashes_dir`]).
fn file_sha256(path: &Path) -> std::io::Result<String> {
    type Kept = (std::path::PathBuf, String, String);
    static KEPT: std::sync::Mutex<Vec<Kept>> = std::sync::Mutex::new(Vec::new());
    let meta = std::fs::metadata(path)?;
    let key = file_key(&meta);
    let mut kept = KEPT.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some((.., hash)) = kept.iter().find(|(p, k, _)| p == path && *k == key) {
        return Ok(hash.clone());
    }
    let hash = kept_sha256(path, &meta, kept_hashes_dir().as_deref())?;
    kept.retain(|(p, ..)| p != path);
    kept.push((path.to_owned(), key, hash.clone()));
    Ok(hash)
}

/// Where hashes of binaries are kept between runs: `$XDG_CACHE_HOME/arm-stack/sha256`, or
/// `~/.cache/arm-stack/sha256`; None without either variable (then every run hashes).
/// Every launch hashed each binary it starts (about 160 MB with their debug info, 0.15 s
/// of CPU before the first process started).
pub fn kept_hashes_dir() -> Option<std::path::PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(std::path::PathBuf::from)
        .or_else(|| std::env::var_os("HOME").filter(|v| !v.is_empty()).map(|h| Path::new(&h).join(".cache")))?;
    Some(base.join("arm-stack").join("sha256"))
}

/// What identifies a file's contents without reading them, as git's index does: device,
/// inode, size, and modification and change times in ns. Writing the file changes its
/// change time, which no program can set back.
fn file_key(meta: &std::fs::Metadata) -> String {
    use std::os::unix::fs::MetadataExt;
    let ns = |s: i64, n: i64| i128::from(s) * 1_000_000_000 + i128::from(n);
    format!(
        "{} {} {} {} {}",
        meta.dev(),
        meta.ino(),
        meta.size(),
        ns(meta.mtime(), meta.mtime_nsec()),
        ns(meta.ctime(), meta.ctime_nsec())
    )
}

/// How long ago a file must have been modified for its hash to be kept between runs.
const SETTLED: std::time::Duration = std::time::Duration::from_secs(1);

/// The SHA-256 of `path` (whose metadata is `meta`), from `dir` while its entry's key is
/// the file's; otherwise read, hashed and kept there (one small file per path, replaced
/// whole by a rename, so launches at once never see half an entry). A cache that cannot
/// be read or written only costs the hashing.
fn kept_sha256(path: &Path, meta: &std::fs::Metadata, dir: Option<&Path>) -> std::io::Result<String> {
    let key = file_key(meta);
    let entry = dir.map(|d| d.join(sha256(path.as_os_str().as_encoded_bytes())));
    if let Some(text) = entry.as_ref().and_then(|e| std::fs::read_to_string(e).ok()) {
        if let Some((k, hash)) = text.trim_end().rsplit_once(' ') {
            if k == key && hash.len() == 64 {
                return Ok(hash.to_owned());
            }
        }
    }
    let hash = sha256(&std::fs::read(path)?);
    // A file written within the last second may be written again within the same tick of
    // the file system's clock, keeping its key: it is not kept yet (git's "racy" entries).
    let settled = meta.modified().ok().and_then(|m| m.elapsed().ok()).is_some_and(|age| age >= SETTLED);
    if let (Some(dir), Some(entry), true) = (dir, entry, settled) {
        let fresh = entry.with_extension(format!("{}.new", std::process::id()));
        let written = std::fs::create_dir_all(dir)
            .and_then(|()| std::fs::write(&fresh, format!("{key} {hash}\n")))
            .and_then(|()| std::fs::rename(&fresh, &entry));
        if written.is_err() {
            let _ = std::fs::remove_file(&fresh);
        }
    }
    Ok(hash)
}

impl Manifest {
    /// The manifest of a run of `scenario` (read from `scenario_file`) in `clock`, by
    /// the binaries `binaries` (process name, path; one that cannot be read is hashed as
    /// `unreadable: …`).
    pub fn new(
        scenario: &protocol::Scenario,
        scenario_file: &Path,
        clock: protocol::Clock,
        binaries: &[(&str, &Path)],
    ) -> Self {
        let text = std::fs::read_to_string(scenario_file).unwrap_or_default();
        let toml = scenario.to_toml();
        let binaries = binaries
            .iter()
            .map(|(name, path)| {
                let hash = file_sha256(path).unwrap_or_else(|e| format!("unreadable: {e}"));
                ((*name).to_owned(), hash)
            })
            .collect();
        Self {
            build: Build::this(),
            clock: clock.to_string(),
            command_line: std::env::args().collect(),
            scenario_file: scenario_file.display().to_string(),
            scenario_file_sha256: sha256(text.as_bytes()),
            scenario_file_text: text,
            scenario_sha256: sha256(toml.as_bytes()),
            scenario_toml: toml,
            binaries,
            floats: FLOATS.into(),
        }
    }

    pub fn write(&self, dir: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(dir.join(MANIFEST_JSON), text + "\n")
    }

    /// The manifest in `dir`, if one is there and reads.
    pub fn read(dir: &Path) -> Option<Self> {
        Self::read_checked(dir).ok().flatten()
    }

    /// The manifest in `dir`: None when there is no file, or what is wrong with the one
    /// there (a manifest that does not read is damage, not an absence).
    pub fn read_checked(dir: &Path) -> Result<Option<Self>, String> {
        let path = dir.join(MANIFEST_JSON);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("{}: {e}", path.display())),
        };
        serde_json::from_str(&text).map(Some).map_err(|e| format!("{}: not a manifest: {e}", path.display()))
    }

    /// As MCAP metadata: flat string pairs (`build.commit`, `binary.gate`, …).
    pub fn metadata(&self) -> BTreeMap<String, String> {
        let b = &self.build;
        let mut m = BTreeMap::from([
            ("build.version".to_owned(), b.version.clone()),
            ("build.commit".to_owned(), b.commit.clone()),
            ("build.rustc".to_owned(), b.rustc.clone()),
            ("build.target".to_owned(), b.target.clone()),
            ("build.target_features".to_owned(), b.target_features.clone()),
            ("clock".to_owned(), self.clock.clone()),
            ("command_line".to_owned(), self.command_line.join(" ")),
            ("scenario_file".to_owned(), self.scenario_file.clone()),
            ("scenario_file_text".to_owned(), self.scenario_file_text.clone()),
            ("scenario_file_sha256".to_owned(), self.scenario_file_sha256.clone()),
            ("scenario_toml".to_owned(), self.scenario_toml.clone()),
            ("scenario_sha256".to_owned(), self.scenario_sha256.clone()),
            ("floats".to_owned(), self.floats.clone()),
        ]);
        m.extend(self.binaries.iter().map(|(k, v)| (format!("binary.{k}"), v.clone())));
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_manifest_names_its_build_and_its_scenario_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("s.toml");
        std::fs::write(&file, "[trigger]\nnu = 0.2\n").unwrap();
        let scenario = protocol::Scenario::load(&file).unwrap();
        let m = Manifest::new(&scenario, &file, protocol::Clock::Stepped, &[("sim", &file)]);
        assert_eq!(m.scenario_file_sha256, sha256(b"[trigger]\nnu = 0.2\n"));
        assert_eq!(m.binaries["sim"], m.scenario_file_sha256, "a binary is hashed by its bytes");
        // The effective scenario reads back as itself.
        let back = protocol::config::RawScenario::from_toml(&m.scenario_toml).unwrap().validate().unwrap();
        assert_eq!(back, scenario);
        m.write(dir.path()).unwrap();
        assert_eq!(Manifest::read(dir.path()), Some(m.clone()));
        assert_eq!(m.metadata()["binary.sim"], m.binaries["sim"]);
        let mut other = m.build.clone();
        other.commit = "0000".into();
        assert_eq!(m.build.difference(&other).map(|d| d.0), Some("commit"));
        assert_eq!(sha256(b""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
    }

    /// A binary's hash is kept while the file stays as it was, and made again once it
    /// changed (a rebuild between two runs of one process).
    #[test]
    fn a_kept_hash_is_the_files_until_the_file_changes() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("binary");
        std::fs::write(&file, "one").unwrap();
        assert_eq!(file_sha256(&file).unwrap(), sha256(b"one"));
        assert_eq!(file_sha256(&file).unwrap(), sha256(b"one"));
        std::fs::write(&file, "three").unwrap();
        assert_eq!(file_sha256(&file).unwrap(), sha256(b"three"));
        assert!(file_sha256(&dir.path().join("none")).is_err());
    }

    /// A hash kept on disk is used while its key is the file's (an entry planted with a
    /// wrong hash is what comes back, so it was not hashed again), and the file is hashed
    /// afresh once it changed.
    #[test]
    fn a_hash_kept_between_runs_is_used_until_the_file_changes() {
        let dir = tempfile::tempdir().unwrap();
        let (file, kept) = (dir.path().join("binary"), dir.path().join("kept"));
        let written_long_ago = |text: &str| {
            std::fs::write(&file, text).unwrap();
            let hour_ago = std::time::SystemTime::now() - std::time::Duration::from_secs(3600);
            std::fs::File::options().write(true).open(&file).unwrap().set_modified(hour_ago).unwrap();
        };
        let meta = || std::fs::metadata(&file).unwrap();
        written_long_ago("one");
        assert_eq!(kept_sha256(&file, &meta(), Some(&kept)).unwrap(), sha256(b"one"));
        let entries: Vec<_> = std::fs::read_dir(&kept).unwrap().flatten().map(|e| e.path()).collect();
        assert_eq!(entries.len(), 1, "one entry, no temporary left: {entries:?}");
        let planted = "f".repeat(64);
        std::fs::write(&entries[0], format!("{} {planted}\n", file_key(&meta()))).unwrap();
        assert_eq!(kept_sha256(&file, &meta(), Some(&kept)).unwrap(), planted);
        // Changed: hashed again, and not kept while it was written just now.
        std::fs::write(&file, "three").unwrap();
        assert_eq!(kept_sha256(&file, &meta(), Some(&kept)).unwrap(), sha256(b"three"));
        assert!(std::fs::read_to_string(&entries[0]).unwrap().ends_with(&format!("{planted}\n")));
        written_long_ago("three");
        assert_eq!(kept_sha256(&file, &meta(), Some(&kept)).unwrap(), sha256(b"three"));
        assert_eq!(std::fs::read_to_string(&entries[0]).unwrap(), format!("{} {}\n", file_key(&meta()), sha256(b"three")));
        // Without a cache directory, or with one that cannot be made, it still hashes.
        assert_eq!(kept_sha256(&file, &meta(), None).unwrap(), sha256(b"three"));
        assert_eq!(kept_sha256(&file, &meta(), Some(&file.join("x"))).unwrap(), sha256(b"three"));
    }
}
