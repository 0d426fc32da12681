//! SIGHUP, what a closed terminal or a dropped ssh connection sends, taken as the stop
//! request it is: the same path as SIGTERM (the safe stop, the records, the report,
//! exit 130), never the default action that kills the process on the spot.
//!
//! Once a terminal has hung up, writing to it fails (EIO), and a Rust `println!` or
//! `eprintln!` panics on that error. So the stream that is a hung-up terminal is sent to
//! `/dev/null` first: the exit lines are lost with the terminal, the records are not.

use std::io;

/// The process's SIGHUP handler: a hung-up terminal on stdout or stderr goes to
/// `/dev/null`, then the process sends itself SIGTERM, so whatever SIGTERM does at that
/// moment (iceoryx2's flag once its handler is in, the default before) SIGHUP does.
extern "C" fn on_hangup(_: libc::c_int) {
    // SAFETY: only async-signal-safe calls (isatty's ioctl, open, dup2, close, kill) and
    // errno, which is restored before returning.
    unsafe {
        let errno = *libc::__errno_location();
        detach_if_hung_up(&[libc::STDOUT_FILENO, libc::STDERR_FILENO]);
        libc::kill(libc::getpid(), libc::SIGTERM);
        *libc::__errno_location() = errno;
    }
}

/// Each of `fds` that is a terminal which hung up (isatty fails with EIO) is replaced by
/// `/dev/null`. A terminal still there, a pipe or a file is left alone.
///
/// # Safety
/// Async-signal-safe; may be called from a signal handler.
unsafe fn detach_if_hung_up(fds: &[libc::c_int]) {
    let mut null = -1;
    for &fd in fds {
        if libc::isatty(fd) == 0 && *libc::__errno_location() == libc::EIO {
            if null < 0 {
                null = libc::open(c"/dev/null".as_ptr(), libc::O_WRONLY);
            }
            if null >= 0 {
                libc::dup2(null, fd);
            }
        }
    }
    if null > libc::STDERR_FILENO {
        libc::close(null);
    }
}

/// Installs the stop signals' handlers: called first in the `main` of every process of
/// the stack. SIGHUP's is this module's; SIGINT's and SIGTERM's are iceoryx2's (a flag
/// that [`crate::termination_requested`] reads), which iceoryx2 itself installs only at
/// a node's first wait: a process that never waited (a plant whose peers were up when it
/// started) was killed outright by a SIGTERM, with its torque on. A failure (sigaction
/// refusing a valid handler: not seen) is said and the process goes on as before,
/// SIGHUP ending it outright.
pub fn install() {
    // Nothing can have been caught before the handler is in, so the flag it returns is false.
    crate::SignalHandler::termination_requested();
    if let Err(e) = try_install() {
        crate::say!("warning: SIGHUP will end this process without its safe stop: installing its handler: {e}");
    }
}

fn try_install() -> io::Result<()> {
    // SAFETY: a zeroed sigaction with our handler and an empty mask.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_hangup as *const () as libc::sighandler_t;
        action.sa_flags = libc::SA_RESTART;
        libc::sigemptyset(&mut action.sa_mask);
        if libc::sigaction(libc::SIGHUP, &action, std::ptr::null_mut()) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Where a stop is noticed (the launcher's `sigtimedwait`, [`crate::termination_requested`],
/// the emulator's signal flag): the streams that were a terminal which hung up are sent
/// to `/dev/null`, so the lines and the report that follow cannot panic on EIO. A process
/// stopped by the launcher's SIGTERM after a hang-up shares the dead terminal too.
pub fn detach_hung_up_streams() {
    // SAFETY: see `detach_if_hung_up`; here from ordinary code.
    unsafe { detach_if_hung_up(&[libc::STDOUT_FILENO, libc::STDERR_FILENO]) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pipe_is_not_taken_for_a_hung_up_terminal() {
        let mut fds = [0; 2];
        // SAFETY: a pipe of our own, checked and closed here.
        unsafe {
            assert_eq!(libc::pipe(fds.as_mut_ptr()), 0);
            let before = libc::fcntl(fds[1], libc::F_GETFL);
            detach_if_hung_up(&[fds[1]]);
            // Still the pipe: its write end takes a byte the read end gets back.
            assert_eq!(libc::write(fds[1], b"x".as_ptr().cast(), 1), 1);
            let mut b = [0u8; 1];
            assert_eq!(libc::read(fds[0], b.as_mut_ptr().cast(), 1), 1);
            assert_eq!(libc::fcntl(fds[1], libc::F_GETFL), before);
            libc::close(fds[0]);
            libc::close(fds[1]);
        }
    }
}
