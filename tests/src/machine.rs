//! Who has the machine: a test whose stack runs on the realtime clock has it alone, every
//! other test (stepped runs, replays, bad input, the CLI) shares it with the others.
//!
//! The claim is an flock(2) on one file in the temporary directory, taken by the test's
//! process the first time it starts a process and held until the process ends: shared,
//! or exclusive from the first realtime launch on. Each test is a process of its own
//! (nextest, and `./test.sh` without it), so the realtime tests run one at a time with
//! nothing beside them, while the rest run on every core. The lock is the machine's, not
//! the checkout's: two checkouts' suites on one machine keep out of each other's way.

use std::fs::File;
use std::os::fd::AsRawFd;
use std::sync::Mutex;

/// What a test needs of the machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Claim {
    /// Runs beside other tests: no timing claim.
    Shared,
    /// A realtime stack: its deadlines and stall bounds are about the stack, so nothing
    /// else runs meanwhile.
    Alone,
}

/// This process's claim (the file and what it holds), kept until the process exits.
static HELD: Mutex<Option<(File, Claim)>> = Mutex::new(None);

/// When this process was granted the machine alone, for [`log_alone_time`].
static ALONE_SINCE: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();

/// At exit, with `ARM_MACHINE_LOG` set, appends the seconds this process had the machine
/// alone to that file, one line a test: how much of a suite's time its realtime tests
/// hold the machine (docs/performance.md, "Building").
extern "C" fn log_alone_time() {
    let (Some(since), Some(path)) = (ALONE_SINCE.get(), std::env::var_os("ARM_MACHINE_LOG")) else { return };
    let exe = std::env::args().collect::<Vec<_>>().join(" ");
    if let Ok(mut f) = File::options().create(true).append(true).open(path) {
        use std::io::Write;
        let _ = writeln!(f, "{:.3} {exe}", since.elapsed().as_secs_f64());
    }
}

/// The lock file every test of every checkout on this machine claims.
pub fn lock_path() -> std::path::PathBuf {
    std::env::temp_dir().join("arm-stack-tests.machine.lock")
}

/// Takes `claim` for the rest of this process (blocking until it is granted): a shared
/// claim held is raised to `Alone` when asked, never lowered.
pub fn claim(claim: Claim) -> crate::Result<()> {
    let mut held = HELD.lock().map_err(|_| "the machine claim's lock is poisoned")?;
    if let Some((_, had)) = held.as_ref() {
        if *had >= claim {
            return Ok(());
        }
    }
    let file = match held.take() {
        Some((file, _)) => file,
        None => File::options()
            .create(true)
            .truncate(false)
            .write(true)
            .open(lock_path())
            .map_err(|e| format!("opening the machine lock {}: {e}", lock_path().display()))?,
    };
    let op = match claim {
        Claim::Shared => libc::LOCK_SH,
        Claim::Alone => libc::LOCK_EX,
    };
    // SAFETY: flock(2) on a file this process keeps open. It blocks until granted: a
    // test that would wait for ever is ended by the runner's timeout.
    if unsafe { libc::flock(file.as_raw_fd(), op) } != 0 {
        return Err(format!("flock {}: {}", lock_path().display(), std::io::Error::last_os_error()));
    }
    *held = Some((file, claim));
    if claim == Claim::Alone && ALONE_SINCE.set(std::time::Instant::now()).is_ok() {
        // SAFETY: registers a plain function with no captured state, run once at exit.
        unsafe { libc::atexit(log_alone_time) };
    }
    Ok(())
}

/// Takes what starting `cmd` needs of the machine ([`claim_of`] its words).
pub fn claim_for(cmd: &std::process::Command) -> crate::Result<()> {
    let words: Vec<String> =
        std::iter::once(cmd.get_program()).chain(cmd.get_args()).map(|w| w.to_string_lossy().into_owned()).collect();
    claim(claim_of(&words))
}

/// What a command line needs: a launch (`launch.sh`, `arm run`) on the realtime clock has
/// the machine alone, anything else shares it. `words` are the program and its arguments
/// (a `bash -c` line is one word holding the whole line).
pub fn claim_of<S: AsRef<str>>(words: &[S]) -> Claim {
    let line: Vec<&str> = words.iter().flat_map(|w| w.as_ref().split_whitespace()).collect();
    let launches = line.iter().enumerate().any(|(i, w)| {
        w.ends_with("launch.sh") || ((*w == "arm" || w.ends_with("/arm")) && line.get(i + 1) == Some(&"run"))
    });
    let stepped = line.windows(2).any(|p| p[0] == "--clock" && p[1] == "stepped") || line.contains(&"--clock=stepped");
    if launches && !stepped {
        Claim::Alone
    } else {
        Claim::Shared
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_realtime_launch_has_the_machine_alone_and_the_rest_share_it() {
        assert_eq!(claim_of(&["/r/launch.sh", "--no-build", "--duration", "2"]), Claim::Alone);
        assert_eq!(claim_of(&["bash", "-c", "./launch.sh --view --duration 2"]), Claim::Alone);
        assert_eq!(claim_of(&["ip", "netns", "exec", "a", "/r/launch.sh", "--side", "plant"]), Claim::Alone);
        assert_eq!(claim_of(&["/r/target/release/arm", "run", "--config", "c.toml"]), Claim::Alone);
        assert_eq!(claim_of(&["/r/launch.sh", "--clock", "stepped"]), Claim::Shared);
        assert_eq!(claim_of(&["bash", "-c", "./launch.sh --clock=stepped --out x"]), Claim::Shared);
        assert_eq!(claim_of(&["/r/target/release/arm", "replay", "out/run1"]), Claim::Shared);
        assert_eq!(claim_of(&["/r/target/release/arm", "sim", "--duration", "2"]), Claim::Shared);
        assert_eq!(claim_of(&["bash", "-c", "arm bench --duration 3"]), Claim::Shared);
    }
}
