//! The in-process reference run: plant, controller and gate composed in lockstep exactly
//! as SPEC §5 describes. The multi-process stack in stepped mode must equal it bit for bit.

pub mod cli;

use monitor::records::TickRecord;
use monitor::summary::FinalState;
use monitor::{RunStats, Summary};
use plant::{Arm, ArmState};
use protocol::Scenario;
use trigger::Gate;

/// Runs `scenario` to the end, handing every tick's record to `on_tick`.
pub fn run(scenario: &Scenario, mut on_tick: impl FnMut(&TickRecord)) -> Summary {
    run_while(scenario, |r| {
        on_tick(r);
        true
    })
}

/// [`run`], stopping early after the first tick for which `on_tick` returns false.
pub fn run_while(scenario: &Scenario, on_tick: impl FnMut(&TickRecord) -> bool) -> Summary {
    run_through(scenario, |x| x, |u| u, on_tick)
}

/// The reference loop with a sensor and an actuator between the law and the arm:
/// `sense` turns the arm's state into what the law reads (a device's resolution, say),
/// `actuate` the gate's torque into what the arm gets (a saturation). [`run_while`] is
/// this loop with both the identity.
pub fn run_through(
    scenario: &Scenario,
    sense: impl FnMut(ArmState) -> ArmState,
    actuate: impl FnMut(f64) -> f64,
    on_tick: impl FnMut(&TickRecord) -> bool,
) -> Summary {
    run_delayed(scenario, 0.0, sense, actuate, on_tick)
}

/// Where a run starts: its first tick, the arm's state there, the law's state before that
/// tick's update (θ̂ for the paper's law), the torque the actuator holds (None: nothing yet, so the first sample is an
/// event), and the statistics of the ticks before it.
#[derive(Debug, Clone)]
pub struct Start {
    pub tick: u64,
    pub arm: ArmState,
    /// The slots the law resumes from ([`controller::Law::restore`]); None: its initial state.
    pub law: Option<[f64; protocol::law::LAW_SLOTS]>,
    pub held_nm: Option<f64>,
    pub stats: RunStats,
    /// Live trajectory posts to answer at their ticks (a replay's fork of a run that had
    /// them: the recorded posts, in the order the controller took them). Those before
    /// `tick` are answered before the start, so the reference is where the run had it.
    pub posts: Vec<protocol::live::ReferenceNotice>,
}

impl Start {
    /// Tick 0 of `scenario`: its initial state and the law's (θ̂(0) for the paper's).
    pub fn of(scenario: &Scenario) -> Self {
        Self {
            tick: 0,
            arm: Arm::new(scenario).state(),
            law: None,
            held_nm: None,
            stats: RunStats::new(scenario),
            posts: Vec::new(),
        }
    }
}

/// [`run_through`] with a transport delay: each event's torque acts `delay_s` into its
/// interval (the one before it until then), as on a realtime stack whose actuation
/// arrives that long after the sample. `delay_s` = 0 is the reference itself, bit for
/// bit; `delay_s` ≥ h holds each torque from the next interval on.
pub fn run_delayed(
    scenario: &Scenario,
    delay_s: f64,
    sense: impl FnMut(ArmState) -> ArmState,
    actuate: impl FnMut(f64) -> f64,
    on_tick: impl FnMut(&TickRecord) -> bool,
) -> Summary {
    run_from(scenario, Start::of(scenario), delay_s, sense, actuate, on_tick)
}

/// The reference loop from `start` to the scenario's end (a replay's fork): the arm,
/// the law and the gate of `scenario`, started where `start` says.
pub fn run_from(
    scenario: &Scenario,
    start: Start,
    delay_s: f64,
    mut sense: impl FnMut(ArmState) -> ArmState,
    mut actuate: impl FnMut(f64) -> f64,
    mut on_tick: impl FnMut(&TickRecord) -> bool,
) -> Summary {
    let h = scenario.h_s();
    let delay_s = delay_s.clamp(0.0, h);
    let mut held = start.held_nm.unwrap_or(0.0);
    let sim = scenario.simulation();
    let mut arm = Arm::with(*scenario.plant(), *scenario.disturbance(), sim.rk4_substeps, start.arm);
    let mut ctrl = controller::for_scenario(scenario);
    if let Some(slots) = &start.law {
        ctrl.restore(slots);
    }
    let mut gate = Gate::new(scenario);
    if let Some(u) = start.held_nm {
        gate.hold(u);
    }
    let mut stats = start.stats;
    let mut live = protocol::live::LiveInput::new(scenario);
    let mut posts = start.posts.iter().peekable();
    while let Some(p) = posts.next_if(|p| p.tick < start.tick) {
        live.decide(ctrl.reference_mut(), &p.post, p.tick, p.t_s);
    }
    for k in start.tick..scenario.ticks() {
        let t = scenario.time_of_tick(k);
        // 0. the posts the controller took at this tick, before its law
        while let Some(p) = posts.next_if(|p| p.tick == k) {
            stats.follow(&live.decide(ctrl.reference_mut(), &p.post, k, t));
        }
        // 1. the plant reports x(t)
        let x = sense(arm.state());
        // 2. + 5. the controller computes ψ from x(t) with its current θ̂, then updates θ̂
        let c = ctrl.step(t, x.q_rad, x.q_dot_rad_s).command(k, t);
        // 3. the gate decides
        let d = gate.decide_on(&c);
        stats.record_tick(t, c.z1_rad, &c.slots);
        stats.record_psi(c.psi_nm);
        if d.event {
            stats.record_event(k, d.u_nm);
        }
        let go_on = on_tick(&TickRecord::new((x.q_rad, x.q_dot_rad_s), &c, d.u_nm, d.event));
        // 4. the plant integrates [t, t + h] with u held (from `delay_s` on, after an event)
        if d.event && delay_s > 0.0 {
            arm.step(t, delay_s, actuate(held));
            if delay_s < h {
                arm.step(t + delay_s, h - delay_s, actuate(d.u_nm));
            }
        } else {
            arm.step(t, h, actuate(d.u_nm));
        }
        held = d.u_nm;
        if !go_on {
            break;
        }
    }
    let x = arm.state();
    stats.summary(Some(ctrl.state()), Some(FinalState { x1_rad: x.q_rad, x2_rad_s: x.q_dot_rad_s }))
}

/// The most ticks [`check_finite`] runs: a scenario's first 200 s at 1 kHz.
pub const CHECK_TICKS: u64 = 200_000;

/// Where a scenario's reference run first went non-finite.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "the scenario's reference run goes non-finite at t = {t_s} s (tick {tick}): x1 = {x1_rad:.4e} rad, x2 = {x2_rad_s:.4e} rad/s, \
     ψ = {psi_nm:.4e} N·m, the law's slots {slots:.4?}; the sampled law is unstable at this sample period with these gains and this \
     arm (shorten simulation.sample_period_s, or change the values)"
)]
pub struct NonFinite {
    pub tick: u64,
    pub t_s: f64,
    pub x1_rad: f64,
    pub x2_rad_s: f64,
    pub psi_nm: f64,
    pub slots: [f64; protocol::law::LAW_SLOTS],
}

/// Runs the first [`CHECK_TICKS`] ticks of `scenario` in-process and fails at the first
/// non-finite value: what validation's rules cannot see (the sampled loop's stability)
/// is checked by running it. `sim --check`, which the launcher runs, includes this.
pub fn check_finite(scenario: &Scenario) -> Result<(), NonFinite> {
    let mut first = None;
    let mut tick = 0u64;
    run_while(scenario, |r| {
        let values = [r.x1_rad, r.x2_rad_s, r.psi_nm, r.u_nm, r.slots[0], r.slots[1], r.slots[2]];
        if values.iter().any(|v| !v.is_finite()) {
            first = Some(NonFinite {
                tick,
                t_s: r.t_s,
                x1_rad: r.x1_rad,
                x2_rad_s: r.x2_rad_s,
                psi_nm: r.psi_nm,
                slots: r.slots,
            });
            return false;
        }
        tick += 1;
        tick < CHECK_TICKS
    });
    first.map_or(Ok(()), Err)
}

/// The samples the stack's processes would have published at one tick of the reference
/// run, for records: plant state, controller command and (on an event) the actuation.
/// Timestamps are the run time in ns (the reference has no wall clock).
pub struct TickMessages {
    pub state: protocol::messages::PlantState,
    pub command: protocol::messages::ControllerCommand,
    pub actuation: Option<protocol::messages::GateActuation>,
}

/// Turns a stream of [`TickRecord`]s back into the stack's messages. For the records of
/// loops whose `actuate` is the identity ([`run_recorded`], a replay's fork): each
/// state says it followed an interval holding the torque it reports.
#[derive(Debug, Default)]
pub struct MessageReplay {
    tick: u64,
    events: u64,
    held_nm: f64,
    /// The states after this tick followed an interval of this crate's loop.
    simulated_from: u64,
}

impl MessageReplay {
    /// For records whose loop starts at `tick` (a fork): the rows before it are another
    /// run's, so their states claim no interval.
    pub fn simulated_from(tick: u64) -> Self {
        Self { simulated_from: tick, ..Self::default() }
    }

    pub fn next(&mut self, r: &TickRecord) -> TickMessages {
        use protocol::messages::{ControllerCommand, GateActuation, PlantState};
        let k = self.tick;
        let stamp = (r.t_s * 1e9).round() as u64;
        let state = PlantState {
            seq: k,
            tick: k,
            t_s: r.t_s,
            q_rad: r.x1_rad,
            q_dot_rad_s: r.x2_rad_s,
            torque_applied_nm: self.held_nm,
            publish_ns: stamp,
            actuations_received: self.events,
            actuation_seq_applied: self.events.checked_sub(1).unwrap_or(u64::MAX),
            // The interval before this sample held the torque held now (a zero-order hold,
            // the loops of this crate with `actuate` the identity): for `arm replay --resim`.
            flags: if k > self.simulated_from { protocol::messages::FLAG_INTERVAL } else { 0 },
            interval_torque_nm: self.held_nm,
            ..Default::default()
        };
        let command = ControllerCommand {
            seq: k,
            tick: k,
            t_s: r.t_s,
            psi_nm: r.psi_nm,
            z1_rad: r.z1_rad,
            slots: r.slots,
            yd_rad: r.yd_rad,
            yd_dot_rad_s: r.yd_dot_rad_s,
            state_publish_ns: stamp,
            publish_ns: stamp,
            ..Default::default()
        };
        let actuation = (r.event == 1).then(|| GateActuation {
            seq: self.events,
            tick: k,
            t_s: r.t_s,
            u_nm: r.u_nm,
            event_index: self.events,
            state_publish_ns: stamp,
            publish_ns: stamp,
            ..Default::default()
        });
        if r.event == 1 {
            self.events += 1;
            self.held_nm = r.u_nm;
        }
        self.tick += 1;
        TickMessages { state, command, actuation }
    }
}

/// Writes one tick of an in-process run into `rec`: the messages the stack's processes
/// would have published, and the row.
pub fn write_tick(
    rec: &mut monitor::records::RunRecorder,
    replay: &mut MessageReplay,
    r: &TickRecord,
) -> Result<(), monitor::records::RecordError> {
    let m = replay.next(r);
    // Received the moment it was published (run time: the reference has no wall clock).
    let d = monitor::records::Delivery { received_ns: m.state.publish_ns, writer: 1 };
    rec.state(&m.state, d)?;
    rec.command(&m.command, d)?;
    if let Some(a) = &m.actuation {
        rec.actuation(a, d)?;
    }
    rec.trace_row(r)?;
    rec.end_of_batch()
}

/// Runs `scenario` and writes every record of the run into `dir` (summary.json,
/// trace.csv, events.csv, run.mcap), handing each tick to `on_tick` as well.
pub fn run_recorded(
    scenario: &Scenario,
    dir: &std::path::Path,
    on_tick: impl FnMut(&TickRecord),
) -> Result<Summary, monitor::records::RecordError> {
    run_recorded_through(scenario, dir, |x| x, |u| u, on_tick)
}

/// [`run_recorded`] with a sensor and an actuator between the law and the arm, as
/// [`run_through`]: the records hold the states as sensed (what the law read), so
/// `arm replay` re-runs the law and the gate on them bit for bit.
pub fn run_recorded_through(
    scenario: &Scenario,
    dir: &std::path::Path,
    sense: impl FnMut(ArmState) -> ArmState,
    actuate: impl FnMut(f64) -> f64,
    mut on_tick: impl FnMut(&TickRecord),
) -> Result<Summary, monitor::records::RecordError> {
    let mut rec = monitor::records::RunRecorder::create(dir, scenario.h_s(), scenario.controller().law)?;
    let mut replay = MessageReplay::default();
    let mut failure = None;
    let summary = run_through(scenario, sense, actuate, |r| {
        on_tick(r);
        if failure.is_none() {
            failure = write_tick(&mut rec, &mut replay, r).err();
        }
        true
    });
    if let Some(e) = failure {
        return Err(e);
    }
    let summary = Summary { manifest: monitor::manifest::Manifest::read(dir), ..summary };
    rec.finish(&summary)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::TriggerRule;
    use runtime::cli::Overrides;
    use std::path::Path;

    fn scenario(file: &str, o: Overrides) -> Scenario {
        o.load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config").join(file)).unwrap()
    }

    #[test]
    fn tc3_converges_before_2tc_and_stays() {
        let s = scenario("paper-tc3.toml", Overrides::default());
        let mut max_after = 0.0f64;
        let mut max_u = 0.0f64;
        let mut theta_min = f64::INFINITY;
        let mut events = 0u64;
        let sum = run(&s, |r| {
            if r.t_s >= 6.0 {
                max_after = max_after.max(r.z1_rad.abs());
            }
            max_u = max_u.max(r.u_nm.abs());
            theta_min = theta_min.min(r.slots[2]);
            events += r.event as u64;
            assert!(r.psi_nm.is_finite() && r.x1_rad.is_finite());
        });
        let settle = sum.settling_time_s.deg2.expect("|z1| must enter 2°");
        assert!(settle < 6.0, "settled into 2° at {settle} s, after 2·Tc");
        assert!(max_after < 2f64.to_radians(), "|z1| after 2·Tc reached {max_after} rad");
        assert_eq!(events, sum.events);
        assert!(sum.events < sum.ticks / 5, "{} events for {} ticks", sum.events, sum.ticks);
        assert!(sum.events > 10);
        assert!(theta_min >= 0.0);
        assert_eq!(sum.max_abs_u_nm, Some(max_u));
        assert_eq!(sum.ticks, 20_000);
    }

    #[test]
    fn tc6_settles_later_than_tc3() {
        let t3 = run(&scenario("paper-tc3.toml", Overrides::default()), |_| {});
        let t6 = run(&scenario("paper-tc6.toml", Overrides::default()), |_| {});
        let (s3, s6) = (t3.settling_time_s.deg2.unwrap(), t6.settling_time_s.deg2.unwrap());
        assert!(s6 > s3, "Tc = 6 settled into 2° at {s6} s, Tc = 3 at {s3} s");
        assert!(s6 < 12.0, "Tc = 6 settled into 2° at {s6} s, after its 2·Tc");
    }

    #[test]
    fn periodic_sends_every_tick_and_relative_saves() {
        let o = Overrides { duration: Some(2.0), ..Default::default() };
        let p = run(&scenario("periodic.toml", o.clone()), |_| {});
        assert_eq!(p.events, p.ticks);
        assert_eq!(p.saving_vs_periodic, 0.0);
        let r = run(&scenario("paper-tc3.toml", o), |_| {});
        assert!(r.saving_vs_periodic > 0.5);
    }

    #[test]
    fn the_run_is_deterministic_and_overrides_apply() {
        let o = Overrides { duration: Some(1.0), rule: Some(TriggerRule::Fixed), ..Default::default() };
        let a = run(&scenario("paper-tc3.toml", o.clone()), |_| {});
        let b = run(&scenario("paper-tc3.toml", o), |_| {});
        assert_eq!(a, b);
        assert_eq!(a.ticks, 1000);
        assert_eq!(a.rule, "fixed");
    }

    #[test]
    fn a_transport_delay_of_zero_is_the_reference_and_one_of_h_the_next_sample_hold() {
        let s = scenario("paper-tc3.toml", Overrides { duration: Some(2.0), ..Default::default() });
        let reference = run(&s, |_| {});
        assert_eq!(run_delayed(&s, 0.0, |x| x, |u| u, |_| true), reference, "delay 0 is the reference");
        let short = run_delayed(&s, 1e-4, |x| x, |u| u, |_| true);
        let full = run_delayed(&s, s.h_s(), |x| x, |u| u, |_| true);
        assert_ne!(short, reference, "a delay changes the trajectory");
        // A delay of h is the torque held from the next sample: the realtime arm before
        // it switched on arrival (840-860 events per 20 s).
        let mut held = 0.0;
        let mut arm = plant::Arm::new(&s);
        let mut ctrl = controller::Controller::new(&s);
        let mut gate = trigger::Gate::new(&s);
        let mut events = 0;
        for k in 0..s.ticks() {
            let t = s.time_of_tick(k);
            let x = arm.state();
            let d = gate.decide(ctrl.step(t, x.q_rad, x.q_dot_rad_s).psi_nm);
            events += u64::from(d.event);
            arm.step(t, s.h_s(), held);
            held = d.u_nm;
        }
        assert_eq!(full.events, events);
    }
}
