//! `arm goto` and `arm follow`: post a new trajectory to a running stack's controller
//! (on `arm/reference/post`) and print its answer (from `arm/controller/reference`).
//! The rules a post must meet are the controller's ([`protocol::live`]); these commands
//! send what they are given and say what the controller decided.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use protocol::live::{describe, PostCounts, ReferenceNotice, TrajectoryPost, POST_ON_RECEIPT};
use protocol::messages::monotonic_ns;
use protocol::reference::Waypoint;
use protocol::services::{bridge_for, validate_domain, Clock, NODE_CONTROLLER};
use runtime::{react, Stack};

/// Exit status when the controller refused the post (its rule is printed).
pub const EXIT_REFUSED: i32 = 2;

/// What `arm goto` and `arm follow` share: where to post, when it takes effect, and
/// the stress options.
#[derive(Debug, Clone, clap::Args)]
pub struct PostArgs {
    /// The running stack's iceoryx2 domain
    #[arg(long, default_value = "arm")]
    pub domain: String,
    /// Take effect at this run time, s (default: at the tick the controller takes the post)
    #[arg(long, value_name = "T", allow_negative_numbers = true)]
    pub at: Option<f64>,
    /// Post the same trajectory this many times (a stress test of the controller's rules:
    /// faster than one post per 20 ms, all but the first are refused as a flood)
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub repeat: u64,
    /// With --repeat: posts per second
    #[arg(long, default_value_t = 1000.0, value_name = "HZ")]
    pub rate_hz: f64,
    /// How long to wait for the controller's answers after the last post, s
    #[arg(long, default_value_t = 3.0, value_name = "S")]
    pub wait_s: f64,
}

/// `arm goto Q --in S`: go to Q and hold it, reached S seconds after the post takes effect.
#[derive(Debug, Clone, clap::Args)]
pub struct GotoArgs {
    /// The target, rad
    #[arg(allow_negative_numbers = true, value_name = "Q")]
    pub q_rad: f64,
    /// Reach the target this many seconds after the post takes effect, s
    #[arg(long = "in", value_name = "S")]
    pub in_s: f64,
    #[command(flatten)]
    pub post: PostArgs,
}

/// `arm follow FILE`: follow the waypoints of a CSV file.
#[derive(Debug, Clone, clap::Args)]
pub struct FollowArgs {
    /// CSV with a header `t_s,q_rad` (and optionally `q_dot_rad_s,q_ddot_rad_s2`), one
    /// point a row, t_s from the post's start (the reference's own y_d there is the
    /// implicit first point); at most 16 points
    pub file: PathBuf,
    #[command(flatten)]
    pub post: PostArgs,
}

pub fn goto(a: &GotoArgs) -> anyhow::Result<i32> {
    let point = Waypoint { t_s: a.in_s, q_rad: a.q_rad, q_dot_rad_s: None, q_ddot_rad_s2: None };
    post(&a.post, &[point])
}

pub fn follow(a: &FollowArgs) -> anyhow::Result<i32> {
    let text = std::fs::read_to_string(&a.file).with_context(|| format!("reading {}", a.file.display()))?;
    let points =
        protocol::reference::waypoints_from_csv(&text).map_err(|e| anyhow::anyhow!("{}: {e}", a.file.display()))?;
    post(&a.post, &points)
}

/// This process's writer number: its pid and the low bits of its start time.
fn writer_id() -> u64 {
    (u64::from(std::process::id()) << 32) | (monotonic_ns() & 0xffff_ffff)
}

/// Posts `points` as `a` says and waits for the answers; 0 when every post was
/// accepted, [`EXIT_REFUSED`] otherwise.
fn post(a: &PostArgs, points: &[Waypoint]) -> anyhow::Result<i32> {
    validate_domain(&a.domain)?;
    if a.repeat == 0 || !(a.rate_hz.is_finite() && a.rate_hz > 0.0) {
        anyhow::bail!("--repeat = {} and --rate-hz = {}: at least 1 post, at a rate > 0", a.repeat, a.rate_hz);
    }
    if !(a.wait_s.is_finite() && a.wait_s > 0.0 && a.wait_s <= 3600.0) {
        anyhow::bail!("--wait-s = {}: must be between 0 and 3600 s", a.wait_s);
    }
    let nodes = crate::domain::live_nodes(&a.domain)?;
    let here = |name: &str| nodes.iter().any(|(n, _)| n == name);
    if !here(NODE_CONTROLLER) && !here(&bridge_for(NODE_CONTROLLER)) {
        anyhow::bail!(
            "no controller is running in domain {:?} (`arm nodes {}` lists what is): start a run first",
            a.domain,
            a.domain
        );
    }
    let stack = Stack::join(&a.domain, "poster", Clock::Realtime)?;
    let mut answers = stack.reader::<ReferenceNotice>(protocol::services::OFF_LOOP_READER_BUFFER)?;
    let mut writer = stack.writer::<TrajectoryPost>()?;
    let me = writer_id();
    let mut sample = TrajectoryPost::through(me, points);
    if let Some(t) = a.at {
        sample.flags &= !POST_ON_RECEIPT;
        sample.start_s = t;
    }
    let started = Instant::now();
    let period = Duration::from_secs_f64(1.0 / a.rate_hz);
    let mut counts = PostCounts::default();
    let mut last: Option<ReferenceNotice> = None;
    let mut take = |counts: &mut PostCounts, last: &mut Option<ReferenceNotice>| -> anyhow::Result<()> {
        while let Some(n) = answers.take_as_is()? {
            if n.post.writer == me {
                counts.count(&n);
                *last = Some(n);
            }
        }
        Ok(())
    };
    for k in 0..a.repeat {
        // Paced against the start, so a slow send does not slow the rate down.
        if let Some(wait) = (started + period.mul_f64(k as f64)).checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        writer.send(sample)?;
        take(&mut counts, &mut last)?;
        if runtime::termination_requested() {
            break;
        }
    }
    let posted = writer.sent();
    let posting_s = started.elapsed().as_secs_f64();
    let deadline = Instant::now() + Duration::from_secs_f64(a.wait_s);
    // The controller's answers come unannounced (the loop wakes no one for them): polled.
    react(&[], Some(Duration::from_millis(5)), || -> anyhow::Result<Option<runtime::LoopEnd>> {
        take(&mut counts, &mut last)?;
        let answered = counts.accepted + counts.refused_total();
        // The answers account for every post: answered, or lost before the controller read it.
        let done = answered > 0 && answered + counts.unread >= posted;
        Ok((done || Instant::now() >= deadline).then_some(runtime::LoopEnd::Finished))
    })?;
    say(a, &counts, last.as_ref(), posted, posting_s)
}

/// Prints the answers; the exit status.
fn say(
    a: &PostArgs,
    c: &PostCounts,
    last: Option<&ReferenceNotice>,
    posted: u64,
    posting_s: f64,
) -> anyhow::Result<i32> {
    let answered = c.accepted + c.refused_total();
    if answered == 0 {
        anyhow::bail!(
            "no answer from the controller in domain {:?} within {} s (--wait-s): did the run end?",
            a.domain,
            a.wait_s
        );
    }
    if posted == 1 {
        if let Some(n) = last {
            println!("{}", describe(n));
        }
    } else {
        println!(
            "posted {posted} in {posting_s:.2} s; the controller answered {answered}: {} accepted, {} refused ({}); {} unread (lost to its full queue), {} unaccounted",
            c.accepted,
            c.refused_total(),
            c.refusals_in_words(),
            c.unread,
            posted.saturating_sub(answered + c.unread)
        );
    }
    Ok(if c.refused_total() == 0 && c.accepted == posted { 0 } else { EXIT_REFUSED })
}
