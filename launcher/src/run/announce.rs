//! What a run tells the world before it starts: its entry in the host's registry of runs
//! (and the tick phase chosen beside the others), its manifest, its announcement.

use std::path::{Path, PathBuf};

use protocol::services::{NODE_BRIDGE, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR, NODE_PLANT};

use crate::domain::{self};
use crate::options::Plan;

use super::children::{here, program_path};

/// The run in this host's registry of runs (what `arm top` lists) until the launcher
/// ends, and the plant's tick phase (`--tick-phase auto`: chosen beside the running
/// stacks, under the registry's lock). A run that cannot be registered goes on unlisted.
pub(crate) fn register(plan: &Plan) -> (Option<runtime::registry::Registration>, Option<u64>) {
    use crate::options::TickPhase;
    use runtime::registry::{self, Liveness};
    let pid = std::process::id();
    let period_ns = plan.scenario.period_ns();
    let mut entry = registry::Entry {
        domain: plan.domain.clone(),
        launcher_pid: pid,
        launcher_start: registry::process_start(pid).unwrap_or(0),
        out: std::fs::canonicalize(&plan.out).unwrap_or_else(|_| plan.out.clone()),
        scenario: plan.scenario.name().to_owned(),
        clock: plan.args.clock.to_string(),
        side: plan.args.side.clone(),
        started_unix_ms: runtime::files::unix_ms(),
        tick_phase_ns: None,
        period_ns,
        loop_cpus: plan.loop_cpus.clone(),
    };
    let dir = registry::dir();
    let over = |e: &registry::Entry| domain::live_nodes(&e.domain).is_ok_and(|n| n.is_empty());
    let registered = registry::locked(&dir, || {
        entry.tick_phase_ns = match plan.tick_phase {
            TickPhase::Unset => None,
            TickPhase::Fixed(ns) => Some(ns),
            TickPhase::Auto => {
                let running: Vec<crate::stagger::Loop> = registry::list(&dir)
                    .into_iter()
                    .filter(|(e, l)| *l == Liveness::Running && e.domain != plan.domain)
                    .filter_map(|(e, _)| {
                        Some(crate::stagger::Loop {
                            period_ns: e.period_ns,
                            phase_ns: e.tick_phase_ns?,
                            cpus: e.loop_cpus,
                        })
                    })
                    .collect();
                Some(crate::stagger::choose(period_ns, &plan.loop_cpus, &running))
            }
        };
        registry::register(&dir, &entry, over)
    });
    match registered {
        Ok(r) => (Some(r), entry.tick_phase_ns),
        Err(e) => {
            runtime::say!("arm run: registering the run in {} failed: {e}; `arm top` will not list it", dir.display());
            // Unregistered, a stack still ticks at the phase it was asked for.
            (None, if let TickPhase::Fixed(ns) = plan.tick_phase { Some(ns) } else { None })
        }
    }
}

/// The run's manifest in its records directory (the monitor copies it into run.mcap and
/// summary.json): the binaries this host runs, hashed, with the build and the scenario.
pub(crate) fn write_manifest(plan: &Plan, bin: &Path) {
    let side = plan.args.side.as_deref();
    let mut binaries: Vec<(&str, PathBuf)> = Vec::new();
    binaries.push(("arm", std::env::current_exe().unwrap_or_default()));
    for p in [NODE_PLANT, NODE_CONTROLLER, NODE_GATE, NODE_MONITOR]
        .into_iter()
        .filter(|p| here(side, p) && !(*p == NODE_PLANT && plan.args.bus_joint))
    {
        let path = match (p, &plan.args.plant_cmd) {
            // A driver command: its program, found on PATH as the shell would.
            (NODE_PLANT, Some(line)) => program_path(line.split_whitespace().next().unwrap_or_default()),
            _ => bin.join(p),
        };
        binaries.push((p, path));
    }
    if side.is_some() {
        binaries.push((NODE_BRIDGE, bin.join(NODE_BRIDGE)));
    }
    let binaries: Vec<(&str, &Path)> = binaries.iter().map(|(n, p)| (*n, p.as_path())).collect();
    let m = monitor::manifest::Manifest::new(&plan.scenario, &plan.config, plan.args.clock, &binaries);
    if let Err(e) = m.write(&plan.out) {
        runtime::say!("arm run: writing the manifest into {}: {e}", plan.out.display());
    }
}

/// The run's first lines: where it runs, on which clock and CPUs, where its records go.
pub(super) fn announce(plan: &Plan, config_file: &Path, tick_phase_ns: Option<u64>) {
    let rt_words = match plan.rt {
        None => "no SCHED_FIFO".to_owned(),
        Some(p) => format!("SCHED_FIFO {p}/{}/{} (plant/controller/gate)", p + 1, p + 2),
    };
    let idle = plan.cpu_latency_us.map_or(String::new(), |us| {
        let cpus: Vec<String> = plan.loop_cpus.iter().map(usize::to_string).collect();
        format!(", CPU {} idle exit ≤ {us} µs", cpus.join(","))
    });
    let phase = tick_phase_ns.map_or(String::new(), |ns| format!(", ticks at phase {:.1} µs", ns as f64 / 1e3));
    runtime::say!(
        "arm run: domain {}, clock {}, config {}, pinned to CPU(s) {}, {rt_words}{idle}{phase}, records in {}",
        plan.domain,
        plan.args.clock,
        plan.config.display(),
        plan.pin_words,
        plan.out.display()
    );
    runtime::say!(
        "arm run: to watch from outside: cd {} && iox2 service list   (iceoryx2 config: {})",
        plan.out.display(),
        config_file.display()
    );
}

