//! The rules a scenario must keep (SPEC §3 and the obvious physical ones), each checked
//! once at load: a value that breaks one is refused with its key, the value and the rule.

use super::*;

impl RawScenario {
    /// The reference's own rules, then the safety limits over the run: |y_d| within
    /// `safety.q_limit_rad` and |y_d'| within `safety.q_dot_limit_rad_s`.
    pub(super) fn validate_reference(&self) -> Result<Trajectory, ConfigError> {
        let invalid = |e: crate::reference::ReferenceError| ConfigError::Reference(e.to_string());
        let trajectory = self.reference.trajectory().map_err(invalid)?;
        let until = self.simulation.duration_s.max(trajectory.end_s());
        let f = &self.safety;
        trajectory
            .check_limits(0.0, until, self.simulation.sample_period_s, f.q_limit_rad, f.q_dot_limit_rad_s)
            .map_err(|e| ConfigError::Reference(e.to_string()))?;
        Ok(trajectory)
    }

    /// Every number finite, the ones that must be positive positive, the plant's signs.
    pub(super) fn validate_numbers(&self) -> Result<(), ConfigError> {
        let finite: [(&'static str, f64); 26] = [
            ("plant.mass_kg", self.plant.mass_kg),
            ("plant.length_m", self.plant.length_m),
            ("plant.friction_nm_s_rad", self.plant.friction_nm_s_rad),
            ("plant.gravity_m_s2", self.plant.gravity_m_s2),
            ("disturbance.amplitude_nm", self.disturbance.amplitude_nm),
            ("disturbance.frequency_rad_s", self.disturbance.frequency_rad_s),
            ("reference.amplitude_rad", self.reference.amplitude_rad),
            ("reference.frequency_rad_s", self.reference.frequency_rad_s),
            ("initial.q_rad", self.initial.q_rad),
            ("initial.q_dot_rad_s", self.initial.q_dot_rad_s),
            ("controller.beta", self.controller.beta),
            ("controller.tc_s", self.controller.tc_s),
            ("controller.rho", self.controller.rho),
            ("controller.epsilon1", self.controller.epsilon1),
            ("controller.epsilon2", self.controller.epsilon2),
            ("controller.r", self.controller.r),
            ("controller.zeta", self.controller.zeta),
            ("controller.theta_hat0", self.controller.theta_hat0),
            ("rbf.centre_min", self.rbf.centre_min),
            ("rbf.centre_max", self.rbf.centre_max),
            ("rbf.width", self.rbf.width),
            ("trigger.nu", self.trigger.nu),
            ("trigger.r1_nm", self.trigger.r1_nm),
            ("trigger.r_bar1_nm", self.trigger.r_bar1_nm),
            ("trigger.fixed_threshold_nm", self.trigger.fixed_threshold_nm),
            ("simulation.sample_period_s", self.simulation.sample_period_s),
        ];
        for (key, value) in finite {
            require(value.is_finite(), key, value, "must be a finite number")?;
        }
        let duration = self.simulation.duration_s;
        require(duration.is_finite(), "simulation.duration_s", duration, "must be a finite number")?;

        let positive: [(&'static str, f64, &str); 13] = [
            ("plant.mass_kg", self.plant.mass_kg, "the link mass must be > 0"),
            ("plant.length_m", self.plant.length_m, "the link length must be > 0"),
            ("controller.tc_s", self.controller.tc_s, "Tc > 0 (SPEC §3)"),
            ("controller.rho", self.controller.rho, "ρ > 0 (SPEC §3)"),
            ("controller.epsilon1", self.controller.epsilon1, "ε1 > 0 (SPEC §3)"),
            ("controller.epsilon2", self.controller.epsilon2, "ε2 > 0 (SPEC §3)"),
            ("controller.r", self.controller.r, "r > 0 (SPEC §3)"),
            ("controller.zeta", self.controller.zeta, "ζ > 0 (SPEC §3)"),
            ("trigger.r1_nm", self.trigger.r1_nm, "r1 > 0 (SPEC §3)"),
            ("trigger.fixed_threshold_nm", self.trigger.fixed_threshold_nm, "the fixed threshold m must be > 0"),
            ("rbf.width", self.rbf.width, "the RBF width η must be > 0"),
            ("simulation.sample_period_s", self.simulation.sample_period_s, "the sample period must be > 0"),
            ("simulation.duration_s", duration, "the duration must be > 0"),
        ];
        for (key, value, rule) in positive {
            require(value > 0.0, key, value, rule)?;
        }
        let p = &self.plant;
        require(p.friction_nm_s_rad >= 0.0, "plant.friction_nm_s_rad", p.friction_nm_s_rad, "friction c0 ≥ 0")?;
        require(p.gravity_m_s2 >= 0.0, "plant.gravity_m_s2", p.gravity_m_s2, "gravity g ≥ 0")?;
        Ok(())
    }

    /// The law's own rules (SPEC §3): β, θ̂(0), ν and r̄1, the RBF network.
    pub(super) fn validate_law(&self) -> Result<(), ConfigError> {
        let c = &self.controller;
        require(c.beta > 0.0 && c.beta < 1.0, "controller.beta", c.beta, "0 < β < 1 (SPEC §3)")?;
        require(c.theta_hat0 >= 0.0, "controller.theta_hat0", c.theta_hat0, "θ̂(0) ≥ 0 (Lemma 6)")?;

        let t = &self.trigger;
        require(t.nu > 0.0 && t.nu < 1.0, "trigger.nu", t.nu, "0 < ν < 1 (SPEC §3)")?;
        let bound = t.r1_nm / (1.0 - t.nu);
        if t.r_bar1_nm <= bound {
            return Err(ConfigError::Invalid {
                key: "trigger.r_bar1_nm",
                value: t.r_bar1_nm.to_string(),
                rule: format!("r̄1 > r1 / (1 − ν) = {bound} (SPEC §3)"),
            });
        }

        let r = &self.rbf;
        if r.nodes == 0 {
            return Err(ConfigError::Invalid {
                key: "rbf.nodes",
                value: "0".into(),
                rule: "the RBF network needs at least one node".into(),
            });
        }
        require(r.centre_max >= r.centre_min, "rbf.centre_max", r.centre_max, "centre_max ≥ centre_min")?;
        Ok(())
    }

    /// The disturbance's step, and the switching and dynamic rules' own values: positive
    /// whichever rule is chosen; the sampled dynamic rule's bound on h only when it is.
    pub(super) fn validate_rules(&self) -> Result<(), ConfigError> {
        let t = &self.trigger;
        for (key, value) in [
            ("trigger.switch_above_nm", t.switch_above_nm),
            ("trigger.switched_threshold_nm", t.switched_threshold_nm),
            ("trigger.dynamic_decay_per_s", t.dynamic_decay_per_s),
            ("trigger.dynamic_weight_s", t.dynamic_weight_s),
        ] {
            require(value.is_finite() && value > 0.0, key, value, "must be a positive number")?;
        }
        let d = &self.disturbance;
        require(d.step_nm.is_finite(), "disturbance.step_nm", d.step_nm, "must be a finite number")?;
        require(d.step_at_s.is_finite() && d.step_at_s >= 0.0, "disturbance.step_at_s", d.step_at_s, "must be ≥ 0 s")?;
        let eta0 = t.dynamic_eta0_nm_s;
        require(eta0.is_finite() && eta0 >= 0.0, "trigger.dynamic_eta0_nm_s", eta0, "η(0) ≥ 0 (Girard 2015)")?;
        if t.rule != TriggerRule::Dynamic {
            return Ok(());
        }
        let h = self.simulation.sample_period_s;
        let step = h * (t.dynamic_decay_per_s + 1.0 / t.dynamic_weight_s);
        require(
            step <= 1.0,
            "trigger.dynamic_weight_s",
            t.dynamic_weight_s,
            &format!(
                "h (λ + 1/θ) ≤ 1 keeps the sampled η ≥ 0; with h = {h} s and λ = {} 1/s it is {step}",
                t.dynamic_decay_per_s
            ),
        )
    }

    /// Magnitudes the integrator and the law can carry, and Tc against the period.
    pub(super) fn validate_magnitudes(&self) -> Result<(), ConfigError> {
        // Magnitudes the integrator and the law can carry without overflow: the products
        // of these (I = 4/3 m l², g1 = 1/I, the gains ~ 1/Tc, θ̂ Sn) must stay finite.
        let ranges: [(&'static str, f64, f64, f64); 8] = [
            ("plant.mass_kg", self.plant.mass_kg, 1e-6, 1e4),
            ("plant.length_m", self.plant.length_m, 1e-4, 1e2),
            ("plant.friction_nm_s_rad", self.plant.friction_nm_s_rad, 0.0, 1e6),
            ("plant.gravity_m_s2", self.plant.gravity_m_s2, 0.0, 1e3),
            ("controller.theta_hat0", self.controller.theta_hat0, 0.0, 1e6),
            ("initial.q_rad", self.initial.q_rad, -1e3, 1e3),
            ("initial.q_dot_rad_s", self.initial.q_dot_rad_s, -1e4, 1e4),
            ("simulation.sample_period_s", self.simulation.sample_period_s, 1e-5, 10.0),
        ];
        for (key, value, lo, hi) in ranges {
            require((lo..=hi).contains(&value), key, value, &format!("must be within [{lo:e}, {hi:e}]"))?;
        }
        let h = self.simulation.sample_period_s;
        require(
            self.controller.tc_s >= 10.0 * h,
            "controller.tc_s",
            self.controller.tc_s,
            &format!("Tc ≥ 10 sample periods ({}) s: the predefined-time gains grow as 1/Tc, and a sampled law with Tc near h diverges", 10.0 * h),
        )?;
        let inertia = self.plant.inertia_kg_m2();
        require(
            inertia.is_finite() && inertia >= 1e-12,
            "plant.length_m",
            self.plant.length_m,
            "the inertia 4/3 m l² must be ≥ 1e-12 kg·m²",
        )?;
        Ok(())
    }

    /// The sub-steps, and the run's ticks: a whole number of periods, within the bound.
    pub(super) fn validate_ticks(&self) -> Result<u64, ConfigError> {
        let s = &self.simulation;
        if s.rk4_substeps == 0 {
            return Err(ConfigError::Invalid {
                key: "simulation.rk4_substeps",
                value: "0".into(),
                rule: "at least one RK4 sub-step per sample".into(),
            });
        }
        let exact = s.duration_s / s.sample_period_s;
        let ticks_f = exact.round();
        if !(1.0..=MAX_TICKS as f64).contains(&ticks_f) {
            return Err(ConfigError::Invalid {
                key: "simulation.duration_s",
                value: s.duration_s.to_string(),
                rule: format!("duration / sample period must give between 1 and {MAX_TICKS} ticks (gives {ticks_f})"),
            });
        }
        // A duration that is not a whole number of periods would be rounded silently.
        if (exact - ticks_f).abs() > 1e-6 {
            return Err(ConfigError::Invalid {
                key: "simulation.duration_s",
                value: s.duration_s.to_string(),
                rule: format!(
                    "must be a whole number of sample periods ({} s); {exact} periods is not",
                    s.sample_period_s
                ),
            });
        }
        Ok(ticks_f as u64)
    }

    /// The `[safety]` rules: every bound positive, finite and within its documented
    /// maximum, the run's start inside the limits it is held to.
    pub(super) fn validate_safety(&self, h: f64) -> Result<(), ConfigError> {
        let f = &self.safety;
        for (key, value) in [
            ("safety.stall_s", f.stall_s),
            ("safety.q_limit_rad", f.q_limit_rad),
            ("safety.q_dot_limit_rad_s", f.q_dot_limit_rad_s),
        ] {
            require(value.is_finite() && value > 0.0, key, value, "must be a positive number")?;
        }
        require(
            f.stall_s >= 2.0 * h,
            "safety.stall_s",
            f.stall_s,
            "the stall bound must be at least 2 sample periods",
        )?;
        let max_stall = MAX_STALL_S.max(10.0 * h);
        require(
            f.stall_s <= max_stall,
            "safety.stall_s",
            f.stall_s,
            &format!("the stall bound is at most {max_stall} s (1 s, or 10 sample periods when longer): a longer silence is not a control loop"),
        )?;
        require(f.hold_s.is_finite() && f.hold_s >= 0.0, "safety.hold_s", f.hold_s, "must be ≥ 0 s")?;
        require(
            f.hold_s <= MAX_HOLD_S,
            "safety.hold_s",
            f.hold_s,
            &format!("the last torque is held at most {MAX_HOLD_S} s after a fault before the safe torque"),
        )?;
        // The hold must end inside the run. The stall bound is not held to the run: the
        // default 20 ms must not refuse a 10-tick run; its maximum bounds it instead.
        let duration = self.simulation.duration_s;
        require(
            f.hold_s <= duration,
            "safety.hold_s",
            f.hold_s,
            &format!("must be within the run (simulation.duration_s = {duration} s)"),
        )?;
        require(
            f.restart_wait_s.is_finite() && (0.0..=3600.0).contains(&f.restart_wait_s),
            "safety.restart_wait_s",
            f.restart_wait_s,
            "must be between 0 (no restart) and 3600 s",
        )?;
        require(f.safe_torque_nm.is_finite(), "safety.safe_torque_nm", f.safe_torque_nm, "must be a finite number")?;
        validate_torque_limit(f)?;
        require(
            self.initial.q_rad.abs() < f.q_limit_rad,
            "initial.q_rad",
            self.initial.q_rad,
            "the initial angle must be inside safety.q_limit_rad",
        )?;
        require(
            self.initial.q_dot_rad_s.abs() < f.q_dot_limit_rad_s,
            "initial.q_dot_rad_s",
            self.initial.q_dot_rad_s,
            "the initial velocity must be inside safety.q_dot_limit_rad_s",
        )?;
        if f.max_rejects == 0 {
            return Err(ConfigError::Invalid {
                key: "safety.max_rejects",
                value: "0".into(),
                rule: "at least 1 rejected sample before the safe action".into(),
            });
        }
        Ok(())
    }
}

/// `safety.torque_limit_nm`: absent, or inside its range with the safe torque within it.
fn validate_torque_limit(f: &SafetyParams) -> Result<(), ConfigError> {
    if let Some(limit) = f.torque_limit_nm {
        let (lo, hi) = TORQUE_LIMIT_RANGE_NM;
        require(
            limit.is_finite() && limit > 0.0,
            "safety.torque_limit_nm",
            limit,
            "must be a positive number (omit it for no limit)",
        )?;
        require(
            (lo..=hi).contains(&limit),
            "safety.torque_limit_nm",
            limit,
            &format!("must be within [{lo:e}, {hi:e}] N·m (omit it for no limit)"),
        )?;
        require(
            f.safe_torque_nm.abs() <= limit,
            "safety.safe_torque_nm",
            f.safe_torque_nm,
            "the safe torque must be within the torque limit",
        )?;
    }
    Ok(())
}
