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
    /// process once per joint in one look, and each look is two system calls and a read
    /// of /proc; the watches of a process look in the same period, so the first asks and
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
