//! Where the programs a test starts are: the release binaries (built once a run), the
//! plant driver under test, the Python environment, the npm client, the emulated servo.

use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;

use crate::*;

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

