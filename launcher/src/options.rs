//! `arm run`'s options as typed (clap), and their validation into a [`Plan`]: every
//! rule checked once, with the option's name in the message.

use std::path::PathBuf;

use protocol::services::Clock;
use protocol::Scenario;
use runtime::cli::{one_of, ScenarioArgs};

use crate::placement::{fifo_permitted, online_cpus, Cpus, Placement};

/// Runs plant, controller, gate and monitor as four processes over iceoryx2 shared
/// memory in a fresh domain, supervises them, and prints the monitor's report. Default:
/// the paper's Tc = 3 s scenario, realtime clock, 20 s. A chain scenario (`[[joints]]`,
/// several servos on one bus) runs one stack per joint and one bus host, each joint's
/// records in OUT/joint-ID (docs/bus.md).
///
/// Exit status: 0 when every process finished its run (after a restart too), 130 when
/// interrupted (Ctrl-C), 1 when a process failed, died, left the run without its
/// end-of-run marker, or the run stopped on a FAULT (the launcher says which and how),
/// 2 for a bad option.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// realtime (wall-clock ticks) or stepped (lockstep, bit-identical to `arm sim`, as
    /// fast as the processes go)
    #[arg(long, value_parser = one_of::<Clock>(&Clock::NAMES), default_value_t = Clock::Realtime)]
    pub clock: Clock,
    /// How long the plant waits for the other processes before tick 0, s (default 10;
    /// 60 with --side, where the other host may start later)
    #[arg(long, value_name = "S")]
    pub wait_readers_s: Option<f64>,
    /// How long the plant waits for the gate to finish a tick (stepped) or confirm the
    /// last one, s (default 10)
    #[arg(long, value_name = "S")]
    pub step_timeout_s: Option<f64>,
    /// Realtime: the plant wakes US before each tick and busy-waits to the deadline
    /// (default 0: sleeps to it); costs US per period of one core's CPU
    #[arg(long, value_name = "US", allow_hyphen_values = true)]
    pub spin_us: Option<String>,
    /// Write the run's records there (default out/<domain>): summary.json, trace.csv,
    /// events.csv, run.mcap, and config/iceoryx2.toml for outside readers
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// iceoryx2 domain (default: a fresh one per run); 1-40 of A-Z a-z 0-9 _ -
    #[arg(long, value_name = "NAME")]
    pub domain: Option<String>,
    /// Pin every process to these CPUs (a list, e.g. 1), `auto` (plant, controller and
    /// gate on the last CPU, the monitor on the others) or `none`
    #[arg(long, default_value = "auto", value_name = "CPUS")]
    pub pin: String,
    /// Realtime: plant, controller and gate under SCHED_FIFO priorities P, P+1, P+2 (P in
    /// 1-97), `auto` (50 when permitted, else none) or `none`; a split run's bridge at
    /// P-1 (at least 1), the monitor SCHED_OTHER, both off the loop's CPU
    #[arg(long, default_value = "auto", value_name = "P")]
    pub rt_priority: String,
    /// Realtime: the loop's CPUs enter no idle state slower than US µs to leave (0: they
    /// poll when idle), a per-CPU PM QoS limit restored when the last launcher using the
    /// CPU exits; `auto` (0 when permitted, else none) or `none`
    #[arg(long, default_value = "auto", value_name = "US", allow_hyphen_values = true)]
    pub cpu_latency_us: String,
    /// `controller`: when the controller dies, start a new one that takes θ̂ from the
    /// gate's checkpoint and resumes the loop (realtime clock)
    #[arg(long, value_name = "PROCESS")]
    pub restart: Option<String>,
    /// With --restart: at most N restarts per run (1-100)
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub max_restarts: u32,
    /// Run CMD instead of the simulated plant (a hardware driver); it gets the same
    /// arguments as the plant (docs/driver-contract.md)
    #[arg(long, value_name = "CMD")]
    pub plant_cmd: Option<String>,
    /// Across two hosts over Zenoh: run only this host's part (plant, controller,
    /// publish or observe) with a bridge to the other's
    #[arg(long, value_name = "SIDE")]
    pub side: Option<String>,
    /// With --side: Zenoh endpoint to listen on, tcp/ADDR:PORT
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Option<String>,
    /// With --side: the far bridge's endpoint, tcp/HOST:PORT
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Option<String>,
    /// With --side: the arm's name in the Zenoh keys, the same on both hosts
    #[arg(long, default_value = "arm", value_name = "NAME")]
    pub arm: String,
    /// With --side: the link lease, ms (default 500)
    #[arg(long, value_name = "MS")]
    pub lease_ms: Option<String>,
    /// With --side: a Zenoh config file (JSON5) for the rest
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<String>,
    /// With --side controller, realtime: send the gate's tick-done over the link at most
    /// once per MS (default 5; 0: every tick)
    #[arg(long, value_name = "MS")]
    pub progress_every_ms: Option<String>,
    /// With --side: peer (the bridges talk directly) or client (through a Zenoh router)
    #[arg(long, value_name = "MODE")]
    pub zenoh_mode: Option<String>,
    /// With --side plant, realtime: the plant's stall bound is safety.stall_s plus MS for
    /// the link (default 100)
    #[arg(long, value_name = "MS")]
    pub link_stall_ms: Option<String>,
    /// Realtime: serve the run live to Foxglove (`arm view`: its WebSocket protocol, the
    /// topics of run.mcap and a statistics topic) on ADDR:PORT [default with no value:
    /// 127.0.0.1:8765]; another address than the loopback is reachable from the network,
    /// unauthenticated
    #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub view: Option<String>,
    /// With --view: states and commands forwarded at most this often, Hz (default 100)
    #[arg(long, value_name = "HZ", requires = "view")]
    pub view_rate_hz: Option<f64>,
    /// Realtime, the built-in plant: the phase of its ticks on CLOCK_MONOTONIC. `auto`:
    /// stacks on this host are staggered (each new one takes the least used eighth of
    /// the period among the running stacks whose loops share its CPUs); `none`: the first
    /// tick one period after start-up, any phase; or NS, below the period
    #[arg(long, default_value = "auto", value_name = "NS")]
    pub tick_phase: String,
    /// Set by a chain's launch in each joint's plan, never an option: the joint's plant is a
    /// thread of the chain's bus host (no plant of its own, no tick phase of its own).
    #[arg(skip)]
    pub bus_joint: bool,
}

/// `--tick-phase`, checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TickPhase {
    /// Chosen at start beside the running stacks (`crate::stagger`).
    Auto,
    /// Any phase: one period after start-up.
    Unset,
    /// This phase, ns.
    Fixed(u64),
}

/// The validated run: what to start, where, and how.
#[derive(Debug, Clone)]
pub struct Plan {
    pub args: RunArgs,
    pub config: PathBuf,
    pub scenario: Scenario,
    pub domain: String,
    pub out: PathBuf,
    /// The loop's processes (plant, controller, gate) and the monitor.
    pub loop_place: Placement,
    pub monitor_place: Placement,
    pub pin_words: String,
    pub rt: Option<i32>,
    pub cpu_latency_us: Option<u32>,
    pub loop_cpus: Vec<usize>,
    /// The plant's tick phase (realtime, the built-in plant on this host; else Unset).
    pub tick_phase: TickPhase,
    pub wait_readers_s: Option<f64>,
    /// With --restart controller and no restart wait in the scenario: 5 s.
    pub restart_wait_s: Option<f64>,
}

/// A bad option: its message names the option and the rule.
#[derive(Debug)]
pub struct Refused(pub String);

fn refuse<T>(msg: impl Into<String>) -> Result<T, Refused> {
    Err(Refused(msg.into()))
}

impl RunArgs {
    /// Checks every option and reads the scenario with the project's loader.
    pub fn plan(self) -> Result<Plan, Refused> {
        let config = runtime::cli::find(&self.scenario.config).map_err(|e| Refused(format!("--config: {e}")))?;
        // Checked whole (its reference run, its devices) by crate::validate before this.
        let scenario = self.scenario.load().map_err(|e| Refused(e.to_string()))?;
        let restart_wait_s = self.check_restart(&scenario)?;
        let wait_readers_s = self.check_side()?;
        if let Some(us) = &self.spin_us {
            if !(1..=7).contains(&us.len()) || !us.bytes().all(|b| b.is_ascii_digit()) {
                return refuse(format!("--spin-us must be a whole number of µs below the sample period, not '{us}'"));
            }
        }
        self.check_view()?;
        let domain = match &self.domain {
            Some(d) => d.clone(),
            None => fresh_domain(),
        };
        if !(1..=40).contains(&domain.len())
            || !domain.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        {
            return refuse("--domain must be 1-40 of A-Z a-z 0-9 _ -");
        }
        let out = self.out.clone().unwrap_or_else(|| runtime::cli::workspace_root().join("out").join(&domain));
        let (loop_cpus, loop_place_cpus, monitor_cpus, pin_words) = self.check_pin()?;
        let rt = self.check_rt()?;
        let cpu_latency_us = self.check_cpu_latency(&loop_cpus)?;
        let tick_phase = self.check_tick_phase(&scenario)?;
        Ok(Plan {
            loop_place: Placement { cpus: loop_place_cpus.clone(), fifo: None },
            monitor_place: Placement { cpus: monitor_cpus.or(loop_place_cpus), fifo: None },
            args: self,
            config,
            scenario,
            domain,
            out,
            pin_words,
            rt,
            cpu_latency_us,
            loop_cpus,
            tick_phase,
            wait_readers_s,
            restart_wait_s,
        })
    }

    fn check_restart(&self, scenario: &Scenario) -> Result<Option<f64>, Refused> {
        match self.restart.as_deref() {
            None => Ok(None),
            Some("controller") => {
                if self.clock != Clock::Realtime {
                    return refuse("--restart controller needs --clock realtime (a stepped run is reproduced, not resumed: run it again)");
                }
                if !(1..=100).contains(&self.max_restarts) {
                    return refuse(format!("--max-restarts must be 1-100, not {}", self.max_restarts));
                }
                if scenario.safety().restart_wait_s == 0.0 {
                    runtime::say!("arm run: --restart controller: the scenario sets no safety.restart_wait_s; the plant waits up to 5 s for a restarted controller (--restart-wait-s)");
                    return Ok(Some(5.0));
                }
                Ok(None)
            }
            Some(other) => refuse(format!(
                "--restart takes 'controller' (the process that can take its state from the gate), not '{other}'"
            )),
        }
    }

    /// The plant's tick phase: only a realtime built-in plant on this host takes one (a
    /// `--plant-cmd` driver is not given one: it is no part of the driver contract).
    fn check_tick_phase(&self, scenario: &Scenario) -> Result<TickPhase, Refused> {
        let period_ns = scenario.period_ns();
        let phase = match self.tick_phase.as_str() {
            "auto" => TickPhase::Auto,
            "none" => TickPhase::Unset,
            ns => match ns.parse::<u64>() {
                Ok(v) if v < period_ns => TickPhase::Fixed(v),
                _ => {
                    return refuse(format!(
                        "--tick-phase must be auto, none or a whole number of ns below the sample period ({period_ns} ns), not '{ns}'"
                    ))
                }
            },
        };
        let plant_here = matches!(self.side.as_deref(), None | Some("plant" | "publish"));
        if self.clock != Clock::Realtime || self.plant_cmd.is_some() || !plant_here || self.bus_joint {
            if let TickPhase::Fixed(_) = phase {
                return refuse("--tick-phase NS is for the built-in plant of a realtime run on this host");
            }
            return Ok(TickPhase::Unset);
        }
        Ok(phase)
    }

    fn check_view(&self) -> Result<(), Refused> {
        let Some(bind) = &self.view else { return Ok(()) };
        if self.clock != Clock::Realtime {
            return refuse("--view needs --clock realtime (a stepped run's writers wait for every reader: a live viewer would brake the loop)");
        }
        runtime::cli::parse_bind(bind).map_err(Refused)?;
        if let Some(why) = crate::tools::missing("view") {
            return refuse(format!("--view starts `arm view`: {why} (./launch.sh --view builds it)"));
        }
        if let Some(hz) = self.view_rate_hz {
            if !(hz.is_finite() && hz > 0.0 && hz <= 1e6) {
                return refuse(format!("--view-rate-hz = {hz}: must be a positive number of Hz (up to 1e6)"));
            }
        }
        Ok(())
    }

    /// The plant's start-up wait: longer across hosts, where the other may start later.
    fn check_side(&self) -> Result<Option<f64>, Refused> {
        let bridge_opts = self.listen.is_some()
            || self.connect.is_some()
            || self.lease_ms.is_some()
            || self.zenoh_config.is_some()
            || self.progress_every_ms.is_some()
            || self.zenoh_mode.is_some()
            || self.link_stall_ms.is_some();
        match self.side.as_deref() {
            None if bridge_opts => refuse("--listen, --connect, --lease-ms, --zenoh-config, --progress-every-ms, --zenoh-mode and --link-stall-ms need --side (plant, controller, publish or observe)"),
            None => Ok(self.wait_readers_s),
            Some("plant" | "controller" | "publish" | "observe") => {
                if self.listen.is_none() && self.connect.is_none() {
                    return refuse(format!(
                        "--side {} needs --listen or --connect (tcp/HOST:PORT): the bridge never guesses its far side",
                        self.side.as_deref().unwrap_or_default()
                    ));
                }
                if self.restart.is_some() {
                    return refuse("--restart is for a stack on one host, not with --side");
                }
                Ok(Some(self.wait_readers_s.unwrap_or(60.0)))
            }
            Some(other) => refuse(format!("--side must be plant, controller, publish or observe, not '{other}'")),
        }
    }

    /// The loop's CPUs (for idle states), the loop's and the monitor's affinity, in words.
    #[allow(clippy::type_complexity)]
    fn check_pin(&self) -> Result<(Vec<usize>, Option<Cpus>, Option<Cpus>, String), Refused> {
        let online = online_cpus();
        let all: Vec<usize> = (0..online).collect();
        match self.pin.as_str() {
            "auto" if online > 1 => {
                let loop_cpu = Cpus(vec![online - 1]);
                let monitor = Cpus((0..online - 1).collect());
                Ok((loop_cpu.0.clone(), Some(loop_cpu.clone()), Some(monitor), loop_cpu.list()))
            }
            "auto" | "none" => Ok((all, None, None, "none".into())),
            list => {
                let cpus = Cpus::parse(list, online).map_err(|e| Refused(format!("--pin {e}")))?;
                Ok((cpus.0.clone(), Some(cpus.clone()), None, cpus.list()))
            }
        }
    }

    fn check_rt(&self) -> Result<Option<i32>, Refused> {
        if self.clock != Clock::Realtime {
            return Ok(None);
        }
        match self.rt_priority.as_str() {
            "none" => Ok(None),
            "auto" => Ok(fifo_permitted(50).then_some(50)),
            p => match p.parse::<i32>() {
                Ok(p) if (1..=99).contains(&p) => {
                    if !fifo_permitted(p) {
                        return refuse(format!(
                            "--rt-priority {p}: SCHED_FIFO is not permitted here (needs root or CAP_SYS_NICE)"
                        ));
                    }
                    // Priorities rise along the pipeline: P, P+1, P+2.
                    Ok(Some(p.min(97)))
                }
                _ => refuse(format!("--rt-priority must be 1-99, auto or none, not '{p}'")),
            },
        }
    }

    fn check_cpu_latency(&self, loop_cpus: &[usize]) -> Result<Option<u32>, Refused> {
        if self.clock != Clock::Realtime {
            return Ok(None);
        }
        match self.cpu_latency_us.as_str() {
            "none" => Ok(None),
            "auto" => Ok(crate::idle::writable(loop_cpus).then_some(0)),
            v => match v.parse::<u32>() {
                Ok(us) if us < 10_000_000 => {
                    if !crate::idle::writable(loop_cpus) {
                        return refuse(format!(
                            "--cpu-latency-us {us}: {} is not writable here (needs root)",
                            crate::idle::file_of(loop_cpus.first().copied().unwrap_or(0))
                        ));
                    }
                    Ok(Some(us))
                }
                _ => refuse(format!("--cpu-latency-us must be a whole number of µs, auto or none, not '{v}'")),
            },
        }
    }
}

/// A fresh domain name: the launcher's pid and the clock's last digits.
pub fn fresh_domain() -> String {
    let ns = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    format!("arm{}_{:06}", std::process::id(), ns % 1_000_000)
}

