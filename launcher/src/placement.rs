//! Where the processes run and at what priority: CPU affinity and SCHED_FIFO, set in
//! each child between fork and exec through the system calls (no `taskset`, no `chrt`).

use std::os::unix::process::CommandExt;
use std::process::Command;

/// A set of CPUs, as a taskset-style list (`1`, `0-2,5`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Cpus(pub Vec<usize>);

impl Cpus {
    /// Parses a CPU list; every CPU must be online here.
    pub fn parse(list: &str, online: usize) -> Result<Self, String> {
        let mut cpus = Vec::new();
        for part in list.split(',') {
            let (a, b) = match part.split_once('-') {
                Some((a, b)) => (a, b),
                None => (part, part),
            };
            let (Ok(a), Ok(b)) = (a.trim().parse::<usize>(), b.trim().parse::<usize>()) else {
                return Err(format!("{list:?} is not a CPU list (e.g. 1 or 0-2,5)"));
            };
            if a > b || b >= online {
                return Err(format!("{list:?}: this machine has CPUs 0-{}", online.saturating_sub(1)));
            }
            cpus.extend(a..=b);
        }
        cpus.sort_unstable();
        cpus.dedup();
        Ok(Self(cpus))
    }

    /// The list as taskset writes it.
    pub fn list(&self) -> String {
        self.0.iter().map(usize::to_string).collect::<Vec<_>>().join(",")
    }

    fn set(&self) -> libc::cpu_set_t {
        // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET stays inside it for the
        // CPUs parse accepted (fewer than CPU_SETSIZE on any machine this runs on).
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &c in &self.0 {
                libc::CPU_SET(c, &mut set);
            }
            set
        }
    }
}

/// The CPUs online here.
pub fn online_cpus() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

/// Whether this process may use SCHED_FIFO at `priority` (tried on a short-lived thread).
pub fn fifo_permitted(priority: i32) -> bool {
    std::thread::spawn(move || {
        let param = libc::sched_param { sched_priority: priority };
        // SAFETY: on the calling thread only, with a valid parameter.
        unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0 }
    })
    .join()
    .unwrap_or(false)
}

/// How one child is placed.
#[derive(Debug, Clone, Default)]
pub struct Placement {
    pub cpus: Option<Cpus>,
    pub fifo: Option<i32>,
}

impl Placement {
    /// Sets up `cmd` so that, in the child, the CPUs and the scheduling are applied and
    /// the signals the launcher blocks for itself are unblocked again.
    pub fn apply(&self, cmd: &mut Command) {
        let set = self.cpus.as_ref().map(Cpus::set);
        let fifo = self.fifo;
        // SAFETY: between fork and exec only async-signal-safe system calls are made, on
        // values prepared before the fork.
        unsafe {
            cmd.pre_exec(move || {
                let mut none: libc::sigset_t = std::mem::zeroed();
                libc::sigemptyset(&mut none);
                libc::sigprocmask(libc::SIG_SETMASK, &none, std::ptr::null_mut());
                if let Some(set) = &set {
                    if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                }
                if let Some(p) = fifo {
                    let param = libc::sched_param { sched_priority: p };
                    if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                }
                Ok(())
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_parse_like_taskset_and_name_the_rule() {
        assert_eq!(Cpus::parse("1", 2), Ok(Cpus(vec![1])));
        assert_eq!(Cpus::parse("0-2,5,1", 8), Ok(Cpus(vec![0, 1, 2, 5])));
        assert_eq!(Cpus::parse("0-2,5", 8).unwrap().list(), "0,1,2,5");
        assert!(Cpus::parse("2", 2).unwrap_err().contains("CPUs 0-1"));
        assert!(Cpus::parse("x", 2).unwrap_err().contains("not a CPU list"));
        assert!(Cpus::parse("1-0", 2).is_err());
    }
}
