//! What a chain's run holds for each joint, as `arm run` holds it for one stack: the
//! joint's domain (free, locked, kept), its entry in `arm top`'s registry, its records
//! directory with its scenario and manifest, and its iceoryx2 config file.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use protocol::chain::{Chain, Joint};
use protocol::services::{NODE_CONTROLLER, NODE_GATE, NODE_MONITOR};

use crate::domain::{self, DomainLock};
use crate::keeper::{self, Keeper};
use crate::options::{Plan, RunArgs};
use crate::run::children::Children;
use crate::signals::{Signals, Wake};

/// One joint's run: its plan (as one stack's, without a plant of its own) and what is
/// held for it until the chain ends (dropped in reverse: the registration first, the
/// keeper last).
pub(super) struct JointRun {
    pub(super) plan: Plan,
    _registration: Option<runtime::registry::Registration>,
    _lock: DomainLock,
    _keeper: Keeper,
}

/// The joint's records directory in the chain's.
pub(super) fn dir(out: &Path, joint: &Joint) -> PathBuf {
    out.join(joint.dir_name())
}

/// The joint's plan: the chain's options with the joint's scenario (written into its
/// records directory), domain and records, its plant the bus host's.
pub(super) fn plan(args: &RunArgs, joint: &Joint, config: &Path, domain: &str, out: &Path) -> anyhow::Result<Plan> {
    let dir = dir(out, joint);
    std::fs::create_dir_all(&dir)?;
    let file = dir.join("scenario.toml");
    let text = format!("# {}: joint id {} of the chain {}\n{}", joint.name, joint.id, config.display(), joint.toml);
    std::fs::write(&file, text)?;
    let mut one = args.clone();
    one.scenario.config = file;
    one.domain = Some(domain.to_owned());
    one.out = Some(dir);
    one.plant_cmd = None;
    one.bus_joint = true;
    one.tick_phase = "none".into();
    one.plan().map_err(|r| anyhow::anyhow!("{}: {}", joint.name, r.0))
}

/// Takes each joint's domain for the chain (free of any stack, locked, kept should the
/// launcher die), registers it and writes its manifest and iceoryx2 config; the first
/// joint whose domain is not free, in words.
pub(super) fn hold(chain: &Chain, plans: Vec<Plan>, bin: &Path) -> Result<Vec<JointRun>, String> {
    let mut held = Vec::with_capacity(plans.len());
    for (joint, plan) in chain.joints.iter().zip(plans) {
        let who = format!("{} (id {})", joint.name, joint.id);
        let nodes = domain::live_nodes(&plan.domain).map_err(|e| format!("{who}: {e:#}"))?;
        let in_use = domain::stack_nodes(&nodes);
        if !in_use.is_empty() {
            return Err(format!(
                "--domain {} of {who} is in use by live processes (name pid): {}; choose another --domain, or stop \
                 that stack first",
                plan.domain,
                in_use.join(", ")
            ));
        }
        let keeper = Keeper::start(&keeper::binary(), &plan.domain, &[])
            .map_err(|e| format!("{who}: starting the keeper (arm keep): {e}"))?;
        let lock = DomainLock::take(&plan.domain).map_err(|why| format!("{who}: {why}"))?;
        // A past run's account in the same directory is not this run's.
        let _ = std::fs::remove_file(plan.out.join(monitor::cause::LAUNCHER_CAUSE_FILE));
        let _ = std::fs::remove_file(plan.out.join(monitor::status::STATUS_FILE));
        let (registration, _) = crate::run::register(&plan);
        crate::run::write_manifest(&plan, bin);
        if let Err(e) = domain::write_config_file(&plan.domain, &plan.out) {
            runtime::say!("arm run: {who}: {e:#}");
        }
        held.push(JointRun { plan, _registration: registration, _lock: lock, _keeper: keeper });
    }
    Ok(held)
}

/// Waits until the chain's controller, gate and monitor (children of this launcher) are
/// live nodes in every joint's domain, at most `bound`; the process that ended first, or
/// the joints not up in time, in words.
pub(super) fn wait_up(children: &mut Children, domains: &[String], signals: &Signals, bound: Duration) -> Result<(), String> {
    let me = std::process::id();
    // A joint seen up is not looked at again: each look lists the nodes of every domain.
    let mut late = domains.to_vec();
    let polled = poll(signals, bound, Duration::from_millis(20), || {
        if let Some((name, end)) = children.ended().into_iter().next() {
            return Err(format!("the {name} ended before every joint was up ({end})"));
        }
        late.retain(|d| !up(d, &[NODE_CONTROLLER, NODE_GATE, NODE_MONITOR], me));
        Ok(late.clone())
    });
    match polled {
        Polled::Up => Ok(()),
        Polled::Failed(why) => Err(why),
        Polled::Late(late) => Err(format!(
            "the controller, gate and monitor were not up in {} after {:.1} s",
            late.join(", "),
            bound.as_secs_f64()
        )),
        Polled::Stopped => Err("interrupted while the chain's processes started".into()),
    }
}

/// How a bounded wait of the chain's start ended.
pub(super) enum Polled {
    /// Nothing was late any more.
    Up,
    /// Still late when the bound passed: what was.
    Late(Vec<String>),
    /// A stop signal (SIGINT, SIGTERM) came first.
    Stopped,
    /// The look said why the wait is over.
    Failed(String),
}

/// Looks at `late` (what is not up yet, or why the wait is over) every `every` until
/// nothing is late, `bound` has passed, or a stop signal came.
pub(super) fn poll(
    signals: &Signals,
    bound: Duration,
    every: Duration,
    mut late: impl FnMut() -> Result<Vec<String>, String>,
) -> Polled {
    let until = Instant::now() + bound;
    loop {
        match late() {
            Err(why) => return Polled::Failed(why),
            Ok(l) if l.is_empty() => return Polled::Up,
            Ok(l) if Instant::now() >= until => return Polled::Late(l),
            Ok(_) => {}
        }
        if signals.wait(every) == Wake::Stop {
            return Polled::Stopped;
        }
    }
}

/// Whether every one of `roles` in `domain` is a live node there, a child of `launcher` (a
/// stack already running in the domain is not this chain's).
pub(super) fn up(domain: &str, roles: &[&str], launcher: u32) -> bool {
    let Ok(nodes) = domain::live_nodes(domain) else { return false };
    roles.iter().all(|want| {
        nodes.iter().any(|(name, pid)| {
            name == want && runtime::peers::proc_stat(*pid).is_some_and(|s| s.parent as u32 == launcher)
        })
    })
}
