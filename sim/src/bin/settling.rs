//! The paper's claim beyond its sinusoid: settling after one move, Tc = 3 s and 6 s,
//! moves of 0.1–1.5 rad, shaped (a minimum-jerk move within 1 rad/s and 2 rad/s²) and
//! unshaped (a step: the reference already at the target, the arm at rest at 0), on the
//! simulated arm with the paper's disturbance. Then targets beyond the RBF network's
//! centres ([-1.5, 1.5] rad), with the centres as shipped and widened to [-3, 3].
//!
//!     ./target/release/settling         (built by `cargo build --release --workspace --bins`)
//!
//! Every run is config/moves.toml with its `[reference]`, Tc, duration and centres
//! changed, through `sim::run`: the same code as `arm sim`.

use protocol::config::{RawScenario, ReferenceKind};
use protocol::reference::Move;

const HOLD_S: f64 = 15.0;

fn scenario(tc_s: f64, target_rad: f64, shaped: bool, centres_rad: f64) -> anyhow::Result<protocol::Scenario> {
    let mut raw = RawScenario::from_file(std::path::Path::new("config/moves.toml"))
        .or_else(|_| RawScenario::from_file(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/moves.toml")))?;
    raw.controller.tc_s = tc_s;
    raw.reference.kind = ReferenceKind::Moves;
    raw.reference.start_rad = Some(if shaped { 0.0 } else { target_rad });
    raw.reference.moves = vec![Move { to_rad: target_rad, hold_s: HOLD_S }];
    raw.simulation.duration_s = 18.0;
    raw.rbf.centre_min = -centres_rad;
    raw.rbf.centre_max = centres_rad;
    Ok(raw.validate()?)
}

/// Settling into 2°, 1° and 0.01 rad, s after the move's start (a step: after t = 0).
fn settling(s: &monitor::Summary) -> [Option<f64>; 3] {
    let st = s.moves.first().map(|m| m.settling_s).unwrap_or(s.settling_time_s);
    [st.deg2, st.deg1, st.rad0_01]
}

fn cell(v: Option<f64>) -> String {
    v.map(|v| format!("{v:.3}")).unwrap_or_else(|| "never".into())
}

fn main() -> anyhow::Result<()> {
    println!("| Tc, s | move, rad | shape | < 2°, s | < 1°, s | < 0.01 rad, s | 2·Tc, s | max \\|u\\|, N·m |");
    println!("|---|---|---|---|---|---|---|---|");
    for tc in [3.0, 6.0] {
        for d in [0.1, 0.5, 1.0, 1.5] {
            for shaped in [true, false] {
                let s = sim::run(&scenario(tc, d, shaped, 1.5)?, |_| {});
                let [a, b, c] = settling(&s);
                let shape = if shaped { "minimum-jerk" } else { "step" };
                let u = s.max_abs_u_nm.unwrap_or(0.0);
                println!("| {tc} | {d} | {shape} | {} | {} | {} | {} | {u:.2} |", cell(a), cell(b), cell(c), 2.0 * tc);
            }
        }
    }
    println!();
    println!("| target, rad | centres, rad | z1 after 2·Tc: max \\|.\\|, ° | mean, ° | events | θ̂ final |");
    println!("|---|---|---|---|---|---|");
    for d in [1.0, 1.5, 2.0, 2.5, 3.0] {
        for centres in [1.5, 3.0] {
            let s = sim::run(&scenario(3.0, d, true, centres)?, |_| {});
            let a = s.z1_after_2tc_deg;
            println!(
                "| {d} | ±{centres} | {:.4} | {:.4} | {} | {:.2e} |",
                a.max.unwrap_or(f64::NAN),
                a.mean.unwrap_or(f64::NAN),
                s.events,
                s.theta_hat.last.unwrap_or(f64::NAN)
            );
        }
    }
    Ok(())
}
