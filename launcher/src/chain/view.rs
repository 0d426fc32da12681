//! `--view` for a chain: one `arm view` per joint, each serving its joint's domain as a
//! one-joint run (its own topics and statistics, as Foxglove shows one stack), the first
//! joint on --view's port and each next one a port above; port 0: each on any free port,
//! which it prints. The viewers are up before the bus host starts: each sees its joint from
//! the first tick, and none joins a domain while the loop's first connections are made.

use std::process::Child;
use std::time::Duration;

use protocol::services::NODE_VIEWER;

use crate::options::{Plan, RunArgs};
use crate::run::children::Children;
use crate::signals::Signals;

use super::joints::{poll, Polled};

/// A started viewer and the domain it serves.
pub(super) struct Viewer {
    child: Child,
    domain: String,
}

/// One joint's viewer to start: its domain, its scenario file, its ADDR:PORT.
pub(super) struct JointView {
    domain: String,
    scenario: String,
    bind: String,
}

/// The joints' plans, and with --view each joint's viewer; an error names --view and the
/// rule.
pub(super) fn plan(args: &RunArgs, plans: Vec<Plan>) -> anyhow::Result<(Vec<Plan>, Vec<JointView>)> {
    let Some(bind) = args.view.as_deref() else { return Ok((plans, Vec::new())) };
    let binds = binds(bind, plans.len()).map_err(anyhow::Error::msg)?;
    let views = plans
        .iter()
        .zip(binds)
        .map(|(p, bind)| JointView { domain: p.domain.clone(), scenario: p.config.display().to_string(), bind })
        .collect();
    Ok((plans, views))
}

/// Each joint's ADDR:PORT for `--view bind`, or why the chain cannot have them.
fn binds(bind: &str, joints: usize) -> Result<Vec<String>, String> {
    let (host, port, _) = runtime::cli::parse_bind(bind).map_err(|e| e.replace("--bind", "--view"))?;
    let host = if host.contains(':') { format!("[{host}]") } else { host };
    if port == 0 {
        return Ok(vec![format!("{host}:0"); joints]);
    }
    let last = u32::from(port) + joints as u32 - 1;
    if last > u32::from(u16::MAX) {
        return Err(format!(
            "--view {bind}: a chain of {joints} joints serves one joint a port, {port} to {last}, past 65535"
        ));
    }
    Ok((0..joints as u16).map(|i| format!("{host}:{}", port + i)).collect())
}

/// Starts each joint's viewer.
pub(super) fn start(children: &Children, views: &[JointView]) -> Vec<Viewer> {
    let clock = children.plan.args.clock.to_string();
    views
        .iter()
        .filter_map(|v| {
            let args = ["--config", &v.scenario, "--clock", &clock, "--domain", &v.domain].map(str::to_owned);
            let child = crate::run::view(children, &args, &v.bind)?;
            Some(Viewer { child, domain: v.domain.clone() })
        })
        .collect()
}

/// Waits, up to `bound`, until every viewer is a live node in its joint's domain or has
/// ended (its own message says why). A viewer still late is said and the run goes on: a
/// viewer is beside the run, not one of its processes.
pub(super) fn wait_up(viewers: &mut [Viewer], signals: &Signals, bound: Duration) {
    let me = std::process::id();
    let polled = poll(signals, bound, Duration::from_millis(5), || {
        let running = viewers.iter_mut().filter_map(|v| matches!(v.child.try_wait(), Ok(None)).then_some(&v.domain));
        Ok(running.filter(|d| !super::joints::up(d, &[NODE_VIEWER], me)).cloned().collect())
    });
    if let Polled::Late(late) = polled {
        runtime::say!(
            "arm run: --view: the viewer of {} was not up after {:.1} s; the run starts without waiting for it",
            late.join(", "),
            bound.as_secs_f64()
        );
    }
}

/// Stops every joint's viewer (each ends by itself after its joint's end markers).
pub(super) fn stop(viewers: Vec<Viewer>) {
    for v in viewers {
        crate::run::stop_viewer(v.child);
    }
}

#[cfg(test)]
mod tests {
    use super::binds;

    #[test]
    fn each_joint_has_its_port_and_the_last_must_exist() {
        assert_eq!(binds("127.0.0.1:8765", 3).unwrap(), ["127.0.0.1:8765", "127.0.0.1:8766", "127.0.0.1:8767"]);
        assert_eq!(binds("127.0.0.1:0", 2).unwrap(), ["127.0.0.1:0", "127.0.0.1:0"]);
        assert_eq!(binds("[::1]:9000", 2).unwrap(), ["[::1]:9000", "[::1]:9001"]);
        let e = binds("127.0.0.1:65535", 2).unwrap_err();
        assert!(e.contains("65535 to 65536") && e.starts_with("--view 127.0.0.1:65535"), "{e}");
        assert!(binds("localhost:8765", 2).unwrap_err().starts_with("--view localhost:8765"));
    }
}
