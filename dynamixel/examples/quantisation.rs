//! What the servo's resolution does to the trigger, in-process and without timing: the
//! reference loop (`sim::run_through`: arm, law, gate) with the state the servo would report, position in
//! 4096 pulses a revolution and velocity in 0.229 rev/min steps, and the torque
//! saturated at the scenario's limit. Prints the events of each variant.
//!
//! `cargo run --release -p dynamixel --example quantisation -- config/dynamixel-xm540.toml`

use dynamixel::table;
use plant::ArmState;
use protocol::Scenario;
use runtime::cli::Overrides;

/// Events and max |z1| after 2·Tc (°) of the reference loop ([`sim::run_through`]) with
/// the state quantised as the servo reports it, and the torque saturated.
fn events(s: &Scenario, quantise_q: bool, quantise_w: bool, saturate: bool) -> (u64, f64) {
    let limit = s.safety().torque_limit_nm.filter(|_| saturate);
    let step = |v: f64, unit: f64, on: bool| if on { (v / unit).round() * unit } else { v };
    let summary = sim::run_through(
        s,
        |x| ArmState {
            q_rad: step(x.q_rad, table::POSITION_UNIT_RAD, quantise_q),
            q_dot_rad_s: step(x.q_dot_rad_s, table::VELOCITY_UNIT_RAD_S, quantise_w),
        },
        |u| limit.map_or(u, |l| u.clamp(-l, l)),
        |_| true,
    );
    (summary.events, summary.z1_after_2tc_deg.max.unwrap_or(f64::NAN))
}

fn main() -> anyhow::Result<()> {
    let path = std::env::args().nth(1).unwrap_or_else(|| "config/dynamixel-xm540.toml".into());
    let s = Overrides::default().load(std::path::Path::new(&path))?;
    println!("{path}: {} ticks", s.ticks());
    println!("{:<44} {:>7} {:>20}", "state the law sees", "events", "max |z1| after 2Tc, °");
    for (label, q, w, sat) in [
        ("exact (the reference)", false, false, false),
        ("exact, torque saturated", false, false, true),
        ("position quantised", true, false, true),
        ("velocity quantised", false, true, true),
        ("both quantised (what the servo reports)", true, true, true),
    ] {
        let (n, z) = events(&s, q, w, sat);
        println!("{label:<44} {n:>7} {z:>20.4}");
    }
    Ok(())
}
