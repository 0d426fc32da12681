//! The per-tick trace row (`trace.csv`), written by `sim` and by the monitor alike.

use serde::{Deserialize, Serialize};

/// The CSV header, in column order (serde writes the fields in declaration order).
pub const TRACE_HEADER: &str =
    "t_s,x1_rad,x2_rad_s,yd_rad,yd_dot_rad_s,z1_rad,z2_rad_s,alpha1_rad_s,psi_nm,u_nm,theta_hat,event";

/// One tick: values at the tick, θ̂ before its update, u after the gate's decision.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct TickRecord {
    pub t_s: f64,
    pub x1_rad: f64,
    pub x2_rad_s: f64,
    pub yd_rad: f64,
    pub yd_dot_rad_s: f64,
    pub z1_rad: f64,
    pub z2_rad_s: f64,
    pub alpha1_rad_s: f64,
    pub psi_nm: f64,
    pub u_nm: f64,
    pub theta_hat: f64,
    /// 1 on ticks where the gate sent, else 0.
    pub event: u8,
}

/// Writes trace rows as CSV with [`TRACE_HEADER`]; floats in shortest round-trip form.
pub struct TraceWriter<W: std::io::Write>(csv::Writer<W>);

impl<W: std::io::Write> TraceWriter<W> {
    pub fn new(w: W) -> Self {
        Self(csv::WriterBuilder::new().has_headers(true).from_writer(w))
    }
    pub fn write(&mut self, r: &TickRecord) -> Result<(), csv::Error> {
        self.0.serialize(r)
    }
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_round_trip() {
        let r = TickRecord { t_s: 0.001, x1_rad: 1.0 / 3.0, psi_nm: -1e-17, event: 1, ..Default::default() };
        let mut w = TraceWriter::new(Vec::new());
        w.write(&r).unwrap();
        w.flush().unwrap();
        let text = String::from_utf8(w.0.into_inner().unwrap()).unwrap();
        assert_eq!(text.lines().next(), Some(TRACE_HEADER));
        let back: TickRecord = csv::Reader::from_reader(text.as_bytes()).deserialize().next().unwrap().unwrap();
        assert_eq!(back, r, "floats must survive the CSV bit for bit");
    }
}
