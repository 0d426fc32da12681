//! Time a virtual machine's host took from it (steal time, the eighth field of each
//! `cpuN` line of /proc/stat): a vCPU the host does not run misses deadlines that no
//! process of the stack can keep. `arm run` names it before a realtime run's outcome;
//! the realtime tests run again a run whose CPUs the host took too much of.

use std::time::{Duration, Instant};

/// Each CPU's steal time at one moment, and that moment.
#[derive(Debug, Clone)]
pub struct Steal {
    at: Instant,
    cpus: Vec<(usize, Duration)>,
}

/// What the host took from each CPU between two readings, over how long.
#[derive(Debug, Clone, PartialEq)]
pub struct Taken {
    pub cpus: Vec<(usize, Duration)>,
    pub span: Duration,
}

impl Steal {
    /// Now, from /proc/stat; None where it cannot be read (not Linux, no procfs).
    pub fn now() -> Option<Self> {
        let text = std::fs::read_to_string("/proc/stat").ok()?;
        // SAFETY: sysconf has no preconditions.
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
        Some(Self { at: Instant::now(), cpus: per_cpu(&text, u64::try_from(hz).ok().filter(|&h| h > 0)?) })
    }

    /// What the host took since `self` (None: /proc/stat cannot be read now).
    pub fn since(&self) -> Option<Taken> {
        let later = Self::now()?;
        Some(taken(&self.cpus, &later.cpus, later.at - self.at))
    }
}

impl Taken {
    /// The CPU the host took the largest share of the span from, and that share (0 to 1).
    pub fn worst(&self) -> Option<(usize, f64)> {
        if self.span.is_zero() {
            return None;
        }
        let share = |d: &Duration| d.as_secs_f64() / self.span.as_secs_f64();
        self.cpus.iter().map(|(cpu, d)| (*cpu, share(d))).max_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Each CPU's loss and the span, in words: "CPU 0 810 ms, CPU 1 10 ms of 3.0 s".
    pub fn words(&self) -> String {
        let each: Vec<String> =
            self.cpus.iter().map(|(cpu, d)| format!("CPU {cpu} {:.0} ms", d.as_secs_f64() * 1e3)).collect();
        format!("{} of {:.1} s", each.join(", "), self.span.as_secs_f64())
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

/// The steal between `before` and `after`, over `span`.
fn taken(before: &[(usize, Duration)], after: &[(usize, Duration)], span: Duration) -> Taken {
    let cpus = after
        .iter()
        .filter_map(|&(cpu, t)| {
            let was = before.iter().find(|(c, _)| *c == cpu).map_or(Duration::ZERO, |&(_, d)| d);
            Some((cpu, t.checked_sub(was)?))
        })
        .collect();
    Taken { cpus, span }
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
    fn the_worst_cpu_is_the_one_with_the_largest_share_and_words_name_each() {
        let before = vec![(0, Duration::from_millis(1000)), (1, Duration::from_millis(500))];
        let after = vec![(0, Duration::from_millis(1810)), (1, Duration::from_millis(510))];
        let t = taken(&before, &after, Duration::from_secs(3));
        let (cpu, share) = t.worst().unwrap_or_default();
        assert_eq!(cpu, 0);
        assert!((share - 0.27).abs() < 1e-9, "{share}");
        assert_eq!(t.words(), "CPU 0 810 ms, CPU 1 10 ms of 3.0 s");
        assert_eq!(taken(&before, &after, Duration::ZERO).worst(), None);
    }
}
