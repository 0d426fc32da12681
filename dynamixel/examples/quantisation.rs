//! What the servo's resolution does to the trigger, in-process and without timing: the
//! reference loop (arm, law, gate) with the state the servo would report, position in
//! 4096 pulses a revolution and velocity in 0.229 rev/min steps, and the torque
//! saturated at the scenario's limit. Prints the events of each variant.
//!
//! `cargo run --release -p dynamixel --example quantisation -- config/dynamixel-xm540.toml`

use controller::Controller;
use dynamixel::table;
use gate::Gate;
use plant::Arm;
use protocol::{Overrides, Scenario};

fn events(s: &Scenario, quantise_q: bool, quantise_w: bool, saturate: bool) -> (u64, f64) {
    let mut arm = Arm::new(s);
    let mut ctrl = Controller::new(s);
    let mut gate = Gate::new(s);
    let limit = s.safety().torque_limit_nm.filter(|_| saturate);
    let (mut n, mut u) = (0u64, 0.0);
    let mut z1_late = 0.0f64;
    for k in 0..s.ticks() {
        let t = s.time_of_tick(k);
        let x = arm.state();
        let q =
            if quantise_q { (x.q_rad / table::POSITION_UNIT_RAD).round() * table::POSITION_UNIT_RAD } else { x.q_rad };
        let w = if quantise_w {
            (x.q_dot_rad_s / table::VELOCITY_UNIT_RAD_S).round() * table::VELOCITY_UNIT_RAD_S
        } else {
            x.q_dot_rad_s
        };
        let c = ctrl.step(t, q, w);
        let d = gate.decide(c.psi_nm);
        if d.event {
            n += 1;
            u = limit.map_or(d.u_nm, |l| d.u_nm.clamp(-l, l));
        }
        if t >= 2.0 * s.controller().tc_s {
            z1_late = z1_late.max(c.z1_rad.abs());
        }
        arm.step(t, s.h_s(), u);
    }
    (n, z1_late.to_degrees())
}

fn main() -> anyhow::Result<()> {
    let path = std::env::args().nth(1).unwrap_or_else(|| "config/dynamixel-xm540.toml".into());
    let s = Scenario::load(std::path::Path::new(&path), &Overrides::default())?;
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
