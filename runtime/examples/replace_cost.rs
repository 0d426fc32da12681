//! What replacing a small file a few times a second costs (the live status): a plain
//! `rename` over the old file against `runtime::files::replace_file`, each 300 times with
//! 21 kB (a live status's size), in a directory of the file system the records go to:
//! the time each took and the bytes that went to the disk (`/proc/self/io`: written,
//! less those dropped before they reached it).
//!
//! `cargo run --release -p runtime --example replace_cost -- out`

use std::path::Path;
use std::time::Instant;

/// The bytes this process has sent to the disk so far: written, less cancelled.
fn disk_bytes() -> Result<i64, Box<dyn std::error::Error>> {
    let io = std::fs::read_to_string("/proc/self/io")?;
    let field = |name: &str| -> i64 {
        io.lines().find_map(|l| l.strip_prefix(name)?.trim().parse().ok()).unwrap_or(0)
    };
    Ok(field("write_bytes:") - field("cancelled_write_bytes:"))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let parent = std::env::args().nth(1).unwrap_or_else(|| "out".into());
    std::fs::create_dir_all(&parent)?;
    let dir = tempfile::tempdir_in(&parent)?;
    let (new, target) = (dir.path().join(".status.tmp"), dir.path().join("live.json"));
    let bytes = vec![b'x'; 21_000];
    let replace = |how: &str, new: &Path, target: &Path| match how {
        "rename" => std::fs::rename(new, target),
        _ => runtime::files::replace_file(new, target),
    };
    println!("{}: 300 replacements of a 21 kB file each way", dir.path().display());
    for how in ["rename", "replace_file", "rename", "replace_file"] {
        let (before, start) = (disk_bytes()?, Instant::now());
        for _ in 0..300 {
            std::fs::write(&new, &bytes)?;
            replace(how, &new, &target)?;
        }
        let each_us = start.elapsed().as_secs_f64() / 300.0 * 1e6;
        println!("{how:<13} {each_us:>6.0} µs each, {:>9} bytes to the disk", disk_bytes()? - before);
    }
    Ok(())
}
