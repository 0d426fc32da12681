//! Small files other processes write (registry entries, live status): read without
//! trusting them, replaced whole, and the wall-clock stamp they carry.

use std::path::Path;

/// Reads a small file that another process writes, trusting nothing about it: opened
/// without blocking (a FIFO put in its place would hang a blocking open), refused unless
/// it is a regular file of at most `limit` bytes.
pub fn read_small_file(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new().read(true).custom_flags(libc::O_NONBLOCK).open(path)?;
    let meta = f.metadata()?;
    if !meta.file_type().is_file() {
        return Err(std::io::Error::new(std::io::ErrorKind::InvalidData, "not a regular file"));
    }
    if meta.len() > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("{} bytes, more than the {limit} such a file has", meta.len()),
        ));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    Read::by_ref(&mut f).take(limit + 1).read_to_end(&mut bytes)?;
    Ok(bytes)
}

/// Now, ms since the Unix epoch.
pub fn unix_ms() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis() as u64)
}

/// Puts the file at `new` in the place of `target`, whole: a reader of `target` sees the
/// old file or the new one, never neither. `new` is gone afterwards.
///
/// For a file rewritten a few times a second (the live status). A `rename` over an
/// existing file makes ext4 write the new file's data to the disk at once (its
/// `auto_da_alloc` guard against zero-length files after a crash), each time: measured
/// here (`cargo run --release -p runtime --example replace_cost`), 180–600 µs a rename of
/// 21 kB and every byte written, where an exchange of the two names
/// (`renameat2(RENAME_EXCHANGE)`) and the removal of the old file take 50–70 µs and write
/// nothing, the old data dropped before it reaches the disk. Where there is nothing
/// to exchange with (the first time) or the file system cannot exchange, a `rename`.
pub fn replace_file(new: &Path, target: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = |p: &Path| std::ffi::CString::new(p.as_os_str().as_bytes()).map_err(std::io::Error::other);
    let (from, to) = (c(new)?, c(target)?);
    // SAFETY: two NUL-terminated paths relative to the working directory, and a flag.
    let rc = unsafe {
        libc::renameat2(libc::AT_FDCWD, from.as_ptr(), libc::AT_FDCWD, to.as_ptr(), libc::RENAME_EXCHANGE)
    };
    if rc == 0 {
        // `new` now names the old file.
        return std::fs::remove_file(new);
    }
    match std::io::Error::last_os_error().raw_os_error() {
        Some(libc::ENOENT | libc::EINVAL | libc::ENOSYS | libc::EOPNOTSUPP) => std::fs::rename(new, target),
        _ => Err(std::io::Error::last_os_error()),
    }
}

/// Writes `bytes` into `path` whole: into `.NAME.tmp` beside it first, then put in its
/// place ([`replace_file`]), so a reader sees the old file or the new one. A failed write
/// (a full disk) leaves no temporary file behind.
pub fn write_whole(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    std::fs::write(&tmp, bytes).and_then(|()| replace_file(&tmp, path)).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replaced_file_holds_the_new_bytes_and_nothing_else_is_left() {
        let dir = tempfile::tempdir().unwrap();
        let (new, target) = (dir.path().join(".status.tmp"), dir.path().join("status"));
        for (i, text) in ["first", "second, longer", "third"].iter().enumerate() {
            std::fs::write(&new, text).unwrap();
            replace_file(&new, &target).unwrap();
            assert_eq!(std::fs::read_to_string(&target).unwrap(), *text, "write {i}");
            let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
            assert_eq!(names, ["status"], "write {i} left more than the file");
        }
        // A reader never finds the place empty while the file is replaced.
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let reader = {
            let (stop, target) = (stop.clone(), target.clone());
            std::thread::spawn(move || {
                let mut reads = 0u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let text = std::fs::read_to_string(&target).expect("the file was missing during a replace");
                    assert!(text == "third" || text.starts_with("again"), "{text:?}");
                    reads += 1;
                }
                reads
            })
        };
        for i in 0..500 {
            std::fs::write(&new, format!("again {i}")).unwrap();
            replace_file(&new, &target).unwrap();
        }
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        assert!(reader.join().unwrap() > 0);
        std::fs::write(&new, "third").unwrap();
        replace_file(&new, &target).unwrap();
        // A missing new file is an error, and the target stays.
        assert!(replace_file(&new, &target).is_err());
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "third");
    }
}
