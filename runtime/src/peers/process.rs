//! A process by its pid, read from /proc: whether it exists, is stopped, its CPU time.

/// One process as the kernel knows it: its pid and its start time (clock ticks after
/// boot, `/proc/<pid>/stat` field 22), taken when the process was first seen. A pid is a
/// number the kernel gives again once its process is gone; the start time tells the
/// peer from a newer process under the same number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Process {
    pub pid: i32,
    /// None where `/proc` could not be read when it was seen (the pid alone then).
    pub(super) start: Option<u64>,
}

/// One look of a peer watch: its period `every` (ns) and the period's index on
/// CLOCK_MONOTONIC ([`crate::peers::Watch::check`]).
pub type Look = (u64, u64);

impl Process {
    /// Process `pid` as it is now.
    pub fn of(pid: i32) -> Self {
        Self { pid, start: proc_stat(pid).map(|s| s.start) }
    }

    /// Whether it is alive: the pid exists, is not a zombie (a zombie has died and waits
    /// only for its parent to reap it, late or never; `kill(pid, 0)` still answers for
    /// it), and is still this process, not a newer one given the same pid.
    pub fn alive(&self) -> bool {
        self.alive_by_pidfd().unwrap_or_else(|| self.alive_by_proc())
    }

    /// [`Process::alive`] through a pidfd (pidfd_open(2)), opened once and kept for the
    /// process's life: one `poll` a look, where `/proc` costs `kill`, an open, reads and a
    /// close (measured: a chain's controller spent a tenth of its CPU on them). A pidfd
    /// refers to one process, never to a newer one given the same pid, and is readable
    /// once that process has exited, a zombie too. None: no pidfd here (a kernel before
    /// 5.3, a filter that refuses the call), and `/proc` answers.
    fn alive_by_pidfd(&self) -> Option<bool> {
        use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
        static OPEN: std::sync::Mutex<Vec<(Process, OwnedFd)>> = std::sync::Mutex::new(Vec::new());
        let mut open = OPEN.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let fd = match open.iter().find(|(p, _)| p == self) {
            Some((_, fd)) => fd.as_raw_fd(),
            None => {
                // SAFETY: pidfd_open(2) takes a pid and flags and returns a new fd or -1.
                let raw = unsafe { libc::syscall(libc::SYS_pidfd_open, self.pid, 0) };
                if raw < 0 {
                    let gone = std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH);
                    return gone.then_some(false);
                }
                // SAFETY: a new fd of ours, owned from here on.
                let fd = unsafe { OwnedFd::from_raw_fd(raw as i32) };
                // The pidfd is of whichever process holds the pid now: it is this one only
                // if that one started when this one did, and no zombie.
                if !self.alive_by_proc() {
                    return Some(false);
                }
                let raw = fd.as_raw_fd();
                open.push((*self, fd));
                raw
            }
        };
        let mut poll = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
        // SAFETY: one valid pollfd, no wait.
        let ready = unsafe { libc::poll(&mut poll, 1, 0) };
        if ready < 0 {
            return None;
        }
        if ready > 0 {
            // Exited: its fd is of no more use.
            open.retain(|(p, _)| p != self);
        }
        Some(ready == 0)
    }

    /// [`Process::alive`] from `/proc`.
    fn alive_by_proc(&self) -> bool {
        // SAFETY: kill(2) with signal 0 only checks that the process exists.
        let rc = unsafe { libc::kill(self.pid, 0) };
        if rc != 0 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH) {
            return false;
        }
        match proc_stat(self.pid) {
            Some(now) => !matches!(now.state, 'Z' | 'X') && self.start.is_none_or(|s| s == now.start),
            // /proc unreadable (another mount namespace): the pid's existence alone.
            None => true,
        }
    }

    /// [`Process::alive`], its answer kept on the asking thread for the rest of `look`:
    /// the peer watch's look. A process serving a chain's joints looks at the same peer
    /// process once per joint in one look, and each look is a system call at least; the
    /// watches of a process look in the same period, so the first asks and
    /// the others take its answer, however long the wake between them took.
    pub fn alive_kept(&self, look: Look) -> bool {
        thread_local! {
            static KEPT: std::cell::RefCell<Vec<(Process, Look, bool)>> = const { std::cell::RefCell::new(Vec::new()) };
        }
        let kept = KEPT.with_borrow(|k| k.iter().find(|(p, at, _)| p == self && *at == look).map(|e| e.2));
        if let Some(alive) = kept {
            return alive;
        }
        let alive = self.alive();
        KEPT.with_borrow_mut(|k| {
            k.retain(|(p, at, _)| p != self && *at == look);
            k.push((*self, look, alive));
        });
        alive
    }

    /// Whether it is stopped (SIGSTOP, a debugger): state `T` or `t`. A stopped process's
    /// node stays `Alive`; only its progress tells.
    pub fn stopped(&self) -> bool {
        proc_stat(self.pid)
            .is_some_and(|now| matches!(now.state, 'T' | 't') && self.start.is_none_or(|s| s == now.start))
    }
}

/// Whether process `pid` is alive now (see [`Process::alive`]); for a pid learned at
/// this moment. A pid kept for later is a [`Process`], which a reused pid cannot fool.
pub fn process_exists(pid: i32) -> bool {
    Process::of(pid).alive()
}

/// What `/proc/<pid>/stat` says of a process (proc(5)): the one reader of that file in
/// the workspace (the peer watch, `arm top`'s registry, the benches' CPU figures).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProcStat {
    /// Its state (field 3): R, S, D, T (stopped), t (traced), Z (zombie), X (dead), …
    pub state: char,
    /// Its parent's pid (field 4).
    pub parent: i32,
    /// CPU time in user and kernel mode (fields 14 and 15), clock ticks.
    pub cpu_ticks: u64,
    /// When it started after boot (field 22), clock ticks: with the pid, a process no
    /// later one given the same pid can be mistaken for.
    pub start: u64,
}

impl ProcStat {
    /// The CPU time, s.
    pub fn cpu_s(&self) -> f64 {
        // SAFETY: sysconf(3) reads a constant.
        self.cpu_ticks as f64 / unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64
    }
}

/// `/proc/<pid>/stat` of process `pid`, if it can be read.
pub fn proc_stat(pid: i32) -> Option<ProcStat> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The fields follow the command name, which is in parentheses and may hold spaces:
    // the state (field 3) first, the parent (field 4) next, utime and stime 11 and 12
    // after the state, the start time (field 22) 19 after it.
    let fields: Vec<&str> = stat[stat.rfind(')')? + 1..].split_whitespace().collect();
    let number = |i: usize| fields.get(i)?.parse::<u64>().ok();
    Some(ProcStat {
        state: fields.first()?.chars().next()?,
        parent: fields.get(1)?.parse().ok()?,
        cpu_ticks: number(11)? + number(12)?,
        start: number(19)?,
    })
}
