//! The bus's cost per tick: round trips of the two transactions of the loop (the state
//! read every tick, the Goal Current write on events) against the emulated servo on a
//! pseudo-terminal, replying at once and holding each reply for its byte time at 1 Mbaud;
//! and the wire time the same packets need on a real bus at 1 and 4 Mbaud.
//!
//! `cargo bench -p dynamixel --bench bus` (ARM_BUS_N transactions per figure, default 5000)

use std::io::BufRead;
use std::process::{Command, Stdio};
use std::time::Duration;

use dynamixel::client::{Kind, Servo};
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
}
