//! `zenoh-ping`: the raw Zenoh anchor of the network bench. `--role pong` answers every
//! ping on `<key>/ping` with the same bytes on `<key>/pong`; `--role ping` sends `--count`
//! pings of `--bytes` each (the plant state's 152 by default), one every `--period-us`, and
//! prints the round trip's percentiles as JSON. Same session settings and QoS as the bridge
//! (express, real-time priority, reliable, blocking congestion control).

use std::time::{Duration, Instant};

use bridge::session::LinkArgs;
use clap::Parser;
use zenoh::Wait;

#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    #[arg(long, value_parser = ["ping", "pong"])]
    role: String,
    /// Key prefix (the same on both ends)
    #[arg(long, default_value = "arm/bench")]
    key: String,
    #[arg(long, default_value_t = 2000)]
    count: u32,
    #[arg(long, default_value_t = 152)]
    bytes: usize,
    /// Pause between pings, µs (0: back to back)
    #[arg(long, default_value_t = 1000)]
    period_us: u64,
    #[command(flatten)]
    link: LinkArgs,
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        runtime::say!("zenoh-ping: {e}");
        std::process::exit(1);
    }
}

fn run(args: &Args) -> Result<(), String> {
    let config = args.link.config().map_err(|e| e.to_string())?;
    let session = zenoh::open(config).wait().map_err(|e| format!("opening the session: {e}"))?;
    let (mine, theirs) = if args.role == "ping" { ("ping", "pong") } else { ("pong", "ping") };
    let publisher = session
        .declare_publisher(format!("{}/{mine}", args.key))
        .express(true)
        .priority(zenoh::qos::Priority::RealTime)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .map_err(|e| e.to_string())?;
    let subscriber = session.declare_subscriber(format!("{}/{theirs}", args.key)).wait().map_err(|e| e.to_string())?;
    let token = format!("{}/ready/{mine}", args.key);
    let _token = session.liveliness().declare_token(&token).wait().map_err(|e| e.to_string())?;
    // Both ends' declarations are up once the other's token is seen.
    let ready = session
        .liveliness()
        .declare_subscriber(format!("{}/ready/{theirs}", args.key))
        .history(true)
        .wait()
        .map_err(|e| e.to_string())?;
    ready.recv_timeout(Duration::from_secs(30)).map_err(|e| e.to_string())?.ok_or("no far end within 30 s")?;
    if args.role == "pong" {
        let mut answered = 0u32;
        while answered < args.count {
            match subscriber.recv_timeout(Duration::from_secs(10)) {
                Ok(Some(s)) => {
                    publisher.put(s.payload().clone()).wait().map_err(|e| e.to_string())?;
                    answered += 1;
                }
                _ => break,
            }
        }
        // Let the last pong leave before the session closes.
        std::thread::sleep(Duration::from_millis(200));
        return Ok(());
    }
    let payload = vec![0u8; args.bytes];
    let mut rtt_us = Vec::with_capacity(args.count as usize);
    let start = Instant::now();
    for i in 0..args.count {
        if args.period_us > 0 {
            let due = start + Duration::from_micros(args.period_us * u64::from(i));
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        let t = Instant::now();
        publisher.put(payload.clone()).wait().map_err(|e| e.to_string())?;
        subscriber
            .recv_timeout(Duration::from_secs(5))
            .map_err(|e| e.to_string())?
            .ok_or("a pong did not come back within 5 s")?;
        rtt_us.push(t.elapsed().as_secs_f64() * 1e6);
    }
    rtt_us.sort_by(f64::total_cmp);
    let q = |p: f64| rtt_us[((rtt_us.len() as f64 - 1.0) * p).round() as usize];
    println!(
        "{}",
        serde_json::json!({"count": rtt_us.len(), "rtt_p50_us": q(0.5), "rtt_p99_us": q(0.99), "rtt_max_us": q(1.0)})
    );
    Ok(())
}
