//! One shutdown escalation for every group of children the launcher stops (a stack's
//! processes, a chain's stacks and its bus host, the live viewer): SIGTERM then SIGCONT,
//! so a stopped process takes its TERM like a running one and ends as it would (a
//! driver's safe stop, the monitor's records), then SIGKILL to whoever is left once the
//! grace has passed. [`Escalation`] is the policy as a value, for the event loops;
//! [`stop`] runs it to the end for a group stopped at once.

use std::time::{Duration, Instant};

/// How long a group has between its TERM and its KILL when it is stopped at once.
pub const GRACE: Duration = Duration::from_secs(1);

/// What to send to a group on its way down: once begun, TERM and CONT; KILL once, the
/// grace after.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Escalation {
    grace: Duration,
    termed: Option<Instant>,
    killed: bool,
}

impl Escalation {
    pub const fn new(grace: Duration) -> Self {
        Self { grace, termed: None, killed: false }
    }

    /// Asks the group to stop at `now`: TERM and CONT the first time, nothing again.
    pub fn begin(&mut self, now: Instant) -> &'static [i32] {
        if self.termed.is_some() {
            return &[];
        }
        self.termed = Some(now);
        &[libc::SIGTERM, libc::SIGCONT]
    }

    /// Whether [`Escalation::begin`] was called.
    pub fn begun(&self) -> bool {
        self.termed.is_some()
    }

    /// What is due at `now`: KILL, once, from the grace after the TERM on.
    pub fn due(&mut self, now: Instant) -> &'static [i32] {
        match self.termed {
            Some(t) if !self.killed && now >= t + self.grace => {
                self.killed = true;
                &[libc::SIGKILL]
            }
            _ => &[],
        }
    }

    /// When [`Escalation::due`] will next have something to send, if ever.
    pub fn next(&self) -> Option<Instant> {
        self.termed.filter(|_| !self.killed).map(|t| t + self.grace)
    }
}

/// Children that can be signalled together and reaped.
pub trait Group {
    /// Sends `signal` to every child not yet reaped.
    fn signal(&mut self, signal: i32);
    /// Reaps whoever has ended; whether none is left.
    fn reap(&mut self) -> bool;
}

/// Stops `group` now: TERM and CONT, then up to `grace` for it to end (`wait` sleeps or
/// waits for a signal, at most the time it is given), then KILL to whoever is left, and
/// reaps them.
pub fn stop(group: &mut impl Group, grace: Duration, mut wait: impl FnMut(Duration)) {
    let mut escalation = Escalation::new(grace);
    let start = Instant::now();
    for &s in escalation.begin(start) {
        group.signal(s);
    }
    while !group.reap() {
        let now = Instant::now();
        let due = escalation.due(now);
        for &s in due {
            group.signal(s);
        }
        match escalation.next() {
            Some(at) => wait((at - now).min(Duration::from_millis(50))),
            // Killed: a KILLed child ends at once; wait for it without a bound.
            None => wait(Duration::from_millis(5)),
        }
    }
}

/// Waits for `child` to end by itself, at most `bound` (polled every 20 ms); its status if
/// it did.
pub fn wait_for(child: &mut std::process::Child, bound: Duration) -> Option<std::process::ExitStatus> {
    let until = Instant::now() + bound;
    loop {
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        if Instant::now() >= until {
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

impl Group for std::process::Child {
    fn signal(&mut self, signal: i32) {
        if self.try_wait().ok().flatten().is_none() {
            // SAFETY: kill(2) on our own child, which has not been reaped (try_wait says so).
            unsafe { libc::kill(self.id() as i32, signal) };
        }
    }
    fn reap(&mut self) -> bool {
        !matches!(self.try_wait(), Ok(None))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn term_and_cont_once_then_kill_once_after_the_grace() {
        let t0 = Instant::now();
        let mut e = Escalation::new(Duration::from_millis(500));
        assert_eq!((e.due(t0), e.next(), e.begun()), (&[][..], None, false), "nothing before it begins");
        assert_eq!(e.begin(t0), &[libc::SIGTERM, libc::SIGCONT]);
        assert_eq!(e.begin(t0 + Duration::from_millis(10)), &[] as &[i32], "a second stop asks nothing new");
        assert_eq!(e.next(), Some(t0 + Duration::from_millis(500)));
        assert_eq!(e.due(t0 + Duration::from_millis(499)), &[] as &[i32]);
        assert_eq!(e.due(t0 + Duration::from_millis(500)), &[libc::SIGKILL]);
        assert_eq!((e.due(t0 + Duration::from_secs(9)), e.next()), (&[][..], None), "KILL once");
    }

    #[test]
    fn stop_terms_a_child_that_ends_on_term_and_kills_one_that_ignores_it() {
        // `sleep` ends on TERM; one that ignores TERM (inherited through exec) is KILLed.
        let mut polite = std::process::Command::new("sleep").arg("30").spawn().unwrap();
        let t = Instant::now();
        stop(&mut polite, Duration::from_secs(5), std::thread::sleep);
        assert!(t.elapsed() < Duration::from_secs(5), "ended on its TERM, before the grace");
        let status = polite.wait().unwrap();
        assert_eq!(std::os::unix::process::ExitStatusExt::signal(&status), Some(libc::SIGTERM));

        let mut stubborn = std::process::Command::new("sh")
            .args(["-c", "trap '' TERM; echo up; exec sleep 30"])
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut up = String::new();
        std::io::BufRead::read_line(&mut std::io::BufReader::new(stubborn.stdout.take().unwrap()), &mut up).unwrap();
        stop(&mut stubborn, Duration::from_millis(200), std::thread::sleep);
        let status = stubborn.wait().unwrap();
        assert_eq!(std::os::unix::process::ExitStatusExt::signal(&status), Some(libc::SIGKILL));
    }
}
