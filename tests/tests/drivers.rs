//! A driver written from docs/drivers.md with a device table of its own
//! (`plant/examples/deadband_arm.rs`, `[device.deadband_arm]`), added without a field in
//! the contract crate: the driver reads and checks its table, `arm check --plant-cmd`
//! asks it to, and the run goes through it.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use tests::*;

const BOUND: Duration = Duration::from_secs(120);

/// The example driver, built if this run has not built it yet.
fn deadband_arm() -> PathBuf {
    binaries().unwrap();
    let exe = root().join("target/release/examples/deadband_arm");
    if !exe.exists() {
        let mut cargo = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()));
        cargo.args(["build", "--release", "-p", "plant", "--example", "deadband_arm"]).current_dir(root());
        Spawned::spawn(cargo).unwrap().wait(BOUND).unwrap().expect_code(0, "building the example driver");
    }
    exe
}

/// A one-second scenario of the paper's arm with `device` as its device table's body.
fn scenario(dir: &Path, name: &str, device: &str) -> PathBuf {
    let path = dir.join(format!("{name}.toml"));
    let text = format!("name = \"{name}\"\n[simulation]\nduration_s = 1.0\n\n[device.deadband_arm]\n{device}\n");
    std::fs::write(&path, text).unwrap();
    path
}

fn arm_check(config: &Path, plant_cmd: Option<&Path>) -> Outcome {
    let mut cmd = Command::new(binaries().unwrap().join("arm"));
    cmd.arg("check").arg("--config").arg(config);
    if let Some(p) = plant_cmd {
        cmd.arg("--plant-cmd").arg(p);
    }
    Spawned::spawn(cmd).unwrap().wait(BOUND).unwrap()
}

#[test]
fn a_driver_checks_its_own_device_table_and_arm_check_asks_it() {
    let exe = deadband_arm();
    let dir = tempfile::tempdir().unwrap();
    let good = scenario(dir.path(), "good", "deadband_nm = 0.2");
    let out = arm_check(&good, Some(&exe));
    out.expect_code(0, "a valid device table");
    assert!(out.stderr.contains("[device.deadband_arm]: valid for this driver"), "{}", out.stderr);

    let wide = scenario(dir.path(), "wide", "deadband_nm = 9.0");
    let out = arm_check(&wide, Some(&exe));
    out.expect_code(1, "a deadband beyond the driver's rule");
    for words in ["device.deadband_arm.deadband_nm", "= 9", "must be 0–5 N·m", "refused the scenario"] {
        assert!(out.stderr.contains(words), "the refusal says {words:?}:\n{}", out.stderr);
    }
    // The contract crate does not read the table: without the driver it is not checked.
    arm_check(&wide, None).expect_code(0, "the scenario without its driver");

    let typo = scenario(dir.path(), "typo", "dead_band_nm = 0.2");
    let out = arm_check(&typo, Some(&exe));
    out.expect_code(1, "an unknown key of the device table");
    assert!(out.stderr.contains("[device.deadband_arm]") && out.stderr.contains("dead_band_nm"), "{}", out.stderr);

    // A table outside `device` is still a typo of the scenario's own.
    let path = dir.path().join("stray.toml");
    std::fs::write(&path, "name = \"stray\"\n[devise.deadband_arm]\ndeadband_nm = 0.2\n").unwrap();
    let out = arm_check(&path, Some(&exe));
    out.expect_code(1, "an unknown top-level table");
    assert!(out.stderr.contains("devise"), "{}", out.stderr);
}

#[test]
fn a_driver_with_its_own_table_runs_the_stack_and_its_table_acts() {
    let exe = deadband_arm().display().to_string();
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str, device: &str| {
        let config = scenario(dir.path(), name, device).display().to_string();
        let stack = Stack::new(&format!("dead{name}")).unwrap().plant(&exe).args(["--clock", "stepped", "--config", &config]);
        let r = stack.run(BOUND).unwrap();
        r.outcome.expect_code(0, &format!("a stepped run through the deadband driver ({device})"));
        let trace = std::fs::read_to_string(&r.trace_path).unwrap();
        stack.assert_clean();
        (config, trace)
    };
    // No deadband: the simulated arm itself, so the run is the reference's bit for bit.
    let (config, trace) = run("none", "deadband_nm = 0.0");
    let (_, expected) = reference(&["--config", &config]).unwrap();
    assert!(trace == expected, "with no deadband the driver is the simulated arm: the trace differs from arm sim's");
    // A deadband of 2 N·m drops the law's small torques: another run.
    let (_, trace) = run("wide", "deadband_nm = 2.0");
    assert!(trace != expected, "a 2 N·m deadband changes the run");
}
