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
}

