//! The fault suite as a benchmark that prints a table (not pass/fail). Each row is one
//! fault done to one process of a launched stack, at a seeded random moment of its run,
//! in one clock:
//! - kill -9 and SIGSTOP (held) of each of the four processes, in both clocks;
//! - SIGSTOP for 300 ms then SIGCONT of the plant and of the monitor (a pause to survive);
//! - kill -9 of the controller under `--restart controller` (a warm restart);
//! - kill -9 of the launcher (the stack runs to its end; its keeper releases the rest);
//! - a zombie peer: the launcher killed, then the controller, which nobody reaps (this
//!   bench makes itself the orphans' subreaper and reaps only after the trial);
//! - a reused pid: the launcher killed, the controller's watchers stopped, the controller
//!   killed and reaped, a new process started under its pid, the watchers resumed.
//!
//! Every trial checks the run's named cause in the three places it is said (the
//! `cause` of `summary.json`, the report's first line, the launcher's last line and
//! exit), and that the stack left nothing: no process, no iceoryx2 file in /dev/shm or
//! /tmp/iceoryx2, no domain lock, no CPU idle-state hold. Then a relaunch in the domain.
//!
//! `cargo bench -p tests --bench faults` (ARM_FAULT_TRIALS per row, default 5;
//! ARM_FAULT_SEED, default 1; ARM_FAULT_ROWS, a comma list of row numbers to run).

use std::time::{Duration, Instant};

use tests::{pid_of, processes_in_domain, shm_leftovers, Outcome, Spawned, Stack};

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

const BOUND: Duration = Duration::from_secs(60);

/// What a trial does.
#[derive(Clone, Copy, PartialEq)]
enum Fault {
    Kill,
    Stop,
    Pause,
    KillRestart,
    KillLauncher,
    Zombie,
    ReusedPid,
}

/// What the run must say afterwards.
#[derive(Clone, Copy)]
enum Expect {
    /// Exit 0, no cause (a survived pause, a restart, a run gone on without its launcher).
    Complete,
    /// This cause (`process`, the start of `how`, `seen_by`), everywhere it is said.
    Cause(&'static str, &'static str, &'static str),
}

struct Case {
    clock: &'static str,
    process: &'static str,
    fault: Fault,
    expect: Expect,
    /// The bound the detection is held to, in words.
    bound: &'static str,
}

const KILLED: &str = "died (killed by signal 9 (KILL))";
const NO_PROGRESS: &str = "stalled: no progress for";
const STOPPED: &str = "stalled: stopped for";
/// A peer gone without its end marker, as the plant's watch words it: died (its node
/// was left dead) or left (another process had cleaned the dead node up already).
const GONE: &str = "died without its end-of-run marker|left the run without its end-of-run marker";

fn plan() -> Vec<Case> {
    let mut v = Vec::new();
    let case = |clock, process, fault, expect, bound| Case { clock, process, fault, expect, bound };
    for clock in ["realtime", "stepped"] {
        for p in ["plant", "controller", "gate", "monitor"] {
            v.push(case(clock, p, Fault::Kill, Expect::Cause(p, KILLED, "launcher"), "launcher's wait"));
        }
        for p in ["controller", "gate"] {
            let bound = if clock == "realtime" { "stall_s 20 ms" } else { "stopped 0.5 s" };
            v.push(case(clock, p, Fault::Stop, Expect::Cause(p, NO_PROGRESS, "plant"), bound));
        }
        for p in ["plant", "monitor"] {
            v.push(case(clock, p, Fault::Stop, Expect::Cause(p, STOPPED, "launcher"), "stopped 1 s"));
            v.push(case(clock, p, Fault::Pause, Expect::Complete, "survived"));
        }
        v.push(case(clock, "launcher", Fault::KillLauncher, Expect::Complete, "keeper"));
    }
    v.push(case("realtime", "controller", Fault::KillRestart, Expect::Complete, "--restart-wait-s"));
    v.push(case("realtime", "controller", Fault::Zombie, Expect::Cause("controller", GONE, "plant"), "stall_s 20 ms"));
    v.push(case("realtime", "controller", Fault::ReusedPid, Expect::Cause("controller", GONE, "plant"), "on resume"));
    v
}

fn signal(pid: i32, sig: i32) {
    // SAFETY: kill(2) on a process of a stack this bench started.
    unsafe { libc::kill(pid, sig) };
}

/// The `/proc` state letter of `pid` (`R`, `S`, `T`, `Z`, …), if it exists.
fn state_of(pid: i32) -> Option<char> {
    runtime::peers::proc_stat(pid).map(|s| s.state)
}

/// Waits (bounded) until `pid`'s state is one of `states`; whether it came to be.
fn until_state(pid: i32, states: &[char]) -> bool {
    let until = Instant::now() + Duration::from_secs(5);
    while Instant::now() < until {
        if state_of(pid).is_none_or(|s| states.contains(&s)) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    false
}

/// Reaps every ended child of this bench (the orphans it took as subreaper) but `keep`.
fn reap_orphans() {
    loop {
        // SAFETY: waitpid(2) on any child, without blocking.
        let pid = unsafe { libc::waitpid(-1, std::ptr::null_mut(), libc::WNOHANG) };
        if pid <= 0 {
            return;
        }
    }
}

/// Starts a sleeper under `pid` (free again), through the kernel's next-pid knob; the
/// sleeper, if the kernel gave it that pid.
fn occupy(pid: i32) -> Option<std::process::Child> {
    for _ in 0..50 {
        std::fs::write("/proc/sys/kernel/ns_last_pid", (pid - 1).to_string()).ok()?;
        let child = std::process::Command::new("sleep").arg("30").spawn().ok()?;
        if child.id() as i32 == pid {
            return Some(child);
        }
        let mut child = child;
        let _ = child.kill();
        let _ = child.wait();
    }
    None
}

/// What one trial saw.
struct Seen {
    outcome: Outcome,
    signalled: Instant,
    launcher: i32,
    /// The process the launcher-less cases put under the victim's pid.
    squatter: Option<std::process::Child>,
    /// Launcher-less cases: from the kill (the zombie) or the watchers' resume (the
    /// reused pid) to the plant's FAULT line, ms.
    seen_ms: Option<f64>,
}

/// Waits for the plant's FAULT line; how long it took from `since`, ms.
fn fault_seen(running: &mut Spawned, since: Instant) -> Option<f64> {
    running.wait_for_stderr("plant: FAULT", Duration::from_secs(10)).ok().map(|_| since.elapsed().as_secs_f64() * 1e3)
}

/// Does the row's fault to the running stack; `None` (with why in `failures`) when the
/// trial could not be made.
fn inflict(c: &Case, stack: &Stack, mut running: Spawned, failures: &mut Vec<String>) -> Option<Seen> {
    let launcher = running.pid() as i32;
    let Some(pid) = pid_of(&stack.domain, if c.process == "launcher" { "plant" } else { c.process }) else {
        failures.push(format!("{} not found", c.process));
        return None;
    };
    let signalled = Instant::now();
    let mut squatter = None;
    let mut seen_ms = None;
    match c.fault {
        Fault::Kill | Fault::KillRestart => signal(pid, libc::SIGKILL),
        Fault::Stop => signal(pid, libc::SIGSTOP),
        Fault::Pause => {
            signal(pid, libc::SIGSTOP);
            std::thread::sleep(Duration::from_millis(300));
            signal(pid, libc::SIGCONT);
        }
        Fault::KillLauncher => running.signal(libc::SIGKILL),
        Fault::Zombie => {
            running.signal(libc::SIGKILL);
            until_state(launcher, &['Z']);
            let killed = Instant::now();
            signal(pid, libc::SIGKILL);
            seen_ms = fault_seen(&mut running, killed);
        }
        Fault::ReusedPid => {
            running.signal(libc::SIGKILL);
            until_state(launcher, &['Z']);
            let watchers: Vec<i32> =
                ["plant", "gate", "monitor"].iter().filter_map(|p| pid_of(&stack.domain, p)).collect();
            for &w in &watchers {
                signal(w, libc::SIGSTOP);
                until_state(w, &['T']);
            }
            signal(pid, libc::SIGKILL);
            until_state(pid, &['Z']);
            // SAFETY: waitpid(2) on the controller, an orphan of ours since the launcher died.
            unsafe { libc::waitpid(pid, std::ptr::null_mut(), 0) };
            squatter = occupy(pid);
            if squatter.is_none() {
                failures.push(format!("the kernel did not give pid {pid} again"));
            }
            let resumed = Instant::now();
            for &w in &watchers {
                signal(w, libc::SIGCONT);
            }
            seen_ms = fault_seen(&mut running, resumed);
        }
    }
    match running.wait(BOUND) {
        Ok(outcome) => Some(Seen { outcome, signalled, launcher, squatter, seen_ms }),
        Err(e) => {
            failures.push(format!("no end: {}", e.lines().rev().take(3).collect::<Vec<_>>().join(" | ")));
            None
        }
    }
}

/// What is wrong with what the run said, against the row's expectation.
fn wrong_words(c: &Case, seen: &Seen, summary: Option<&monitor::Summary>) -> Option<String> {
    let Some(s) = summary else { return Some("no summary.json".into()) };
    let out = &seen.outcome;
    let launcher_lives = !matches!(c.fault, Fault::KillLauncher | Fault::Zombie | Fault::ReusedPid);
    let last = out.stderr.lines().rfind(|l| l.starts_with("arm run:")).unwrap_or_default();
    let first = out.stdout.lines().next().unwrap_or_default();
    match c.expect {
        Expect::Complete => {
            if launcher_lives && out.code() != Some(0) {
                return Some(format!("exit {:?}: {last}", out.code()));
            }
            s.cause.as_ref().map(|cause| format!("a cause where none was: {}", cause.words()))
        }
        Expect::Cause(process, how, seen_by) => {
            let Some(cause) = s.cause.as_ref() else { return Some(format!("no cause; report: {first}")) };
            let words = cause.words();
            // `how` may give alternatives, split by '|'.
            let how_fits = how.split('|').any(|h| cause.how.starts_with(h));
            if cause.process != process || !how_fits || !cause.seen_by.starts_with(seen_by) {
                return Some(format!("cause {words} (seen by the {})", cause.seen_by));
            }
            if first != format!("CAUSE        {words} (seen by the {})", cause.seen_by) {
                return Some(format!("report's first line: {first}"));
            }
            if launcher_lives && (out.code() != Some(1) || !last.contains(&words)) {
                return Some(format!("launcher: exit {:?}, {last}", out.code()));
            }
            None
        }
    }
}

/// What the stack left on the machine.
fn leftovers(stack: &Stack, launcher: i32) -> Vec<String> {
    let mut left: Vec<String> = processes_in_domain(&stack.domain).into_iter().map(|(_, cmd)| cmd).collect();
    left.extend(shm_leftovers(&stack.domain));
    let tmp = std::env::var_os("TMPDIR").map_or_else(|| std::path::PathBuf::from("/tmp"), Into::into);
    let lock = tmp.join(format!("arm-stack-{}.lock", stack.domain));
    if lock.exists() {
        left.push(lock.display().to_string());
    }
    let held: Vec<String> = std::fs::read_dir("/run/arm-cpu-idle")
        .map(|d| d.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default();
    left.extend(held.iter().filter(|f| f.ends_with(&format!(".holder.{launcher}"))).cloned());
    if !held.iter().any(|f| f.contains(".holder.")) {
        left.extend(held.iter().filter(|f| f.ends_with(".orig")).cloned());
    }
    left
}

#[derive(Default)]
struct Row {
    trials: u32,
    named: u32,
    clean: u32,
    relaunched: u32,
    stop_ms: Vec<f64>,
    detect_ms: Vec<f64>,
    gap_ms: Vec<f64>,
    failures: Vec<String>,
    /// The causes named, in words, with how often.
    causes: std::collections::BTreeMap<String, u32>,
}

fn trial(c: &Case, delay_ms: u64, row: &mut Row) {
    row.trials += 1;
    let Ok(stack) = Stack::new(&format!("f{}", c.process)) else { return };
    // A stepped run goes at the machine's pace: 120 s of run time last about 8 s here.
    let mut args = vec!["--clock", c.clock, "--duration", if c.clock == "stepped" { "120" } else { "4" }];
    if c.fault == Fault::KillRestart {
        args.extend(["--restart", "controller"]);
    }
    let stack = stack.args(args);
    let Ok(mut running) = stack.spawn() else { return };
    if running.wait_for_stderr("monitor: t", BOUND).is_err() {
        row.failures.push("the run did not start".into());
        return;
    }
    std::thread::sleep(Duration::from_millis(delay_ms));
    let seen = inflict(c, &stack, running, &mut row.failures);
    reap_orphans();
    let Some(mut seen) = seen else { return };
    row.stop_ms.push(seen.signalled.elapsed().as_secs_f64() * 1e3);
    if let Some(mut s) = seen.squatter.take() {
        let _ = s.kill();
        let _ = s.wait();
    }
    let launcher = seen.launcher;
    let run = stack.finish(seen.outcome.clone());
    let summary = run.summary.as_ref();
    match (seen.seen_ms, summary.and_then(|s| s.fault.as_ref())) {
        (Some(ms), _) => row.detect_ms.push(ms),
        (None, Some(f)) => row.detect_ms.push(f.detected_after_ms),
        _ => {}
    }
    if let Some(cause) = summary.and_then(|s| s.cause.as_ref()) {
        // Grouped by their words, the measured figures left out ("for N ms").
        let all = cause.words();
        let all: Vec<&str> = all.split(' ').collect();
        let words: Vec<&str> = all
            .iter()
            .enumerate()
            .map(|(i, w)| {
                let measured = w.parse::<f64>().is_ok() && all.get(i + 1).is_some_and(|u| ["ms", "s"].contains(u));
                if measured {
                    "N"
                } else {
                    w
                }
            })
            .collect();
        *row.causes.entry(format!("{} (seen by the {})", words.join(" "), cause.seen_by)).or_default() += 1;
    }
    row.gap_ms.extend(summary.into_iter().flat_map(|s| s.restarts.iter().map(|r| r.gap_s * 1e3)));
    match wrong_words(c, &seen, summary) {
        None => row.named += 1,
        Some(why) => row.failures.push(why),
    }
    let left = leftovers(&stack, launcher);
    if left.is_empty() {
        row.clean += 1;
    } else {
        row.failures.push(format!("left: {left:?}"));
    }
    // A relaunch in the same domain, with no manual cleanup.
    if let Ok(again) = Stack::new("again") {
        let again = again.args(["--domain", &stack.domain, "--clock", "stepped", "--duration", "0.2"]);
        if again.run(BOUND).is_ok_and(|r| r.outcome.code() == Some(0)) {
            row.relaunched += 1;
        }
    }
}

/// min / median / max, 0 decimal(s).
fn spread(v: &[f64]) -> String {
    tests::spread(v.iter().copied(), 0)
}

fn fault_words(f: Fault) -> &'static str {
    match f {
        Fault::Kill => "kill -9",
        Fault::Stop => "SIGSTOP (held)",
        Fault::Pause => "SIGSTOP 300 ms, SIGCONT",
        Fault::KillRestart => "kill -9, --restart",
        Fault::KillLauncher => "kill -9",
        Fault::Zombie => "zombie (unreaped kill -9)",
        Fault::ReusedPid => "reused pid",
    }
}

fn main() {
    let env = |k: &str| std::env::var(k).ok();
    let trials: u32 = env("ARM_FAULT_TRIALS").and_then(|v| v.parse().ok()).unwrap_or(5);
    let seed: u64 = env("ARM_FAULT_SEED").and_then(|v| v.parse().ok()).unwrap_or(1);
    let only: Option<Vec<usize>> = env("ARM_FAULT_ROWS").map(|v| v.split(',').filter_map(|n| n.parse().ok()).collect());
    let mut rng = Rng(seed.max(1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    // Orphans come to this bench, not to init: a killed process whose launcher is gone
    // stays a zombie until the trial is over.
    // SAFETY: prctl(2) on this process.
    unsafe { libc::prctl(libc::PR_SET_CHILD_SUBREAPER, 1) };
    println!("fault bench: {trials} trials per row, seed {seed}; realtime runs of 4 s at 1 kHz, stepped runs of 120 s");
    let header = ["#", "clock", "process", "fault", "trials", "cause named", "clean", "relaunch"];
    println!(
        "{:>2} {:<8} {:<10} {:<25} {:>6} {:>11} {:>5} {:>8} {:>22} {:>18} {:>16} {:>16}",
        header[0],
        header[1],
        header[2],
        header[3],
        header[4],
        header[5],
        header[6],
        header[7],
        "signal → end, ms",
        "detected after, ms",
        "bound",
        "restart gap, ms"
    );
    for (i, c) in plan().iter().enumerate() {
        if only.as_ref().is_some_and(|o| !o.contains(&(i + 1))) {
            continue;
        }
        let mut row = Row::default();
        for _ in 0..trials {
            trial(c, rng.below(1500), &mut row);
        }
        println!(
            "{:>2} {:<8} {:<10} {:<25} {:>6} {:>10}% {:>5} {:>8} {:>22} {:>18} {:>16} {:>16}",
            i + 1,
            c.clock,
            c.process,
            fault_words(c.fault),
            row.trials,
            (100 * row.named).checked_div(row.trials).unwrap_or(0),
            row.clean,
            row.relaunched,
            spread(&row.stop_ms),
            spread(&row.detect_ms),
            c.bound,
            spread(&row.gap_ms)
        );
        for (words, n) in &row.causes {
            println!("    cause ({n}): {words}");
        }
        for f in &row.failures {
            println!("    not as expected: {f}");
        }
    }
    println!("(min / median / max. 'cause named': summary.json's cause names the process, how and who saw it, the");
    println!(" report's first line says the same words, the launcher (where it lives) exits 1 with them in its last");
    println!(" line; a pause, a restart and a killed launcher end complete with no cause. 'clean': no process,");
    println!(" iceoryx2 file, domain lock or CPU idle hold left. 'detected after': the plant's fault record; for");
    println!(" the zombie and the reused pid, from the kill or the watchers' resume to the plant's FAULT line.)");
}
