//! A disk that fills during a run: the loop keeps its timing, the monitor stops writing,
//! keeps counting and reports the whole run; the launcher says the records were lost and
//! where; nothing half-written is left behind.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use tests::Stack;

const BOUND: Duration = Duration::from_secs(60);

/// A tmpfs of `size` mounted over `dir` (the stack's records directory), unmounted on drop.
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn mount(dir: &Path, size: &str) -> Self {
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir)
            .output()
            .expect("running mount(8)");
        assert!(
            out.status.success(),
            "mounting a {size} tmpfs on {} (this test needs root, as CI has): {}",
            dir.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        SmallDisk(dir.to_owned())
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_loses_records_not_the_run_and_says_where() {
    let stack = Stack::new("disk").unwrap().builtin_plant().args(["--duration", "3"]);
    // About a second of a 1 kHz run's records: the disk fills early in the run.
    let disk = SmallDisk::mount(stack.out.path(), "192k");
    let run = stack.run(BOUND).unwrap();
    let out = &run.outcome;
    out.expect_code(1, "a run whose records did not fit");
    let dir = stack.out.path().display().to_string();
    assert!(out.stderr.contains("RECORDS LOST") && out.stderr.contains(&dir), "the launcher's words:\n{}", out.stderr);
    assert!(out.stderr.contains("No space left on device"), "the monitor names the error:\n{}", out.stderr);
    assert!(out.stdout.contains("RECORDS      INCOMPLETE"), "the report marks the records:\n{}", out.stdout);
    // The loop itself was not touched: every state went through, the report counts them all.
    assert!(out.stdout.contains("3000"), "the report covers the whole run's 3000 ticks:\n{}", out.stdout);
    assert!(!out.stderr.contains("died"), "{}", out.stderr);
    let names: Vec<String> =
        std::fs::read_dir(stack.out.path()).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    assert!(
        !names.iter().any(|n| n.ends_with(".tmp") || n.ends_with(".recovering")),
        "half-written files left: {names:?}"
    );
    drop(disk);
    stack.assert_clean();
}
