//! The human report: our figures beside the paper's (SPEC §6), saying where they differ.

use std::fmt::Write;

use crate::summary::Summary;

/// What the paper reports for a scenario (Section 4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperFigures {
    pub events: u64,
    pub saving_vs_500hz: f64,
}

/// The paper's figures for the run `s` describes, if the paper made that run (20 s,
/// 1 kHz or any period, Tc = 3 or 6 with the relative rule, Tc = 3 with the fixed rule).
pub fn paper_figures(s: &Summary) -> Option<PaperFigures> {
    if (s.duration_s - 20.0).abs() > 1e-9 {
        return None;
    }
    if s.law != protocol::law::LawKind::Paper {
        return None;
    }
    let tc3 = s.tc_s == 3.0;
    let tc6 = s.tc_s == 6.0;
    match s.rule.as_str() {
        "relative" if tc3 => Some(PaperFigures { events: 986, saving_vs_500hz: 0.9014 }),
        "relative" if tc6 => Some(PaperFigures { events: 735, saving_vs_500hz: 1.0 - 735.0 / 10_000.0 }),
        "fixed" if tc3 => Some(PaperFigures { events: 1582, saving_vs_500hz: 0.8418 }),
        _ => None,
    }
}

fn opt(v: Option<f64>, scale: f64, digits: usize) -> String {
    v.map_or_else(|| "never".to_owned(), |x| format!("{:.*}", digits, x * scale))
}

/// The trigger and tracking part of the report (the monitor adds traffic and timing).
pub fn render(s: &Summary) -> String {
    let mut o = String::new();
    if let Some(c) = &s.cause {
        let _ = writeln!(o, "CAUSE        {} (seen by the {})", c.words(), c.seen_by);
        for then in &c.then {
            let _ = writeln!(o, "             then, because of it: {then}");
        }
    }
    // The law is named when it is not the paper's (the paper's runs read as they always have).
    let law = if s.law == protocol::law::LawKind::Paper { String::new() } else { format!("law {}, ", s.law) };
    let _ = writeln!(
        o,
        "scenario     {} ({law}rule {}, Tc = {} s, h = {} ms, {} ticks = {:.3} s)",
        s.scenario,
        s.rule,
        s.tc_s,
        s.sample_period_s * 1e3,
        s.ticks,
        s.duration_s
    );
    faults(&mut o, s);
    tracking(&mut o, s);
    traffic(&mut o, s);
    timing(&mut o, s);
    o
}

/// How the run ended: interrupted, a fault, restarts, stalls, a late monitor, what never came.
fn faults(o: &mut String, s: &Summary) {
    if s.interrupted {
        let _ = writeln!(o, "             INTERRUPTED before the last tick: figures cover what ran");
    }
    if let Some(f) = &s.fault {
        let _ = writeln!(
            o,
            "FAULT        {} ({}) at t = {:.3} s (tick {}), detected after {:.1} ms; held {:.3} N·m, then the safe torque {} N·m",
            f.kind, f.process, f.t_s, f.tick, f.detected_after_ms, f.torque_held_nm, f.safe_torque_nm
        );
    }
    for r in &s.restarts {
        let _ = writeln!(
            o,
            "RESTART      controller lost after tick {}, resumed at tick {} by a restarted controller: {} ticks ({:.3} s) without control{}{}",
            r.last_command_tick,
            r.resumed_at_tick,
            r.gap_ticks,
            r.gap_s,
            match r.commands_missed_at_resume {
                0 => String::new(),
                n => format!(" (as received: the monitor missed the new controller's first {n} commands)"),
            },
            r.plant_notice
                .as_ref()
                .map(|f| format!(", the plant at the safe torque {} N·m after holding {:.3} N·m", f.safe_torque_nm, f.torque_held_nm))
                .unwrap_or_default()
        );
    }
    for st in &s.plant_stalls {
        let _ = writeln!(
            o,
            "STALL        the plant published no state for {:.1} ms after tick {}{}{}",
            st.lasted_ms,
            st.after_tick,
            if st.stopped { " (its process was stopped)" } else { "" },
            if st.resumed { "; the run went on" } else { "; it did not come back" }
        );
    }
    for l in &s.monitor_late {
        let _ = writeln!(
            o,
            "LATE         the monitor received no state for {:.1} ms after tick {}; the plant published on time (its gap {:.1} ms): the monitor was late, not the plant",
            l.lasted_ms, l.after_tick, l.plant_gap_ms
        );
    }
    if let Some(why) = &s.incomplete {
        let _ = writeln!(o, "             INCOMPLETE: {why}; figures cover what ran");
    }
    if let Some(why) = &s.records_lost {
        let _ = writeln!(o, "RECORDS      INCOMPLETE: {why}; the figures here cover the whole run");
    }
}

/// When |z1| entered each band for good, beside 2·Tc; then one line per move of a moves
/// or waypoints reference: its settling from the move's start, and its events while
/// moving and while holding.
fn settling(o: &mut String, s: &Summary) {
    let st = &s.settling_time_s;
    let _ = writeln!(
        o,
        "settling     |z1| < 2° at {} s, < 1° at {} s, < 0.01 rad at {} s (bound 2·Tc = {} s)",
        opt(st.deg2, 1.0, 3),
        opt(st.deg1, 1.0, 3),
        opt(st.rad0_01, 1.0, 3),
        s.settling_bound_s
    );
    if let Some(p) = &s.posts {
        let refused: Vec<String> = p.refused.iter().map(|(name, n)| format!("{n} {name}")).collect();
        let _ = writeln!(
            o,
            "live posts   {} accepted, {} refused{}, {} unread",
            p.accepted,
            p.refused.values().sum::<u64>(),
            if refused.is_empty() { String::new() } else { format!(" ({})", refused.join(", ")) },
            p.unread
        );
    }
    for (i, m) in s.moves.iter().enumerate() {
        let st = &m.settling_s;
        let _ = writeln!(
            o,
            "{:<13}{}: to {:.3} rad at {:.3} s: |z1| < 2° after {} s, < 1° after {} s, < 0.01 rad after {} s (2·Tc = {} s); events {} moving ({:.3} s), {} holding",
            if i == 0 { "moves" } else { "" },
            i + 1,
            m.target_rad,
            m.start_s,
            opt(st.deg2, 1.0, 3),
            opt(st.deg1, 1.0, 3),
            opt(st.rad0_01, 1.0, 3),
            s.settling_bound_s,
            m.events_moving,
            m.reached_s - m.start_s,
            m.events_holding
        );
    }
}

/// The trigger and the tracking: events, settling, the error after 2·Tc, θ̂, the paper's figures.
fn tracking(o: &mut String, s: &Summary) {
    let i = &s.inter_event_s;
    let _ = writeln!(
        o,
        "events       {} ({:.1}/s); saving {:.2} % vs this periodic loop, {:.2} % vs 500 Hz, {:.2} % vs 1 kHz",
        s.events,
        s.events_per_s,
        100.0 * s.saving_vs_periodic,
        100.0 * s.saving_vs_500hz,
        100.0 * s.saving_vs_1khz
    );
    let _ = writeln!(
        o,
        "inter-event  min {} / mean {} / p50 {} / p99 {} / max {} ms (min is the Zeno guard)",
        opt(i.min, 1e3, 1),
        opt(i.mean, 1e3, 2),
        opt(i.p50, 1e3, 1),
        opt(i.p99, 1e3, 1),
        opt(i.max, 1e3, 1)
    );
    settling(o, s);
    let a = &s.z1_after_2tc_deg;
    if a.max.is_some() {
        let _ = writeln!(
            o,
            "after 2·Tc   z1 max |.| {}°, RMS {}°, mean {}°",
            opt(a.max, 1.0, 4),
            opt(a.rms, 1.0, 4),
            opt(a.mean, 1.0, 4)
        );
    } else {
        let _ = writeln!(o, "after 2·Tc   no samples: the run ended before 2·Tc = {} s", s.settling_bound_s);
    }
    let t = &s.theta_hat;
    let _ = writeln!(
        o,
        "signals      max |u| {} N·m; θ̂ in [{}, {}], final {}",
        opt(s.max_abs_u_nm, 1.0, 3),
        opt(t.min, 1.0, 4),
        opt(t.max, 1.0, 4),
        opt(t.last, 1.0, 4)
    );
    if let Some(sat) = s.saturation {
        let _ = writeln!(
            o,
            "saturation   ψ beyond ±{} N·m (safety.torque_limit_nm) on {} of {} ticks: the actuator held the limit",
            sat.limit_nm, sat.saturated_ticks, s.ticks
        );
    }
    if let Some(f) = s.final_state {
        let _ = writeln!(o, "final state  x1 = {:.6} rad, x2 = {:.6} rad/s", f.x1_rad, f.x2_rad_s);
    }
    if let Some(p) = paper_figures(s) {
        let _ = writeln!(
            o,
            "vs paper     events {} (paper {}, {:+.1} %); saving vs 500 Hz {:.2} % (paper {:.2} %)",
            s.events,
            p.events,
            100.0 * (s.events as f64 / p.events as f64 - 1.0),
            100.0 * s.saving_vs_500hz,
            100.0 * p.saving_vs_500hz
        );
        let converged = s.settling_time_s.deg2.is_some_and(|t| t < s.settling_bound_s);
        let _ = writeln!(
            o,
            "             convergence before 2·Tc: ours {}, paper yes{}",
            if converged { "yes" } else { "NO" },
            if converged { "" } else { " — this run differs from the paper here" }
        );
        let _ = writeln!(o, "             (the paper gives neither its integrator, its step nor its fixed threshold m, so its counts are a reference, not a target)");
    }
}

/// What each service carried, the bus and the link.
fn traffic(o: &mut String, s: &Summary) {
    if let Some(sv) = &s.services {
        let _ = writeln!(o, "traffic      service     sent   received   lost  stale      bytes");
        for (name, c) in [("state", sv.state), ("command", sv.command), ("actuation", sv.actuation)] {
            let _ = writeln!(
                o,
                "             {:<9} {:>6} {:>10} {:>6} {:>6} {:>10}",
                name, c.sent, c.received, c.lost, c.stale, c.bytes
            );
        }
        if sv.commands_rejected + sv.safe_actions + sv.non_finite_states > 0 {
            let _ = writeln!(
                o,
                "             REJECTED: {} non-finite states seen, {} commands rejected by the controller, {} safe torques sent by the gate",
                sv.non_finite_states, sv.commands_rejected, sv.safe_actions
            );
        }
        if let Some(n) = sv.actuation_received_by_plant {
            let _ = writeln!(o, "             actuations taken by the plant: {n}");
        }
    }
    if let Some(b) = &s.bus {
        let _ = writeln!(
            o,
            "bus          goal-current writes {} of {} state reads ({:.1} % not sent); packets out {} ({} bytes), in {} ({} bytes)",
            b.goal_writes,
            b.state_reads,
            if b.state_reads > 0 { 100.0 * (1.0 - b.goal_writes as f64 / b.state_reads as f64) } else { 0.0 },
            b.packets_written,
            b.bytes_written,
            b.packets_read,
            b.bytes_read
        );
        let _ = writeln!(
            o,
            "             retries {}, timeouts {}, CRC errors {}, refused {}, clamped {}; round trip p50 {:.0} / p99 {:.0} / max {:.0} µs",
            b.retries, b.timeouts, b.crc_errors, b.status_errors, b.clamped, b.round_trip_p50_us, b.round_trip_p99_us, b.round_trip_max_us
        );
    }
    if let Some(l) = &s.link {
        let _ = writeln!(
            o,
            "link         the network hop (bridge, Zenoh; lease {} ms): messages and payload bytes each way",
            l.lease_ms
        );
        for (i, name) in protocol::messages::LINK_CHANNELS.iter().enumerate() {
            if l.sent_messages[i] + l.received_messages[i] > 0 {
                let _ = writeln!(
                    o,
                    "             {name:<19} out {:>7} ({:>9} B)   in {:>7} ({:>9} B)",
                    l.sent_messages[i], l.sent_bytes[i], l.received_messages[i], l.received_bytes[i]
                );
            }
        }
        let state = l.received_messages[0].max(l.sent_messages[0]);
        let actuation = l.received_messages[4].max(l.sent_messages[4]);
        if state > 0 {
            let _ = writeln!(
                o,
                "             actuations over the link {actuation} of {state} states ({:.1} % not sent){}",
                100.0 * (1.0 - actuation as f64 / state as f64),
                if l.refused > 0 { format!("; REFUSED {} malformed messages", l.refused) } else { String::new() }
            );
        }
    }
}

/// Latency, jitter and deadlines (realtime).
fn timing(o: &mut String, s: &Summary) {
    if let Some(rt) = &s.realtime {
        let p = |x: &crate::traffic::Percentiles| {
            format!(
                "p50 {} / p99 {} / max {} µs ({} samples)",
                opt(x.p50_us, 1.0, 1),
                opt(x.p99_us, 1.0, 1),
                opt(x.max_us, 1.0, 1),
                x.samples
            )
        };
        let _ = writeln!(o, "latency      state → gate actuation   {}", p(&rt.latency_state_to_actuation_us));
        let _ = writeln!(o, "             state → plant receives   {}", p(&rt.latency_state_to_plant_us));
        let _ = writeln!(o, "tick jitter  {}", p(&rt.tick_jitter_us));
        let _ = writeln!(o, "deadlines    {} missed", rt.missed_deadlines);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::summary::RunStats;
    use protocol::config::Scenario;

    #[test]
    fn report_names_the_papers_figures_for_the_papers_run() {
        let mut st = RunStats::new(&Scenario::paper());
        for k in 0..20_000u64 {
            st.record_tick(k as f64 * 0.001, if k < 3000 { 0.5 } else { 0.0 }, &[0.0, 0.0, 1.0]);
            if k % 20 == 0 {
                st.record_event(k, 1.0);
            }
        }
        let text = render(&st.summary(Some([0.0, 0.0, 1.0]), None));
        assert!(text.contains("paper 986"), "{text}");
        assert!(text.contains("events       1000"), "{text}");
        assert!(text.contains("ours yes"), "{text}");
        assert!(text.contains("< 2° at 3.000 s"), "{text}");
    }
}
