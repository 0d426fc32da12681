//! Trigger and tracking statistics (the `summary.json` schema).

use hdrhistogram::Histogram;
use protocol::config::Scenario;
use serde::{Deserialize, Serialize};

/// The settling bands of |z1|, rad: 2°, 1°, 0.01 rad.
pub const BANDS_RAD: [f64; 3] = [2.0 * std::f64::consts::PI / 180.0, std::f64::consts::PI / 180.0, 0.01];

/// Min / mean / p50 / p99 / max of a set of durations, s (null when the set is empty).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Spread {
    pub min: Option<f64>,
    pub mean: Option<f64>,
    pub p50: Option<f64>,
    pub p99: Option<f64>,
    pub max: Option<f64>,
}

/// One bin of the inter-event histogram: `count` intervals in (previous upper_s, upper_s].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bin {
    pub upper_s: f64,
    pub count: u64,
}

/// Settling time of |z1| into each band, s: the first sample time after which |z1| stays
/// inside to the end of the run; null if it never does.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Settling {
    pub deg2: Option<f64>,
    pub deg1: Option<f64>,
    pub rad0_01: Option<f64>,
}

/// z1 over [2·Tc, end], degrees: max |z1|, RMS, and the signed mean (a steady bias).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AfterBound {
    pub max: Option<f64>,
    pub rms: Option<f64>,
    pub mean: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ThetaRange {
    pub min: Option<f64>,
    pub max: Option<f64>,
    /// θ̂ after the run's last update.
    #[serde(rename = "final")]
    pub last: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FinalState {
    pub x1_rad: f64,
    pub x2_rad_s: f64,
}

/// The run's summary, written by `sim --json` and `monitor --summary` alike.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: String,
    /// The law that computed ψ (`controller.law`; absent in records older than the
    /// choice, which were all the paper's).
    #[serde(default)]
    pub law: protocol::law::LawKind,
    pub rule: String,
    pub tc_s: f64,
    pub sample_period_s: f64,
    /// Ticks recorded (controller samples).
    pub ticks: u64,
    /// Events (actuations) recorded.
    pub events: u64,
    pub duration_s: f64,
    pub events_per_s: f64,
    pub inter_event_s: Spread,
    pub inter_event_histogram: Vec<Bin>,
    /// 1 − events / ticks: against sending every sample of this loop.
    pub saving_vs_periodic: f64,
    /// 1 − events / (500 Hz · duration): the paper's comparison.
    pub saving_vs_500hz: f64,
    /// 1 − events / (1 kHz · duration).
    pub saving_vs_1khz: f64,
    pub settling_bound_s: f64,
    pub settling_time_s: Settling,
    pub z1_after_2tc_deg: AfterBound,
    pub max_abs_u_nm: Option<f64>,
    pub theta_hat: ThetaRange,
    pub final_state: Option<FinalState>,
    /// Each move of a `moves` or `waypoints` reference: its settling and its events
    /// (absent for the sine).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub moves: Vec<crate::moves::MoveSummary>,
    /// Live trajectory posts the controller answered (absent when none came).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub posts: Option<crate::moves::PostsSummary>,
    /// Per-service traffic (monitor only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub services: Option<crate::traffic::Services>,
    /// Latency, jitter and deadlines (monitor, realtime clock only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realtime: Option<crate::traffic::RealtimeFigures>,
    /// True when the run was stopped (Ctrl-C) before its last tick.
    #[serde(default)]
    pub interrupted: bool,
    /// Why the run is incomplete when a process left it without its end-of-run marker
    /// (null for a complete or an interrupted run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub incomplete: Option<String>,
    /// Why the records directory does not hold the whole run (a full or read-only disk):
    /// the file that failed and the error; the figures here still cover the whole run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub records_lost: Option<String>,
    /// The run's cause: the first fault, which process and how, in the words the report's
    /// first line and the launcher's last line use (monitor only; absent for a complete
    /// or a user-interrupted run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cause: Option<Cause>,
    /// What ran, built how, on which scenario (where the records directory had a
    /// manifest: runs of `arm run` and `sim --out`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub manifest: Option<crate::manifest::Manifest>,
    /// The fault the plant stopped the run on (monitor only; null when none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault: Option<FaultSummary>,
    /// Controller restarts the run went on through (monitor, `launch.sh --restart
    /// controller`); absent when none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub restarts: Vec<RestartSummary>,
    /// Silences of the plant longer than `safety.stall_s` (monitor, realtime clock), as
    /// the plant's own stamps show them: the run goes on when the plant does; absent
    /// when none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub plant_stalls: Vec<PlantStall>,
    /// Silences longer than `safety.stall_s` that were the monitor's own: no state
    /// reached it, while the plant's stamps show it published on time (realtime clock).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub monitor_late: Vec<MonitorLate>,
    /// The actuator's saturation, when the scenario sets `safety.torque_limit_nm`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub saturation: Option<Saturation>,
    /// The device bus of a plant that has one (the Dynamixel backend), as it last reported.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bus: Option<protocol::messages::PlantBus>,
    /// What crossed the network link, when the plant is beyond a bridge (`bridge`), as
    /// the bridge on this host last reported: per channel of
    /// `protocol::messages::LINK_CHANNELS`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link: Option<protocol::messages::BridgeTraffic>,
}

/// Why a run stopped before its end: the first fault. What the other processes did
/// because of it are its consequences, not causes of their own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cause {
    /// The process at fault: `plant`, `controller`, `gate`, `monitor`, `bridge`.
    pub process: String,
    /// What happened to it, after its name: `died (killed by signal 9 (KILL))`,
    /// `stalled: no progress for 22.4 ms (its process was stopped)`, `left the run without
    /// its end-of-run marker`, …
    pub how: String,
    /// Who saw it: `launcher` (it reaped the process), `plant` (its fault record),
    /// `monitor` (its own watch).
    pub seen_by: String,
    /// What followed from it (a process that left because of it), in words.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub then: Vec<String>,
}

impl Cause {
    /// The cause in one phrase: "the controller died (killed by signal 9 (KILL))".
    pub fn words(&self) -> String {
        format!("the {} {}", self.process, self.how)
    }

    /// The cause a plant's fault record names.
    pub fn of_fault(f: &FaultSummary) -> Self {
        let how = match f.kind.as_str() {
            "peer-died" => "died without its end-of-run marker".to_owned(),
            "peer-left" => "left the run without its end-of-run marker".to_owned(),
            "peer-stalled" => format!("stalled: no progress for {:.1} ms", f.detected_after_ms),
            "state-out-of-limits" => format!("joint left its limits at tick {}", f.tick),
            "driver-failed" => "driver failed".to_owned(),
            "joint-stopped" => {
                "stopped with its chain: another joint on the bus faulted (the bus report names it)".to_owned()
            }
            other => format!("fault {other}"),
        };
        // The plant's own fault (its joint, its driver) is the plant's.
        let process =
            if f.process == "controller or gate" { "loop (controller or gate)".into() } else { f.process.clone() };
        Self { process, how, seen_by: "plant".into(), then: Vec::new() }
    }
}

/// How often the control signal lay beyond the actuator's torque limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Saturation {
    /// `safety.torque_limit_nm`, N·m.
    pub limit_nm: f64,
    /// Ticks whose ψ lay beyond ±limit: the gate decided on, and the actuator held, the
    /// limit instead.
    pub saturated_ticks: u64,
}

/// A stretch in which the plant published no state for longer than `safety.stall_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantStall {
    /// The last state before the silence.
    pub after_tick: u64,
    /// How long the plant published nothing, ms, from its own `publish_ns` stamps (to the
    /// end of the run, as the monitor saw it, if it never came back).
    pub lasted_ms: f64,
    /// Whether the plant's process was seen stopped (SIGSTOP, a debugger) while it lasted.
    pub stopped: bool,
    /// Whether states came again.
    pub resumed: bool,
    /// How late the first state after the silence was against its tick's deadline, ms
    /// (the plant's `lateness_ns`); absent if none came.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub late_ms: Option<f64>,
}

/// A stretch in which no state reached the monitor for longer than `safety.stall_s`,
/// though the plant published on time: the monitor itself was late (preempted, paused).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MonitorLate {
    /// The last state the monitor had received before it.
    pub after_tick: u64,
    /// How long the monitor received nothing, ms.
    pub lasted_ms: f64,
    /// The plant's own gap across it, from its `publish_ns` stamps, ms (beyond the
    /// nominal pace of any ticks the monitor lost in between).
    pub plant_gap_ms: f64,
}

/// One controller loss that a restarted controller resumed from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RestartSummary {
    /// The tick of the lost controller's last command.
    pub last_command_tick: u64,
    /// The tick of the restarted controller's first command that the monitor received.
    pub resumed_at_tick: u64,
    /// The restarted controller's commands before that one, which the monitor never
    /// received (its first command's `seq`): 0 unless the monitor's reader missed them.
    #[serde(default)]
    pub commands_missed_at_resume: u64,
    /// Ticks without a command between them, as the monitor received them.
    pub gap_ticks: u64,
    /// The same, s.
    pub gap_s: f64,
    /// The plant's notice of the loss (tick, torques), when it reached the monitor.
    pub plant_notice: Option<FaultSummary>,
}

/// A fault as the plant published it on arm/plant/fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultSummary {
    /// `peer-died`, `peer-left`, `peer-stalled`, `state-out-of-limits`, `driver-failed`, `joint-stopped` (a chain's joint stopped for another joint's fault).
    pub kind: String,
    /// The process at fault (`plant` for its own joint or driver).
    pub process: String,
    pub tick: u64,
    pub t_s: f64,
    /// How long it had lasted when the plant detected it, ms.
    pub detected_after_ms: f64,
    pub torque_held_nm: f64,
    pub safe_torque_nm: f64,
}

impl FaultSummary {
    pub fn of(f: &protocol::messages::PlantFault) -> Self {
        let kind = protocol::messages::FaultKind::from_code(f.kind)
            .and_then(|k| serde_json::to_value(k).ok())
            .and_then(|v| v.as_str().map(str::to_owned))
            .unwrap_or_else(|| format!("unknown ({})", f.kind));
        Self {
            kind,
            process: protocol::messages::fault_process_name(f.process).to_owned(),
            tick: f.tick,
            t_s: f.t_s,
            detected_after_ms: f.detected_after_ns as f64 / 1e6,
            torque_held_nm: f.torque_held_nm,
            safe_torque_nm: f.safe_torque_nm,
        }
    }
}

/// The streaming settling detector of [`BANDS_RAD`]: for each band, the time of the first
/// sample of the current run of samples inside it (None while outside), updated by one
/// sample of |z1|. The run's figures and each move's ([`crate::moves`]) use it.
pub(crate) fn track_bands(inside_since_s: &mut [Option<f64>; 3], t_s: f64, z1_rad: f64) {
    for (since, limit) in inside_since_s.iter_mut().zip(BANDS_RAD) {
        if z1_rad.abs() <= limit {
            since.get_or_insert(t_s);
        } else {
            *since = None;
        }
    }
}

/// The statistics accumulator.
#[derive(Debug, Clone)]
pub struct RunStats {
    scenario: String,
    law: protocol::law::LawKind,
    rule: String,
    tc_s: f64,
    h_s: f64,
    bound_s: f64,
    ticks: u64,
    bands: [Option<f64>; 3],
    after_n: u64,
    after_sum: f64,
    after_sumsq: f64,
    after_max: f64,
    theta_min: f64,
    theta_max: f64,
    events: u64,
    last_event_tick: Option<u64>,
    /// Inter-event intervals in ticks (exact below 2048 ticks at 3 significant figures).
    intervals: Histogram<u64>,
    interval_min: u64,
    interval_max: u64,
    interval_sum: u64,
    max_abs_u: f64,
    torque_limit_nm: Option<f64>,
    saturated: u64,
    moves: crate::moves::Moves,
    /// The reference as live trajectories changed it, for the moves' spans.
    reference: protocol::reference::Trajectory,
    posts: protocol::live::PostCounts,
}

impl RunStats {
    pub fn new(s: &Scenario) -> Self {
        Self {
            scenario: s.name().to_owned(),
            law: s.controller().law,
            rule: s.trigger().rule.to_string(),
            tc_s: s.controller().tc_s,
            h_s: s.h_s(),
            bound_s: s.settling_bound_s(),
            ticks: 0,
            bands: [None; 3],
            after_n: 0,
            after_sum: 0.0,
            after_sumsq: 0.0,
            after_max: 0.0,
            theta_min: f64::INFINITY,
            theta_max: f64::NEG_INFINITY,
            events: 0,
            last_event_tick: None,
            // 3 significant figures, auto-resizing: cannot fail.
            intervals: Histogram::new(3).unwrap_or_else(|_| unreachable!("sigfig 3 is valid")),
            interval_min: u64::MAX,
            interval_max: 0,
            interval_sum: 0,
            max_abs_u: 0.0,
            torque_limit_nm: s.safety().torque_limit_nm,
            saturated: 0,
            moves: crate::moves::Moves::new(s.trajectory().moves()),
            reference: s.trajectory().clone(),
            posts: protocol::live::PostCounts::default(),
        }
    }

    /// The controller's answer to a live post: counted, and an accepted trajectory's
    /// move added to the moves (the reference follows it as the controller's did).
    pub fn follow(&mut self, n: &protocol::live::ReferenceNotice) {
        self.posts.count(n);
        if n.verdict != 0 {
            return;
        }
        if let Ok(next) = self.reference.taken_over(n.start_s, &n.post.waypoints()) {
            self.reference = next;
            self.moves.update(self.reference.moves());
        }
    }

    /// One tick's control signal ψ, N·m: counted when it lies beyond the torque limit.
    pub fn record_psi(&mut self, psi_nm: f64) {
        if self.torque_limit_nm.is_some_and(|limit| psi_nm.abs() > limit) {
            self.saturated += 1;
        }
    }

    /// One controller sample: time, z1 (rad) and the law's slots (θ̂ used at that tick,
    /// for a law that has one).
    pub fn record_tick(&mut self, t_s: f64, z1_rad: f64, slots: &[f64; protocol::law::LAW_SLOTS]) {
        self.ticks += 1;
        self.moves.record_tick(t_s, z1_rad);
        track_bands(&mut self.bands, t_s, z1_rad);
        if t_s >= self.bound_s {
            let deg = z1_rad.to_degrees();
            self.after_n += 1;
            self.after_sum += deg;
            self.after_sumsq += deg * deg;
            self.after_max = self.after_max.max(deg.abs());
        }
        if let Some(i) = self.law.theta_slot() {
            self.theta_min = self.theta_min.min(slots[i]);
            self.theta_max = self.theta_max.max(slots[i]);
        }
    }

    /// One event of the gate at `tick` sending `u_nm`.
    pub fn record_event(&mut self, tick: u64, u_nm: f64) {
        self.events += 1;
        if let Some(prev) = self.last_event_tick {
            let d = tick.saturating_sub(prev).max(1);
            // Auto-resizing histogram: recording cannot fail for d ≥ 1.
            let _ = self.intervals.record(d);
            self.interval_min = self.interval_min.min(d);
            self.interval_max = self.interval_max.max(d);
            self.interval_sum += d;
        }
        self.last_event_tick = Some(tick);
        self.max_abs_u = self.max_abs_u.max(u_nm.abs());
        self.moves.record_event(tick as f64 * self.h_s);
    }

    pub fn ticks(&self) -> u64 {
        self.ticks
    }
    pub fn events(&self) -> u64 {
        self.events
    }

    /// The summary so far. `law_final`: the law's state after the last update (the end
    /// marker's slots); `final_state`: x at the end of the run (both None if not known yet).
    pub fn summary(&self, law_final: Option<[f64; protocol::law::LAW_SLOTS]>, final_state: Option<FinalState>) -> Summary {
        let theta_slot = self.law.theta_slot();
        let theta_final = law_final.zip(theta_slot).map(|(s, i)| s[i]);
        let h = self.h_s;
        let duration = self.ticks as f64 * h;
        let n_int = self.intervals.len();
        let inter = if n_int == 0 {
            Spread::default()
        } else {
            Spread {
                min: Some(self.interval_min as f64 * h),
                mean: Some(self.interval_sum as f64 / n_int as f64 * h),
                p50: Some(self.intervals.value_at_quantile(0.5) as f64 * h),
                p99: Some(self.intervals.value_at_quantile(0.99) as f64 * h),
                max: Some(self.interval_max as f64 * h),
            }
        };
        let histogram = if n_int == 0 {
            Vec::new()
        } else {
            self.intervals
                .iter_log(1, 2.0)
                .map(|v| Bin { upper_s: v.value_iterated_to() as f64 * h, count: v.count_since_last_iteration() })
                .collect()
        };
        let saving = |reference: f64| if reference > 0.0 { 1.0 - self.events as f64 / reference } else { 0.0 };
        let after = if self.after_n == 0 {
            AfterBound::default()
        } else {
            let n = self.after_n as f64;
            AfterBound {
                max: Some(self.after_max),
                rms: Some((self.after_sumsq / n).sqrt()),
                mean: Some(self.after_sum / n),
            }
        };
        let seen = self.ticks > 0 && theta_slot.is_some();
        Summary {
            scenario: self.scenario.clone(),
            law: self.law,
            rule: self.rule.clone(),
            tc_s: self.tc_s,
            sample_period_s: h,
            ticks: self.ticks,
            events: self.events,
            duration_s: duration,
            events_per_s: if duration > 0.0 { self.events as f64 / duration } else { 0.0 },
            inter_event_s: inter,
            inter_event_histogram: histogram,
            saving_vs_periodic: saving(self.ticks as f64),
            saving_vs_500hz: saving(500.0 * duration),
            saving_vs_1khz: saving(1000.0 * duration),
            settling_bound_s: self.bound_s,
            settling_time_s: Settling { deg2: self.bands[0], deg1: self.bands[1], rad0_01: self.bands[2] },
            z1_after_2tc_deg: after,
            max_abs_u_nm: (self.events > 0).then_some(self.max_abs_u),
            theta_hat: ThetaRange {
                min: seen.then_some(self.theta_min),
                max: seen.then_some(self.theta_max),
                last: theta_final,
            },
            final_state,
            services: None,
            realtime: None,
            interrupted: false,
            incomplete: None,
            records_lost: None,
            cause: None,
            manifest: None,
            fault: None,
            restarts: Vec::new(),
            plant_stalls: Vec::new(),
            monitor_late: Vec::new(),
            saturation: self.torque_limit_nm.map(|limit_nm| Saturation { limit_nm, saturated_ticks: self.saturated }),
            bus: None,
            link: None,
            moves: self.moves.summary(),
            posts: crate::moves::PostsSummary::of(&self.posts),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats() -> RunStats {
        RunStats::new(&Scenario::paper())
    }

    #[test]
    fn settling_is_the_first_time_after_the_last_excursion() {
        let mut s = stats();
        let h = 0.001;
        // |z1| = 0.1 rad until t = 1 s, 0.02 rad (inside 2°, outside 1°) until 2 s, one
        // excursion to 0.05 at 2.5 s, then 0.001 rad to the end at 10 s.
        for k in 0..10_000u64 {
            let t = k as f64 * h;
            let z = if k < 1000 {
                0.1
            } else if k < 2000 {
                -0.02
            } else if k == 2500 {
                0.05
            } else {
                0.001
            };
            s.record_tick(t, z, &[0.0, 0.0, 1.0]);
        }
        let sum = s.summary(None, None);
        assert_eq!(sum.settling_time_s.deg2, Some(2501.0 * h));
        assert_eq!(sum.settling_time_s.deg1, Some(2501.0 * h));
        assert_eq!(sum.settling_time_s.rad0_01, Some(2501.0 * h));
        // After 2·Tc = 6 s: |z1| = 0.001 rad throughout.
        let deg = 0.001f64.to_degrees();
        assert!((sum.z1_after_2tc_deg.max.unwrap() - deg).abs() < 1e-15);
        assert!((sum.z1_after_2tc_deg.rms.unwrap() - deg).abs() < 1e-12);
        assert!((sum.z1_after_2tc_deg.mean.unwrap() - deg).abs() < 1e-12);
    }

    #[test]
    fn never_settling_is_null_and_always_inside_is_zero() {
        let mut s = stats();
        s.record_tick(0.0, 0.0, &[0.0, 0.0, 1.0]);
        s.record_tick(0.001, 0.0, &[0.0, 0.0, 1.0]);
        assert_eq!(s.summary(None, None).settling_time_s.deg1, Some(0.0));
        s.record_tick(0.002, 1.0, &[0.0, 0.0, 1.0]);
        let sum = s.summary(None, None);
        assert_eq!(sum.settling_time_s.deg2, None);
        assert_eq!(sum.settling_time_s.rad0_01, None);
    }

    #[test]
    fn inter_event_figures_and_savings() {
        let mut s = stats();
        for k in 0..1000 {
            s.record_tick(k as f64 * 0.001, 0.0, &[0.0, 0.0, 0.5 + k as f64 * 1e-3]);
        }
        // Events at ticks 0, 1, 3, 7, 107: intervals 1, 2, 4, 100 ticks.
        for (tick, u) in [(0, 1.0), (1, -3.0), (3, 2.0), (7, 0.0), (107, 1.5)] {
            s.record_event(tick, u);
        }
        let sum = s.summary(Some([0.0, 0.0, 0.25]), Some(FinalState { x1_rad: 0.1, x2_rad_s: 0.2 }));
        assert_eq!(sum.events, 5);
        assert_eq!(sum.ticks, 1000);
        let i = sum.inter_event_s;
        assert_eq!(i.min, Some(0.001));
        assert_eq!(i.max, Some(0.1));
        assert!((i.mean.unwrap() - 0.107 / 4.0).abs() < 1e-15);
        assert_eq!(i.p50, Some(0.002));
        assert_eq!(i.p99, Some(0.1));
        assert_eq!(sum.inter_event_histogram.iter().map(|b| b.count).sum::<u64>(), 4);
        assert_eq!(sum.saving_vs_periodic, 1.0 - 5.0 / 1000.0);
        assert_eq!(sum.saving_vs_500hz, 1.0 - 5.0 / 500.0);
        assert_eq!(sum.saving_vs_1khz, 1.0 - 5.0 / 1000.0);
        assert_eq!(sum.max_abs_u_nm, Some(3.0));
        assert_eq!(sum.theta_hat.min, Some(0.5));
        assert!((sum.theta_hat.max.unwrap() - 1.499).abs() < 1e-12);
        assert_eq!(sum.theta_hat.last, Some(0.25));
        // The JSON schema: the keys the tests and scripts read.
        let json = serde_json::to_value(&sum).unwrap();
        for key in [
            "ticks",
            "events",
            "inter_event_s",
            "saving_vs_periodic",
            "settling_time_s",
            "z1_after_2tc_deg",
            "max_abs_u_nm",
            "theta_hat",
            "final_state",
        ] {
            assert!(json.get(key).is_some(), "missing {key}");
        }
        assert!(json["theta_hat"].get("final").is_some());
        assert!(json["settling_time_s"].get("rad0_01").is_some());
        let back: Summary = serde_json::from_value(json).unwrap();
        assert_eq!(back, sum);
    }
}
