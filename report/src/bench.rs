//! The event-triggered control bench: every cell of laws × rules × motions × plants ×
//! seeds run by the in-process loop (the same cores as the stack's processes), scored on
//! the same footing. Pure: no files, no threads (the command, `bench_cli`, does both).

use std::path::Path;

use monitor::records::TickRecord;
use monitor::Summary;
use plant::ArmState;
use protocol::config::{RawScenario, TriggerRule};
use protocol::law::LawKind;
use protocol::messages::GateActuation;
use protocol::Scenario;
use serde::Serialize;

/// The motion a cell tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Motion {
    /// The paper's y_d = 0.72 sin t over 20 s (`config/paper-tc3.toml`).
    Sine,
    /// Three minimum-jerk moves with holds (`config/moves.toml`).
    Moves,
    /// The sine with a step of [`STEP_NM`] added to d(t) at [`STEP_AT_S`].
    Step,
}

/// The disturbance step of [`Motion::Step`], N·m, and when it comes, s (after 2·Tc, so it
/// tests the loop once it has settled).
pub const STEP_NM: f64 = 3.0;
pub const STEP_AT_S: f64 = 10.0;

impl Motion {
    pub const ALL: [Motion; 3] = [Motion::Sine, Motion::Moves, Motion::Step];
    pub fn name(self) -> &'static str {
        match self {
            Motion::Sine => "sine",
            Motion::Moves => "moves",
            Motion::Step => "step",
        }
    }
}

/// The plant a cell runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PlantKind {
    /// The simulated arm, exact state, exact torque.
    Sim,
    /// The same arm behind an emulated Dynamixel XM540-W270 (the emulator's model): the
    /// state read as the servo reports it (4096 pulses a revolution, 0.229 rev/min steps),
    /// the torque saturated at [`SERVO_TORQUE_LIMIT_NM`] (the gate decides on it, as
    /// `config/dynamixel-xm540.toml` sets `safety.torque_limit_nm`) and applied in whole
    /// steps of the goal current (2.69 mA × 10.6/4.4 N·m/A).
    Servo,
}

/// The servo's torque at its current limit of 4.4 A, N·m (`config/dynamixel-xm540.toml`).
pub const SERVO_TORQUE_LIMIT_NM: f64 = 10.6;

impl PlantKind {
    pub const ALL: [PlantKind; 2] = [PlantKind::Sim, PlantKind::Servo];
    pub fn name(self) -> &'static str {
        match self {
            PlantKind::Sim => "sim",
            PlantKind::Servo => "servo",
        }
    }

    /// What the law reads of the arm's state.
    pub fn sense(self, x: ArmState) -> ArmState {
        use dynamixel::table::{POSITION_UNIT_RAD, VELOCITY_UNIT_RAD_S};
        match self {
            PlantKind::Sim => x,
            PlantKind::Servo => ArmState {
                q_rad: (x.q_rad / POSITION_UNIT_RAD).round() * POSITION_UNIT_RAD,
                q_dot_rad_s: (x.q_dot_rad_s / VELOCITY_UNIT_RAD_S).round() * VELOCITY_UNIT_RAD_S,
            },
        }
    }

    /// The torque the arm gets for the torque the gate sent.
    pub fn actuate(self, u_nm: f64) -> f64 {
        use dynamixel::table::{CURRENT_UNIT_A, XM540_W270_TORQUE_CONSTANT_NM_A};
        match self {
            PlantKind::Sim => u_nm,
            PlantKind::Servo => {
                let step = CURRENT_UNIT_A * XM540_W270_TORQUE_CONSTANT_NM_A;
                ((u_nm / step).round() * step).clamp(-SERVO_TORQUE_LIMIT_NM, SERVO_TORQUE_LIMIT_NM)
            }
        }
    }
}

/// One cell of the matrix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cell {
    pub law: LawKind,
    pub rule: TriggerRule,
    pub motion: Motion,
    pub plant: PlantKind,
    /// 0: the motion's own initial state; n > 0: it moved by a draw of seed n.
    pub seed: u64,
}

impl Cell {
    /// `law.rule.motion.plant.sN`, the name of its files.
    pub fn id(&self) -> String {
        format!("{}.{}.{}.{}.s{}", self.law, self.rule, self.motion.name(), self.plant.name(), self.seed)
    }
}

/// The matrix's axes.
#[derive(Debug, Clone)]
pub struct Matrix {
    pub laws: Vec<LawKind>,
    pub rules: Vec<TriggerRule>,
    pub motions: Vec<Motion>,
    pub plants: Vec<PlantKind>,
    pub seeds: u64,
}

impl Matrix {
    /// Every cell, laws outermost.
    pub fn cells(&self) -> Vec<Cell> {
        let mut out = Vec::new();
        for &law in &self.laws {
            for &rule in &self.rules {
                for &motion in &self.motions {
                    for &plant in &self.plants {
                        out.extend((0..self.seeds).map(|seed| Cell { law, rule, motion, plant, seed }));
                    }
                }
            }
        }
        out
    }
}

/// The scenarios the motions start from: the sine (and the step) and the moves.
#[derive(Debug, Clone)]
pub struct Bases {
    pub sine: RawScenario,
    pub moves: RawScenario,
}

/// The largest start offset a seed draws: ±0.1 rad and ±0.2 rad/s.
const SEED_Q_RAD: f64 = 0.1;
const SEED_Q_DOT_RAD_S: f64 = 0.2;

/// splitmix64: a fixed sequence per seed, the same on every machine and every build (a
/// library generator may change its stream between versions; a bench cell must not).
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A draw in [−1, 1).
fn unit(state: &mut u64) -> f64 {
    (splitmix64(state) >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// The scenario of `cell`: its motion's base with the cell's law, rule, plant and seed.
pub fn scenario(cell: &Cell, bases: &Bases) -> Result<Scenario, protocol::ConfigError> {
    let mut raw = match cell.motion {
        Motion::Sine | Motion::Step => bases.sine.clone(),
        Motion::Moves => bases.moves.clone(),
    };
    raw.name = Some(format!("bench cell {}", cell.id()));
    raw.controller.law = cell.law;
    raw.trigger.rule = cell.rule;
    if cell.motion == Motion::Step {
        raw.disturbance.step_nm = STEP_NM;
        raw.disturbance.step_at_s = STEP_AT_S;
    }
    if cell.plant == PlantKind::Servo {
        raw.safety.torque_limit_nm = Some(SERVO_TORQUE_LIMIT_NM);
    }
    if cell.seed > 0 {
        let mut state = cell.seed;
        raw.initial.q_rad += SEED_Q_RAD * unit(&mut state);
        raw.initial.q_dot_rad_s += SEED_Q_DOT_RAD_S * unit(&mut state);
    }
    raw.validate()
}

/// A cell's figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Score {
    /// ∫|z1| dt, rad·s.
    pub iae_rad_s: f64,
    /// ∫z1² dt, rad²·s.
    pub ise_rad2_s: f64,
    /// ∫t |z1| dt, rad·s².
    pub itae_rad_s2: f64,
    /// max |z1| from 2·Tc on, °.
    pub max_z1_after_2tc_deg: Option<f64>,
    /// When |z1| entered 2° for good, s: from the start for the sine and the step, the
    /// slowest move's (after its start) for the moves; None if it never did.
    pub settling_2deg_s: Option<f64>,
    pub events: u64,
    pub ticks: u64,
    /// Inter-event time, s.
    pub inter_event_min_s: Option<f64>,
    pub inter_event_mean_s: Option<f64>,
    pub inter_event_p99_s: Option<f64>,
    /// Bytes the gate published on arm/gate/actuation (one `ArmGateActuation` an event).
    pub actuation_bytes: u64,
    /// ∫u² dt of the torque the actuator held, N²·m²·s.
    pub u2_integral_nm2_s: f64,
    /// Σ|Δu| over the events (actuator wear), N·m.
    pub wear_nm: f64,
}

/// The running sums of a [`Score`] over the ticks.
#[derive(Debug, Default)]
struct Sums {
    h_s: f64,
    iae: f64,
    ise: f64,
    itae: f64,
    u2: f64,
    wear: f64,
    held: Option<f64>,
    ticks: u64,
}

impl Sums {
    fn tick(&mut self, r: &TickRecord) {
        let (h, z) = (self.h_s, r.z1_rad.abs());
        // t = k·h from the count, not the row's t_s: a trace.csv row's time is a decimal,
        // which reads back a few ULPs from the loop's own.
        let t = self.ticks as f64 * h;
        self.ticks += 1;
        self.iae += z * h;
        self.ise += z * z * h;
        self.itae += t * z * h;
        if r.event == 1 {
            self.wear += (r.u_nm - self.held.unwrap_or(0.0)).abs();
            self.held = Some(r.u_nm);
        }
        self.u2 += r.u_nm * r.u_nm * h;
    }

    fn score(&self, s: &Summary) -> Score {
        let moves = &s.moves;
        let settling = if moves.is_empty() {
            s.settling_time_s.deg2
        } else {
            moves.iter().map(|m| m.settling_s.deg2).try_fold(0.0f64, |worst, t| t.map(|t| worst.max(t)))
        };
        Score {
            iae_rad_s: self.iae,
            ise_rad2_s: self.ise,
            itae_rad_s2: self.itae,
            max_z1_after_2tc_deg: s.z1_after_2tc_deg.max,
            settling_2deg_s: settling,
            events: s.events,
            ticks: s.ticks,
            inter_event_min_s: s.inter_event_s.min,
            inter_event_mean_s: s.inter_event_s.mean,
            inter_event_p99_s: s.inter_event_s.p99,
            actuation_bytes: s.events * std::mem::size_of::<GateActuation>() as u64,
            u2_integral_nm2_s: self.u2,
            wear_nm: self.wear,
        }
    }
}

/// Runs `cell` (whose scenario is `scenario`) in-process and scores it; with `records`,
/// writes the run's records there too (trace.csv, events.csv, run.mcap, summary.json),
/// which `arm replay` re-runs bit for bit.
pub fn run(cell: &Cell, scenario: &Scenario, records: Option<&Path>) -> Result<Score, monitor::records::RecordError> {
    let mut sums = Sums { h_s: scenario.h_s(), ..Default::default() };
    let plant = cell.plant;
    let summary = match records {
        None => sim::run_through(scenario, |x| plant.sense(x), |u| plant.actuate(u), |r| {
            sums.tick(r);
            true
        }),
        Some(dir) => {
            sim::run_recorded_through(scenario, dir, |x| plant.sense(x), |u| plant.actuate(u), |r| sums.tick(r))?
        }
    };
    Ok(sums.score(&summary))
}

/// The score of a run's records in `dir` (its trace.csv and summary.json): what
/// [`run`] gives for the same run, for a run of the stack's processes.
pub fn score_records(dir: &Path, scenario: &Scenario) -> anyhow::Result<Score> {
    let summary_path = dir.join(monitor::records::SUMMARY_JSON);
    let text = std::fs::read_to_string(&summary_path)?;
    let summary: Summary = serde_json::from_str(&text)?;
    let mut sums = Sums { h_s: scenario.h_s(), ..Default::default() };
    let trace = dir.join(monitor::records::TRACE_CSV);
    for row in csv::Reader::from_path(&trace)?.deserialize() {
        let r: TickRecord = row?;
        sums.tick(&r);
    }
    Ok(sums.score(&summary))
}

/// The first figure in which two scores differ (bit for bit), in words.
pub fn first_difference(a: &Score, b: &Score) -> Option<String> {
    let (ja, jb) = (serde_json::to_value(a).ok()?, serde_json::to_value(b).ok()?);
    let (ma, mb) = (ja.as_object()?, jb.as_object()?);
    ma.iter().find(|(k, v)| mb.get(*k) != Some(v)).map(|(k, v)| format!("{k}: {v} in-process, {} through the processes", mb[k]))
}

/// The paper's own event count for a cell it reports (its Tc = 3 runs on the sine, the
/// exact arm): 986 with the relative rule, 1 582 with a fixed threshold.
pub fn papers_events(cell: &Cell) -> Option<u64> {
    let papers_cell = cell.law == LawKind::Paper && cell.motion == Motion::Sine && cell.plant == PlantKind::Sim;
    match cell.rule {
        TriggerRule::Relative if papers_cell => Some(986),
        TriggerRule::Fixed if papers_cell => Some(1582),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bases() -> Bases {
        let load = |f: &str| RawScenario::from_file(&runtime::cli::find(Path::new(f)).unwrap()).unwrap();
        Bases { sine: load("config/paper-tc3.toml"), moves: load("config/moves.toml") }
    }

    /// The paper's cell is today's run: the same summary as `arm sim` of the paper's file.
    #[test]
    fn the_papers_cell_is_the_papers_run() {
        let b = bases();
        let cell = Cell { law: LawKind::Paper, rule: TriggerRule::Relative, motion: Motion::Sine, plant: PlantKind::Sim, seed: 0 };
        let s = scenario(&cell, &b).unwrap();
        let reference = sim::run(&b.sine.clone().validate().unwrap(), |_| {});
        let score = run(&cell, &s, None).unwrap();
        assert_eq!(score.events, reference.events);
        assert_eq!(score.max_z1_after_2tc_deg, reference.z1_after_2tc_deg.max);
        assert_eq!(score.actuation_bytes, 64 * reference.events);
    }

    /// The scores are the integrals they say: a hand-made run of three ticks.
    #[test]
    fn the_sums_integrate_the_error_and_the_torque() {
        let mut s = Sums { h_s: 0.5, ..Default::default() };
        let row = |z1_rad, u_nm, event| TickRecord { z1_rad, u_nm, event, ..Default::default() };
        s.tick(&row(0.2, 2.0, 1));
        s.tick(&row(-0.4, 2.0, 0));
        s.tick(&row(0.0, -1.0, 1));
        assert!((s.iae - 0.5 * 0.6).abs() < 1e-15);
        assert!((s.ise - 0.5 * (0.04 + 0.16)).abs() < 1e-15);
        assert!((s.itae - 0.5 * (0.5 * 0.4)).abs() < 1e-15);
        assert!((s.u2 - 0.5 * (4.0 + 4.0 + 1.0)).abs() < 1e-15);
        assert_eq!(s.wear, 2.0 + 3.0);
    }

    #[test]
    fn the_servo_reads_in_its_units_and_applies_whole_current_steps_within_its_limit() {
        let x = PlantKind::Servo.sense(ArmState { q_rad: 0.123_456, q_dot_rad_s: -0.5 });
        let pulses = x.q_rad / dynamixel::table::POSITION_UNIT_RAD;
        assert!((pulses - pulses.round()).abs() < 1e-9 && (x.q_rad - 0.123_456).abs() < 1e-3);
        let u = PlantKind::Servo.actuate(1.0);
        let step = dynamixel::table::CURRENT_UNIT_A * dynamixel::table::XM540_W270_TORQUE_CONSTANT_NM_A;
        assert!((u / step - (u / step).round()).abs() < 1e-9 && (u - 1.0).abs() <= step / 2.0);
        assert_eq!(PlantKind::Servo.actuate(50.0), SERVO_TORQUE_LIMIT_NM);
        assert_eq!(PlantKind::Sim.actuate(50.0), 50.0);
    }

    #[test]
    fn a_seed_moves_the_start_within_its_bounds_and_the_same_seed_the_same_way() {
        let b = bases();
        let cell = |seed| Cell { law: LawKind::Pid, rule: TriggerRule::Fixed, motion: Motion::Sine, plant: PlantKind::Sim, seed };
        let (s0, s1, s1b, s2) =
            (scenario(&cell(0), &b).unwrap(), scenario(&cell(1), &b).unwrap(), scenario(&cell(1), &b).unwrap(), scenario(&cell(2), &b).unwrap());
        assert_eq!(s1.initial(), s1b.initial());
        assert_ne!(s1.initial(), s2.initial());
        let dq = (s1.initial().q_rad - s0.initial().q_rad).abs();
        assert!(dq > 0.0 && dq <= SEED_Q_RAD);
        assert_eq!(s1.controller().law, LawKind::Pid);
        assert_eq!(s1.trigger().rule, TriggerRule::Fixed);
    }
}
