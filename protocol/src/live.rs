//! Live trajectories: what any process may post on [`TRAJECTORY_POST`] while a run goes
//! (a bounded list of points and the instant it takes effect), the rules a post must
//! meet, and the controller's answer on [`REFERENCE_NOTICE`]. One copy of the rules
//! ([`LiveInput::decide`]), run by the controller process and by `arm replay` over the
//! recorded answers.
//!
//! A post's points are times from its start (as ros2_control's `time_from_start`); the
//! reference's own y_d, y_d' and y_d'' at the start are its implicit first point, so the
//! new trajectory joins the old one with position, velocity and acceleration continuous
//! ([`Trajectory::taken_over`]).
//!
//! [`TRAJECTORY_POST`]: crate::services::TRAJECTORY_POST
//! [`REFERENCE_NOTICE`]: crate::services::REFERENCE_NOTICE

use iceoryx2::prelude::ZeroCopySend;

use crate::messages::{sample, Sample};
use crate::reference::{Broken, Trajectory, Waypoint};
use crate::Scenario;

/// Points one post holds at most.
pub const POST_POINTS: usize = 16;
/// `flags` bit (posts): take effect at the tick the controller takes the post
/// (`start_s` is not read).
pub const POST_ON_RECEIPT: u32 = 1 << 8;
/// `flags` bit (posts): every point gives its velocity and acceleration; without it,
/// only positions are read and the rates come from the spline through them.
pub const POST_WITH_RATES: u32 = 1 << 9;
/// The shortest interval between one writer's posts, on average since its previous post
/// the controller took (the ones lost in between counted): a writer posting faster is a
/// flood, and every post of it is refused until it slows down. 50 posts a second.
pub const POST_MIN_INTERVAL_NS: u64 = 20_000_000;
/// How many writers the controller remembers (the oldest is forgotten first).
const WRITERS_KEPT: usize = 16;

/// One point of a post: its time from the post's start and where y_d is to be then.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Default,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    serde::Serialize,
    schemars::JsonSchema,
)]
#[repr(C)]
#[type_name("ArmPostPoint")]
pub struct PostPoint {
    /// Time from the post's start, s (> 0, increasing).
    pub t_s: f64,
    /// Position, rad.
    pub q_rad: f64,
    /// Velocity, rad/s (read with [`POST_WITH_RATES`]).
    pub q_dot_rad_s: f64,
    /// Acceleration, rad/s² (read with [`POST_WITH_RATES`]).
    pub q_ddot_rad_s2: f64,
}

/// A new trajectory for y_d, posted by any process on
/// [`crate::services::TRAJECTORY_POST`].
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Default,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    serde::Serialize,
    schemars::JsonSchema,
)]
#[repr(C)]
#[type_name("ArmTrajectoryPost")]
pub struct TrajectoryPost {
    /// The writer's sequence number over its posts (0, 1, 2, …).
    pub seq: u64,
    /// Who posts: a number unique to the writer (`arm goto` uses its pid and start
    /// time). One writer's trajectory in progress is not replaced by another's.
    pub writer: u64,
    /// When the trajectory takes effect, run time s (not read with [`POST_ON_RECEIPT`]).
    pub start_s: f64,
    /// The points; the first `n_points` are read.
    pub points: [PostPoint; POST_POINTS],
    /// CLOCK_MONOTONIC time of publication, ns (the flood rule reads it).
    pub publish_ns: u64,
    /// How many of `points` are the trajectory (1 to [`POST_POINTS`]).
    pub n_points: u32,
    /// [`POST_ON_RECEIPT`], [`POST_WITH_RATES`].
    pub flags: u32,
}

impl TrajectoryPost {
    /// A post of `points` (time from start, position), taking effect on receipt.
    pub fn through(writer: u64, points: &[Waypoint]) -> Self {
        let mut post = Self { writer, flags: POST_ON_RECEIPT, n_points: points.len() as u32, ..Self::default() };
        if points.first().is_some_and(|p| p.q_dot_rad_s.is_some()) {
            post.flags |= POST_WITH_RATES;
        }
        for (slot, p) in post.points.iter_mut().zip(points) {
            *slot = PostPoint {
                t_s: p.t_s,
                q_rad: p.q_rad,
                q_dot_rad_s: p.q_dot_rad_s.unwrap_or(0.0),
                q_ddot_rad_s2: p.q_ddot_rad_s2.unwrap_or(0.0),
            };
        }
        post
    }

    /// The points as waypoints (time from the start), the rates where given.
    pub fn waypoints(&self) -> Vec<Waypoint> {
        let rates = self.flags & POST_WITH_RATES != 0;
        let n = (self.n_points as usize).min(POST_POINTS);
        self.points[..n]
            .iter()
            .map(|p| Waypoint {
                t_s: p.t_s,
                q_rad: p.q_rad,
                q_dot_rad_s: rates.then_some(p.q_dot_rad_s),
                q_ddot_rad_s2: rates.then_some(p.q_ddot_rad_s2),
            })
            .collect()
    }
}

/// The controller's answer to one post it took, on [`crate::services::REFERENCE_NOTICE`].
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Default,
    ZeroCopySend,
    bytemuck::Pod,
    bytemuck::Zeroable,
    serde::Serialize,
    schemars::JsonSchema,
)]
#[repr(C)]
#[type_name("ArmReferenceNotice")]
pub struct ReferenceNotice {
    /// The controller's sequence number over its notices.
    pub seq: u64,
    /// The tick at which the controller took the post (before that tick's law step).
    pub tick: u64,
    /// Its run time, s.
    pub t_s: f64,
    /// When the trajectory takes effect, s (the tick's time for [`POST_ON_RECEIPT`]).
    pub start_s: f64,
    /// When it reaches its last point, s (0 when refused).
    pub end_s: f64,
    /// Posts of this writer that never reached the controller since its previous one
    /// (a reader queue that overflowed: a flood).
    pub unread: u64,
    /// CLOCK_MONOTONIC time of publication, ns.
    pub publish_ns: u64,
    /// 0 accepted, else the [`Refusal`] code.
    pub verdict: u32,
    pub flags: u32,
    /// The post, as it came.
    pub post: TrajectoryPost,
}

sample!(
    TrajectoryPost,
    crate::services::TRAJECTORY_POST,
    crate::services::TRAJECTORY_POST_NOTIFY,
    crate::services::HISTORY_SIZE,
    false,
    crate::services::POST_PUBLISHERS
);
// Off the loop too: a poster that reads its answers slowly must not hold the controller
// up in the stepped clock (where the loop's writers wait for their readers).
sample!(
    ReferenceNotice,
    crate::services::REFERENCE_NOTICE,
    crate::services::REFERENCE_NOTICE_NOTIFY,
    crate::services::HISTORY_SIZE,
    false,
    crate::services::MAX_PUBLISHERS
);

/// Why a post was refused; the codes travel in [`ReferenceNotice::verdict`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u32)]
pub enum Refusal {
    /// No point, or more than [`POST_POINTS`].
    PointCount = 1,
    /// A point's value or the start is NaN or infinite.
    NonFinite = 2,
    /// A point's time is not after the one before it (the first not after the start).
    TimesNotIncreasing = 3,
    /// It would take effect before the tick the controller took it at.
    InThePast = 4,
    /// Its writer posts faster than one post per [`POST_MIN_INTERVAL_NS`].
    TooOften = 5,
    /// Another writer's trajectory is in progress (until its last point).
    SecondWriter = 6,
    /// y_d or y_d' would leave `safety.q_limit_rad` or `safety.q_dot_limit_rad_s`.
    OutOfLimits = 7,
    /// With rates, the last point is not at rest (its position is held after it).
    NotAtRest = 8,
}

impl Refusal {
    pub const ALL: [Refusal; 8] = [
        Self::PointCount,
        Self::NonFinite,
        Self::TimesNotIncreasing,
        Self::InThePast,
        Self::TooOften,
        Self::SecondWriter,
        Self::OutOfLimits,
        Self::NotAtRest,
    ];

    pub fn from_code(code: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|r| *r as u32 == code)
    }

    /// The refusal's name, as the notices, the summary and `arm goto` print it.
    pub fn name(self) -> &'static str {
        match self {
            Self::PointCount => "point-count",
            Self::NonFinite => "non-finite",
            Self::TimesNotIncreasing => "times-not-increasing",
            Self::InThePast => "in-the-past",
            Self::TooOften => "too-often",
            Self::SecondWriter => "second-writer",
            Self::OutOfLimits => "out-of-limits",
            Self::NotAtRest => "not-at-rest",
        }
    }

    /// The rule, in words.
    pub fn rule(self) -> String {
        match self {
            Self::PointCount => format!("a post holds 1 to {POST_POINTS} points"),
            Self::NonFinite => "every time and position (and rate) is a finite number".into(),
            Self::TimesNotIncreasing => "point times are after the start and increase".into(),
            Self::InThePast => "a post takes effect at or after the tick the controller takes it".into(),
            Self::TooOften => {
                format!("one writer posts at most once every {} ms", POST_MIN_INTERVAL_NS / 1_000_000)
            }
            Self::SecondWriter => "a writer's trajectory in progress is replaced only by the same writer".into(),
            Self::OutOfLimits => "y_d and y_d' stay within safety.q_limit_rad and safety.q_dot_limit_rad_s".into(),
            Self::NotAtRest => "with rates, the last point is at rest (velocity and acceleration 0)".into(),
        }
    }
}

/// What the controller took from each writer: its last post's `seq` and stamp.
#[derive(Debug, Clone, Copy)]
struct Seen {
    writer: u64,
    seq: u64,
    publish_ns: u64,
}

/// The counts of a run's posts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PostCounts {
    pub accepted: u64,
    /// Per [`Refusal`], in the order of [`Refusal::ALL`].
    pub refused: [u64; 8],
    /// Posts that never reached the controller (lost to a full queue).
    pub unread: u64,
}

impl PostCounts {
    /// One notice counted.
    pub fn count(&mut self, n: &ReferenceNotice) {
        self.unread += n.unread;
        match Refusal::from_code(n.verdict) {
            None => self.accepted += 1,
            Some(r) => self.refused[r as usize - 1] += 1,
        }
    }

    pub fn refused_total(&self) -> u64 {
        self.refused.iter().sum()
    }

    /// The refusals that happened, by name, in the order of [`Refusal::ALL`].
    pub fn refused_by_name(&self) -> Vec<(&'static str, u64)> {
        Refusal::ALL.iter().zip(self.refused).filter(|(_, n)| *n > 0).map(|(r, n)| (r.name(), n)).collect()
    }

    /// `3 too-often, 1 second-writer`: the refusals in words (empty when none).
    pub fn refusals_in_words(&self) -> String {
        self.refused_by_name().iter().map(|(name, n)| format!("{n} {name}")).collect::<Vec<_>>().join(", ")
    }
}

/// The rules a post meets, and the state they need: who posted what when, and whose
/// trajectory is in progress. Pure: the same posts at the same ticks give the same
/// answers and the same reference.
#[derive(Debug, Clone)]
pub struct LiveInput {
    q_limit_rad: f64,
    q_dot_limit_rad_s: f64,
    h_s: f64,
    seen: Vec<Seen>,
    /// The writer of the trajectory in progress and when it reaches its last point.
    owner: Option<(u64, f64)>,
    pub counts: PostCounts,
}

impl LiveInput {
    pub fn new(scenario: &Scenario) -> Self {
        let safety = scenario.safety();
        Self {
            q_limit_rad: safety.q_limit_rad,
            q_dot_limit_rad_s: safety.q_dot_limit_rad_s,
            h_s: scenario.h_s(),
            seen: Vec::new(),
            owner: None,
            counts: PostCounts::default(),
        }
    }

    /// Answers `post`, taken at `tick` (run time `t_s`), and on acceptance replaces
    /// `reference` with the one that follows it. The notice's `seq` and stamp are the
    /// writer's to set.
    pub fn decide(
        &mut self,
        reference: &mut Trajectory,
        post: &TrajectoryPost,
        tick: u64,
        t_s: f64,
    ) -> ReferenceNotice {
        let (unread, flood) = self.saw(post);
        let start_s = if post.flags & POST_ON_RECEIPT != 0 { t_s } else { post.start_s };
        let mut notice = ReferenceNotice { tick, t_s, start_s, unread, post: *post, ..ReferenceNotice::default() };
        let verdict = if flood {
            Err(Refusal::TooOften)
        } else {
            self.accept(reference, post, start_s, t_s).map(|end_s| notice.end_s = end_s)
        };
        if let Err(r) = verdict {
            notice.verdict = r as u32;
        }
        self.counts.count(&notice);
        notice
    }

    /// Remembers the post's writer, seq and stamp: how many of its posts were lost since
    /// the one before, and whether it posts faster than the flood rule allows.
    fn saw(&mut self, post: &TrajectoryPost) -> (u64, bool) {
        let now = Seen { writer: post.writer, seq: post.seq, publish_ns: post.publish_ns };
        let Some(i) = self.seen.iter().position(|s| s.writer == post.writer) else {
            if self.seen.len() == WRITERS_KEPT {
                self.seen.remove(0);
            }
            self.seen.push(now);
            // A writer numbers its posts from 0: the ones before its first taken were lost.
            return (post.seq, false);
        };
        let before = std::mem::replace(&mut self.seen[i], now);
        let posts = post.seq.saturating_sub(before.seq).max(1);
        let interval_ns = post.publish_ns.saturating_sub(before.publish_ns) / posts;
        (posts - 1, interval_ns < POST_MIN_INTERVAL_NS)
    }

    /// The rules but the flood's; the new trajectory's end on acceptance.
    fn accept(
        &mut self,
        reference: &mut Trajectory,
        post: &TrajectoryPost,
        start_s: f64,
        t_s: f64,
    ) -> Result<f64, Refusal> {
        if post.n_points == 0 || post.n_points as usize > POST_POINTS {
            return Err(Refusal::PointCount);
        }
        if !start_s.is_finite() {
            return Err(Refusal::NonFinite);
        }
        if start_s < t_s {
            return Err(Refusal::InThePast);
        }
        if let Some((owner, until_s)) = self.owner {
            if owner != post.writer && t_s < until_s {
                return Err(Refusal::SecondWriter);
            }
        }
        let next = reference.taken_over(start_s, &post.waypoints()).map_err(|e| match e.broken {
            Broken::NotFinite => Refusal::NonFinite,
            Broken::NotAtRest => Refusal::NotAtRest,
            Broken::TimesNotIncreasing | Broken::Shape => Refusal::TimesNotIncreasing,
        })?;
        let end_s = next.end_s();
        next.check_limits(start_s, end_s, self.h_s, self.q_limit_rad, self.q_dot_limit_rad_s)
            .map_err(|_| Refusal::OutOfLimits)?;
        *reference = next;
        self.owner = Some((post.writer, end_s));
        Ok(end_s)
    }
}

/// What a notice says, in words: `accepted: …` or `refused (name): the rule`.
pub fn describe(n: &ReferenceNotice) -> String {
    match Refusal::from_code(n.verdict) {
        None => format!(
            "accepted at tick {} (t = {:.3} s): y_d follows {} point(s) from t = {:.3} s to t = {:.3} s",
            n.tick, n.t_s, n.post.n_points, n.start_s, n.end_s
        ),
        Some(r) => format!("refused at tick {} (t = {:.3} s): {}: {}", n.tick, n.t_s, r.name(), r.rule()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(t: f64, q: f64) -> Waypoint {
        Waypoint { t_s: t, q_rad: q, q_dot_rad_s: None, q_ddot_rad_s2: None }
    }

    fn post(writer: u64, seq: u64, publish_ms: u64, points: &[Waypoint]) -> TrajectoryPost {
        TrajectoryPost { seq, publish_ns: publish_ms * 1_000_000, ..TrajectoryPost::through(writer, points) }
    }

    fn setup() -> (LiveInput, Trajectory) {
        let s = Scenario::paper();
        (LiveInput::new(&s), s.trajectory().clone())
    }

    #[test]
    fn an_accepted_post_joins_the_sine_with_position_velocity_and_acceleration_continuous() {
        let (mut live, mut r) = setup();
        let before = r.clone();
        let n = live.decide(&mut r, &post(7, 0, 0, &[point(1.5, 0.4), point(3.0, -0.2)]), 2_345, 2.345);
        assert_eq!(n.verdict, 0, "{}", describe(&n));
        assert!(n.start_s == 2.345 && (n.end_s - 5.345).abs() < 1e-12, "{n:?}");
        // Before the start the old reference, bit for bit; at the start the same setpoint.
        for t in [0.0, 1.0, 2.344] {
            assert_eq!(r.at(t), before.at(t));
        }
        let (a, b) = (before.at(2.345), r.at(2.345));
        assert!((a.y_rad - b.y_rad).abs() < 1e-15 && (a.y_dot_rad_s - b.y_dot_rad_s).abs() < 1e-15);
        assert!((a.y_ddot_rad_s2 - b.y_ddot_rad_s2).abs() < 1e-12, "{a:?} {b:?}");
        // Through its points, at rest at the last, held after it.
        assert!((r.at(2.345 + 1.5).y_rad - 0.4).abs() < 1e-12);
        let end = r.at(10.0);
        assert!((end.y_rad + 0.2).abs() < 1e-12 && end.y_dot_rad_s == 0.0, "{end:?}");
        let spans = r.moves();
        assert_eq!(spans.len(), 1);
        assert!((spans[0].target_rad + 0.2).abs() < 1e-12 && spans[0].start_s == 2.345);
    }

    #[test]
    fn a_second_post_of_the_same_writer_replaces_the_rest_of_the_first_smoothly() {
        let (mut live, mut r) = setup();
        live.decide(&mut r, &post(7, 0, 0, &[point(2.0, 0.5)]), 1_000, 1.0);
        let first = r.clone();
        let n = live.decide(&mut r, &post(7, 1, 500, &[point(1.0, -0.3)]), 1_500, 1.5);
        assert_eq!(n.verdict, 0, "{}", describe(&n));
        let (a, b) = (first.at(1.5), r.at(1.5));
        assert!((a.y_rad - b.y_rad).abs() < 1e-12 && (a.y_dot_rad_s - b.y_dot_rad_s).abs() < 1e-12);
        assert!((r.at(2.5).y_rad + 0.3).abs() < 1e-12 && r.moves().len() == 2);
    }

    #[test]
    fn each_bad_post_is_refused_by_its_rule_and_changes_nothing() {
        let (mut live, mut r) = setup();
        let original = r.clone();
        let too_many: Vec<Waypoint> = (1..=17).map(|i| point(i as f64 * 0.1, 0.1)).collect();
        let mut past = post(1, 0, 0, &[point(1.0, 0.2)]);
        past.flags &= !POST_ON_RECEIPT;
        past.start_s = 0.5;
        let mut none = post(2, 0, 0, &[]);
        none.n_points = 0;
        let with_rates = |v| Waypoint { t_s: 1.0, q_rad: 0.2, q_dot_rad_s: Some(v), q_ddot_rad_s2: Some(0.0) };
        let cases = [
            (post(3, 0, 0, &too_many), Refusal::PointCount),
            (none, Refusal::PointCount),
            (post(4, 0, 0, &[point(1.0, f64::NAN)]), Refusal::NonFinite),
            (post(5, 0, 0, &[point(1.0, 0.2), point(1.0, 0.3)]), Refusal::TimesNotIncreasing),
            (post(6, 0, 0, &[point(0.0, 0.2)]), Refusal::TimesNotIncreasing),
            (past, Refusal::InThePast),
            (post(8, 0, 0, &[point(1.0, 7.0)]), Refusal::OutOfLimits),
            (post(9, 0, 0, &[point(0.01, 2.0)]), Refusal::OutOfLimits),
            (post(10, 0, 0, &[with_rates(0.5)]), Refusal::NotAtRest),
        ];
        for (p, want) in cases {
            let n = live.decide(&mut r, &p, 1_000, 1.0);
            assert_eq!(Refusal::from_code(n.verdict), Some(want), "{p:?}: {}", describe(&n));
            assert_eq!(r, original, "a refused post changed the reference");
        }
        assert_eq!((live.counts.accepted, live.counts.refused_total()), (0, 9));
    }

    #[test]
    fn a_second_writer_waits_until_the_trajectory_in_progress_ends() {
        let (mut live, mut r) = setup();
        assert_eq!(live.decide(&mut r, &post(1, 0, 0, &[point(2.0, 0.5)]), 1_000, 1.0).verdict, 0);
        let n = live.decide(&mut r, &post(2, 0, 100, &[point(1.0, 0.1)]), 1_100, 1.1);
        assert_eq!(Refusal::from_code(n.verdict), Some(Refusal::SecondWriter));
        // After the first writer's last point (t = 3 s), anyone.
        assert_eq!(live.decide(&mut r, &post(2, 1, 2_100, &[point(1.0, 0.1)]), 3_100, 3.1).verdict, 0);
    }

    #[test]
    fn a_flood_is_refused_and_its_losses_counted() {
        let (mut live, mut r) = setup();
        assert_eq!(live.decide(&mut r, &post(1, 0, 0, &[point(1.0, 0.5)]), 1_000, 1.0).verdict, 0);
        let kept = r.clone();
        // 10 000 posts a second, one in ten read: each answer sees nine lost.
        for k in 1..100u64 {
            let p = TrajectoryPost { seq: k * 10, publish_ns: k * 1_000_000, ..post(1, 0, 0, &[point(1.0, -0.5)]) };
            let n = live.decide(&mut r, &p, 1_000 + k, 1.0 + k as f64 * 1e-3);
            assert_eq!(Refusal::from_code(n.verdict), Some(Refusal::TooOften));
            assert_eq!(n.unread, 9);
        }
        assert_eq!(r, kept);
        assert_eq!(live.counts.refused[Refusal::TooOften as usize - 1], 99);
        assert_eq!(live.counts.unread, 99 * 9);
        // Slowed down to one post in 50 ms: accepted again.
        let calm = TrajectoryPost { seq: 991, publish_ns: 150_000_000, ..post(1, 0, 0, &[point(1.0, -0.5)]) };
        assert_eq!(live.decide(&mut r, &calm, 1_200, 1.2).verdict, 0);
    }

    #[test]
    fn the_post_and_notice_layouts_are_fixed() {
        assert_eq!(std::mem::size_of::<PostPoint>(), 32);
        assert_eq!(std::mem::size_of::<TrajectoryPost>(), 24 + 16 * 32 + 16);
        assert_eq!(std::mem::size_of::<ReferenceNotice>(), 64 + std::mem::size_of::<TrajectoryPost>());
        assert_eq!(std::mem::offset_of!(TrajectoryPost, points), 24);
        assert_eq!(std::mem::offset_of!(ReferenceNotice, post), 64);
    }
}
