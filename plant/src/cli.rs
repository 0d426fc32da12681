//! The plant's command line and the `main` of every Rust plant process.

use std::time::Duration;

use protocol::config::DeviceTable;
use protocol::Scenario;
use runtime::cli::StackArgs;
use runtime::LoopEnd;

use crate::driver::{Driver, DriverError};
use crate::host::{self, HostError, HostOptions};
use crate::link::StackLink;

/// A plant of the stack: publishes the joint state on arm/plant/state every tick and
/// applies each torque the gate sends on arm/gate/actuation. Before tick 0 it waits until
/// the controller, the gate and the monitor have opened their ports.
#[derive(Debug, Clone, clap::Parser)]
#[command(version)]
pub struct PlantArgs {
    #[command(flatten)]
    pub stack: StackArgs,
    /// How long to wait for the other processes before tick 0, s
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub wait_readers_s: f64,
    /// How long the gate may take to finish a tick (stepped) or confirm the last one, s
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub step_timeout_s: f64,
    /// Realtime clock: a tick that starts later than this fraction of the period is a missed deadline
    #[arg(long, default_value_t = 0.5, value_name = "FRACTION")]
    pub deadline_tolerance: f64,
    /// Realtime clock: wake this long before each tick's deadline and busy-wait the rest, µs
    /// (0: sleep to the deadline). Trades CPU (spin ÷ period of one core) for the timer's
    /// wake-up lateness; must stay below the period
    #[arg(long, default_value_t = 0, value_name = "US")]
    pub spin_us: u64,
    /// Realtime, when the gate is beyond a bridge (a split run): the stall bound is
    /// safety.stall_s plus this allowance for the link (its jitter, the gate's progress
    /// period across it), ms
    #[arg(long, default_value_t = 100.0, value_name = "MS")]
    pub link_stall_ms: f64,
    /// Realtime: tick at the instants t with t mod h = NS on CLOCK_MONOTONIC (the phase
    /// `arm run` staggers several stacks' ticks by), ns below the period; default: the
    /// first tick one period after start-up, whatever its phase
    #[arg(long, value_name = "NS")]
    pub tick_phase_ns: Option<u64>,
    /// Check the scenario, these options and the driver's device table, say so, and exit
    /// without opening anything (what `arm check --plant-cmd` asks of a driver)
    #[arg(long)]
    pub check: bool,
}

/// Why a plant process failed before or while running.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    #[error("{flag} = {value}: must be a positive number below 1e6 (--link-stall-ms may be 0)")]
    BadOption { flag: &'static str, value: f64 },
    #[error("--spin-us = {spin_us}: must be below the sample period h = {period_us} µs")]
    SpinTooLong { spin_us: u64, period_us: f64 },
    #[error("--tick-phase-ns = {phase_ns}: must be below the sample period h = {period_ns} ns")]
    PhaseTooLong { phase_ns: u64, period_ns: u64 },
    #[error(transparent)]
    Config(#[from] protocol::ConfigError),
    #[error(transparent)]
    Stack(#[from] runtime::StackError),
    #[error("starting the driver: {0}")]
    Driver(#[from] DriverError),
    #[error(transparent)]
    Host(#[from] HostError),
}

impl PlantArgs {
    /// The host's options, checked.
    pub fn options(&self) -> Result<HostOptions, PlantError> {
        for (flag, value) in [
            ("--wait-readers-s", self.wait_readers_s),
            ("--step-timeout-s", self.step_timeout_s),
            ("--deadline-tolerance", self.deadline_tolerance),
        ] {
            if !(value.is_finite() && value > 0.0 && value < 1e6) {
                return Err(PlantError::BadOption { flag, value });
            }
        }
        if !(self.link_stall_ms.is_finite() && (0.0..1e6).contains(&self.link_stall_ms)) {
            return Err(PlantError::BadOption { flag: "--link-stall-ms", value: self.link_stall_ms });
        }
        Ok(HostOptions {
            clock: self.stack.clock,
            wait_peers: Duration::from_secs_f64(self.wait_readers_s),
            step_timeout: Duration::from_secs_f64(self.step_timeout_s),
            deadline_tolerance: self.deadline_tolerance,
            link_allowance: Duration::from_secs_f64(self.link_stall_ms / 1e3),
            tick_phase_ns: self.tick_phase_ns,
            safe_action_faults: false,
        })
    }
}

/// Runs a plant process with the driver `make` builds from the scenario: parses the
/// arguments, joins the stack, runs the host and exits by the stack's convention. This
/// is the whole `main` of a Rust driver.
pub fn main<D: Driver + 'static>(make: impl FnOnce(&Scenario, &PlantArgs) -> Result<D, DriverError>) -> ! {
    use clap::Parser;
    let args = PlantArgs::parse();
    runtime::cli::exit("plant", run(&args, make));
}

/// [`main`] without the exit: the outcome of one plant run.
pub fn run<D: Driver + 'static>(
    args: &PlantArgs,
    make: impl FnOnce(&Scenario, &PlantArgs) -> Result<D, DriverError>,
) -> Result<LoopEnd, PlantError> {
    let Some((scenario, ())) = prepare(args, None, |_| Ok(()))? else { return Ok(LoopEnd::Finished) };
    let driver = make(&scenario, args)?;
    run_joint(args, &scenario, &args.stack.domain, driver, "plant")
}

/// [`main`] for a driver with a device table of its own, `[device.NAME]` ([`DeviceTable`]):
/// the table is read and checked before anything opens (and alone with `--check`), and
/// `make` gets it typed.
pub fn main_with_table<T: DeviceTable, D: Driver + 'static>(
    make: impl FnOnce(&Scenario, T, &PlantArgs) -> Result<D, DriverError>,
) -> ! {
    use clap::Parser;
    let args = PlantArgs::parse();
    runtime::cli::exit("plant", run_with_table(&args, make));
}

/// [`main_with_table`] without the exit.
pub fn run_with_table<T: DeviceTable, D: Driver + 'static>(
    args: &PlantArgs,
    make: impl FnOnce(&Scenario, T, &PlantArgs) -> Result<D, DriverError>,
) -> Result<LoopEnd, PlantError> {
    let path = T::path();
    let Some((scenario, table)) = prepare(args, Some(&path), |s| Ok(T::from_scenario(s)?))? else {
        return Ok(LoopEnd::Finished);
    };
    let driver = make(&scenario, table, args)?;
    run_joint(args, &scenario, &args.stack.domain, driver, "plant")
}

/// What a plant run reads and checks before anything opens: the scenario, these options
/// and the driver's table (`read`, named `table` in `--check`'s answer). None when
/// `--check` asked for only that, answered on stderr.
fn prepare<T>(
    args: &PlantArgs,
    table: Option<&str>,
    read: impl FnOnce(&Scenario) -> Result<T, PlantError>,
) -> Result<Option<(Scenario, T)>, PlantError> {
    runtime::hangup::install();
    let scenario = args.stack.scenario()?;
    check(args, &scenario)?;
    let read = read(&scenario)?;
    if args.check {
        let table = table.map_or(String::new(), |t| format!(" and its [{t}]"));
        runtime::say!("plant: {}{table}: valid for this driver", args.stack.scenario.config.display());
        return Ok(None);
    }
    Ok(Some((scenario, read)))
}

/// Checks `args` against `scenario` before anything opens: the spin and the phase fit
/// within the period.
pub fn check(args: &PlantArgs, scenario: &Scenario) -> Result<HostOptions, PlantError> {
    let options = args.options()?;
    let spin_ns = args.spin_us * 1000;
    let period_ns = scenario.period_ns();
    if spin_ns >= period_ns && args.stack.clock == protocol::Clock::Realtime {
        return Err(PlantError::SpinTooLong { spin_us: args.spin_us, period_us: scenario.h_s() * 1e6 });
    }
    if let Some(phase_ns) = args.tick_phase_ns.filter(|p| *p >= period_ns) {
        return Err(PlantError::PhaseTooLong { phase_ns, period_ns });
    }
    Ok(options)
}

/// One joint's plant on `domain`: joins the stack there, runs the host with `driver`, and
/// says how it went, as `who`.
pub fn run_joint<D: Driver + 'static>(
    args: &PlantArgs,
    scenario: &Scenario,
    domain: &str,
    driver: D,
    who: &str,
) -> Result<LoopEnd, PlantError> {
    let options = HostOptions { safe_action_faults: true, ..check(args, scenario)? };
    let mut link = open_link(args, scenario, domain)?;
    let started = std::time::Instant::now();
    let (result, _) = host::run(scenario, driver, &mut link, options);
    let r = result?;
    say_run(who, &r, started);
    Ok(r.end)
}

/// A joint served by [`run_joints`]: its scenario, its domain, its driver and how its
/// lines on stderr begin.
pub struct ServedJoint<'a, D> {
    pub scenario: &'a Scenario,
    pub domain: &'a str,
    pub driver: D,
    pub who: String,
}

/// Every joint's plant in this thread (a bus host's): each joins its own stack, all tick
/// on one sleep ([`host::joints`]), and each says how it went. `connected(i)`: joint `i`'s
/// stack is up. Each joint's end in their order; `Err((i, why))` when joint `i`'s options
/// or ports could not be had, before any joint ran.
pub fn run_joints<D: Driver + 'static>(
    args: &PlantArgs,
    joints: Vec<ServedJoint<'_, D>>,
    connected: impl FnMut(usize),
) -> Result<Vec<Result<LoopEnd, PlantError>>, (usize, PlantError)> {
    let mut links = Vec::with_capacity(joints.len());
    let mut options = None;
    for (i, j) in joints.iter().enumerate() {
        let o = check(args, j.scenario).map_err(|e| (i, e))?;
        options.get_or_insert(HostOptions { safe_action_faults: true, ..o });
        links.push(open_link(args, j.scenario, j.domain).map_err(|e| (i, e))?);
    }
    // Realtime: one intake thread takes every joint's actuations.
    if args.stack.clock == protocol::Clock::Realtime {
        let domains: Vec<_> = joints.iter().map(|j| (j.domain.to_owned(), restarts(args, j.scenario))).collect();
        let intakes = crate::intake::start(&domains, args.stack.clock).map_err(|(i, e)| (i, e.into()))?;
        links = links.into_iter().zip(intakes).map(|(link, intake)| link.with_intake(intake)).collect();
    }
    let Some(options) = options else { return Ok(Vec::new()) };
    let whos: Vec<String> = joints.iter().map(|j| j.who.clone()).collect();
    let started = std::time::Instant::now();
    let served = joints
        .into_iter()
        .zip(links.iter_mut())
        .map(|(j, link)| host::joints::Joint { scenario: j.scenario, driver: j.driver, link })
        .collect();
    let ends = host::joints::run_joints(served, options, connected);
    Ok(ends
        .into_iter()
        .zip(&whos)
        .map(|((result, _), who)| {
            let r = result?;
            say_run(who, &r, started);
            Ok(r.end)
        })
        .collect())
}

/// A joint's link to its stack on `domain`.
fn open_link(args: &PlantArgs, scenario: &Scenario, domain: &str) -> Result<StackLink, PlantError> {
    Ok(StackLink::open(domain, args.stack.clock, restarts(args, scenario))?.spinning(args.spin_us * 1000))
}

/// Whether a lost controller may be replaced (realtime, `safety.restart_wait_s` > 0).
fn restarts(args: &PlantArgs, scenario: &Scenario) -> bool {
    scenario.safety().restart_wait_s > 0.0 && args.stack.clock == protocol::Clock::Realtime
}

/// How a joint's run went, on stderr.
fn say_run(who: &str, r: &host::HostReport, started: std::time::Instant) {
    runtime::say!(
        "{who}: {} ticks published in {:.1} ms, {} actuations received ({} non-finite refused, {} clamped), {} missed deadlines{}{}",
        r.ticks_published,
        started.elapsed().as_secs_f64() * 1e3,
        r.actuations_received,
        r.actuations_rejected,
        r.actuations_clamped,
        r.missed_deadlines,
        match r.longest_wait_ns {
            0 => String::new(),
            ns => format!(", longest wait for the gate {:.1} ms", ns as f64 / 1e6),
        },
        match r.end {
            LoopEnd::Finished => "",
            LoopEnd::Interrupted => " (interrupted)",
            LoopEnd::PeerLost(_) => " (a peer was lost)",
            LoopEnd::Fault(_) => " (stopped on a fault)",
        }
    );
}
