//! A realtime run's last lines name the CPUs the VM's host took a noticeable share of the
//! run from (`runtime::steal`), before its outcome, so its misses are not blamed on the
//! stack alone.

use runtime::steal::{Steal, Taken};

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
    if let Some(said) = START.get().and_then(Steal::since).as_ref().and_then(words) {
        runtime::say!("arm run: {said}");
    }
}

/// Below this share of the run's wall time on every CPU, nothing is said.
const WORTH_SAYING: f64 = 0.01;

/// The line for what the host took, if worth saying.
fn words(taken: &Taken) -> Option<String> {
    let (_, worst) = taken.worst()?;
    (worst >= WORTH_SAYING).then(|| {
        format!(
            "this machine's host ran other work on its CPUs during the run (steal time in /proc/stat): {}; \
             deadlines missed meanwhile may be the host's, not the stack's",
            taken.words()
        )
    })
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;

    #[test]
    fn a_share_of_one_percent_on_one_cpu_is_named_and_less_is_not() {
        let span = Duration::from_secs(3);
        let quiet = Taken { cpus: vec![(0, Duration::from_millis(20)), (1, Duration::from_millis(10))], span };
        assert_eq!(words(&quiet), None);
        let stolen = Taken { cpus: vec![(0, Duration::from_millis(810)), (1, Duration::from_millis(10))], span };
        let said = words(&stolen).unwrap_or_default();
        assert!(said.contains("CPU 0 810 ms, CPU 1 10 ms of 3.0 s"), "{said}");
    }
}
