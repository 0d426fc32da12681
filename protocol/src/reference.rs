//! The reference y_d(t): the motion the joint is to follow, with y_d' and y_d'', as the
//! law, `arm sim`, `arm replay` and the monitor's figures all read it (one copy).
//!
//! Three kinds, chosen by `[reference] kind`:
//! - `sine`: y_d = A sin(ω t), the paper's (Section 3), evaluated exactly as the law
//!   always did, so its runs stay bit for bit;
//! - `moves`: targets with hold times, each move a minimum-jerk quintic (zero velocity
//!   and acceleration at both ends) as short as `max_velocity_rad_s` and
//!   `max_acceleration_rad_s2` allow;
//! - `waypoints`: (time, position[, velocity, acceleration]) points, a quintic between
//!   each pair, as ros2_control's JointTrajectoryController does with positions,
//!   velocities and accelerations; with positions only, the velocities and accelerations
//!   at the points come from the clamped cubic spline through them (at rest at both ends).
//!
//! Every kind is C² (y_d, y_d' and y_d'' continuous): the law differentiates y_d once
//! (α1 carries y_d', eq. (30)) and the torque follows y_d'', so a jump in either would be a
//! torque spike the trigger then has to send.
//!
//! Why minimum-jerk and not a jerk-limited (seven-phase) profile: it is one closed-form
//! quintic per move, C² with zero jerk at neither end but smooth everywhere (C^∞ inside
//! a move), its peak velocity (15/8 · D/T) and peak acceleration (10/√3 · D/T²) have
//! closed forms, so the shortest T within both limits is one line; a jerk-limited profile
//! is time-optimal under a jerk bound but is only C² at its seven joins and needs a
//! case analysis per move. The law's predefined-time bound concerns the tracking error,
//! not the reference, so the reference's smoothness is what matters here.

use serde::{Deserialize, Serialize};

/// y_d, y_d' and y_d'' at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoint {
    /// y_d, rad.
    pub y_rad: f64,
    /// y_d', rad/s.
    pub y_dot_rad_s: f64,
    /// y_d'', rad/s².
    pub y_ddot_rad_s2: f64,
}

/// One move of a reference, as the figures see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveSpan {
    /// When y_d starts to move, s.
    pub start_s: f64,
    /// When y_d reaches the target (and holds it until the next move), s.
    pub reached_s: f64,
    /// The target, rad.
    pub target_rad: f64,
}

/// One move of a `moves` reference: go to `to_rad`, then hold it for `hold_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Move {
    /// The target, rad.
    pub to_rad: f64,
    /// How long the target is held once reached, s.
    #[serde(default)]
    pub hold_s: f64,
}

/// One point of a `waypoints` reference.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Time from the run's start, s.
    pub t_s: f64,
    /// Position, rad.
    pub q_rad: f64,
    /// Velocity, rad/s (give it with the acceleration at every point, or at none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_dot_rad_s: Option<f64>,
    /// Acceleration, rad/s².
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q_ddot_rad_s2: Option<f64>,
}

/// Waypoints from CSV text: a header naming `t_s` and `q_rad`, and optionally
/// `q_dot_rad_s` and `q_ddot_rad_s2` (empty cells where not given); one waypoint a row.
/// The error names the row (the header is row 1).
pub fn waypoints_from_csv(text: &str) -> Result<Vec<Waypoint>, String> {
    let mut reader = csv::ReaderBuilder::new().trim(csv::Trim::All).from_reader(text.as_bytes());
    reader
        .deserialize::<Waypoint>()
        .enumerate()
        .map(|(i, row)| row.map_err(|e| format!("row {}: {e}", i + 2)))
        .collect()
}

/// What a reference breaks: the key, the point (move or waypoint, from 1), the value and
/// the rule, in words.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`reference.{key}`{} = {value} breaks the rule: {rule}", at.map(|i| format!(" of {} {i}", if key.starts_with("moves") { "move" } else { "waypoint" })).unwrap_or_default())]
pub struct ReferenceError {
    pub key: &'static str,
    /// The move's or waypoint's number, from 1.
    pub at: Option<usize>,
    pub value: String,
    pub rule: String,
    /// Which kind of rule, for a caller that answers each kind its own way (a live post's
    /// refusal code).
    pub broken: Broken,
}

/// The kinds of rule a reference can break.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Broken {
    /// A value is NaN or infinite.
    NotFinite,
    /// A point's time is not after the one before it (or the first is not where it must be).
    TimesNotIncreasing,
    /// The last point is not at rest.
    NotAtRest,
    /// Anything else about the reference's shape (too few points, limits not positive).
    Shape,
}

fn refuse(broken: Broken, key: &'static str, at: Option<usize>, value: f64, rule: impl Into<String>) -> ReferenceError {
    ReferenceError { key, at, value: value.to_string(), rule: rule.into(), broken }
}

/// Where a reference leaves the joint's limits: y_d or y_d', its value and when.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the reference reaches {what} = {value} {unit} at t = {t_s} s, outside safety.{limit_key} = {limit} {unit}")]
pub struct LimitError {
    pub what: &'static str,
    pub value: f64,
    pub t_s: f64,
    pub unit: &'static str,
    pub limit_key: &'static str,
    pub limit: f64,
}

/// A quintic y(τ) = Σ c_i τ^i on [t0, t0 + len], τ = t − t0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    t0: f64,
    len: f64,
    c: [f64; 6],
    /// The position it ends at, as given (the polynomial's end is within a few ULPs).
    y1: f64,
}

impl Segment {
    /// The quintic from (y, v, a) at its start to (y, v, a) at its end over `len` s.
    fn quintic(t0: f64, len: f64, from: Setpoint, to: Setpoint) -> Self {
        let (y0, v0, a0) = (from.y_rad, from.y_dot_rad_s, from.y_ddot_rad_s2);
        let (y1, v1, a1) = (to.y_rad, to.y_dot_rad_s, to.y_ddot_rad_s2);
        let t = len;
        let (t2, t3) = (t * t, t * t * t);
        let c3 = (20.0 * (y1 - y0) - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t2) / (2.0 * t3);
        let c4 = (30.0 * (y0 - y1) + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t2) / (2.0 * t3 * t);
        let c5 = (12.0 * (y1 - y0) - 6.0 * (v1 + v0) * t + (a1 - a0) * t2) / (2.0 * t3 * t2);
        Self { t0, len, c: [y0, v0, a0 / 2.0, c3, c4, c5], y1 }
    }

    fn at(&self, t: f64) -> Setpoint {
        let tau = (t - self.t0).clamp(0.0, self.len);
        let c = &self.c;
        let y = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))));
        let v = c[1] + tau * (2.0 * c[2] + tau * (3.0 * c[3] + tau * (4.0 * c[4] + tau * 5.0 * c[5])));
        let a = 2.0 * c[2] + tau * (6.0 * c[3] + tau * (12.0 * c[4] + tau * 20.0 * c[5]));
        Setpoint { y_rad: y, y_dot_rad_s: v, y_ddot_rad_s2: a }
    }
}

/// A reference, ready to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub enum Trajectory {
    /// y_d = A sin(ω t).
    Sine { amplitude_rad: f64, frequency_rad_s: f64 },
    /// Quintic segments end to end from t = 0 (holds are segments too); past the last,
    /// its end is held.
    Segments(Vec<Segment>),
    /// A reference that live trajectories took over ([`Trajectory::taken_over`]): `base`
    /// before `from_s`, the live segments from it on (past the last, its end is held).
    /// `spans` holds one span per live trajectory, from its start to its last point.
    Live { base: Box<Trajectory>, from_s: f64, segments: Vec<Segment>, spans: Vec<MoveSpan> },
}

/// y_d at `t_s` on quintic segments laid end to end: the segment that holds `t_s`; past
/// the last, its end held at rest.
fn segments_at(segments: &[Segment], t_s: f64) -> Setpoint {
    let i = segments.partition_point(|s| s.t0 <= t_s).saturating_sub(1);
    match segments.get(i) {
        Some(s) if t_s <= s.t0 + s.len || i + 1 < segments.len() => s.at(t_s),
        Some(s) => Setpoint { y_rad: s.at(s.t0 + s.len).y_rad, ..Setpoint::default() },
        None => Setpoint::default(),
    }
}

/// The peak velocity and acceleration of a minimum-jerk move of D over T are
/// 15/8 · D/T and 10/√3 · D/T².
const MIN_JERK_PEAK_V: f64 = 15.0 / 8.0;
const MIN_JERK_PEAK_A: f64 = 5.773_502_691_896_258; // 10/√3

impl Trajectory {
    /// y_d, y_d', y_d'' at `t_s`.
    pub fn at(&self, t_s: f64) -> Setpoint {
        match self {
            // The law's own expressions (SPEC §2), in its order of operations.
            Self::Sine { amplitude_rad: a, frequency_rad_s: w } => Setpoint {
                y_rad: a * (w * t_s).sin(),
                y_dot_rad_s: a * w * (w * t_s).cos(),
                y_ddot_rad_s2: -a * w * w * (w * t_s).sin(),
            },
            Self::Segments(segments) => segments_at(segments, t_s),
            Self::Live { base, from_s, segments, .. } => {
                if t_s < *from_s {
                    base.at(t_s)
                } else {
                    segments_at(segments, t_s)
                }
            }
        }
    }

    /// When the last segment ends (0 for a sine: it never settles on a point).
    pub fn end_s(&self) -> f64 {
        match self {
            Self::Sine { .. } => 0.0,
            Self::Segments(s) | Self::Live { segments: s, .. } => s.last().map(|s| s.t0 + s.len).unwrap_or(0.0),
        }
    }

    /// Each move (a segment that is not a hold): when it starts, when it reaches its
    /// target, and the target. What the report's per-move figures are measured from.
    pub fn moves(&self) -> Vec<MoveSpan> {
        match self {
            Self::Sine { .. } => Vec::new(),
            Self::Segments(s) => s
                .iter()
                .filter(|s| s.c[1..].iter().any(|c| *c != 0.0))
                .map(|s| MoveSpan { start_s: s.t0, reached_s: s.t0 + s.len, target_rad: s.y1 })
                .collect(),
            Self::Live { base, from_s, spans, .. } => {
                base.moves().into_iter().filter(|m| m.start_s < *from_s).chain(spans.iter().copied()).collect()
            }
        }
    }

    /// This reference with a live trajectory taking over at `start_s`: y_d follows it
    /// from there, `points` given as time from `start_s` (the first after it, times
    /// increasing). The first segment starts from this reference's own y_d, y_d' and y_d''
    /// at `start_s`, so the join is C² (no jump of position, velocity or acceleration);
    /// points with velocities and accelerations get quintics through them, points without
    /// get the cubic spline's (the first knot keeps the current rates). What comes after
    /// `start_s` in this reference (an earlier live trajectory's rest) is dropped.
    pub fn taken_over(&self, start_s: f64, points: &[Waypoint]) -> Result<Self, ReferenceError> {
        let now = self.at(start_s);
        let rates = points.first().is_some_and(|p| p.q_dot_rad_s.is_some());
        let mut all = vec![Waypoint {
            t_s: 0.0,
            q_rad: now.y_rad,
            q_dot_rad_s: rates.then_some(now.y_dot_rad_s),
            q_ddot_rad_s2: rates.then_some(now.y_ddot_rad_s2),
        }];
        all.extend_from_slice(points);
        check_points(&all)?;
        let mut knots = knot_setpoints(&all);
        knots[0] = now;
        let (base, from_s, mut segments, mut spans) = match self {
            Self::Live { base, from_s, segments, spans } if *from_s < start_s => {
                (base.clone(), *from_s, segments.clone(), spans.clone())
            }
            Self::Live { base, .. } => (base.clone(), start_s, Vec::new(), Vec::new()),
            other => (Box::new(other.clone()), start_s, Vec::new(), Vec::new()),
        };
        segments.retain(|s| s.t0 < start_s);
        if let Some(last) = segments.last_mut() {
            last.len = last.len.min(start_s - last.t0);
        }
        spans.retain(|m| m.start_s < start_s);
        segments.extend(
            all.windows(2)
                .zip(knots.windows(2))
                .map(|(p, k)| Segment::quintic(start_s + p[0].t_s, p[1].t_s - p[0].t_s, k[0], k[1])),
        );
        let last = all[all.len() - 1];
        spans.push(MoveSpan { start_s, reached_s: start_s + last.t_s, target_rad: last.q_rad });
        Ok(Self::Live { base, from_s, segments, spans })
    }

    /// Whether y_d and y_d' stay within the joint's limits over [from_s, until_s],
    /// sampled every `h_s` and at every segment's ends: the one rule a scenario's
    /// reference and a live trajectory both meet.
    pub fn check_limits(
        &self,
        from_s: f64,
        until_s: f64,
        h_s: f64,
        q_limit_rad: f64,
        q_dot_limit_rad_s: f64,
    ) -> Result<(), LimitError> {
        let ((ty, y), (tv, v)) = self.peaks_between(from_s, until_s, h_s);
        // A NaN peak is beyond every limit.
        if y.is_nan() || y.abs() > q_limit_rad {
            return Err(LimitError { what: "y_d", value: y, t_s: ty, unit: "rad", limit_key: "q_limit_rad", limit: q_limit_rad });
        }
        if v.is_nan() || v.abs() > q_dot_limit_rad_s {
            let limit_key = "q_dot_limit_rad_s";
            return Err(LimitError { what: "y_d'", value: v, t_s: tv, unit: "rad/s", limit_key, limit: q_dot_limit_rad_s });
        }
        Ok(())
    }

    /// A minimum-jerk profile through `moves` from `start_rad` at rest.
    pub fn moves_from(start_rad: f64, moves: &[Move], max_v: f64, max_a: f64) -> Result<Self, ReferenceError> {
        if !(max_v.is_finite() && max_v > 0.0) {
            return Err(refuse(Broken::Shape, "max_velocity_rad_s", None, max_v, "a moves reference needs a velocity limit > 0"));
        }
        if !(max_a.is_finite() && max_a > 0.0) {
            return Err(refuse(Broken::Shape, "max_acceleration_rad_s2", None, max_a, "a moves reference needs an acceleration limit > 0"));
        }
        if moves.is_empty() {
            return Err(refuse(Broken::Shape, "moves", None, 0.0, "a moves reference lists at least one move"));
        }
        let (mut t, mut from, mut segments) = (0.0, start_rad, Vec::new());
        for (i, m) in moves.iter().enumerate() {
            if !m.to_rad.is_finite() {
                return Err(refuse(Broken::NotFinite, "moves.to_rad", Some(i + 1), m.to_rad, "must be a finite number"));
            }
            if !(m.hold_s.is_finite() && m.hold_s >= 0.0) {
                return Err(refuse(Broken::NotFinite, "moves.hold_s", Some(i + 1), m.hold_s, "must be a finite number ≥ 0"));
            }
            let d = (m.to_rad - from).abs();
            let len = (MIN_JERK_PEAK_V * d / max_v).max((MIN_JERK_PEAK_A * d / max_a).sqrt());
            let rest = |y| Setpoint { y_rad: y, ..Setpoint::default() };
            if len > 0.0 {
                segments.push(Segment::quintic(t, len, rest(from), rest(m.to_rad)));
                t += len;
            }
            if m.hold_s > 0.0 {
                segments.push(Segment::quintic(t, m.hold_s, rest(m.to_rad), rest(m.to_rad)));
                t += m.hold_s;
            }
            from = m.to_rad;
        }
        Ok(Self::Segments(segments))
    }

    /// Quintic segments through `points` (the first at t = 0, times increasing).
    pub fn through(points: &[Waypoint]) -> Result<Self, ReferenceError> {
        check_points(points)?;
        let knots = knot_setpoints(points);
        let segments = points
            .windows(2)
            .zip(knots.windows(2))
            .map(|(p, k)| Segment::quintic(p[0].t_s, p[1].t_s - p[0].t_s, k[0], k[1]))
            .collect();
        Ok(Self::Segments(segments))
    }

    /// The reference's largest |y_d| and |y_d'| over [0, until_s], sampled every `h_s`
    /// and at every segment's ends: (time, value) of each.
    pub fn peaks(&self, until_s: f64, h_s: f64) -> ((f64, f64), (f64, f64)) {
        self.peaks_between(0.0, until_s, h_s)
    }

    /// [`Trajectory::peaks`] over [from_s, until_s].
    fn peaks_between(&self, from_s: f64, until_s: f64, h_s: f64) -> ((f64, f64), (f64, f64)) {
        let mut instants: Vec<f64> = Vec::new();
        if let Self::Segments(s) | Self::Live { segments: s, .. } = self {
            let inside = |t: &f64| (from_s..=until_s).contains(t);
            instants.extend(s.iter().flat_map(|s| [s.t0, s.t0 + s.len]).filter(inside));
        }
        let n = ((until_s - from_s) / h_s).ceil().max(0.0) as u64;
        instants.extend((0..=n).map(|k| (from_s + k as f64 * h_s).min(until_s)));
        let (mut y, mut v) = ((0.0, 0.0_f64), (0.0, 0.0_f64));
        for t in instants {
            let p = self.at(t);
            if p.y_rad.abs() > y.1.abs() || !p.y_rad.is_finite() {
                y = (t, p.y_rad);
            }
            if p.y_dot_rad_s.abs() > v.1.abs() || !p.y_dot_rad_s.is_finite() {
                v = (t, p.y_dot_rad_s);
            }
        }
        (y, v)
    }
}

/// Every point finite, the first at t = 0, times increasing, velocity and acceleration
/// at every point or at none, the last at rest when given.
fn check_points(points: &[Waypoint]) -> Result<(), ReferenceError> {
    if points.len() < 2 {
        return Err(refuse(Broken::Shape, "waypoints", None, points.len() as f64, "a waypoints reference has at least two points"));
    }
    let given = points[0].q_dot_rad_s.is_some();
    for (i, p) in points.iter().enumerate() {
        let n = Some(i + 1);
        for (key, v) in [("waypoints.t_s", Some(p.t_s)), ("waypoints.q_rad", Some(p.q_rad)), ("waypoints.q_dot_rad_s", p.q_dot_rad_s), ("waypoints.q_ddot_rad_s2", p.q_ddot_rad_s2)] {
            if let Some(v) = v.filter(|v| !v.is_finite()) {
                return Err(refuse(Broken::NotFinite, key, n, v, "must be a finite number"));
            }
        }
        if p.q_dot_rad_s.is_some() != given || p.q_ddot_rad_s2.is_some() != given {
            return Err(refuse(Broken::Shape, "waypoints.q_dot_rad_s", n, p.q_dot_rad_s.unwrap_or(f64::NAN), "give q_dot_rad_s and q_ddot_rad_s2 at every waypoint or at none"));
        }
        if i == 0 && p.t_s != 0.0 {
            return Err(refuse(Broken::TimesNotIncreasing, "waypoints.t_s", n, p.t_s, "the first waypoint is at t = 0 (where the run starts)"));
        }
        if i > 0 && p.t_s <= points[i - 1].t_s {
            return Err(refuse(Broken::TimesNotIncreasing, "waypoints.t_s", n, p.t_s, format!("times increase: the waypoint before is at {} s", points[i - 1].t_s)));
        }
    }
    let last = points[points.len() - 1];
    for (key, v) in [("waypoints.q_dot_rad_s", last.q_dot_rad_s), ("waypoints.q_ddot_rad_s2", last.q_ddot_rad_s2)] {
        if let Some(v) = v.filter(|v| *v != 0.0) {
            return Err(refuse(Broken::NotAtRest, key, Some(points.len()), v, "the last waypoint is at rest (0): its position is held after it"));
        }
    }
    Ok(())
}

/// (y, v, a) at each point: as given, or from the clamped cubic spline through the
/// positions (zero velocity at both ends), with zero acceleration at both ends.
fn knot_setpoints(points: &[Waypoint]) -> Vec<Setpoint> {
    if let (Some(_), Some(_)) = (points[0].q_dot_rad_s, points[0].q_ddot_rad_s2) {
        return points
            .iter()
            .map(|p| Setpoint { y_rad: p.q_rad, y_dot_rad_s: p.q_dot_rad_s.unwrap_or(0.0), y_ddot_rad_s2: p.q_ddot_rad_s2.unwrap_or(0.0) })
            .collect();
    }
    let n = points.len();
    let h: Vec<f64> = points.windows(2).map(|p| p[1].t_s - p[0].t_s).collect();
    let slope: Vec<f64> = points.windows(2).zip(&h).map(|(p, h)| (p[1].q_rad - p[0].q_rad) / h).collect();
    // The moments M_i = y''(t_i) of the clamped spline: a tridiagonal system (Thomas).
    let (mut diag, mut upper, mut rhs) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut lower = vec![0.0; n];
    diag[0] = 2.0 * h[0];
    upper[0] = h[0];
    rhs[0] = 6.0 * slope[0];
    for i in 1..n - 1 {
        lower[i] = h[i - 1];
        diag[i] = 2.0 * (h[i - 1] + h[i]);
        upper[i] = h[i];
        rhs[i] = 6.0 * (slope[i] - slope[i - 1]);
    }
    lower[n - 1] = h[n - 2];
    diag[n - 1] = 2.0 * h[n - 2];
    rhs[n - 1] = -6.0 * slope[n - 2];
    for i in 1..n {
        let w = lower[i] / diag[i - 1];
        diag[i] -= w * upper[i - 1];
        rhs[i] -= w * rhs[i - 1];
    }
    let mut m = vec![0.0; n];
    m[n - 1] = rhs[n - 1] / diag[n - 1];
    for i in (0..n - 1).rev() {
        m[i] = (rhs[i] - upper[i] * m[i + 1]) / diag[i];
    }
    (0..n)
        .map(|i| {
            let v = if i == 0 || i == n - 1 { 0.0 } else { slope[i] - h[i] * (2.0 * m[i] + m[i + 1]) / 6.0 };
            let a = if i == 0 || i == n - 1 { 0.0 } else { m[i] };
            Setpoint { y_rad: points[i].q_rad, y_dot_rad_s: v, y_ddot_rad_s2: a }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The largest jump of y, y' and y'' across `t` (left and right limits 1 ns apart),
    /// against the size of y'' there: C² means all three vanish with the gap.
    fn jumps(r: &Trajectory, t: f64) -> [f64; 3] {
        let (l, rr) = (r.at(t - 1e-9), r.at(t + 1e-9));
        [(l.y_rad - rr.y_rad).abs(), (l.y_dot_rad_s - rr.y_dot_rad_s).abs(), (l.y_ddot_rad_s2 - rr.y_ddot_rad_s2).abs()]
    }

    fn three_moves() -> Trajectory {
        let moves = [Move { to_rad: 1.2, hold_s: 2.0 }, Move { to_rad: -0.4, hold_s: 1.0 }, Move { to_rad: 0.3, hold_s: 0.0 }];
        Trajectory::moves_from(0.0, &moves, 1.0, 2.0).unwrap()
    }

    #[test]
    fn the_sine_is_the_laws_own_expression_bit_for_bit() {
        let r = Trajectory::Sine { amplitude_rad: 0.72, frequency_rad_s: 1.0 };
        for k in 0..20_000 {
            let t = k as f64 * 0.001;
            let p = r.at(t);
            assert_eq!(p.y_rad.to_bits(), (0.72 * (1.0 * t).sin()).to_bits());
            assert_eq!(p.y_dot_rad_s.to_bits(), (0.72 * 1.0 * (1.0 * t).cos()).to_bits());
        }
    }

    #[test]
    fn moves_are_c2_at_every_join_reach_their_targets_and_keep_their_limits() {
        let r = three_moves();
        let Trajectory::Segments(s) = &r else { panic!("segments") };
        assert_eq!(s.len(), 5, "three moves and two holds");
        for seg in s {
            let j = jumps(&r, seg.t0);
            assert!(j[0] < 1e-8 && j[1] < 1e-7 && j[2] < 1e-6, "a jump at t = {}: {j:?}", seg.t0);
        }
        let targets: Vec<f64> = r.moves().iter().map(|m| m.target_rad).collect();
        for (got, want) in targets.iter().zip([1.2, -0.4, 0.3]) {
            assert!((got - want).abs() < 1e-12, "targets {targets:?}");
        }
        // Each move as short as the tighter limit allows: that limit is reached, the other kept.
        let (mut vmax, mut amax) = (0.0_f64, 0.0_f64);
        for k in 0..=(r.end_s() / 1e-4) as u64 {
            let p = r.at(k as f64 * 1e-4);
            vmax = vmax.max(p.y_dot_rad_s.abs());
            amax = amax.max(p.y_ddot_rad_s2.abs());
        }
        assert!(vmax <= 1.0 + 1e-9 && amax <= 2.0 + 1e-9, "limits 1 rad/s, 2 rad/s²: {vmax} {amax}");
        assert!(vmax > 0.999 || amax > 1.999, "the tighter limit is reached: {vmax} {amax}");
        // Held after the last move, at rest.
        let after = r.at(r.end_s() + 5.0);
        assert_eq!((after.y_rad, after.y_dot_rad_s, after.y_ddot_rad_s2), (r.at(r.end_s()).y_rad, 0.0, 0.0));
        assert!((after.y_rad - 0.3).abs() < 1e-12);
    }

    #[test]
    fn a_move_of_d_takes_the_min_jerk_time_of_the_tighter_limit() {
        // D = 1.2 rad: 15/8 · 1.2 / 1 = 2.25 s by velocity; √(5.7735 · 1.2 / 2) = 1.861 s by acceleration.
        let r = Trajectory::moves_from(0.0, &[Move { to_rad: 1.2, hold_s: 0.0 }], 1.0, 2.0).unwrap();
        assert!((r.end_s() - 2.25).abs() < 1e-12, "{}", r.end_s());
        let mid = r.at(1.125);
        assert!((mid.y_rad - 0.6).abs() < 1e-12 && (mid.y_dot_rad_s - 1.0).abs() < 1e-12 && mid.y_ddot_rad_s2.abs() < 1e-12, "{mid:?}");
    }

    #[test]
    fn waypoints_with_positions_only_are_c2_pass_through_every_point_and_end_at_rest() {
        let pts: Vec<Waypoint> = [(0.0, 0.0), (1.0, 0.5), (2.5, -0.3), (4.0, 0.8), (5.0, 0.8)]
            .iter()
            .map(|&(t, q)| Waypoint { t_s: t, q_rad: q, q_dot_rad_s: None, q_ddot_rad_s2: None })
            .collect();
        let r = Trajectory::through(&pts).unwrap();
        for p in &pts {
            assert!((r.at(p.t_s).y_rad - p.q_rad).abs() < 1e-12, "through {p:?}");
            let j = jumps(&r, p.t_s);
            assert!(j[0] < 1e-8 && j[1] < 1e-7 && j[2] < 1e-6, "a jump at t = {}: {j:?}", p.t_s);
        }
        for t in [0.0, 5.0] {
            let p = r.at(t);
            assert!(p.y_dot_rad_s.abs() < 1e-12 && p.y_ddot_rad_s2.abs() < 1e-12, "at rest at {t}: {p:?}");
        }
        // The interior knots keep the cubic spline's velocity: not zero (the path goes on through them).
        assert!(r.at(1.0).y_dot_rad_s.abs() > 0.05, "{:?}", r.at(1.0));
    }

    #[test]
    fn waypoints_with_velocities_and_accelerations_meet_them() {
        let w = |t, q, v, a| Waypoint { t_s: t, q_rad: q, q_dot_rad_s: Some(v), q_ddot_rad_s2: Some(a) };
        let r = Trajectory::through(&[w(0.0, 0.0, 0.0, 0.0), w(1.0, 0.4, 0.3, -0.2), w(2.0, 0.5, 0.0, 0.0)]).unwrap();
        // From both sides: the segment that ends at the point and the one that starts there.
        for t in [1.0 - 1e-12, 1.0] {
            let p = r.at(t);
            assert!((p.y_rad - 0.4).abs() < 1e-9 && (p.y_dot_rad_s - 0.3).abs() < 1e-9 && (p.y_ddot_rad_s2 + 0.2).abs() < 1e-9, "{t}: {p:?}");
        }
        let end = r.at(2.0 - 1e-12);
        assert!((end.y_rad - 0.5).abs() < 1e-9 && end.y_dot_rad_s.abs() < 1e-9 && end.y_ddot_rad_s2.abs() < 1e-9, "{end:?}");
    }

    #[test]
    fn bad_waypoints_are_refused_naming_the_point_the_value_and_the_rule() {
        let w = |t, q| Waypoint { t_s: t, q_rad: q, q_dot_rad_s: None, q_ddot_rad_s2: None };
        let cases: [(Vec<Waypoint>, &str); 5] = [
            (vec![w(0.0, 0.0), w(1.0, 0.2), w(1.0, 0.3)], "`reference.waypoints.t_s` of waypoint 3 = 1 breaks the rule: times increase"),
            (vec![w(0.5, 0.0), w(1.0, 0.2)], "`reference.waypoints.t_s` of waypoint 1 = 0.5 breaks the rule: the first waypoint is at t = 0"),
            (vec![w(0.0, 0.0), w(1.0, f64::NAN)], "`reference.waypoints.q_rad` of waypoint 2 = NaN breaks the rule: must be a finite number"),
            (vec![w(0.0, 0.0)], "at least two points"),
            (
                vec![w(0.0, 0.0), Waypoint { q_dot_rad_s: Some(0.0), q_ddot_rad_s2: Some(0.0), ..w(1.0, 0.1) }],
                "at every waypoint or at none",
            ),
        ];
        for (pts, want) in cases {
            let e = Trajectory::through(&pts).unwrap_err().to_string();
            assert!(e.contains(want), "{e:?} does not say {want:?}");
        }
        let e = Trajectory::moves_from(0.0, &[Move { to_rad: f64::INFINITY, hold_s: 0.0 }], 1.0, 1.0).unwrap_err().to_string();
        assert!(e.contains("`reference.moves.to_rad` of move 1 = inf"), "{e}");
    }
}
