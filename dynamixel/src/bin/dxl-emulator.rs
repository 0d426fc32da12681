//! `dxl-emulator`: an emulated Dynamixel servo, or a chain of them, on a pseudo-terminal.
//! Prints the port to open, or with `--run` starts the driver with `--port <it>` and
//! serves it until the driver exits, then exits with the driver's status.

use std::io::Write;
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus};
use std::sync::atomic::{AtomicI32, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Parser;
use dynamixel::emulator::{Chain, EmulatedServo, Faults};
use dynamixel::packet::Parser as PacketParser;
use protocol::Scenario;

/// An emulated Dynamixel X-series servo (protocol 2.0) driving the scenario's arm, on a
/// pseudo-terminal: the real serial path without the hardware. With a chain scenario
/// (`[[joints]]`), one servo per joint on the same port, each with its joint's arm.
#[derive(Debug, Parser)]
#[command(version)]
struct Args {
    /// Scenario whose arm and `[dynamixel]` section (id, model, torque constant) the servo
    /// emulates; with --run, the driver's own `--config` when this is not given
    #[arg(long)]
    config: Option<PathBuf>,
    /// The ids on the bus, e.g. 1,2 (default: the scenario's dynamixel.id, or every
    /// joint's id of a chain); every id emulates the same arm unless the chain gives its own
    #[arg(long, value_delimiter = ',', value_name = "ID,…")]
    ids: Vec<u8>,
    /// The injected faults (CRC errors, drops, delays, the overload) apply to this id
    /// only (default: every id); --silent-from-read (a pulled cable) silences them all
    #[arg(long, value_name = "ID")]
    fault_id: Option<u8>,
    /// Hold each reply for its byte time at this baud rate, bit/s (realistic bus timing)
    #[arg(long, value_name = "BIT_S")]
    byte_time_baud: Option<u32>,
    /// Seed of the injected faults
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Probability that a reply goes out with a corrupted CRC
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    crc_error_rate: f64,
    /// Probability that a reply is not sent
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    drop_rate: f64,
    /// Probability that a reply is held --delay-ms
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    delay_rate: f64,
    #[arg(long, default_value_t = 5.0, value_name = "MS")]
    delay_ms: f64,
    /// An overload shutdown (Hardware Error Status bit 5) at this state read
    #[arg(long, value_name = "N")]
    overload_at_read: Option<u64>,
    /// From this state read on (a Read or a Sync Read of the state block, the n-th on the
    /// bus), no servo receives or answers anything: a pulled cable
    #[arg(long, value_name = "N")]
    silent_from_read: Option<u64>,
    /// Start this driver command with `--port <the emulated port>` appended, serve it
    /// until it exits, and exit with its status
    #[arg(long, num_args = 1.., allow_hyphen_values = true, trailing_var_arg = true, value_name = "CMD")]
    run: Vec<String>,
    /// With --run: when the driver has exited, write how each servo was left (torque on or
    /// off, its watchdog, its counts) to this file as JSON, beside the lines on stderr
    #[arg(long, value_name = "FILE", requires = "run")]
    end_json: Option<PathBuf>,
}

static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNAL.store(sig, Ordering::SeqCst);
}

/// Each emulated servo's id and scenario: a chain's joints, or one scenario's servo (on
/// every id of --ids).
fn servos_of(args: &Args) -> anyhow::Result<Vec<(u8, Scenario)>> {
    let from_run = args.run.iter().position(|a| a == "--config").and_then(|i| args.run.get(i + 1)).map(PathBuf::from);
    let scenario = match args.config.clone().or(from_run) {
        Some(p) => {
            let path = runtime::cli::find(&p)?;
            if let Some(chain) = protocol::chain::Chain::from_file(&path, &|_| {})? {
                let all: Vec<(u8, Scenario)> = chain.joints.into_iter().map(|j| (j.id, j.scenario)).collect();
                return Ok(if args.ids.is_empty() {
                    all
                } else {
                    let pick = |id: u8| all.iter().find(|(i, _)| *i == id).map(|(_, s)| s.clone());
                    args.ids
                        .iter()
                        .map(|&id| {
                            Ok((id, pick(id).ok_or_else(|| anyhow::anyhow!("--ids: {id} is no joint of the chain"))?))
                        })
                        .collect::<anyhow::Result<_>>()?
                });
            }
            runtime::cli::Overrides::default().load(&p)?
        }
        None => Scenario::paper(),
    };
    let own = dynamixel::DynamixelParams::from_scenario(&scenario)?.id;
    let ids = if args.ids.is_empty() { vec![own] } else { args.ids.clone() };
    Ok(ids.into_iter().map(|id| (id, scenario.clone())).collect())
}

fn main() {
    match run() {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            runtime::say!("dxl-emulator: error: {e:#}");
            std::process::exit(1);
        }
    }
}

fn run() -> anyhow::Result<i32> {
    let args = Args::parse();
    let faults = faults_of(&args)?;
    let mut servos = Vec::new();
    for (id, scenario) in servos_of(&args)? {
        let mut d = dynamixel::DynamixelParams::from_scenario(&scenario)?;
        d.id = id;
        let own = if args.fault_id.is_none_or(|f| f == id) {
            faults.clone()
        } else {
            Faults { seed: faults.seed, ..Faults::default() }
        };
        let mut servo = EmulatedServo::new(&scenario, &d, own);
        servo.byte_time_baud = args.byte_time_baud;
        servos.push(servo);
    }
    if let Some(f) = args.fault_id.filter(|f| !servos.iter().any(|s| s.id() == *f)) {
        bail!("--fault-id {f}: no servo with that id on the bus");
    }
    let mut chain = Chain::new(servos);
    chain.silent_after_reads = args.silent_from_read.map(|n| n.saturating_sub(1));

    let (mut device, host_end) = serial2::SerialPort::pair().context("opening a pseudo-terminal pair")?;
    // The host end stays open here too: without an open slave, reads on the master fail.
    let port = std::fs::read_link(format!("/proc/self/fd/{}", host_end.as_raw_fd()))
        .context("finding the pseudo-terminal's path")?;
    device.set_read_timeout(READ_SLICE).context("setting the read timeout")?;
    // SAFETY: the handler only stores into an atomic.
    unsafe {
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        // A closed terminal: the driver gets it too (the process group), or from us below.
        libc::signal(libc::SIGHUP, on_signal as *const () as libc::sighandler_t);
    }

    let mut child = match args.run.split_first() {
        Some((cmd, rest)) => Some(
            Command::new(cmd).args(rest).arg("--port").arg(&port).spawn().with_context(|| format!("starting {cmd}"))?,
        ),
        None => {
            println!("{}", port.display());
            std::io::stdout().flush().ok();
            None
        }
    };
    if child.is_some() {
        move_off_the_loop();
    }
    let ids: Vec<String> = chain.servos.iter().map(|s| s.id().to_string()).collect();
    runtime::say!("dxl-emulator: servo id {} on {}", ids.join(", "), port.display());

    serve(&mut device, &mut chain, child.as_mut(), args.end_json.as_deref())
}

/// The probabilities and times of `args`' injected faults, checked.
fn faults_of(args: &Args) -> anyhow::Result<Faults> {
    for (flag, p) in
        [("--crc-error-rate", args.crc_error_rate), ("--drop-rate", args.drop_rate), ("--delay-rate", args.delay_rate)]
    {
        if !(0.0..=1.0).contains(&p) {
            bail!("{flag} = {p}: a probability must be in [0, 1]");
        }
    }
    if !(args.delay_ms.is_finite() && (0.0..=10_000.0).contains(&args.delay_ms)) {
        bail!("--delay-ms = {}: must be 0–10000 ms", args.delay_ms);
    }
    Ok(Faults {
        seed: args.seed,
        crc_error_rate: args.crc_error_rate,
        drop_rate: args.drop_rate,
        delay_rate: args.delay_rate,
        delay: Duration::from_secs_f64(args.delay_ms / 1e3),
        overload_at_read: args.overload_at_read,
    })
}

/// How long one read of the pseudo-terminal waits for a byte.
const READ_SLICE: Duration = Duration::from_millis(1);
/// A round of the serving loop later than its read slice by more than this is time the
/// emulator was not running (a tick of a loaded machine's scheduler is a few ms).
const ABSENT_AFTER: Duration = Duration::from_millis(5);

/// Serves the bus until a signal (alone) or the driver's exit (with `child`); the exit
/// status.
fn serve(
    device: &mut serial2::SerialPort,
    chain: &mut Chain,
    mut child: Option<&mut Child>,
    end_json: Option<&std::path::Path>,
) -> anyhow::Result<i32> {
    let mut parser = PacketParser::default();
    let mut buf = [0u8; 512];
    let mut ended: Option<(ExitStatus, Instant)> = None;
    let mut awake = Instant::now();
    loop {
        match device.read(&mut buf) {
            Ok(n) if n > 0 => parser.push(&buf[..n]),
            Ok(_) => {}
            // A signal (ours: SIGTERM/SIGINT/SIGHUP, handled below) or no byte within the slice.
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock | std::io::ErrorKind::Interrupted
                ) => {}
            Err(e) if e.raw_os_error() == Some(libc::EIO) => std::thread::sleep(Duration::from_millis(1)),
            Err(e) => return Err(e).context("reading the pseudo-terminal"),
        }
        // The loop comes round within a read slice (plus the replies it held): a longer
        // gap is time this process was not running, which a servo's own processor never
        // loses, so its watchdog does not count it as the host's silence.
        let gap = awake.elapsed().saturating_sub(READ_SLICE);
        if gap > ABSENT_AFTER {
            chain.absent(gap);
        }
        answer(device, chain, &mut parser)?;
        awake = Instant::now();
        chain.advance_to(awake);

        let sig = SIGNAL.swap(0, Ordering::SeqCst);
        if sig != 0 {
            // A stop may come from a terminal that hung up (SIGHUP to us, or the
            // launcher's SIGTERM after its own): what is said next must not panic on it.
            runtime::hangup::detach_hung_up_streams();
        }
        match child.as_deref_mut() {
            None if sig != 0 => break,
            None => {}
            Some(c) => {
                if sig != 0 {
                    // The driver needs the bus for its safe stop: pass the signal on and
                    // serve until it exits.
                    // SAFETY: kill(2) on our own child.
                    unsafe { libc::kill(c.id() as i32, sig) };
                }
                if ended.is_none() {
                    if let Some(status) = c.try_wait().context("waiting for the driver")? {
                        ended = Some((status, Instant::now()));
                    }
                }
            }
        }
        if let Some((status, at)) = ended {
            // A driver that died with the torque on: the watchdog is the servo's last
            // line of defence. Serve on until it fired (or half a second).
            let torque_on = chain.servos.iter().any(|s| s.counts.watchdog_expiries == 0 && s.driving());
            if !torque_on || at.elapsed() > Duration::from_millis(500) {
                report_end(chain, status);
                if let Some(path) = end_json {
                    write_end_json(path, chain, status)?;
                }
                return Ok(runtime::cli::shell_status(status));
            }
        }
    }
    match chain.servos.as_slice() {
        [s] => runtime::say!("dxl-emulator: stopped; {}", counts_line(s)),
        many => {
            for s in many {
                runtime::say!("dxl-emulator: stopped; id {}: {}", s.id(), counts_line(s));
            }
        }
    }
    Ok(0)
}

/// Answers every whole packet received so far, each after its reply's delay.
/// Answers every whole packet received so far: each reply after its delay, counted from
/// the one before it (a Sync Read's replies follow each other on the wire).
fn answer(device: &mut serial2::SerialPort, chain: &mut Chain, parser: &mut PacketParser) -> anyhow::Result<()> {
    while let Some(p) = parser.next_packet() {
        let now = Instant::now();
        let mut due = now;
        for reply in chain.on_parsed(p, now) {
            due += reply.after;
            while Instant::now() < due {
                std::hint::spin_loop();
            }
            if !reply.bytes.is_empty() {
                device.write_all(&reply.bytes).context("writing the pseudo-terminal")?;
            }
        }
    }
    Ok(())
}

/// A servo has its own processor: the emulator must not compete with the driver it
/// serves. The driver was started with the placement the emulator was given (the loop's
/// CPU, its SCHED_FIFO priority); the emulator moves to the other CPUs and, under
/// SCHED_FIFO, 10 above the driver, so it answers as promptly as hardware would.
fn move_off_the_loop() {
    // SAFETY: affinity calls on this process with valid, initialised arguments.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) == 0 {
            let cpus = libc::sysconf(libc::_SC_NPROCESSORS_ONLN).max(1) as usize;
            let mut others: libc::cpu_set_t = std::mem::zeroed();
            let mut any = false;
            for cpu in 0..cpus {
                if !libc::CPU_ISSET(cpu, &set) {
                    libc::CPU_SET(cpu, &mut others);
                    any = true;
                }
            }
            if any {
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &others);
            }
        }
    }
    runtime::sched::raise_fifo(10, 98);
}

fn counts_line(s: &EmulatedServo) -> String {
    let c = &s.counts;
    format!(
        "{} packets ({} state reads, {} goal writes; {} in Sync Reads, {} in Sync Writes), {} replies, {} bad CRC in; injected: {} CRC errors, {} drops, {} delays; watchdog expiries {}; longest silence with torque on {:.1} ms; the emulator not running {} times, longest {:.1} ms (not counted as silence)",
        c.packets,
        c.state_reads,
        c.goal_writes,
        c.sync_reads,
        c.sync_goal_writes,
        c.replies,
        c.bad_crc_in,
        c.injected_crc,
        c.injected_drops,
        c.injected_delays,
        c.watchdog_expiries,
        c.torque_on_silence_max_us as f64 / 1e3,
        c.absences,
        c.absence_max_us as f64 / 1e3
    )
}

/// The counts at the driver's end, and whether it left a servo driving: one line for a
/// lone servo, one per id for a chain.
/// How one servo was left when the driver exited (`--end-json`).
#[derive(serde::Serialize)]
struct ServoEnd<'a> {
    id: u8,
    /// The torque still on and the watchdog not fired: the driver left it driving.
    torque_on: bool,
    watchdog_stopped: bool,
    counts: &'a dynamixel::emulator::EmulatorCounts,
}

fn write_end_json(path: &std::path::Path, chain: &Chain, status: ExitStatus) -> anyhow::Result<()> {
    let servos: Vec<ServoEnd> = chain
        .servos
        .iter()
        .map(|s| ServoEnd {
            id: s.id(),
            torque_on: s.driving(),
            watchdog_stopped: s.counts.watchdog_expiries > 0,
            counts: &s.counts,
        })
        .collect();
    let end = serde_json::json!({ "driver_status": runtime::cli::shell_status(status), "servos": servos });
    std::fs::write(path, serde_json::to_string_pretty(&end)? + "\n")
        .with_context(|| format!("--end-json {}: writing", path.display()))
}

fn report_end(chain: &Chain, status: ExitStatus) {
    let one = chain.servos.len() == 1;
    if !one {
        runtime::say!("dxl-emulator: the driver exited ({status})");
    }
    for s in &chain.servos {
        let who = if one { String::new() } else { format!("id {}: ", s.id()) };
        if one {
            runtime::say!("dxl-emulator: the driver exited ({status}); {}", counts_line(s));
        } else {
            runtime::say!("dxl-emulator: {who}{}", counts_line(s));
        }
        if s.counts.watchdog_expiries > 0 {
            runtime::say!("dxl-emulator: {who}the Bus Watchdog stopped the servo (the driver left it with torque on)");
        } else if s.driving() {
            runtime::say!("dxl-emulator: {who}WARNING: the driver left the servo with torque on");
        }
    }
}
