//! Stack benchmarks that print figures (not pass/fail):
//! - stepped: wall time and ticks/s of the 20 s Tc = 3 s scenario through the four
//!   processes, beside the in-process `sim` run in the same invocation;
//! - realtime at 1 kHz: sensor-to-actuation latency, tick jitter, missed deadlines and the
//!   CPU time of each process, unpinned and with every process pinned to one core.
//!
//! `cargo bench -p tests --bench stack` (ARM_BENCH_REALTIME_S sets the realtime length,
//! default 10 s; ARM_BENCH_ROUNDS repeats the realtime variants, default 1;
//! ARM_BENCH_VARIANTS=defaults runs only launch.sh's defaults, records off and on)

use std::process::{Command, Stdio};
use std::time::Instant;

use tests::{binaries, root, shm_leftovers, unique_domain, Summary};

struct ProcessRun {
    name: &'static str,
    cpu_ms: f64,
    stderr: String,
}

/// Starts the four processes (optionally under `taskset -c pin`), waits for each with
/// wait4 to read its CPU time, and returns the monitor's summary.
fn stack(
    domain: &str,
    clock: &str,
    duration: &str,
    pin: Option<&str>,
    fifo: bool,
    records: bool,
) -> (Summary, Vec<ProcessRun>, f64) {
    let bin = binaries().expect("build");
    let dir = tempfile::tempdir().expect("tempdir");
    let summary = dir.path().join("summary.json");
    let common = ["--domain", domain, "--clock", clock, "--duration", duration];
    let mut children = Vec::new();
    let start = Instant::now();
    for name in ["monitor", "gate", "controller", "plant"] {
        // The same wrappers launch.sh uses: taskset for the core, chrt for SCHED_FIFO
        // (control loop only, never the monitor).
        // Pinned like launch.sh: the loop on the given CPU, the monitor on the others.
        let mut argv: Vec<String> = Vec::new();
        if let Some(cpus) = pin {
            let monitor_cpus = if cpus == "1" { "0" } else { "1" };
            argv.extend(["taskset".into(), "-c".into(), if name == "monitor" { monitor_cpus } else { cpus }.into()]);
        }
        let priority = match name {
            "plant" => Some("50"),
            "controller" => Some("51"),
            "gate" => Some("52"),
            _ => None,
        };
        if let (true, Some(p)) = (fifo, priority) {
            argv.extend(["chrt".into(), "-f".into(), p.into()]);
        }
        argv.push(bin.join(name).display().to_string());
        let mut cmd = Command::new(&argv[0]);
        cmd.args(&argv[1..]);
        cmd.args(common).current_dir(root()).stdout(Stdio::null()).stderr(Stdio::piped());
        if name == "monitor" {
            cmd.arg("--summary").arg(&summary).arg("-q");
            if records {
                cmd.arg("--out").arg(dir.path().join("records"));
            }
        }
        children.push((name, cmd.spawn().expect("spawn")));
    }
    let mut runs = Vec::new();
    for (name, mut child) in children {
        let mut stderr = String::new();
        if let Some(mut e) = child.stderr.take() {
            use std::io::Read;
            let _ = e.read_to_string(&mut stderr);
        }
        let mut status = 0;
        // SAFETY: an all-zero rusage is a valid value to be overwritten by wait4.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: wait4 on our own child's pid with valid pointers.
        unsafe { libc::wait4(child.id() as i32, &mut status, 0, &mut usage) };
        let tv = |t: libc::timeval| t.tv_sec as f64 * 1e3 + t.tv_usec as f64 / 1e3;
        runs.push(ProcessRun { name, cpu_ms: tv(usage.ru_utime) + tv(usage.ru_stime), stderr });
    }
    let wall = start.elapsed().as_secs_f64();
    for f in shm_leftovers(domain) {
        let _ = std::fs::remove_file(f);
    }
    let text = std::fs::read_to_string(&summary).expect("monitor summary");
    (serde_json::from_str(&text).expect("summary json"), runs, wall)
}

fn plant_loop_ms(runs: &[ProcessRun]) -> Option<f64> {
    let line =
        runs.iter().find(|r| r.name == "plant")?.stderr.lines().find(|l| l.contains("ticks published in"))?.to_owned();
    line.split("published in ").nth(1)?.split(" ms").next()?.parse().ok()
}

fn main() {
    // Plain `cargo bench` passes --bench; nothing else to parse.
    let realtime_s: f64 = std::env::var("ARM_BENCH_REALTIME_S").ok().and_then(|v| v.parse().ok()).unwrap_or(10.0);
    binaries().expect("build the release binaries");

    println!("== stepped clock, 20 s Tc = 3 s scenario (20 000 ticks) ==");
    let s = protocol_paper();
    let t = Instant::now();
    let reference = sim::run(&s, |_| {});
    let sim_ms = t.elapsed().as_secs_f64() * 1e3;
    println!("sim (in-process)            {sim_ms:8.1} ms  {:10.0} ticks/s", 20_000.0 / sim_ms * 1e3);
    for (round, pin) in [None, None, Some("1"), Some("1")].into_iter().enumerate() {
        let (summary, runs, wall) = stack(&unique_domain("benchstep"), "stepped", "20", pin, false, false);
        assert_eq!(summary.events, reference.events, "stepped stack must equal sim");
        let loop_ms = plant_loop_ms(&runs).unwrap_or(f64::NAN);
        println!(
            "stack run {round} ({}): tick loop {loop_ms:8.1} ms  {:10.0} ticks/s   (processes start to exit {:.0} ms; {:.0}x sim)",
            pin.map_or("unpinned".to_owned(), |c| format!("CPU {c}")),
            20_000.0 / loop_ms * 1e3,
            wall * 1e3,
            loop_ms / sim_ms
        );
    }

    let duration = format!("{realtime_s}");
    let fifo_ok = Command::new("chrt").args(["-f", "50", "true"]).status().is_ok_and(|s| s.success());
    // (pin, SCHED_FIFO, monitor writes records): the last two compare records off and on
    // at launch.sh's defaults.
    let mut variants = vec![(None, false, false), (Some("1"), false, false)];
    if fifo_ok {
        variants.extend([(None, true, false)]);
    }
    variants.extend([(Some("1"), fifo_ok, false), (Some("1"), fifo_ok, true)]);
    if std::env::var("ARM_BENCH_VARIANTS").is_ok_and(|v| v == "defaults") {
        variants.drain(..variants.len() - 2);
    }
    let rounds: usize = std::env::var("ARM_BENCH_ROUNDS").ok().and_then(|v| v.parse().ok()).unwrap_or(1);
    let variants: Vec<_> = (0..rounds).flat_map(|_| variants.clone()).collect();
    for (pin, fifo, records) in variants {
        println!(
            "\n== realtime clock, 1 kHz, {realtime_s} s, {}{}, records {} ==",
            pin.map_or("unpinned".into(), |c| format!("loop pinned to CPU {c}, monitor to the other")),
            if fifo { ", loop under SCHED_FIFO 50/51/52" } else { "" },
            if records { "on" } else { "off" }
        );
        let (s, runs, _) = stack(&unique_domain("benchrt"), "realtime", &duration, pin, fifo, records);
        let rt = s.realtime.expect("realtime figures");
        let p = |x: &monitor::traffic::Percentiles| {
            format!(
                "p50 {:7.1}  p99 {:7.1}  max {:8.1} µs",
                x.p50_us.unwrap_or(f64::NAN),
                x.p99_us.unwrap_or(f64::NAN),
                x.max_us.unwrap_or(f64::NAN)
            )
        };
        println!("state → gate actuation      {}", p(&rt.latency_state_to_actuation_us));
        println!("state → plant receives      {}", p(&rt.latency_state_to_plant_us));
        println!("tick jitter                 {}", p(&rt.tick_jitter_us));
        println!("missed deadlines            {} of {} ticks", rt.missed_deadlines, s.ticks);
        let sv = s.services.expect("services");
        println!("lost samples                {}", sv.state.lost + sv.command.lost + sv.actuation.lost);
        let mut total = 0.0;
        for r in &runs {
            let pct = r.cpu_ms / (realtime_s * 1e3) * 100.0;
            total += pct;
            println!("cpu {:<11}             {:8.1} ms = {:5.2} % of one core", r.name, r.cpu_ms, pct);
        }
        println!("cpu all four                {total:5.2} % of one core");
    }
}

fn protocol_paper() -> protocol::Scenario {
    protocol::Scenario::load(&root().join("config/paper-tc3.toml")).expect("config/paper-tc3.toml")
}
