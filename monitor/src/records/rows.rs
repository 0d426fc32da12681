//! The rows of a run's records: one a tick (trace.csv) and one an event (events.csv), and
//! the trace's writer.

use protocol::law::{LawKind, LAW_SLOTS};
use protocol::messages::{ControllerCommand, GateActuation};
use serde::{Deserialize, Serialize};

/// The CSV header, in column order (serde writes the fields in declaration order).
pub const TRACE_HEADER: &str =
    "t_s,x1_rad,x2_rad_s,yd_rad,yd_dot_rad_s,z1_rad,z2_rad_s,alpha1_rad_s,psi_nm,u_nm,theta_hat,event";

/// The trace's header for `law`: [`TRACE_HEADER`] with the law's slot names in the columns
/// of z2, α1 and θ̂ (the paper's law: [`TRACE_HEADER`] itself). The psi_nm column sits
/// between slots 1 and 2, where it always has.
pub fn trace_header(law: LawKind) -> [&'static str; 12] {
    let [a, b, c] = law.slots().map(|s| s.name);
    ["t_s", "x1_rad", "x2_rad_s", "yd_rad", "yd_dot_rad_s", "z1_rad", a, b, "psi_nm", "u_nm", c, "event"]
}

/// A trace row as its columns read, by position (the slot columns are named by the law).
type TraceColumns = (f64, f64, f64, f64, f64, f64, f64, f64, f64, f64, f64, u8);

/// One tick: values at the tick, the law's slots (θ̂ before its update for the paper's
/// law), u after the gate's decision.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(from = "TraceColumns")]
pub struct TickRecord {
    pub t_s: f64,
    pub x1_rad: f64,
    pub x2_rad_s: f64,
    pub yd_rad: f64,
    pub yd_dot_rad_s: f64,
    pub z1_rad: f64,
    /// The law's diagnostics ([`LawKind::slots`]).
    pub slots: [f64; LAW_SLOTS],
    pub psi_nm: f64,
    pub u_nm: f64,
    /// 1 on ticks where the gate sent, else 0.
    pub event: u8,
}

impl From<TraceColumns> for TickRecord {
    fn from(c: TraceColumns) -> Self {
        let (t_s, x1_rad, x2_rad_s, yd_rad, yd_dot_rad_s, z1_rad, s0, s1, psi_nm, u_nm, s2, event) = c;
        Self { t_s, x1_rad, x2_rad_s, yd_rad, yd_dot_rad_s, z1_rad, slots: [s0, s1, s2], psi_nm, u_nm, event }
    }
}

impl TickRecord {
    /// The row of one tick: the state `x` the command answered, the command's values, the
    /// torque held after the gate's decision. The one constructor of a row, for the
    /// monitor's join and the in-process reference alike.
    pub fn new(x: (f64, f64), c: &ControllerCommand, u_nm: f64, event: bool) -> Self {
        Self {
            t_s: c.t_s,
            x1_rad: x.0,
            x2_rad_s: x.1,
            yd_rad: c.yd_rad,
            yd_dot_rad_s: c.yd_dot_rad_s,
            z1_rad: c.z1_rad,
            slots: c.slots,
            psi_nm: c.psi_nm,
            u_nm,
            event: event as u8,
        }
    }
}

/// Decimals that write every multiple of `h_s` exactly: 3 for 1 ms, 5 for 0.25 ms (at
/// most 9, a nanosecond).
pub fn time_decimals(h_s: f64) -> usize {
    (0..=9)
        .find(|&d| {
            let scaled = h_s * 10f64.powi(d as i32);
            (scaled - scaled.round()).abs() < 1e-6 * scaled.max(1.0)
        })
        .unwrap_or(9)
}

/// A time in the records: fixed decimals (no float noise: `0.004`, never
/// `0.003999999999997783`).
pub(super) fn fixed(t_s: f64, decimals: usize) -> String {
    let mut out = String::new();
    write_fixed(&mut out, t_s, decimals);
    out
}

/// [`fixed`] into `out`, emptied first (a row's buffer, kept between rows).
fn write_fixed(out: &mut String, t_s: f64, decimals: usize) {
    use std::fmt::Write as _;
    out.clear();
    let _ = write!(out, "{t_s:.decimals$}");
}

pub(super) fn shortest(v: f64) -> String {
    ryu::Buffer::new().format(v).to_owned()
}

/// Writes trace rows as CSV with the law's [`trace_header`]: `t_s` in fixed decimals chosen from
/// the sample period, every other float in shortest round-trip form (bit for bit).
pub struct TraceWriter<W: std::io::Write> {
    pub(super) csv: csv::Writer<W>,
    pub(super) decimals: usize,
    header: Option<[&'static str; 12]>,
    /// The row's time, formatted: kept so a row allocates nothing.
    time: String,
}

impl<W: std::io::Write> TraceWriter<W> {
    /// A trace of a run of `law` with sample period `h_s`.
    pub fn new(w: W, h_s: f64, law: LawKind) -> Self {
        Self {
            csv: csv::WriterBuilder::new().has_headers(false).from_writer(w),
            decimals: time_decimals(h_s),
            header: Some(trace_header(law)),
            time: String::new(),
        }
    }
    /// Writes one row, field by field from stack buffers (a chain's monitor writes one a
    /// tick a joint): the same text as [`fixed`] and [`shortest`] give.
    pub fn write(&mut self, r: &TickRecord) -> Result<(), csv::Error> {
        if let Some(header) = self.header.take() {
            self.csv.write_record(header)?;
        }
        write_fixed(&mut self.time, r.t_s, self.decimals);
        self.csv.write_field(&self.time)?;
        let mut b = ryu::Buffer::new();
        let [s0, s1, s2] = r.slots;
        for v in [r.x1_rad, r.x2_rad_s, r.yd_rad, r.yd_dot_rad_s, r.z1_rad, s0, s1, r.psi_nm, r.u_nm, s2] {
            self.csv.write_field(b.format(v))?;
        }
        let mut e = itoa::Buffer::new();
        self.csv.write_field(e.format(r.event))?;
        self.csv.write_record(None::<&[u8]>)
    }
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.csv.flush()
    }
}

/// One row of `events.csv`, and one message of the records' derived channel
/// [`EVENTS_TOPIC`] in run.mcap.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct EventRow {
    /// 0 for the first event (at t = 0).
    pub event_index: u64,
    pub tick: u64,
    pub t_s: f64,
    /// The torque sent, N·m.
    pub u_nm: f64,
    /// t_k − t_(k−1) = (k − k_prev)·h, s; empty for the first event.
    pub interval_s: Option<f64>,
}

impl EventRow {
    /// The row of event `a`, which came after the event at tick `previous` (None: it is
    /// the first), in a run with sample period `h_s`.
    pub fn of(a: &GateActuation, previous: Option<u64>, h_s: f64) -> Self {
        Self {
            event_index: a.event_index,
            tick: a.tick,
            t_s: a.t_s,
            u_nm: a.u_nm,
            interval_s: previous.map(|k| a.tick.saturating_sub(k) as f64 * h_s),
        }
    }
}

