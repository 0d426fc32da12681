//! The laws a scenario can name (`controller.law`) and what each puts in the command's
//! slot table: [`crate::messages::ControllerCommand::slots`] carries [`LAW_SLOTS`] values
//! whose names and units the law gives here, so the monitor, the records and the replay
//! carry any law's diagnostics without knowing its fields. docs/driver-contract.md
//! lists the tables.
//!
//! One rule for every law: a law's state is in its slots as it was *before* the tick's
//! update (θ̂ as ψ used it), so the slots of tick k restore the law to re-run tick k (a
//! replay's fork), and the end-of-run marker carries the state after the last update.
//!
//! No maths lives here: the laws are in the `controller` crate, one module each.

use serde::{Deserialize, Serialize};

use crate::config::{require, ConfigError};
use crate::kinds::named_kinds;

/// How many diagnostics a command carries, whatever the law.
pub const LAW_SLOTS: usize = 3;

/// One diagnostic of a law: its column name in trace.csv (unit in the name), its unit,
/// and what it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slot {
    pub name: &'static str,
    pub unit: &'static str,
    pub meaning: &'static str,
}

const PAPER_SLOTS: [Slot; LAW_SLOTS] = [
    Slot { name: "z2_rad_s", unit: "rad/s", meaning: "virtual-control error z2 = x2 − α1, eq. (15)" },
    Slot { name: "alpha1_rad_s", unit: "rad/s", meaning: "virtual control α1, eq. (30)" },
    Slot { name: "theta_hat", unit: "1", meaning: "adaptive parameter θ̂ used at this tick (before its update), eq. (32)" },
];

const PID_SLOTS: [Slot; LAW_SLOTS] = [
    Slot { name: "integral_rad_s", unit: "rad·s", meaning: "∫(y_d − q) dt before this tick's update, clamped (anti-windup)" },
    Slot { name: "derivative_rad_s", unit: "rad/s", meaning: "(y_d' − q') through the first-order filter, before this tick's update" },
    Slot { name: "unclamped_nm", unit: "N·m", meaning: "kp e + ki ∫e + kd ė before the output limit" },
];

/// Every law (`controller.law`), one line each: the variant, its name in a scenario and
/// on the command line, the type in the `controller` crate that implements it (built by
/// its `new(&Scenario)`), and its slot table above. The table calls `$then!` with its
/// lines, so each crate writes what it needs from them once; a new law is its module in
/// `controller` and one line here (and its slot table, if its diagnostics are new).
#[macro_export]
macro_rules! laws {
    ($then:ident) => {
        $then! {
            /// The paper's predefined-time adaptive neural law, eq. (10)–(33); the default.
            #[default]
            Paper = "paper" => paper::Controller with PAPER_SLOTS,
            /// The paper's law with the adaptation off: θ̂ held at θ̂(0), so the network's
            /// part is what the difference to `paper` shows.
            PaperFrozen = "paper-frozen" => frozen::Frozen with PAPER_SLOTS,
            /// A PID on the tracking error with anti-windup and a filtered derivative (`[pid]`).
            Pid = "pid" => pid::Pid with PID_SLOTS,
        }
    };
}

macro_rules! law_kinds {
    ($( $(#[$doc:meta])* $Variant:ident = $name:literal => $module:ident :: $Type:ident with $slots:ident ),+ $(,)?) => {
        named_kinds! {
            /// Which law computes ψ.
            #[derive(Default)]
            pub enum LawKind is "a law" {
                $( $(#[$doc])* $Variant = $name ),+
            }
        }

        impl LawKind {
            /// The command's slot table for this law.
            pub fn slots(self) -> &'static [Slot; LAW_SLOTS] {
                match self {
                    $( LawKind::$Variant => &$slots ),+
                }
            }
        }
    };
}

laws!(law_kinds);

impl LawKind {
    /// Which slot holds θ̂ (named `theta_hat`), for a law that has one (the summary's θ̂
    /// range).
    pub fn theta_slot(self) -> Option<usize> {
        self.slots().iter().position(|s| s.name == "theta_hat")
    }
}

/// The PID baseline, u = kp e + ki ∫e dt + kd ė_f with e = y_d − q. The defaults place a
/// triple closed-loop pole at −ω = −10 rad/s on the arm's linearisation I s² + c0 s
/// (I = 1/3 kg·m², c0 = 1 N·m·s/rad): kp = 3 I ω², ki = I ω³, kd = 3 I ω − c0;
/// docs/bench.md gives the procedure for another arm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PidParams {
    /// Proportional gain kp, N·m/rad, ≥ 0.
    pub kp_nm_rad: f64,
    /// Integral gain ki, N·m/(rad·s), ≥ 0.
    pub ki_nm_rad_s: f64,
    /// Derivative gain kd, N·m·s/rad, ≥ 0.
    pub kd_nm_s_rad: f64,
    /// Time constant τ of the derivative's first-order filter, s, ≥ 0 (0: unfiltered).
    pub derivative_filter_s: f64,
    /// The integral term's bound: |ki ∫e| ≤ this, N·m, > 0 (anti-windup by clamping).
    pub integral_limit_nm: f64,
    /// The output's bound, N·m, > 0: the integral does not grow while the output is
    /// beyond it in the direction of the error (conditional integration).
    pub output_limit_nm: f64,
}

impl Default for PidParams {
    fn default() -> Self {
        Self {
            kp_nm_rad: 100.0,
            ki_nm_rad_s: 1000.0 / 3.0,
            kd_nm_s_rad: 9.0,
            derivative_filter_s: 0.002,
            integral_limit_nm: 10.0,
            output_limit_nm: 30.0,
        }
    }
}

impl PidParams {
    /// Every value finite, the gains ≥ 0, the limits > 0.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, value) in [
            ("pid.kp_nm_rad", self.kp_nm_rad),
            ("pid.ki_nm_rad_s", self.ki_nm_rad_s),
            ("pid.kd_nm_s_rad", self.kd_nm_s_rad),
            ("pid.derivative_filter_s", self.derivative_filter_s),
        ] {
            require(value.is_finite() && value >= 0.0, key, value, "must be a finite number ≥ 0")?;
        }
        for (key, value) in [("pid.integral_limit_nm", self.integral_limit_nm), ("pid.output_limit_nm", self.output_limit_nm)] {
            require(value.is_finite() && value > 0.0, key, value, "must be a positive number")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_the_papers_slots_are_the_traces_columns() {
        for k in LawKind::ALL {
            assert_eq!(k.to_string().parse::<LawKind>(), Ok(k));
        }
        assert!("PID".parse::<LawKind>().unwrap_err().contains("one of paper, paper-frozen, pid"));
        let names: Vec<_> = LawKind::Paper.slots().iter().map(|s| s.name).collect();
        assert_eq!(names, ["z2_rad_s", "alpha1_rad_s", "theta_hat"]);
        assert_eq!(LawKind::Pid.theta_slot(), None);
        assert_eq!(LawKind::PaperFrozen.theta_slot(), Some(2));
    }

    #[test]
    fn the_default_gains_place_a_triple_pole_at_minus_ten() {
        let p = PidParams::default();
        let (i, c0, w) = (1.0 / 3.0, 1.0, 10.0);
        // I s³ + (c0 + kd) s² + kp s + ki = I (s + ω)³
        assert!(((c0 + p.kd_nm_s_rad) / i - 3.0 * w).abs() < 1e-12);
        assert!((p.kp_nm_rad / i - 3.0 * w * w).abs() < 1e-9);
        assert!((p.ki_nm_rad_s / i - w * w * w).abs() < 1e-9);
    }
}
