//! The bus's cost per tick: round trips of the two transactions of the loop (the state
//! read every tick, the Goal Current write on events) against the emulated servo on a
//! pseudo-terminal, replying at once and holding each reply for its byte time at 1 Mbaud;
//! and the wire time the same packets need on a real bus at 1 and 4 Mbaud.
//!
//! Then a chain of 1–8 servos on one bus: the wire time of one tick (one Sync Read of
//! every joint, and Goal Current written every tick or only on the event trigger's
//! events), the most joints a 1 ms tick holds each way, and the Sync Read's round trip
//! measured on the emulated chain holding each reply for its byte time.
//!
//! `cargo bench -p dynamixel --bench bus` (ARM_BUS_N transactions per figure, default 5000)

use std::io::BufRead;
use std::process::{Command, Stdio};
use std::time::Duration;

use dynamixel::client::{sync_read_bytes, sync_write_bytes, wire_us, Kind, Servo};
use dynamixel::table;
use hdrhistogram::Histogram;

fn figure(servo: &mut Servo, n: usize, write: bool) -> Histogram<u64> {
    let mut h = Histogram::<u64>::new(3).unwrap();
    for i in 0..n {
        let start = std::time::Instant::now();
        let ok = if write {
            let units = ((i % 200) as i16 - 100).to_le_bytes();
            servo.write(Kind::GoalWrite, table::GOAL_CURRENT, &units).is_ok()
        } else {
            let (a, len) = table::STATE_BLOCK;
            servo.read(Kind::StateRead, a, len).is_ok()
        };
        if ok {
            let _ = h.record(start.elapsed().as_micros().max(1) as u64);
        }
    }
    h
}

fn main() {
    let n: usize = std::env::var("ARM_BUS_N").ok().and_then(|v| v.parse().ok()).unwrap_or(5000);
    println!("bus round trips against dxl-emulator on a pseudo-terminal, {n} transactions each (µs)");
    println!("{:<34} {:>8} {:>8} {:>8} {:>8}", "transaction", "p50", "p99", "max", "lost");
    for (label, extra) in
        [("replies at once", vec![]), ("replies after their byte time at 1 Mbaud", vec!["--byte-time-baud", "1000000"])]
    {
        let mut emu = match Command::new(env!("CARGO_BIN_EXE_dxl-emulator"))
            .args(&extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
        {
            Ok(c) => c,
            Err(e) => {
                println!("cannot start dxl-emulator: {e}");
                return;
            }
        };
        let mut port = String::new();
        let stdout = emu.stdout.take().map(std::io::BufReader::new);
        if let Some(mut out) = stdout {
            let _ = out.read_line(&mut port);
        }
        let port = port.trim().to_owned();
        let Ok(mut servo) = Servo::open(&port, 1_000_000, 1, Duration::from_millis(5), 0) else {
            println!("cannot open {port}");
            let _ = emu.kill();
            return;
        };
        // Return Delay Time 0, as the driver sets it.
        let _ = servo.write(Kind::Other, table::RETURN_DELAY_TIME, &[0]);
        println!("-- {label}");
        for (what, write) in [("state read (14 B out, 21 B back)", false), ("goal write (14 B out, 11 B back)", true)] {
            let h = figure(&mut servo, n, write);
            println!(
                "{:<34} {:>8} {:>8} {:>8} {:>8}",
                what,
                h.value_at_quantile(0.5),
                h.value_at_quantile(0.99),
                h.max(),
                n as u64 - h.len()
            );
        }
        let _ = emu.kill();
        let _ = emu.wait();
    }
    // Wire time on a real bus: 10 bits a byte, both packets of a transaction.
    println!("-- wire time on a real bus (no Return Delay Time, no USB latency), µs");
    for baud in [1_000_000u64, 4_000_000] {
        let t = |bytes: u64| bytes * 10 * 1_000_000 / baud;
        let (read, write) = (t(14 + 21), t(14 + 11));
        println!(
            "{:>2} Mbaud: state read {read}, goal write {write}; a tick with an event {} of 1000 (1 kHz)",
            baud / 1_000_000,
            read + write
        );
    }
    chain(n);
}

/// The emulator on a pseudo-terminal with `args`; its port.
fn emulator(args: &[String]) -> Option<(std::process::Child, String)> {
    let mut emu = Command::new(env!("CARGO_BIN_EXE_dxl-emulator"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .ok()?;
    let mut port = String::new();
    let mut out = std::io::BufReader::new(emu.stdout.take()?);
    out.read_line(&mut port).ok()?;
    Some((emu, port.trim().to_owned()))
}

/// A chain of 1–8 joints: wire time per tick from the packet sizes, and the Sync Read
/// measured on the emulated chain.
fn chain(n: usize) {
    // How often the event trigger fires in the paper's Tc = 3 s run (its in-process
    // reference): the fraction of ticks on which a joint's Goal Current is written.
    let scenario = protocol::Scenario::paper();
    let s = sim::run(&scenario, |_| {});
    let p_event = s.events as f64 / s.ticks as f64;
    let (_, block) = table::STATE_BLOCK;
    println!("-- a chain on one bus: wire time of one tick, µs (state block {block} B per joint; events on {:.1} % of ticks, the paper's run)", p_event * 100.0);
    println!(
        "{:>6} {:>8} | {:>12} {:>12} {:>12} | {:>12} {:>12}",
        "joints", "baud", "Sync Read", "+ periodic", "+ triggered", "measured p50", "p99"
    );
    let mut fits = Vec::new();
    for baud in [1_000_000u32, 4_000_000] {
        let (mut periodic_max, mut triggered_max) = (0, 0);
        for joints in 1..=8usize {
            let read = wire_us(sync_read_bytes(joints, block as usize), baud);
            // Periodic: one Sync Write of every joint each tick. Triggered: each event its
            // own Sync Write of one joint, on p_event of each joint's ticks.
            let periodic = read + wire_us(sync_write_bytes(joints, 2), baud);
            let triggered = read + joints as f64 * p_event * wire_us(sync_write_bytes(1, 2), baud);
            let measured = measure(joints, baud, n / 5);
            println!(
                "{joints:>6} {:>6}M | {read:>12.1} {periodic:>12.1} {triggered:>12.1} | {:>12} {:>12}",
                baud / 1_000_000,
                measured.as_ref().map_or("-".into(), |h| h.value_at_quantile(0.5).to_string()),
                measured.as_ref().map_or("-".into(), |h| h.value_at_quantile(0.99).to_string()),
            );
        }
        // The most that fit, from the packet sizes (beyond the 8 measured).
        for joints in 1..=64usize {
            let read = wire_us(sync_read_bytes(joints, block as usize), baud);
            if read + wire_us(sync_write_bytes(joints, 2), baud) <= 1000.0 {
                periodic_max = joints;
            }
            if read + joints as f64 * p_event * wire_us(sync_write_bytes(1, 2), baud) <= 1000.0 {
                triggered_max = joints;
            }
        }
        fits.push((baud, periodic_max, triggered_max));
    }
    for (baud, p, t) in fits {
        println!(
            "{} Mbaud: a 1 ms tick's wire time holds {p} joints written every tick, {t} written on the trigger's events (from the packet sizes)",
            baud / 1_000_000
        );
    }
}

/// Round trips of `count` Sync Reads of `joints` servos on the emulated chain, each reply
/// held its byte time at `baud`, µs.
fn measure(joints: usize, baud: u32, count: usize) -> Option<Histogram<u64>> {
    let ids: Vec<u8> = (1..=joints as u8).collect();
    let list = ids.iter().map(u8::to_string).collect::<Vec<_>>().join(",");
    let (mut emu, port) = emulator(&["--ids".into(), list, "--byte-time-baud".into(), baud.to_string()])?;
    let result = Servo::open(&port, baud, 1, Duration::from_millis(5), 0).ok().map(|mut servo| {
        for id in &ids {
            servo.id = *id;
            let _ = servo.write(Kind::Other, table::RETURN_DELAY_TIME, &[0]);
        }
        let mut h = Histogram::<u64>::new(3).unwrap();
        let (a, len) = table::STATE_BLOCK;
        for _ in 0..count.max(1) {
            let start = std::time::Instant::now();
            let (replies, _) = servo.sync_read(&ids, a, len);
            if replies.iter().all(|(_, r)| matches!(r, dynamixel::client::SyncReply::Data(_))) {
                let _ = h.record(start.elapsed().as_micros().max(1) as u64);
            }
        }
        h
    });
    let _ = emu.kill();
    let _ = emu.wait();
    result
}
