//! One wake of the monitor's loop: drain every reader into the state, say the live line,
//! judge the silence and the peers, and carry out what the state asked for.

use std::time::{Duration, Instant};

use protocol::services::{NODE_CONTROLLER, NODE_GATE, NODE_PLANT};
use runtime::peers::Watch;
use runtime::{LoopEnd, Stack};

use crate::state::{Effects, MonitorState};

use super::readers::Readers;
use super::writer::{Records, StatusWriter};

/// After the plant ended the run on a fault, how long the monitor waits for the other
/// end markers.
const FAULT_GRACE: Duration = Duration::from_secs(1);

/// The monitor loop's own state: the peer watch and the live line.
pub(super) struct Loop {
    /// How its lines on stderr begin: `monitor`, or `monitor: NAME` in a chain.
    pub(super) who: String,
    pub(super) watch: Watch,
    pub(super) started: Instant,
    pub(super) last_live: Instant,
    pub(super) live_every: Duration,
    pub(super) quiet: bool,
    pub(super) stall_s: f64,
    pub(super) restart_allowed: bool,
    /// When the plant's end marker came after its fault record.
    pub(super) fault_ended_at: Option<Instant>,
    /// After the plant's fault record: the controller or gate of this host seen stopped
    /// (the plant names "the controller or the gate" when the link hides which).
    pub(super) stopped_here: Option<&'static str>,
    pub(super) status: Option<StatusWriter>,
}

impl Loop {
    /// One wake: drain every reader into the state, say the live line, judge the silence
    /// and the peers.
    pub(super) fn step(
        &mut self,
        stack: &Stack,
        r: &mut Readers,
        m: &mut MonitorState,
        fx: &mut Effects,
    ) -> anyhow::Result<Option<LoopEnd>> {
        r.open_fault_reader_once_peers_are_known(stack, &self.watch, self.started)?;
        let got_state = r.drain(m, fx)?;
        m.end_of_batch(fx);
        // The watch learns of this drain's end markers before it looks at the peers.
        watch_effects(fx, &mut self.watch, r);
        if self.last_live.elapsed() >= self.live_every && !self.quiet {
            self.last_live = Instant::now();
            let sv = r.services(None, &m.odd);
            let (t, ticks, events, saving, z1_deg, missed) = m.live();
            fx.lines.push(format!(
                "t {t:7.3} s | ticks {ticks:6} | events {events:5} (saving {saving:5.1} %) | z1 {z1_deg:+8.4}° | lost {} | stale {} | missed {missed}",
                sv.state.lost + sv.command.lost + sv.actuation.lost,
                sv.state.stale + sv.command.stale + sv.actuation.stale,
            ));
        }
        if let Some(w) = self.status.as_mut().filter(|w| w.due()) {
            let mut summary = m.snapshot();
            summary.services = Some(r.services(m.plant_received, &m.odd));
            (summary.bus, summary.link) = (r.bus_last, r.link_last);
            w.write(summary, m.history().clone(), false);
        }
        if r.fault_seen_ns.is_some() && self.stopped_here.is_none() {
            let watch = &self.watch;
            self.stopped_here =
                [NODE_CONTROLLER, NODE_GATE].into_iter().find(|p| watch.process(p).is_some_and(|p| p.stopped()));
        }
        if !got_state && !r.state.counts().ended {
            let watch = &self.watch;
            let stopped = || watch.process(NODE_PLANT).is_some_and(|p| p.stopped());
            fx.lines.extend(m.on_silence(r.drain_ns, self.stall_s, stopped));
        }
        // The plant ended the run while the controller was lost: no command end will come.
        if r.all_ended() || (m.awaiting_restart() && r.state.counts().ended) {
            return Ok(Some(LoopEnd::Finished));
        }
        // The plant ended the run on its fault: a stopped controller or gate (the fault's
        // own cause, perhaps on another host) may never send its end marker.
        if r.fault_seen_ns.is_some() && r.state.counts().ended {
            let since = *self.fault_ended_at.get_or_insert_with(Instant::now);
            if since.elapsed() >= FAULT_GRACE {
                fx.lines.push(format!(
                    "the plant ended the run on its fault; {} did not come within {} s: finishing with what arrived",
                    r.missing_ends().join(", "),
                    FAULT_GRACE.as_secs_f64()
                ));
                return Ok(Some(LoopEnd::Finished));
            }
        }
        let lost = match self.watch.check(stack)? {
            // What the peer sent before it left (its end marker among it) may have come
            // after this wake's drain: taken first, it is no loss.
            Some(lost) => {
                if drained_its_end(r, m, fx, &mut self.watch, lost.peer)? {
                    return Ok(r.all_ended().then_some(LoopEnd::Finished));
                }
                Some(lost)
            }
            None => None,
        };
        match lost {
            Some(lost) if lost.peer == NODE_CONTROLLER && self.restart_allowed => {
                // The plant waits for a restarted controller: so does the monitor, whose
                // command reader takes the new one's stream from seq 0. If none comes,
                // the plant ends the run on the fault and its end marker ends ours.
                fx.lines.push(format!("{lost}; the run may go on with a restarted controller"));
                fx.await_new_controller = true;
                m.on_controller_lost();
                Ok(None)
            }
            other => Ok(other.map(LoopEnd::PeerLost)),
        }
    }
}

/// Drains once more for a peer the watch saw go; whether its end marker was there.
pub(super) fn drained_its_end(
    r: &mut Readers,
    m: &mut MonitorState,
    fx: &mut Effects,
    watch: &mut Watch,
    peer: &str,
) -> anyhow::Result<bool> {
    r.drain(m, fx)?;
    m.end_of_batch(fx);
    watch_effects(fx, watch, r);
    Ok(r.ended(peer))
}

/// Carries out what the state asked of the peer watch and the command reader.
pub(super) fn watch_effects(fx: &mut Effects, watch: &mut Watch, r: &mut Readers) {
    for p in fx.heard.drain(..) {
        watch.heard(p);
    }
    for p in fx.ended.drain(..) {
        watch.ended(p);
    }
    if std::mem::take(&mut fx.await_new_controller) {
        watch.forget(NODE_CONTROLLER);
        r.command.accept_new_writer();
        r.notices.accept_new_writer();
    }
    if std::mem::take(&mut fx.rewatch_controller) {
        watch.rewatch(NODE_CONTROLLER);
    }
}

/// Carries out what the state asked for.
pub(super) fn carry_out(mut fx: Effects, who: &str, watch: &mut Watch, r: &mut Readers, records: Option<&Records>) {
    for line in fx.lines.drain(..) {
        runtime::say!("{who}: {line}");
    }
    watch_effects(&mut fx, watch, r);
    if let Some(w) = records {
        w.send(fx.records);
    }
}
