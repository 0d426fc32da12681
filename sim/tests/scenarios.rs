//! A property over scenario values: validation and the launcher's check never panic, a
//! scenario they reject is named with the reason, and every scenario they accept runs
//! without a non-finite value anywhere in the loop. Validation's rules alone do not get
//! there (this property found arms and gains whose sampled loop diverges inside every
//! bound), so the check also runs the reference ([`sim::check_finite`]). The `[safety]`
//! keys are drawn too: an accepted scenario's bounds lie inside their documented maxima,
//! and with a torque limit no torque the gate sends lies beyond it.

use proptest::prelude::*;
use protocol::config::{MAX_HOLD_S, MAX_STALL_S, TORQUE_LIMIT_RANGE_NM};
use protocol::RawScenario;

/// A value from a range the rules allow, or one of the values that broke runs before.
fn value(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => lo..hi,
        1 => prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(-1.0),
            Just(0.0),
            Just(1e-300),
            Just(1e200),
            Just(1e308)
        ],
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn accepted_scenarios_stay_finite(
        mass in value(1e-6, 1e4),
        length in value(1e-4, 1e2),
        friction in value(0.0, 1e3),
        tc in value(1e-3, 100.0),
        theta0 in value(0.0, 1e6),
        q0 in value(-6.0, 6.0),
        q_dot0 in value(-100.0, 100.0),
        h in value(1e-5, 1e-2),
        ticks in 1u32..400,
        nu in value(0.0, 1.0),
        r1 in value(1e-3, 5.0),
        zeta in value(1e-3, 10.0),
        stall in value(1e-3, 3.0),
        hold in value(0.0, 3.0),
        limit in prop::option::of(value(1e-4, 2e5)),
        q_dot_limit in value(1.0, 200.0),
    ) {
        let mut raw = RawScenario::default();
        raw.plant.mass_kg = mass;
        raw.plant.length_m = length;
        raw.plant.friction_nm_s_rad = friction;
        raw.controller.tc_s = tc;
        raw.controller.theta_hat0 = theta0;
        raw.controller.zeta = zeta;
        raw.initial.q_rad = q0;
        raw.initial.q_dot_rad_s = q_dot0;
        raw.simulation.sample_period_s = h;
        raw.simulation.duration_s = ticks as f64 * h;
        raw.trigger.nu = nu;
        raw.trigger.r1_nm = r1;
        raw.trigger.r_bar1_nm = r1 / (1.0 - nu.clamp(0.0, 0.99)) + 1.0;
        raw.safety.stall_s = stall;
        raw.safety.hold_s = hold;
        raw.safety.torque_limit_nm = limit;
        raw.safety.q_dot_limit_rad_s = q_dot_limit;
        let duration = raw.simulation.duration_s;
        let Ok(scenario) = raw.validate() else { return Ok(()) };
        let f = scenario.safety();
        prop_assert!(f.stall_s <= MAX_STALL_S.max(10.0 * h), "stall_s {}", f.stall_s);
        prop_assert!(f.hold_s <= MAX_HOLD_S && f.hold_s <= duration, "hold_s {}", f.hold_s);
        prop_assert!(scenario.initial().q_dot_rad_s.abs() < f.q_dot_limit_rad_s);
        if let Some(l) = f.torque_limit_nm {
            prop_assert!((TORQUE_LIMIT_RANGE_NM.0..=TORQUE_LIMIT_RANGE_NM.1).contains(&l), "torque limit {l}");
        }
        match sim::check_finite(&scenario) {
            Err(e) => {
                // The tick it names really is the first non-finite one.
                let mut k = 0u64;
                let mut first = None;
                sim::run_while(&scenario, |r| {
                    if first.is_none() && [r.x1_rad, r.x2_rad_s, r.psi_nm, r.u_nm, r.slots[2]].iter().any(|v| !v.is_finite()) {
                        first = Some(k);
                    }
                    k += 1;
                    first.is_none()
                });
                prop_assert_eq!(first, Some(e.tick));
                prop_assert!(e.to_string().contains("non-finite"));
            }
            Ok(()) => {
                let mut bad = None;
                let (mut beyond_limit, mut saturated) = (0u64, 0u64);
                let summary = sim::run(&scenario, |r| {
                    let values = [r.x1_rad, r.x2_rad_s, r.psi_nm, r.u_nm, r.slots[2], r.z1_rad, r.slots[0]];
                    if bad.is_none() && values.iter().any(|v| !v.is_finite()) {
                        bad = Some(*r);
                    }
                    if let Some(l) = f.torque_limit_nm {
                        beyond_limit += u64::from(r.u_nm.abs() > l);
                        saturated += u64::from(r.psi_nm.abs() > l);
                    }
                });
                prop_assert!(bad.is_none(), "accepted scenario went non-finite: {}\nat {:?}", scenario.to_toml(), bad);
                prop_assert_eq!(beyond_limit, 0, "a torque beyond the limit was held");
                prop_assert_eq!(summary.saturation.map(|s| s.saturated_ticks), f.torque_limit_nm.map(|_| saturated));
            }
        }
    }
}
