//! A sweep over one or two scenario parameters, each point run by the in-process
//! reference in parallel.

use protocol::config::RawScenario;
use protocol::Scenario;
use rayon::prelude::*;
use serde::Serialize;

/// A parameter the sweep can vary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Param {
    /// ν (trigger.nu), also in ψ's gain.
    Nu,
    /// r1 (trigger.r1_nm), N·m.
    R1,
    /// the fixed threshold m (trigger.fixed_threshold_nm), N·m.
    M,
    /// Tc (controller.tc_s), s.
    Tc,
    /// r̄1 (trigger.r_bar1_nm), N·m.
    RBar1,
}

impl Param {
    pub fn parse(name: &str) -> Result<Self, String> {
        Ok(match name {
            "nu" => Param::Nu,
            "r1" => Param::R1,
            "m" => Param::M,
            "tc" => Param::Tc,
            "r_bar1" => Param::RBar1,
            other => return Err(format!("unknown parameter {other:?}: one of nu, r1, m, tc, r_bar1")),
        })
    }
    pub fn name(self) -> &'static str {
        match self {
            Param::Nu => "nu",
            Param::R1 => "r1",
            Param::M => "m",
            Param::Tc => "tc",
            Param::RBar1 => "r_bar1",
        }
    }
    /// The unit, as written on charts.
    pub fn unit(self) -> &'static str {
        match self {
            Param::Nu => "(dimensionless)",
            Param::R1 | Param::M | Param::RBar1 => "N·m",
            Param::Tc => "s",
        }
    }
    /// The column name, with the unit.
    pub fn column(self) -> &'static str {
        match self {
            Param::Nu => "nu_dimensionless",
            Param::R1 => "r1_nm",
            Param::M => "m_nm",
            Param::Tc => "tc_s",
            Param::RBar1 => "r_bar1_nm",
        }
    }
    fn set(self, raw: &mut RawScenario, v: f64) {
        match self {
            Param::Nu => raw.trigger.nu = v,
            Param::R1 => raw.trigger.r1_nm = v,
            Param::M => raw.trigger.fixed_threshold_nm = v,
            Param::Tc => raw.controller.tc_s = v,
            Param::RBar1 => raw.trigger.r_bar1_nm = v,
        }
    }
    pub fn get(self, raw: &RawScenario) -> f64 {
        match self {
            Param::Nu => raw.trigger.nu,
            Param::R1 => raw.trigger.r1_nm,
            Param::M => raw.trigger.fixed_threshold_nm,
            Param::Tc => raw.controller.tc_s,
            Param::RBar1 => raw.trigger.r_bar1_nm,
        }
    }
}

/// One swept parameter and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    pub param: Param,
    pub values: Vec<f64>,
}

impl Axis {
    /// `NAME=START:END:COUNT` (COUNT evenly spaced values, both ends included) or
    /// `NAME=V1,V2,...`.
    pub fn parse(spec: &str) -> Result<Self, String> {
        let (name, values) = spec
            .split_once('=')
            .ok_or_else(|| format!("--param {spec:?}: expected NAME=START:END:COUNT or NAME=V1,V2,..."))?;
        let param = Param::parse(name.trim())?;
        let num =
            |s: &str| s.trim().parse::<f64>().map_err(|e| format!("--param {spec:?}: {s:?} is not a number ({e})"));
        let values = if values.contains(':') {
            let parts: Vec<&str> = values.split(':').collect();
            let [a, b, n] = parts[..] else {
                return Err(format!("--param {spec:?}: a range is START:END:COUNT"));
            };
            let (a, b) = (num(a)?, num(b)?);
            let n: usize =
                n.trim().parse().map_err(|_| format!("--param {spec:?}: COUNT {n:?} is not a whole number"))?;
            if n == 0 || n > 10_000 {
                return Err(format!("--param {spec:?}: COUNT must be 1 to 10000"));
            }
            if n == 1 {
                vec![a]
            } else {
                // Rounded to 12 significant digits, so 0.1:0.5:5 gives 0.3, not 0.30000000000000004.
                (0..n).map(|i| round12(a + (b - a) * i as f64 / (n - 1) as f64)).collect()
            }
        } else {
            values.split(',').map(num).collect::<Result<Vec<_>, _>>()?
        };
        if values.iter().any(|v| !v.is_finite()) {
            return Err(format!("--param {spec:?}: values must be finite"));
        }
        Ok(Self { param, values })
    }
}

fn round12(v: f64) -> f64 {
    if v == 0.0 {
        return 0.0;
    }
    let scale = 10f64.powi(11 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale
}

/// One point of a sweep and what the reference run gave.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PointResult {
    /// (parameter, value) of this point.
    #[serde(skip)]
    pub at: Vec<(Param, f64)>,
    pub events: u64,
    pub saving_vs_periodic: f64,
    /// RMS of z1 over [2·Tc, end], degrees (NaN if the run ends before 2·Tc).
    pub rms_after_2tc_deg: f64,
    pub max_after_2tc_deg: f64,
    /// Settling time into 2°, s (NaN if never).
    pub settling_deg2_s: f64,
    pub on_front: bool,
    /// The base scenario's own point (the paper's parameters for the paper's file).
    pub is_base: bool,
}

/// Validates every point first (a bad point is an error naming it and the rule), then
/// runs them in parallel, calling `progress` once per finished point.
pub fn run(base: &RawScenario, axes: &[Axis], progress: impl Fn() + Sync) -> Result<Vec<PointResult>, String> {
    let mut grid: Vec<Vec<(Param, f64)>> = vec![Vec::new()];
    for axis in axes {
        grid = grid
            .into_iter()
            .flat_map(|prefix| {
                axis.values.iter().map(move |&v| {
                    let mut p = prefix.clone();
                    p.push((axis.param, v));
                    p
                })
            })
            .collect();
    }
    // The base point, so the chart can show where the scenario file (the paper) sits.
    let base_at: Vec<(Param, f64)> = axes.iter().map(|a| (a.param, a.param.get(base))).collect();
    if !grid.contains(&base_at) {
        grid.push(base_at.clone());
    }
    let scenarios: Vec<Scenario> = grid
        .iter()
        .map(|at| {
            let mut raw = base.clone();
            for &(p, v) in at {
                p.set(&mut raw, v);
            }
            raw.validate().map_err(|e| {
                let point: Vec<String> = at.iter().map(|(p, v)| format!("{}={v}", p.name())).collect();
                format!("sweep point {}: {e}", point.join(", "))
            })
        })
        .collect::<Result<_, _>>()?;
    let mut results: Vec<PointResult> = scenarios
        .par_iter()
        .zip(grid.par_iter())
        .map(|(s, at)| {
            let summary = sim::run(s, |_| {});
            progress();
            let nan = f64::NAN;
            PointResult {
                at: at.clone(),
                events: summary.events,
                saving_vs_periodic: summary.saving_vs_periodic,
                rms_after_2tc_deg: summary.z1_after_2tc_deg.rms.unwrap_or(nan),
                max_after_2tc_deg: summary.z1_after_2tc_deg.max.unwrap_or(nan),
                settling_deg2_s: summary.settling_time_s.deg2.unwrap_or(nan),
                on_front: false,
                is_base: *at == base_at,
            }
        })
        .collect();
    let pts: Vec<(f64, f64)> = results.iter().map(|r| (r.events as f64, r.rms_after_2tc_deg)).collect();
    for i in crate::pareto::front(&pts) {
        results[i].on_front = true;
    }
    Ok(results)
}

/// Number of points a sweep over `axes` runs (plus possibly the base point).
pub fn grid_size(axes: &[Axis]) -> usize {
    axes.iter().map(|a| a.values.len()).product()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_parse() {
        assert_eq!(Axis::parse("nu=0.1:0.3:3").unwrap().values, vec![0.1, 0.2, 0.3]);
        assert_eq!(Axis::parse("r1=0.5,1,2").unwrap().values, vec![0.5, 1.0, 2.0]);
        assert_eq!(Axis::parse("tc=3:3:1").unwrap().values, vec![3.0]);
        assert!(Axis::parse("zeta=1,2").unwrap_err().contains("unknown parameter"));
        assert!(Axis::parse("nu=0.1:0.2").is_err());
        assert!(Axis::parse("nu=a,b").is_err());
        assert!(Axis::parse("nu").is_err());
    }

    #[test]
    fn a_bad_point_is_named() {
        let axes = [Axis::parse("nu=0.5,1.5").unwrap()];
        let e = run(&RawScenario::default(), &axes, || {}).unwrap_err();
        assert!(e.contains("nu=1.5") && e.contains("trigger.nu"), "{e}");
    }

    #[test]
    fn sweep_runs_each_point_and_marks_the_front() {
        let mut base = RawScenario::default();
        base.simulation.duration_s = 8.0;
        let axes = [Axis::parse("nu=0.1,0.3").unwrap(), Axis::parse("r1=0.2,0.8").unwrap()];
        let count = std::sync::atomic::AtomicUsize::new(0);
        let r = run(&base, &axes, || {
            count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .unwrap();
        // 4 grid points plus the base (ν = 0.2, r1 = 0.5).
        assert_eq!(r.len(), 5);
        assert_eq!(count.into_inner(), 5);
        assert_eq!(r.iter().filter(|p| p.is_base).count(), 1);
        // A larger r1 sends fewer events at the same ν.
        let events =
            |nu: f64, r1: f64| r.iter().find(|p| p.at == vec![(Param::Nu, nu), (Param::R1, r1)]).unwrap().events;
        assert!(events(0.1, 0.8) < events(0.1, 0.2));
        let front: Vec<_> = r.iter().filter(|p| p.on_front).collect();
        assert!(!front.is_empty());
        for f in &front {
            assert!(r.iter().all(|p| !crate::pareto::dominates(
                (p.events as f64, p.rms_after_2tc_deg),
                (f.events as f64, f.rms_after_2tc_deg)
            )));
        }
    }
}
