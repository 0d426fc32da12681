//! Trigger and tracking statistics: the `summary.json` schema here, its accumulator over a
//! run in `stats`.

mod stats;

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

/// The joint's last state: a non-finite value (a broken sensor's NaN) is null in JSON, and
/// reads back as NaN.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FinalState {
    #[serde(deserialize_with = "null_as_nan")]
    pub x1_rad: f64,
    #[serde(deserialize_with = "null_as_nan")]
    pub x2_rad_s: f64,
}

fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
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
            "commands-rejected" => format!(
                "gave up at tick {}: its law went non-finite or its states could not reach it, and the gate sent \
                 the safe torque after safety.max_rejects rejected commands in a row",
                f.tick
            ),
            "joint-stopped" => {
                "stopped with its chain: another joint on the bus faulted first (that joint's own cause names the \
                 fault, and on a servo bus the bus report too)"
                    .to_owned()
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

pub(crate) use stats::track_bands;
pub use stats::RunStats;

#[cfg(test)]
mod tests {
    use protocol::config::Scenario;

    use super::*;

    fn stats() -> RunStats {
        RunStats::new(&Scenario::paper())
    }

    #[test]
    fn a_non_finite_final_state_reads_back_as_nan() {
        let text = serde_json::to_string(&FinalState { x1_rad: f64::NAN, x2_rad_s: 0.25 }).unwrap();
        assert_eq!(text, r#"{"x1_rad":null,"x2_rad_s":0.25}"#);
        let back: FinalState = serde_json::from_str(&text).unwrap();
        assert!(back.x1_rad.is_nan() && back.x2_rad_s == 0.25, "{back:?}");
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
