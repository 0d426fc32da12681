//! `--view`: `arm view` beside the stack, started and stopped with the run but not one of
//! its supervised processes.

use std::process::{Child, Command};
use std::time::Duration;

use protocol::services::NODE_MONITOR;

use crate::shutdown::{self};

use super::children::Children;

/// `--view`: `arm view` beside the stack, off the loop's CPU, not one of the supervised
/// processes (its end or failure is not the run's).
pub(super) fn start_viewer(children: &Children) -> Option<Child> {
    let bind = children.plan.args.view.as_deref()?;
    view(children, &children.common, bind)
}

/// `arm view` of the stack `stack_args` name (its --config, --domain, --clock) on `bind`,
/// on the monitor's CPU; None (said) if it could not be started.
pub(crate) fn view(children: &Children, stack_args: &[String], bind: &str) -> Option<Child> {
    let plan = &children.plan;
    let mut cmd = Command::new(children.bin.join("arm"));
    cmd.arg("view").args(stack_args).args(["--bind", bind]);
    if let Some(hz) = plan.args.view_rate_hz {
        cmd.args(["--view-rate-hz", &hz.to_string()]);
    }
    children.place(NODE_MONITOR).apply(&mut cmd);
    match cmd.spawn() {
        Ok(c) => Some(c),
        Err(e) => {
            runtime::say!("arm run: --view: starting `arm view` failed: {e}; the run goes on without it");
            None
        }
    }
}

/// The viewer ends by itself after the run's end markers (and a second of lingering for
/// its clients); one that does not is stopped, so the domain's clean-up finds it gone.
pub(crate) fn stop_viewer(mut viewer: Child) {
    if shutdown::wait_for(&mut viewer, Duration::from_secs(5)).is_none() {
        shutdown::stop(&mut viewer, shutdown::GRACE, std::thread::sleep);
    }
}

