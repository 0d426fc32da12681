//! The benches' figures over rounds, and cyclictest, the machine's own anchor beside them.

/// "min / median / max" of the finite values in `v`, with `decimals` digits; "-" when
/// there is none: how the benches print a figure measured over several rounds.
pub fn spread(v: impl IntoIterator<Item = f64>, decimals: usize) -> String {
    let mut v: Vec<f64> = v.into_iter().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return "-".into();
    }
    v.sort_by(f64::total_cmp);
    format!("{:.decimals$} / {:.decimals$} / {:.decimals$}", v[0], v[v.len() / 2], v[v.len() - 1])
}

/// cyclictest's histogram (`-h`, `-q`): the wakes per µs of lateness over all its threads,
/// the ones beyond the histogram, and the largest: the machine's own anchor beside a bench.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Cyclictest {
    /// (µs, wakes), rising.
    pub bins: Vec<(u64, u64)>,
    pub overflows: u64,
    pub max_us: f64,
}

impl Cyclictest {
    /// Reads cyclictest's output: lines "<µs> <wakes per thread>…", then
    /// "# Histogram Overflows: <per thread>…" and "# Max Latencies: <per thread>…".
    pub fn parse(text: &str) -> Self {
        let numbers = |rest: &str| rest.split_whitespace().filter_map(|v| v.parse::<u64>().ok()).collect::<Vec<_>>();
        let mut c = Self::default();
        for line in text.lines() {
            if let Some(rest) = line.strip_prefix("# Histogram Overflows:") {
                c.overflows = numbers(rest).iter().sum();
            } else if let Some(rest) = line.strip_prefix("# Max Latencies:") {
                c.max_us = numbers(rest).into_iter().max().unwrap_or(0) as f64;
            } else if !line.starts_with('#') {
                let mut f = line.split_whitespace().map(|v| v.parse::<u64>().ok());
                if let Some(Some(us)) = f.next() {
                    c.bins.push((us, f.flatten().sum()));
                }
            }
        }
        c
    }

    /// The lateness at quantile `q` of every wake (the overflows counted beyond the last
    /// bin), µs; None without a wake.
    pub fn quantile_us(&self, q: f64) -> Option<f64> {
        let total: u64 = self.bins.iter().map(|b| b.1).sum::<u64>() + self.overflows;
        let want = (total as f64 * q).ceil() as u64;
        let mut seen = 0;
        for &(us, n) in &self.bins {
            seen += n;
            if seen >= want.max(1) {
                return Some(us as f64);
            }
        }
        (total > 0).then_some(self.max_us)
    }

    /// Wakes later than `us` µs, the overflows among them.
    pub fn later_than(&self, us: u64) -> u64 {
        self.bins.iter().filter(|b| b.0 > us).map(|b| b.1).sum::<u64>() + self.overflows
    }
}

/// cyclictest for `loops` wakes of 1 ms on `cpus` (one thread per CPU, "1" or "0,1") at the
/// plant's priority, started beside other work; [`Cyclictest::beside_figures`] reads it.
pub fn cyclictest_beside(cpus: &str, loops: u64) -> Option<std::process::Child> {
    let threads = cpus.split(',').count().to_string();
    std::process::Command::new("cyclictest")
        .args(["-m", "-p", "50", "-i", "1000", "-l", &loops.to_string(), "-q", "-h", "2000"])
        .args(["-t", &threads, "-a", cpus])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .ok()
}

impl Cyclictest {
    /// A [`cyclictest_beside`] run's figures once it ends: (p99 µs, wakes later than
    /// 500 µs), over all its threads.
    pub fn beside_figures(child: std::process::Child) -> Option<(f64, u64)> {
        let out = child.wait_with_output().ok()?;
        let c = Self::parse(&String::from_utf8_lossy(&out.stdout));
        Some((c.quantile_us(0.99)?, c.later_than(500)))
    }
}

/// The CPU time each process says at its exit (`NAME: cpu S s` on stderr), summed by name
/// over a launcher's stderr: (name, s).
pub fn cpu_by_process(stderr: &str) -> Vec<(String, f64)> {
    let mut v: Vec<(String, f64)> = Vec::new();
    for line in stderr.lines() {
        let Some((name, rest)) = line.split_once(": cpu ") else { continue };
        let Some(secs) = rest.strip_suffix(" s").and_then(|x| x.parse::<f64>().ok()) else { continue };
        match v.iter_mut().find(|(n, _)| n == name) {
            Some(e) => e.1 += secs,
            None => v.push((name.to_owned(), secs)),
        }
    }
    v
}

/// The CPU time so far, in seconds, of every process serving one of `domains` (a run's
/// launcher and its processes; a chain's serve all its joints' domains, counted once).
pub fn cpu_seconds_serving(domains: &[String]) -> f64 {
    let mut pids: Vec<u32> = domains.iter().flat_map(|d| crate::processes_in_domain(d)).map(|(pid, _)| pid).collect();
    pids.sort_unstable();
    pids.dedup();
    pids.iter().filter_map(|&p| runtime::peers::proc_stat(p as i32)).map(|s| s.cpu_s()).sum()
}

/// The steady CPU of runs started now and lasting `seconds`, in % of one core: the CPU
/// time their processes take between 3 s after the start and 2 s before the end (so the
/// start-up and the teardown, which a long run pays once, are left out). None for runs
/// shorter than 8 s.
pub fn steady_cpu_pct(domains: &[String], seconds: f64) -> Option<f64> {
    if seconds < 8.0 {
        return None;
    }
    std::thread::sleep(std::time::Duration::from_secs(3));
    let (t0, c0) = (std::time::Instant::now(), cpu_seconds_serving(domains));
    std::thread::sleep(std::time::Duration::from_secs_f64(seconds - 5.0));
    let (t1, c1) = (std::time::Instant::now(), cpu_seconds_serving(domains));
    Some((c1 - c0) * 100.0 / (t1 - t0).as_secs_f64())
}

/// What iceoryx2's node and service files ([`runtime::iceoryx2_dir`]) are on: an ext4
/// mounted without a journal checks every inode it may reuse for a recent deletion
/// (ext4's `recently_deleted`), and each run creates and deletes about 90 such files a
/// joint, so there a run's start-up grows with the runs just before it. For the benches'
/// headers: "ext4 without a journal", "ext4", "tmpfs", or the mount's type.
pub fn iceoryx2_files_on() -> String {
    let dir = runtime::iceoryx2_dir();
    let mounts = std::fs::read_to_string("/proc/self/mounts").unwrap_or_default();
    // The longest mount point that holds the directory.
    let Some((device, fs)) = mounts
        .lines()
        .filter_map(|l| {
            let f: Vec<&str> = l.split(' ').collect();
            (f.len() > 2 && dir.starts_with(f[1])).then(|| (f[1].len(), f[0], f[2]))
        })
        .max_by_key(|m| m.0)
        .map(|(_, device, fs)| (device, fs))
    else {
        return "unknown".into();
    };
    let dev = device.rsplit('/').next().unwrap_or(device);
    match (fs, std::fs::read_to_string(format!("/sys/fs/ext4/{dev}/journal_task"))) {
        ("ext4", Ok(task)) if task.trim() == "<none>" => "ext4 without a journal".into(),
        (fs, _) => fs.to_owned(),
    }
}

#[cfg(test)]
mod cyclictest_tests {
    use super::Cyclictest;

    #[test]
    fn the_histogram_of_two_threads_is_summed_and_the_overflows_counted_beyond_it() {
        let out = "# /dev/cpu_dma_latency set to 0us\n000000 000000 000000\n000001 000090 000080\n000002 000008 000015\n000003 000001 000004\n# Total: 000099 000099\n# Histogram Overflows: 00001 00001\n# Max Latencies: 02417 00003\n";
        let c = Cyclictest::parse(out);
        assert_eq!(c.bins, [(0, 0), (1, 170), (2, 23), (3, 5)]);
        assert_eq!((c.overflows, c.max_us), (2, 2417.0));
        assert_eq!(c.quantile_us(0.5), Some(1.0));
        assert_eq!(c.quantile_us(0.95), Some(2.0));
        // 198 of 200 wakes within 3 µs: the last 1 % is beyond the histogram.
        assert_eq!(c.quantile_us(0.99), Some(3.0));
        assert_eq!(c.quantile_us(0.999), Some(2417.0));
        assert_eq!(c.later_than(1), 30);
        assert_eq!(Cyclictest::parse("").quantile_us(0.99), None);
    }

    #[test]
    fn each_process_cpu_line_is_summed_by_name() {
        let err = "gate: cpu 0.5 s\nmonitor: joint 1: t 1 s\ngate: cpu 0.25 s\ncontroller: cpu 1 s\nplant: cpu x s\n";
        assert_eq!(super::cpu_by_process(err), [("gate".to_owned(), 0.75), ("controller".to_owned(), 1.0)]);
    }
}

