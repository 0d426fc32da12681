//! Small files other processes write (registry entries, live status): read without
//! trusting them, and the wall-clock stamp they carry.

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
