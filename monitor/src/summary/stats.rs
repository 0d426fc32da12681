//! The statistics accumulator: one tick, one event, one ψ at a time, into a [`Summary`].

use hdrhistogram::Histogram;
use protocol::config::Scenario;

use super::*;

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
    /// The law's θ̂ slot, looked up once (the per-tick path only indexes it).
    theta_slot: Option<usize>,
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
            theta_slot: s.controller().law.theta_slot(),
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
        if let Some(i) = self.theta_slot {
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
        let theta_slot = self.theta_slot;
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

