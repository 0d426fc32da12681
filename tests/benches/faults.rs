//! The fault suite as a benchmark that prints a table (not pass/fail): seeded kill -9 of
//! each process at a random moment of a realtime run, SIGSTOP of the controller and of
//! the gate (a stall), SIGSTOP/SIGCONT of the plant and of the monitor (a pause that must
//! be survived), and kill -9 of the controller under `--restart controller` (a warm
//! restart that must resume the run). For every trial: the launcher's exit and message, the time from the
//! signal to the launcher's exit, the fault record and its detection time, leftovers,
//! and a relaunch in the same domain.
//!
//! `cargo bench -p tests --bench faults` (ARM_FAULT_TRIALS per kind, default 10;
//! ARM_FAULT_SEED, default 1).

use std::time::{Duration, Instant};

use tests::{pid_of, processes_in_domain, shm_leftovers, Stack};

/// xorshift64*: a seeded, reproducible choice of moments, nothing more.
struct Rng(u64);
impl Rng {
    fn below(&mut self, n: u64) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) % n
    }
}

#[derive(Default)]
struct Row {
    trials: u32,
    as_expected: u32,
    clean: u32,
    relaunched: u32,
    stop_ms: Vec<f64>,
    detect_ms: Vec<f64>,
    gap_ms: Vec<f64>,
    failures: Vec<String>,
}

fn signal(pid: i32, sig: i32) {
    // SAFETY: kill(2) on a process of a stack this bench started.
    unsafe { libc::kill(pid, sig) };
}

/// What a trial does to its process.
#[derive(Clone, Copy)]
enum Action {
    Kill,
    Stall,
    Pause,
    KillRestart,
}

fn trial(process: &str, action: Action, delay_ms: u64, row: &mut Row) {
    row.trials += 1;
    let Ok(stack) = Stack::new(&format!("f{process}")) else { return };
    let stack = stack.args(["--duration", "4"]);
    let stack = if matches!(action, Action::KillRestart) { stack.args(["--restart", "controller"]) } else { stack };
    let Ok(mut running) = stack.spawn() else { return };
    if running.wait_for_stderr("monitor: t", Duration::from_secs(60)).is_err() {
        row.failures.push(format!("{process}: the run did not start"));
        return;
    }
    std::thread::sleep(Duration::from_millis(delay_ms));
    let Some(pid) = pid_of(&stack.domain, process) else {
        row.failures.push(format!("{process}: not found"));
        return;
    };
    let at = Instant::now();
    match action {
        Action::Kill | Action::KillRestart => signal(pid, libc::SIGKILL),
        Action::Stall => signal(pid, libc::SIGSTOP),
        Action::Pause => {
            signal(pid, libc::SIGSTOP);
            std::thread::sleep(Duration::from_millis(300));
            signal(pid, libc::SIGCONT);
        }
    }
    let out = match running.wait(Duration::from_secs(60)) {
        Ok(o) => o,
        Err(e) => {
            row.failures.push(format!("{process}: {e}"));
            return;
        }
    };
    row.stop_ms.push(at.elapsed().as_secs_f64() * 1e3);
    let run = stack.finish(out);
    let summary = run.summary.as_ref();
    let expected = match action {
        Action::Kill => {
            run.outcome.code() == Some(1)
                && run.outcome.stderr.contains(&format!("{process} died (killed by signal 9"))
                && summary.is_some()
        }
        Action::Stall => {
            let fault = summary.and_then(|s| s.fault.as_ref());
            if let Some(f) = fault {
                row.detect_ms.push(f.detected_after_ms);
            }
            run.outcome.code() == Some(1) && fault.is_some_and(|f| f.process == process && f.kind == "peer-stalled")
        }
        // The silent plant is reported; the monitor's pause needs no one to notice.
        Action::Pause => {
            run.outcome.code() == Some(0)
                && (process != "plant" || summary.is_some_and(|s| s.plant_stalls.iter().any(|st| st.stopped)))
        }
        Action::KillRestart => {
            let restarts = summary.map(|s| s.restarts.as_slice()).unwrap_or_default();
            row.gap_ms.extend(restarts.iter().map(|r| r.gap_s * 1e3));
            run.outcome.code() == Some(0) && restarts.len() == 1 && summary.is_some_and(|s| s.fault.is_none())
        }
    };
    if expected {
        row.as_expected += 1;
    } else {
        row.failures.push(format!(
            "{process}: exit {:?}; stderr tail: {}",
            run.outcome.code(),
            run.outcome.stderr.lines().rev().take(3).collect::<Vec<_>>().join(" | ")
        ));
    }
    if processes_in_domain(&stack.domain).is_empty() && shm_leftovers(&stack.domain).is_empty() {
        row.clean += 1;
    }
    // A relaunch in the same domain, with no manual cleanup.
    if let Ok(again) = Stack::new("again") {
        let again = again.args(["--domain", &stack.domain, "--clock", "stepped", "--duration", "0.2"]);
        if again.run(Duration::from_secs(60)).is_ok_and(|r| r.outcome.code() == Some(0)) {
            row.relaunched += 1;
        }
    }
}

/// min / median / max, 0 decimal(s).
fn spread<I: IntoIterator<Item = T>, T: std::borrow::Borrow<f64>>(v: I) -> String {
    tests::spread(v.into_iter().map(|x| *x.borrow()), 0)
}

fn main() {
    let trials: u32 = std::env::var("ARM_FAULT_TRIALS").ok().and_then(|v| v.parse().ok()).unwrap_or(10);
    let seed: u64 = std::env::var("ARM_FAULT_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(1);
    let mut rng = Rng(seed.max(1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let plan: [(&str, Action, &str); 9] = [
        ("controller", Action::Kill, "kill -9"),
        ("gate", Action::Kill, "kill -9"),
        ("monitor", Action::Kill, "kill -9"),
        ("plant", Action::Kill, "kill -9"),
        ("controller", Action::Stall, "SIGSTOP"),
        ("gate", Action::Stall, "SIGSTOP"),
        ("plant", Action::Pause, "SIGSTOP 300 ms, SIGCONT"),
        ("monitor", Action::Pause, "SIGSTOP 300 ms, SIGCONT"),
        ("controller", Action::KillRestart, "kill -9, --restart"),
    ];
    println!("fault suite: {trials} trials per row, seed {seed}, realtime 1 kHz runs of 4 s, launch.sh defaults");
    println!(
        "{:<11} {:<24} {:>7} {:>12} {:>6} {:>9} {:>24} {:>22} {:>20}",
        "process",
        "fault",
        "trials",
        "as expected",
        "clean",
        "relaunch",
        "signal → exit, ms",
        "stall detected after, ms",
        "restart gap, ms"
    );
    for (process, action, what) in plan {
        let mut row = Row::default();
        for _ in 0..trials {
            trial(process, action, rng.below(1500), &mut row);
        }
        println!(
            "{:<11} {:<24} {:>7} {:>12} {:>6} {:>9} {:>24} {:>22} {:>20}",
            process,
            what,
            row.trials,
            row.as_expected,
            row.clean,
            row.relaunched,
            spread(&row.stop_ms),
            spread(&row.detect_ms),
            spread(&row.gap_ms)
        );
        for f in &row.failures {
            println!("    not as expected: {f}");
        }
    }
    println!("(min / median / max; 'as expected': kill -9 → exit 1 naming the process, summary.json written;");
    println!(" SIGSTOP → the plant's fault names the process; a 300 ms pause → the run completes, exit 0,");
    println!(" the plant's reported as a stall; kill -9 with --restart → one restart, no fault, exit 0;");
    println!(" restart gap: ticks without a command between the dead controller's last and the new one's first)");
}
