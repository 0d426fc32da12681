//! What `arm top` shows of each stack, as text cells: pure, so the terminal view and
//! `--once` print the same figures, and tests read them without a terminal.

use monitor::status::LiveStatus;
use monitor::traffic::{Percentiles, Services};
use monitor::Summary;

use runtime::registry::{BadEntry, Entry, Liveness};

/// A status not rewritten for this long, while its run has not ended, is stale: the
/// monitor is stopped, hung or gone.
pub const STALE_AFTER_MS: u64 = 2_000;

/// A run registered this long without a live status is not starting any more: its
/// monitor never wrote one (the monitor writes its first within a second of its start).
pub const STARTING_FOR_MS: u64 = 15_000;

/// The most characters a cell shows; a longer one is cut with `…`.
pub const CELL_MAX: usize = 64;

/// A text from a file another process wrote, made fit for a terminal: control
/// characters (a terminal's escapes among them) shown escaped, never sent raw, and at
/// most [`CELL_MAX`] characters.
pub fn printable(s: &str) -> String {
    let mut out = String::new();
    for (n, c) in s.chars().enumerate() {
        if n == CELL_MAX - 1 && s.chars().count() > CELL_MAX {
            out.push('…');
            break;
        }
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// One stack as `arm top` knows it.
#[derive(Debug, Clone)]
pub struct Stack {
    pub entry: Entry,
    pub liveness: Liveness,
    pub status: Option<LiveStatus>,
    /// Its entry has left the registry (its launcher ended): shown for a while with the
    /// last status it left.
    pub deregistered: bool,
    /// What is wrong with its live status file, when it is there but does not read.
    pub status_problem: Option<String>,
}

/// The columns of the stack table, in order. SCENARIO is last: it may hold blanks.
pub const COLUMNS: [&str; 17] = [
    "DOMAIN", "CLOCK", "STATE", "T_S", "TICKS", "EVENTS", "EV/S", "SAVE%", "LOST", "STALE", "PLANT_US", "JIT99_US",
    "MISSED", "FAULT", "RESTARTS", "LINK", "SCENARIO",
];

/// What the terse columns hold.
pub const LEGEND: &str =
    "LOST, STALE: per service, state/command/actuation · PLANT_US: state → plant latency p50/p99 · \
JIT99_US: tick lateness p99 · SAVE%: ticks without an event · LINK: bytes sent/received over a split run's link";

/// How a run ended, in one word, from its final summary.
pub fn outcome(s: &Summary) -> &'static str {
    if s.fault.is_some() {
        "FAULT"
    } else if s.incomplete.is_some() {
        "INCOMPLETE"
    } else if s.interrupted {
        "INTERRUPTED"
    } else {
        "complete"
    }
}

impl Stack {
    /// The STATE cell: starting, running, stale, a split run's side without its
    /// monitor, launcher-gone, or the run's outcome once it ended.
    pub fn state(&self, now_unix_ms: u64) -> String {
        match &self.status {
            Some(st) if st.ended => outcome(&st.summary).to_owned(),
            _ if self.deregistered => "gone".to_owned(),
            _ if self.liveness == Liveness::LauncherGone => "launcher-gone".to_owned(),
            Some(st) if now_unix_ms.saturating_sub(st.written_unix_ms) > STALE_AFTER_MS => "stale".to_owned(),
            Some(_) => "running".to_owned(),
            None if self.status_problem.is_some() => "bad-status".to_owned(),
            None => match self.entry.side.as_deref() {
                Some(side @ ("plant" | "publish")) => format!("{side}-side"),
                _ if now_unix_ms.saturating_sub(self.entry.started_unix_ms) > STARTING_FOR_MS => "no-status".to_owned(),
                _ => "starting".to_owned(),
            },
        }
    }

    /// The row's cells, in [`COLUMNS`] order, each [`printable`].
    pub fn cells(&self, now_unix_ms: u64) -> Vec<String> {
        self.raw_cells(now_unix_ms).iter().map(|c| printable(c)).collect()
    }

    fn raw_cells(&self, now_unix_ms: u64) -> Vec<String> {
        let e = &self.entry;
        let mut v = vec![e.domain.clone(), e.clock.clone(), self.state(now_unix_ms)];
        let scenario = match (&self.status, &self.status_problem) {
            (Some(st), _) => st.summary.scenario.clone(),
            (None, Some(why)) => format!("{why} ({})", e.scenario),
            (None, None) => e.scenario.clone(),
        };
        let Some(st) = &self.status else {
            v.extend(std::iter::repeat_n("-".to_owned(), COLUMNS.len() - 4));
            v.push(scenario);
            return v;
        };
        let s = &st.summary;
        let t_s = s.duration_s;
        let rt = s.realtime.unwrap_or_default();
        let services = s.services.unwrap_or_default();
        v.extend([
            format!("{t_s:.3}"),
            s.ticks.to_string(),
            s.events.to_string(),
            format!("{:.1}", s.events_per_s),
            format!("{:.1}", 100.0 * s.saving_vs_periodic),
            per_service(&services, |c| c.lost),
            per_service(&services, |c| c.stale),
            format!("{}/{}", us(rt.latency_state_to_plant_us.p50_us), us(rt.latency_state_to_plant_us.p99_us)),
            us(rt.tick_jitter_us.p99_us),
            if s.realtime.is_some() { rt.missed_deadlines.to_string() } else { "-".into() },
            s.fault.as_ref().map_or("-".into(), |f| f.kind.clone()),
            s.restarts.len().to_string(),
            link(s),
            scenario,
        ]);
        v
    }
}

/// The row of a registry file that is not an entry: its name, `bad-entry`, and why.
pub fn bad_entry_cells(b: &BadEntry) -> Vec<String> {
    let mut v = vec![printable(&b.file), "-".to_owned(), "bad-entry".to_owned()];
    v.extend(std::iter::repeat_n("-".to_owned(), COLUMNS.len() - 4));
    v.push(printable(&b.why));
    v
}

fn per_service(s: &Services, f: fn(&monitor::traffic::ServiceCount) -> u64) -> String {
    format!("{}/{}/{}", f(&s.state), f(&s.command), f(&s.actuation))
}

/// A latency in µs, one decimal; "-" when none was measured.
pub fn us(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.1}"))
}

/// A byte count in k (1000) or M, for narrow cells.
pub fn bytes(n: u64) -> String {
    match n {
        0..1_000 => n.to_string(),
        1_000..1_000_000 => format!("{:.1}k", n as f64 / 1e3),
        _ => format!("{:.1}M", n as f64 / 1e6),
    }
}

/// A split run's link traffic: payload bytes put on the link / taken from it.
fn link(s: &Summary) -> String {
    s.link.map_or("-".into(), |l| {
        format!("{}/{}", bytes(l.sent_bytes.iter().sum()), bytes(l.received_bytes.iter().sum()))
    })
}

/// The selected stack's service table: (service, sent, received, lost, stale, bytes).
pub fn service_rows(s: &Summary) -> Vec<[String; 6]> {
    let Some(sv) = s.services else { return Vec::new() };
    [("arm/plant/state", sv.state), ("arm/controller/command", sv.command), ("arm/gate/actuation", sv.actuation)]
        .into_iter()
        .map(|(name, c)| {
            [
                name.to_owned(),
                c.sent.to_string(),
                c.received.to_string(),
                c.lost.to_string(),
                c.stale.to_string(),
                bytes(c.bytes),
            ]
        })
        .collect()
}

/// Where the joint is sent: the newest y_d, and the live posts the controller answered.
pub fn reference_line(st: &LiveStatus) -> String {
    let yd = st.history.yd_rad.back().map_or("-".into(), |p| format!("{:+.3} rad at t = {:.1} s", p[1], p[0]));
    let posts = st.summary.posts.as_ref().map_or("none".into(), |p| {
        format!("{} accepted, {} refused, {} unread", p.accepted, p.refused.values().sum::<u64>(), p.unread)
    });
    format!("reference y_d {yd}; moves {}; live posts {posts}", st.summary.moves.len())
}

/// The selected stack's other figures, one line each.
pub fn figure_lines(s: &Summary) -> Vec<String> {
    let mut v = Vec::new();
    if let Some(rt) = s.realtime {
        let p = |name: &str, p: Percentiles| {
            format!("{name:<24} p50 {:>8}  p99 {:>8}  max {:>8} µs", us(p.p50_us), us(p.p99_us), us(p.max_us))
        };
        v.push(p("state → gate (event)", rt.latency_state_to_actuation_us));
        v.push(p("state → plant (event)", rt.latency_state_to_plant_us));
        v.push(p("tick lateness (jitter)", rt.tick_jitter_us));
        v.push(format!("missed deadlines         {}", rt.missed_deadlines));
    }
    if let Some(sv) = s.services {
        v.push(format!(
            "rejected commands {}, safe actions {}, non-finite states {}, actuations at the plant {}",
            sv.commands_rejected,
            sv.safe_actions,
            sv.non_finite_states,
            sv.actuation_received_by_plant.map_or("-".into(), |n| n.to_string())
        ));
    }
    if let Some(f) = &s.fault {
        v.push(format!("FAULT {} by the {} at tick {} ({:.3} s)", f.kind, f.process, f.tick, f.t_s));
    }
    for r in &s.restarts {
        v.push(format!("restart: resumed at tick {} after {} ticks without a command", r.resumed_at_tick, r.gap_ticks));
    }
    if let Some(b) = s.bus {
        v.push(format!(
            "bus: {} reads, {} writes, {} retries, {} timeouts, round trip p99 {:.0} µs",
            b.state_reads, b.goal_writes, b.retries, b.timeouts, b.round_trip_p99_us
        ));
    }
    if let Some(c) = &s.cause {
        v.push(format!("cause: {}", c.words()));
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use monitor::traffic::{RealtimeFigures, ServiceCount};

    fn stack(status: Option<LiveStatus>) -> Stack {
        Stack {
            entry: Entry::example("d1", 1, 0, std::path::Path::new("/tmp")),
            liveness: Liveness::Running,
            status,
            deregistered: false,
            status_problem: None,
        }
    }

    fn status(ended: bool, written: u64) -> LiveStatus {
        let mut summary = monitor::RunStats::new(&protocol::Scenario::paper()).summary(None, None);
        summary.ticks = 2500;
        summary.duration_s = 2.5;
        summary.events = 125;
        summary.events_per_s = 50.0;
        summary.saving_vs_periodic = 0.95;
        summary.services = Some(Services {
            state: ServiceCount { sent: 2500, received: 2498, lost: 2, stale: 0, bytes: 2498 * 152 },
            command: ServiceCount { sent: 2500, received: 2500, lost: 0, stale: 1, bytes: 0 },
            actuation: ServiceCount { sent: 125, received: 125, lost: 0, stale: 0, bytes: 0 },
            ..Default::default()
        });
        let p = |p50, p99| Percentiles { samples: 1, p50_us: Some(p50), p99_us: Some(p99), max_us: Some(p99) };
        summary.realtime = Some(RealtimeFigures {
            latency_state_to_actuation_us: p(30.0, 60.0),
            latency_state_to_plant_us: p(41.26, 88.0),
            tick_jitter_us: p(5.0, 12.34),
            missed_deadlines: 3,
        });
        LiveStatus {
            domain: "d1".into(),
            clock: "realtime".into(),
            monitor_pid: 2,
            written_unix_ms: written,
            ended,
            summary,
            history: Default::default(),
        }
    }

    #[test]
    fn a_running_stack_shows_its_figures_in_column_order() {
        let cells = stack(Some(status(false, 10_000))).cells(10_500);
        assert_eq!(cells.len(), COLUMNS.len());
        let by: std::collections::BTreeMap<_, _> = COLUMNS.iter().zip(&cells).collect();
        assert_eq!(by[&"STATE"], "running");
        assert_eq!(by[&"TICKS"], "2500");
        assert_eq!(by[&"EVENTS"], "125");
        assert_eq!(by[&"SAVE%"], "95.0");
        assert_eq!(by[&"LOST"], "2/0/0");
        assert_eq!(by[&"STALE"], "0/1/0");
        assert_eq!(by[&"PLANT_US"], "41.3/88.0");
        assert_eq!(by[&"JIT99_US"], "12.3");
        assert_eq!(by[&"MISSED"], "3");
        assert_eq!(by[&"SCENARIO"], &cells[16]);
    }

    #[test]
    fn the_reference_line_gives_the_newest_y_d_and_the_posts() {
        let mut st = status(false, 0);
        assert_eq!(reference_line(&st), "reference y_d -; moves 0; live posts none");
        st.history.yd_rad.extend([[1.0, 0.2], [1.1, -0.4567]]);
        st.summary.posts = Some(monitor::moves::PostsSummary {
            accepted: 2,
            refused: [("too-often".to_owned(), 5)].into(),
            unread: 9,
        });
        assert_eq!(
            reference_line(&st),
            "reference y_d -0.457 rad at t = 1.1 s; moves 0; live posts 2 accepted, 5 refused, 9 unread"
        );
    }

    #[test]
    fn the_state_says_what_is_known_of_the_run() {
        assert_eq!(stack(None).state(0), "starting");
        assert_eq!(stack(Some(status(false, 10_000))).state(10_000 + STALE_AFTER_MS + 1), "stale");
        assert_eq!(stack(Some(status(true, 0))).state(1_000_000), "complete", "an ended run is never stale");
        let mut gone = stack(Some(status(false, 10_000)));
        gone.liveness = Liveness::LauncherGone;
        assert_eq!(gone.state(10_000), "launcher-gone");
        let mut faulted = status(true, 0);
        faulted.summary.fault = Some(monitor::summary::FaultSummary {
            kind: "peer-stalled".into(),
            process: "gate".into(),
            tick: 1,
            t_s: 0.001,
            detected_after_ms: 20.0,
            torque_held_nm: 0.0,
            safe_torque_nm: 0.0,
        });
        assert_eq!(stack(Some(faulted.clone())).state(0), "FAULT");
        assert_eq!(stack(Some(faulted)).cells(0)[13], "peer-stalled");
        let mut plant_side = stack(None);
        plant_side.entry.side = Some("plant".into());
        assert_eq!(plant_side.state(0), "plant-side");
        assert_eq!(plant_side.cells(0)[4], "-");
    }

    #[test]
    fn byte_counts_fit_a_narrow_cell() {
        assert_eq!((bytes(999), bytes(1_500), bytes(2_345_678)), ("999".into(), "1.5k".into(), "2.3M".into()));
    }
}
