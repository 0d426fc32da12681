//! The launcher's signals: SIGINT, SIGTERM, SIGHUP (a closed terminal) and SIGCHLD are blocked and taken with
//! `sigtimedwait`, so the wait for the children's ends, the reaper's deadlines and the
//! user's stop are one wait. The children get an empty mask again before they exec
//! ([`crate::placement::Placement::apply`]).

use std::time::Duration;

/// What ended a wait.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// SIGINT, SIGTERM or SIGHUP: stop the run.
    Stop,
    /// A child ended, or the time passed: look again.
    Look,
}

pub struct Signals {
    set: libc::sigset_t,
}

impl Signals {
    /// Blocks the four signals for this thread (the launcher's only one).
    pub fn block() -> std::io::Result<Self> {
        // SAFETY: sigset operations on a zeroed set we own; sigprocmask on this thread.
        unsafe {
            let mut set: libc::sigset_t = std::mem::zeroed();
            libc::sigemptyset(&mut set);
            for s in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP, libc::SIGCHLD] {
                libc::sigaddset(&mut set, s);
            }
            if libc::sigprocmask(libc::SIG_BLOCK, &set, std::ptr::null_mut()) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(Self { set })
        }
    }

    /// Waits at most `timeout` for one of the signals.
    pub fn wait(&self, timeout: Duration) -> Wake {
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: sigtimedwait on a set we built; the info struct may be null.
        let s = unsafe { libc::sigtimedwait(&self.set, std::ptr::null_mut(), &ts) };
        if s == libc::SIGHUP {
            // The terminal may be gone: what the launcher prints next must not panic on it.
            runtime::hangup::detach_hung_up_streams();
        }
        if s == libc::SIGINT || s == libc::SIGTERM || s == libc::SIGHUP {
            Wake::Stop
        } else {
            Wake::Look
        }
    }
}
