//! The bridge's watch over a run: the far side, this host's processes, the run's end and
//! signals ([`RunWatch`]), which decides the bridge's exit.

use std::sync::atomic::Ordering;
use std::time::Instant;

use protocol::services::{exit_peer_lost, EXIT_FAILED, EXIT_FINISHED, EXIT_INTERRUPTED, EXIT_LINK_LOST};
use runtime::peers::{NodeTable, Process};
use runtime::Stack;

use crate::wire::Channel;

use crate::handshake::interrupted;
use crate::{BridgeArgs, BridgeError, Flags, Ports, AFTER_END};

/// Watches the far side, this host's processes, the run's end and signals. The plant's
/// end-of-run marker on arm/plant/state is the run's end, whichever way it crossed:
/// before it, a process here or the far bridge that leaves is a loss; after it, the
/// processes finish and leave, each side in its own time.
pub(crate) struct RunWatch<'a> {
    pub(crate) stack: &'a Stack,
    pub(crate) args: &'a BridgeArgs,
    pub(crate) arm: &'a str,
    pub(crate) flags: &'a Flags,
    pub(crate) ports: &'a Ports,
}

impl RunWatch<'_> {
    /// The bridge's exit status, once the run is over here.
    pub(crate) fn until_done(&self) -> Result<i32, BridgeError> {
        let linked = Instant::now();
        let mut local: Vec<(&str, Process)> = Vec::new();
        let mut locals_gone_at: Option<Instant> = None;
        loop {
            if interrupted(self.stack) {
                return Ok(EXIT_INTERRUPTED);
            }
            let ended = self.flags.state_ended.load(Ordering::Acquire);
            if self.flags.far_lost.load(Ordering::Acquire) && !ended {
                runtime::say!(
                    "bridge: FAULT: the far bridge (--side {}, arm {}) is gone before the end of the run: the link is \
                     down or the far host's bridge died (no liveliness within the {} ms lease); stopping, so this \
                     host's processes fail safe",
                    self.args.side.far().name(),
                    self.arm,
                    self.args.link.lease_ms
                );
                return Ok(EXIT_LINK_LOST);
            }
            if let Some(code) = self.learn_local(&mut local, linked)? {
                return Ok(code);
            }
            if let Some((gone, _)) = local.iter().find(|(_, process)| !process.alive()) {
                if !ended {
                    // A process here that left before the end: the far side must not wait.
                    runtime::say!("bridge: the {gone} on this host left before the end of the run: stopping the link");
                    return Ok(exit_peer_lost(gone));
                }
            }
            if ended && !local.is_empty() && local.iter().all(|(_, process)| !process.alive()) {
                let since = *locals_gone_at.get_or_insert_with(Instant::now);
                if self.after_end(since) {
                    return Ok(EXIT_FINISHED);
                }
            }
            let (incoming, outgoing) = self.ports;
            if outgoing.is_finished() || incoming.is_finished() {
                let which = if outgoing.is_finished() { "to-link" } else { "from-link" };
                runtime::say!("bridge: its {which} thread stopped before the end");
                return Ok(EXIT_FAILED);
            }
        }
    }

    /// Learns the processes that start after the bridge is ready (the plant, on its host).
    pub(crate) fn learn_local<'s>(
        &self,
        local: &mut Vec<(&'s str, Process)>,
        linked: Instant,
    ) -> Result<Option<i32>, BridgeError>
    where
        's: 'static,
    {
        let side = self.args.side;
        if local.len() >= side.local().len() {
            return Ok(None);
        }
        let nodes = NodeTable::read(self.stack)?;
        for p in side.local() {
            if !local.iter().any(|(n, _)| n == p) {
                if let Some(&pid) = nodes.pids(p).first() {
                    local.push((p, Process::of(pid)));
                }
            }
        }
        if local.is_empty() && linked.elapsed().as_secs_f64() >= self.args.ready_wait_s {
            runtime::say!(
                "bridge: no {} started on this host within --ready-wait-s {} s",
                side.local().join(", "),
                self.args.ready_wait_s
            );
            return Ok(Some(EXIT_FAILED));
        }
        Ok(None)
    }

    /// After the end, with this host's processes gone: whether to leave now. Whatever is
    /// still to come from the far side has no reader left here.
    pub(crate) fn after_end(&self, since: Instant) -> bool {
        let f = self.flags;
        let done = f.out_done.load(Ordering::Acquire) && f.in_done.load(Ordering::Acquire);
        if !(done || f.far_lost.load(Ordering::Acquire) || since.elapsed() >= AFTER_END) {
            return false;
        }
        if !f.in_done.load(Ordering::Acquire)
            && self.args.side.incoming().iter().any(|c| c.has_end() || *c == Channel::TickDone)
        {
            runtime::say!(
                "bridge: the far side (--side {}) had not ended its streams {} ms after the end here: the run here \
                 ended on its own fault, or the link is down",
                self.args.side.far().name(),
                since.elapsed().as_millis()
            );
        }
        true
    }
}
