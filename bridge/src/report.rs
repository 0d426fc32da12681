//! The bridge's closing words: its CPU and its link traffic in a line for people, and the
//! traffic as JSON for programs (`--counts-json`).

use std::time::Duration;

use protocol::messages::BridgeTraffic;

use crate::wire::Channel;

/// The process's CPU time (all threads, Zenoh's included) against the time it ran.
pub(crate) fn cpu_line(ran: Duration) -> String {
    // SAFETY: getrusage fills the zeroed struct it is given.
    let usage = unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_SELF, &mut u);
        u
    };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    let cpu = secs(usage.ru_utime) + secs(usage.ru_stime);
    format!(
        "cpu {:.1} % of one core ({cpu:.2} s in {:.1} s)",
        100.0 * cpu / ran.as_secs_f64().max(1e-3),
        ran.as_secs_f64()
    )
}

/// One line of what crossed the link, for stderr.
pub fn traffic_line(t: &BridgeTraffic) -> String {
    let mut parts = Vec::new();
    for c in Channel::ALL {
        let i = c.index();
        if t.sent_messages[i] > 0 || t.received_messages[i] > 0 {
            parts.push(format!(
                "{} out {} ({} B) in {} ({} B)",
                c.suffix(),
                t.sent_messages[i],
                t.sent_bytes[i],
                t.received_messages[i],
                t.received_bytes[i]
            ));
        }
    }
    if parts.is_empty() {
        parts.push("nothing".into());
    }
    format!("link traffic: {}; refused {}", parts.join(", "), t.refused)
}

/// The link traffic `t` as JSON at `path` (the fields of [`BridgeTraffic`], its arrays in
/// [`protocol::messages::LINK_CHANNELS`]' order).
pub(crate) fn write_counts(path: &std::path::Path, t: &BridgeTraffic) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(t).map_err(std::io::Error::other)?;
    std::fs::write(path, text)
}
