//! `plant-dynamixel-bus`: the bus host. One process that owns one serial port and is the
//! plant of N stacks, one per joint of a chain scenario (`[[joints]]`), each on its own
//! domain. Every joint runs the ordinary plant host, all in one thread that sleeps once a
//! tick for all of them (`plant::host::joints`), each over a [`dynamixel::bus::BusJoint`]
//! (or, with `--simulated`, the simulated arm of its own scenario: N joints through this
//! host equal N `sim` runs). `arm run` starts it for a
//! chain; the bus report goes to `--report` and stderr at the end.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;
use clap::{CommandFactory, FromArgMatches};
use dynamixel::bus::{Bus, BusReport, JointSpec};
use plant::cli::{PlantArgs, ServedJoint};
use plant::start::{AtStartLine, StartLine};
use plant::driver::{Driver, JointState, StopReason};
use plant::DriverError;
use protocol::chain::{Chain, Joint, OnJointFault};
use protocol::Clock;
use runtime::LoopEnd;

#[derive(Debug, clap::Parser)]
#[command(version)]
struct Args {
    #[command(flatten)]
    plant: PlantArgs,
    /// Each joint's domain (default: the --domain followed by -j and the joint's id)
    #[command(flatten)]
    joints: runtime::cli::JointsArgs,
    /// Serial port of the bus, e.g. /dev/ttyUSB0 (overrides dynamixel.port)
    #[arg(long)]
    port: Option<String>,
    /// Each joint the simulated arm of its own scenario (no bus): the stepped clock
    /// reproduces N `sim` runs bit for bit
    #[arg(long)]
    simulated: bool,
    /// With --simulated: joint ID's simulated sensor reads q = NaN from T s on (a broken
    /// encoder), to see what the chain does with one joint's fault
    #[arg(long, value_name = "ID:S", requires = "simulated", value_parser = nan_from)]
    nan_from: Option<(u8, f64)>,
    /// Write the bus report here (JSON)
    #[arg(long, value_name = "FILE")]
    report: Option<PathBuf>,
    /// How long to wait for the status packets beyond their transfer time, ms, in
    /// (0, 1000] (overrides dynamixel.reply_timeout_ms)
    #[arg(long, value_name = "MS", value_parser = dynamixel::params::reply_timeout_ms)]
    reply_timeout_ms: Option<f64>,
    /// Retries of a Sync Read for the servos that did not answer, 0–10 (overrides
    /// dynamixel.retries)
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(0..=10))]
    retries: Option<u32>,
}

const ABOUT: &str = "The bus host: one serial port, N Dynamixel servos daisy-chained on it, each the plant of its \
                     own stack. Per tick one Sync Read of every joint's state; one Sync Write of Goal Current for \
                     exactly the joints whose gate sent an event. A joint's fault stops it at its safe torque, and \
                     every joint unless chain.on_joint_fault = \"continue\".";

fn main() {
    runtime::hangup::install();
    let args = Args::from_arg_matches(&Args::command().about(ABOUT).get_matches()).unwrap_or_else(|e| e.exit());
    runtime::cli::exit("plant-dynamixel-bus", run(&args));
}

fn run(args: &Args) -> anyhow::Result<LoopEnd> {
    let stack = &args.plant.stack;
    let (chain, domains) = stack.chain(&args.joints)?;
    let mut plant = args.plant.clone();
    if stack.clock == Clock::Realtime && plant.tick_phase_ns.is_none() {
        // One Sync Read serves every joint only if they tick at the same instants.
        plant.tick_phase_ns = Some(0);
    }
    for j in &chain.joints {
        plant::cli::check(&plant, &j.scenario).map_err(|e| anyhow::anyhow!("{}: {e}", j.name))?;
    }
    let bus = if args.simulated { None } else { Some(open(args, &chain, plant.tick_phase_ns.unwrap_or(0))?) };
    // Every joint's stack first, then every joint's activation: one tick 0 for all.
    let line = StartLine::new(chain.joints.len(), chain.params.on_joint_fault == OnJointFault::StopAll);
    let served = Served { plant: &plant, chain: &chain, domains: &domains, line: &line };
    let ends = match &bus {
        Some(b) => served.run(|i, _| b.joint(i))?,
        None => served.run(|_, joint| {
            let broken_from_s = args.nan_from.filter(|(id, _)| *id == joint.id).map(|(_, t)| t);
            BrokenSensor { arm: simulated(joint, &plant), broken_from_s }
        })?,
    };
    if let Some(b) = &bus {
        let r = BusReport { first_fault: line.first_fault(), ..b.report() };
        report(&r, &chain, args.report.as_deref())?;
    }
    worst(ends)
}

/// What every joint's plant is run with.
struct Served<'a> {
    plant: &'a PlantArgs,
    chain: &'a Chain,
    domains: &'a [String],
    line: &'a Arc<StartLine>,
}

impl Served<'_> {
    /// Every joint's plant in this thread, over the driver `make` gives it, from the start
    /// line; each joint's end, named.
    fn run<D: Driver + 'static>(&self, make: impl Fn(usize, &Joint) -> D) -> anyhow::Result<Vec<anyhow::Result<LoopEnd>>> {
        let joints = self.chain.joints.iter().zip(self.domains).enumerate();
        let joints = joints
            .map(|(i, (joint, domain))| ServedJoint {
                scenario: &joint.scenario,
                domain,
                driver: AtStartLine::new(make(i, joint), self.line.clone(), joint.name.clone()),
                who: format!("plant {}", joint.name),
            })
            .collect();
        let name = |i: usize| self.chain.joints.get(i).map_or("?", |j| j.name.as_str());
        let ends = plant::cli::run_joints(self.plant, joints, |i| self.line.register(name(i)))
            .map_err(|(i, e)| anyhow::anyhow!("plant {}: {e}", name(i)))?;
        Ok(ends.into_iter().enumerate().map(|(i, end)| end.map_err(|e| anyhow::anyhow!("plant {}: {e}", name(i)))).collect())
    }
}

fn simulated(joint: &Joint, args: &PlantArgs) -> plant::SimulatedArm {
    let arm = plant::SimulatedArm::new(&joint.scenario);
    match args.stack.clock {
        Clock::Realtime => arm.switching_on_arrival(),
        Clock::Stepped => arm,
    }
}

/// `--nan-from ID:S`.
fn nan_from(text: &str) -> Result<(u8, f64), String> {
    let bad = || format!("{text:?}: ID:S, a joint's id and a time in seconds ≥ 0, e.g. 2:0.5");
    let (id, t) = text.split_once(':').ok_or_else(bad)?;
    let (id, t) = (id.parse::<u8>().map_err(|_| bad())?, t.parse::<f64>().map_err(|_| bad())?);
    if !(t.is_finite() && t >= 0.0) {
        return Err(bad());
    }
    Ok((id, t))
}

/// A simulated joint whose sensor may break (`--nan-from`): from `broken_from_s` on it
/// reads q = NaN; the arm itself moves on as simulated.
struct BrokenSensor {
    arm: plant::SimulatedArm,
    broken_from_s: Option<f64>,
}

impl Driver for BrokenSensor {
    fn name(&self) -> String {
        match self.broken_from_s {
            Some(t) => format!("{} (its sensor reads NaN from {t} s on, --nan-from)", self.arm.name()),
            None => self.arm.name(),
        }
    }
    fn read(&mut self, t_s: f64) -> Result<JointState, DriverError> {
        let x = self.arm.read(t_s)?;
        Ok(match self.broken_from_s {
            Some(from) if t_s >= from => JointState { q_rad: f64::NAN, ..x },
            _ => x,
        })
    }
    fn write(&mut self, torque_nm: f64) -> Result<(), DriverError> {
        self.arm.write(torque_nm)
    }
    fn advance(&mut self, t_s: f64, h_s: f64) -> Result<(), DriverError> {
        self.arm.advance(t_s, h_s)
    }
    fn safe_stop(&mut self, reason: &StopReason) {
        self.arm.safe_stop(reason)
    }
    fn interval(&self) -> Option<&plant::arm::Interval> {
        self.arm.interval()
    }
}

/// The bus with every joint's servo set up, torque off.
fn open(args: &Args, chain: &Chain, phase_ns: u64) -> anyhow::Result<std::sync::Arc<Bus>> {
    let mut specs = Vec::with_capacity(chain.joints.len());
    for j in &chain.joints {
        let mut params = dynamixel::DynamixelParams::from_scenario(&j.scenario)
            .with_context(|| format!("{}: its [dynamixel]", j.name))?;
        params.reply_timeout_ms = args.reply_timeout_ms.unwrap_or(params.reply_timeout_ms);
        params.retries = args.retries.unwrap_or(params.retries);
        specs.push(JointSpec { name: j.name.clone(), params });
    }
    let port = args
        .port
        .clone()
        .or_else(|| specs.first().and_then(|s| s.params.port.clone()))
        .ok_or_else(|| anyhow::anyhow!("no serial port: pass --port (e.g. /dev/ttyUSB0) or set dynamixel.port"))?;
    if let Some(warning) = dynamixel::latency_timer_warning(&port) {
        runtime::say!("plant-dynamixel-bus: warning: {warning}");
    }
    Bus::open(&port, &specs, chain.params.on_joint_fault, chain.h_s(), phase_ns)
        .map_err(|e: DriverError| anyhow::anyhow!("{e}"))
}

/// The bus report on stderr, and as JSON where asked.
fn report(r: &BusReport, chain: &Chain, file: Option<&std::path::Path>) -> anyhow::Result<()> {
    let ticks = chain.joints.first().map_or(0, |j| j.scenario.ticks());
    let t = &r.totals;
    runtime::say!(
        "plant-dynamixel-bus: bus {} at {} bit/s: {} Sync Reads ({} reads shared), {} Sync Writes carrying {} goals; \
         {} bytes out, {} in; {:.1} µs on the wire per tick; {} retries, {} timeouts, {} CRC errors",
        r.port,
        r.baud_rate,
        t.sync_reads,
        t.shared_reads,
        t.sync_writes,
        t.joints_written,
        t.bytes_written,
        t.bytes_read,
        r.wire_us_per_tick(ticks),
        t.retries,
        t.timeouts,
        t.crc_errors
    );
    for j in &r.joints {
        let b = &j.bus;
        runtime::say!(
            "plant-dynamixel-bus: {} (id {}): {} state reads, {} goals written, {} bytes out, {} in, {} retries, \
             {} timeouts, {} clamped",
            j.name, j.id, b.state_reads, b.goal_writes, b.bytes_written, b.bytes_read, b.retries, b.timeouts, b.clamped
        );
    }
    if let Some(path) = file {
        let text = serde_json::to_string_pretty(r)?;
        std::fs::write(path, text).with_context(|| format!("--report {}", path.display()))?;
    }
    Ok(())
}

/// The process's outcome: the worst joint's (a failure, then a fault, a lost peer, an
/// interrupt).
fn worst(ends: Vec<anyhow::Result<LoopEnd>>) -> anyhow::Result<LoopEnd> {
    let ends = ends.into_iter().collect::<anyhow::Result<Vec<_>>>()?;
    LoopEnd::worst(ends).ok_or_else(|| anyhow::anyhow!("no joint ran"))
}
