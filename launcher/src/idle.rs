//! CPU idle states for a realtime run: the loop sleeps most of each period, and leaving
//! a halted CPU is most of its wake-up lateness. The loop's CPUs get a per-CPU PM QoS
//! resume-latency limit (sysfs); the others keep their idle states, so a virtual
//! machine's host does not see every vCPU busy.
//!
//! Several launchers may hold the same CPU: each leaves a holder file, the first saves
//! the CPU's own value and the last one out restores it, all under one lock (`flock`). A
//! killed launcher's holder is stale (its pid is gone): the next launcher removes it and,
//! if no live holder is left, restores the saved value.

use std::fs::{self, File};
use std::io;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

const DIR: &str = "/run/arm-cpu-idle";

fn qos_file(cpu: usize) -> PathBuf {
    PathBuf::from(format!("/sys/devices/system/cpu/cpu{cpu}/power/pm_qos_resume_latency_us"))
}

/// Whether every one of `cpus`' PM QoS files may be written here (root).
pub fn writable(cpus: &[usize]) -> bool {
    cpus.iter().all(|&c| fs::OpenOptions::new().write(true).open(qos_file(c)).is_ok())
}

/// The sysfs file of `cpu`, for messages.
pub fn file_of(cpu: usize) -> String {
    qos_file(cpu).display().to_string()
}

struct Locked<'a>(&'a File);

impl<'a> Locked<'a> {
    fn new(f: &'a File) -> io::Result<Self> {
        // SAFETY: flock(2) on an open file of ours.
        if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) } != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(Self(f))
    }
}

impl Drop for Locked<'_> {
    fn drop(&mut self) {
        // SAFETY: as above.
        unsafe { libc::flock(self.0.as_raw_fd(), libc::LOCK_UN) };
    }
}

/// This launcher's hold on the loop's CPUs' idle states; released on drop.
pub struct IdleHold {
    cpus: Vec<usize>,
    lock: File,
    pid: u32,
}

impl IdleHold {
    /// Holds `cpus` out of idle states slower than `latency_us` to leave (0: none at all).
    pub fn take(cpus: &[usize], latency_us: u32) -> io::Result<Self> {
        fs::create_dir_all(DIR)?;
        let lock = File::create(Path::new(DIR).join("lock"))?;
        let hold = Self { cpus: cpus.to_vec(), lock, pid: std::process::id() };
        // In this file 0 means "no limit" and "n/a" "no idle state at all".
        let value = if latency_us == 0 { "n/a".to_owned() } else { latency_us.to_string() };
        {
            let _locked = Locked::new(&hold.lock)?;
            for &c in cpus {
                let orig = Path::new(DIR).join(format!("cpu{c}.orig"));
                if !orig.exists() {
                    fs::write(&orig, fs::read_to_string(qos_file(c))?)?;
                }
                File::create(hold.holder(c))?;
                fs::write(qos_file(c), &value)?;
            }
        }
        Ok(hold)
    }

    fn holder(&self, cpu: usize) -> PathBuf {
        HolderOf { pid: self.pid }.holder(cpu)
    }
}

/// The holder files of one launcher.
struct HolderOf {
    pid: u32,
}

impl HolderOf {
    fn holder(&self, cpu: usize) -> PathBuf {
        Path::new(DIR).join(format!("cpu{cpu}.holder.{}", self.pid))
    }

    /// Whether a live launcher other than this one holds `cpu`; stale holders go.
    fn held_by_another(&self, cpu: usize) -> bool {
        let prefix = format!("cpu{cpu}.holder.");
        let Ok(entries) = fs::read_dir(DIR) else { return false };
        let mut held = false;
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some(pid) = name.strip_prefix(&prefix).and_then(|p| p.parse::<i32>().ok()) else { continue };
            if pid as u32 == self.pid {
                continue;
            }
            // A zombie launcher holds nothing any more.
            if runtime::peers::process_exists(pid) {
                held = true;
            } else {
                let _ = fs::remove_file(e.path());
            }
        }
        held
    }
}

impl Drop for IdleHold {
    fn drop(&mut self) {
        let _ = release_held(&self.lock, &self.cpus, self.pid);
    }
}

/// Releases the hold that launcher `pid` took on `cpus` (a launcher killed before its
/// own release ran): its holder files go, and each CPU no live launcher holds gets its
/// own value back.
pub fn release(cpus: &[usize], pid: u32) -> io::Result<()> {
    let lock = File::create(Path::new(DIR).join("lock"))?;
    release_held(&lock, cpus, pid)
}

fn release_held(lock: &File, cpus: &[usize], pid: u32) -> io::Result<()> {
    let _locked = Locked::new(lock)?;
    let hold = HolderOf { pid };
    for &c in cpus {
        let _ = fs::remove_file(hold.holder(c));
        let orig = Path::new(DIR).join(format!("cpu{c}.orig"));
        if !hold.held_by_another(c) {
            if let Ok(v) = fs::read_to_string(&orig) {
                if fs::write(qos_file(c), v.trim()).is_ok() {
                    let _ = fs::remove_file(&orig);
                }
            }
        }
    }
    Ok(())
}
