//! Time a virtual machine's host took from it during a run (steal time, the eighth field
//! of each `cpuN` line of /proc/stat): a vCPU the host does not run misses deadlines that
//! no process of the stack can keep. A realtime run's last lines name the CPUs that lost a
//! noticeable share of the run (before its outcome), so its misses are not blamed on the
//! stack alone.

use std::time::{Duration, Instant};

/// The run's start, for [`say_since_start`]: one run a launcher.
static START: std::sync::OnceLock<Steal> = std::sync::OnceLock::new();

/// Notes each CPU's steal time now, as the run's start.
pub fn mark_start() {
    if let Some(now) = Steal::now() {
        let _ = START.set(now);
    }
}

/// Says (as `arm run`) what the host took since [`mark_start`], if worth saying: called
/// once the run's processes have ended, before its outcome, which stays the last line.
pub fn say_since_start() {
    if let Some(said) = START.get().and_then(Steal::since) {
        runtime::say!("arm run: {said}");
    }
}

/// Below this share of the run's wall time on every CPU, nothing is said.
const WORTH_SAYING: f64 = 0.01;

/// Each CPU's steal time at one moment, and that moment.
struct Steal {
    at: Instant,
    cpus: Vec<(usize, Duration)>,
}

impl Steal {
    /// Now, from /proc/stat; None where it cannot be read (not Linux, no procfs).
    fn now() -> Option<Self> {
        let text = std::fs::read_to_string("/proc/stat").ok()?;
        // SAFETY: sysconf has no preconditions.
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
        Some(Self { at: Instant::now(), cpus: per_cpu(&text, u64::try_from(hz).ok().filter(|&h| h > 0)?) })
    }

    /// What to say about the steal since `self`, if any CPU lost at least 1 % of the time.
    fn since(&self) -> Option<String> {
        let later = Self::now()?;
        words(&self.cpus, &later.cpus, later.at - self.at)
    }
}

/// Each `cpuN` line's steal field (the eighth number), in ticks of `hz`.
fn per_cpu(stat: &str, hz: u64) -> Vec<(usize, Duration)> {
    stat.lines()
        .filter_map(|line| {
            let mut fields = line.split_ascii_whitespace();
            let cpu = fields.next()?.strip_prefix("cpu")?.parse::<usize>().ok()?;
            let ticks = fields.nth(7)?.parse::<u64>().ok()?;
            Some((cpu, Duration::from_nanos(ticks.saturating_mul(1_000_000_000) / hz)))
        })
        .collect()
}

/// The line for the steal between `before` and `after` over `span`, if worth saying.
fn words(before: &[(usize, Duration)], after: &[(usize, Duration)], span: Duration) -> Option<String> {
    let lost: Vec<(usize, Duration)> = after
        .iter()
        .filter_map(|&(cpu, t)| {
            let was = before.iter().find(|(c, _)| *c == cpu).map_or(Duration::ZERO, |&(_, d)| d);
            Some((cpu, t.checked_sub(was)?))
        })
        .collect();
    if span.is_zero() || !lost.iter().any(|(_, d)| d.as_secs_f64() / span.as_secs_f64() >= WORTH_SAYING) {
        return None;
    }
    let each: Vec<String> =
        lost.iter().map(|(cpu, d)| format!("CPU {cpu} {:.0} ms", d.as_secs_f64() * 1e3)).collect();
    Some(format!(
        "this machine's host ran other work on its CPUs during the run (steal time in /proc/stat): {} of {:.1} s; \
         deadlines missed meanwhile may be the host's, not the stack's",
        each.join(", "),
        span.as_secs_f64()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAT: &str = "cpu  5771151 36 768813 3780123 48908 0 10405 135478 0 0\n\
                        cpu0 2884053 23 351613 1954506 34101 0 1542 77557 0 0\n\
                        cpu1 2887098 13 417200 1825616 14807 0 8863 57920 0 0\n\
                        intr 1 2 3\n";

    #[test]
    fn each_cpus_steal_is_its_eighth_field() {
        let cpus = per_cpu(STAT, 100);
        assert_eq!(cpus, vec![(0, Duration::from_millis(775_570)), (1, Duration::from_millis(579_200))]);
    }

    #[test]
    fn a_share_of_one_percent_on_one_cpu_is_named_and_less_is_not() {
        let before = vec![(0, Duration::from_millis(1000)), (1, Duration::from_millis(500))];
        let span = Duration::from_secs(3);
        let quiet = vec![(0, Duration::from_millis(1020)), (1, Duration::from_millis(510))];
        assert_eq!(words(&before, &quiet, span), None);
        let stolen = vec![(0, Duration::from_millis(1810)), (1, Duration::from_millis(510))];
        let said = words(&before, &stolen, span).unwrap_or_default();
        assert!(said.contains("CPU 0 810 ms, CPU 1 10 ms of 3.0 s"), "{said}");
    }
}
