//! The rules a configuration must satisfy, each refusal naming the key, its value and the rule.

use crate::{Config, ConfigError, PlantConfig, Reference, Sinusoid};
use std::collections::BTreeMap;

fn err(key: &str, value: impl std::fmt::Display, rule: &str) -> ConfigError {
    ConfigError { key: key.to_string(), value: value.to_string(), rule: rule.to_string() }
}

fn finite(key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() { Ok(()) } else { Err(err(key, v, "must be a finite number")) }
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    finite(key, v)?;
    if v > 0.0 { Ok(()) } else { Err(err(key, v, "must be > 0")) }
}

fn sinusoid(key: &str, s: &Sinusoid) -> Result<(), ConfigError> {
    finite(&format!("{key}.amplitude"), s.amplitude)?;
    finite(&format!("{key}.phase_rad"), s.phase_rad)?;
    finite(&format!("{key}.freq_rad_s"), s.freq_rad_s)?;
    if s.freq_rad_s < 0.0 {
        return Err(err(&format!("{key}.freq_rad_s"), s.freq_rad_s, "must be >= 0"));
    }
    Ok(())
}

fn reference(key: &str, r: &Reference) -> Result<(), ConfigError> {
    match *r {
        Reference::Constant { value_rad } => finite(&format!("{key}.value_rad"), value_rad),
        Reference::SmoothStep { from_rad, to_rad, start_s, duration_s } => {
            finite(&format!("{key}.from_rad"), from_rad)?;
            finite(&format!("{key}.to_rad"), to_rad)?;
            finite(&format!("{key}.start_s"), start_s)?;
            positive(&format!("{key}.duration_s"), duration_s)
        }
        Reference::Sine { offset_rad, amplitude_rad, freq_rad_s, phase_rad } => {
            finite(&format!("{key}.offset_rad"), offset_rad)?;
            finite(&format!("{key}.amplitude_rad"), amplitude_rad)?;
            finite(&format!("{key}.phase_rad"), phase_rad)?;
            finite(&format!("{key}.freq_rad_s"), freq_rad_s)
        }
    }
}

fn spd(key: &str, q: &[[f64; 2]; 2]) -> Result<(), ConfigError> {
    for (i, row) in q.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            finite(&format!("{key}[{i}][{j}]"), *v)?;
        }
    }
    let shown = format!("{q:?}");
    if (q[0][1] - q[1][0]).abs() > 1e-12 * (q[0][1].abs() + q[1][0].abs()).max(1.0) {
        return Err(err(key, shown, "must be symmetric"));
    }
    if !(q[0][0] > 0.0 && q[0][0] * q[1][1] - q[0][1] * q[1][0] > 0.0) {
        return Err(err(key, shown, "must be positive definite"));
    }
    Ok(())
}

/// The physical parameters of `table` (`plant`, or `truth` after its overlay).
fn plant(table: &str, p: &PlantConfig) -> Result<(), ConfigError> {
    for (name, v) in [
        ("m1_kg", p.m1_kg),
        ("m2_kg", p.m2_kg),
        ("r1_m", p.r1_m),
        ("r2_m", p.r2_m),
        ("g_m_s2", p.g_m_s2),
        ("n_gear", p.n_gear),
        ("kt_nm_per_a", p.kt_nm_per_a),
        ("j_kg_m2", p.j_kg_m2),
        ("ja_kg_m2", p.ja_kg_m2),
        ("jb_kg_m2", p.jb_kg_m2),
        ("n_tilde", p.n_tilde),
        ("ph_m", p.ph_m),
        ("km_nm_per_a", p.km_nm_per_a),
        ("eta", p.eta),
        ("ldt_m", p.ldt_m),
        ("la_m", p.la_m),
    ] {
        positive(&format!("{table}.{name}"), v)?;
    }
    for (name, v) in [
        ("ke_v_s_per_rad", p.ke_v_s_per_rad),
        ("bm_nm_s_per_rad", p.bm_nm_s_per_rad),
        ("ba_nm_s_per_rad", p.ba_nm_s_per_rad),
        ("bb_nm_s_per_rad", p.bb_nm_s_per_rad),
    ] {
        finite(&format!("{table}.{name}"), v)?;
        if v < 0.0 {
            return Err(err(&format!("{table}.{name}"), v, "must be >= 0"));
        }
    }
    finite(&format!("{table}.a0_rad"), p.a0_rad)?;
    if p.eta > 1.0 {
        return Err(err(&format!("{table}.eta"), p.eta, "a transmission efficiency must be in (0, 1]"));
    }
    Ok(())
}

/// `[plant]` with the `[truth]` keys put over it; a key that is not a physical (f64) parameter of `[plant]`
/// is refused naming it.
pub(crate) fn overlay(p: &PlantConfig, truth: &BTreeMap<String, f64>) -> Result<PlantConfig, ConfigError> {
    if truth.is_empty() {
        return Ok(p.clone());
    }
    let mut table = toml::Table::try_from(p).map_err(|e| err("plant", "", &e.to_string()))?;
    for (key, v) in truth {
        match table.get(key) {
            Some(toml::Value::Float(_)) => {
                finite(&format!("truth.{key}"), *v)?;
                table.insert(key.clone(), toml::Value::Float(*v));
            }
            _ => {
                return Err(err(
                    &format!("truth.{key}"),
                    v,
                    "unknown key: [truth] takes the physical parameters of [plant] (m1_kg, m2_kg, ..., bb_nm_s_per_rad)",
                ));
            }
        }
    }
    table.try_into().map_err(|e: toml::de::Error| err("truth", "", &e.to_string()))
}

fn probability(key: &str, v: f64) -> Result<(), ConfigError> {
    finite(key, v)?;
    if (0.0..=1.0).contains(&v) { Ok(()) } else { Err(err(key, v, "a probability must be in [0, 1]")) }
}

fn non_negative(key: &str, v: f64) -> Result<(), ConfigError> {
    finite(key, v)?;
    if v >= 0.0 { Ok(()) } else { Err(err(key, v, "must be >= 0")) }
}

fn timing(t: &crate::TimingConfig) -> Result<(), ConfigError> {
    probability("scenario.timing.drop_state_prob", t.drop_state_prob)?;
    probability("scenario.timing.late_command_prob", t.late_command_prob)?;
    probability("scenario.timing.stall_prob", t.stall_prob)?;
    let [lo, hi] = t.stall_periods;
    if lo == 0 || lo > hi {
        return Err(err(
            "scenario.timing.stall_periods",
            format!("[{lo}, {hi}]"),
            "must be [min, max] with 1 <= min <= max",
        ));
    }
    Ok(())
}

fn sensor(s: &crate::SensorConfig) -> Result<(), ConfigError> {
    non_negative("scenario.sensor.angle_quantum_rad", s.angle_quantum_rad)?;
    non_negative("scenario.sensor.angle_noise_rad", s.angle_noise_rad)?;
    non_negative("scenario.sensor.rate_noise_rad_s", s.rate_noise_rad_s)
}

/// `[controller.arc_sat]` and `controller.reference_shaping`.
fn arc_sat(k: &crate::ControllerConfig) -> Result<(), ConfigError> {
    let a = &k.arc_sat;
    for i in 0..2 {
        positive(&format!("controller.arc_sat.lambda_per_s[{i}]"), a.lambda_per_s[i])?;
        positive(&format!("controller.arc_sat.k_s_per_s[{i}]"), a.k_s_per_s[i])?;
        // Only arc-sat runs this feedback, so only arc-sat ties it to the cap (a live cap change of another law
        // must meet the envelope, not a rule of a law it does not run).
        if k.law == crate::Law::ArcSat && a.k_s_per_s[i] > k.lambda_cap_per_s {
            return Err(err(
                &format!("controller.arc_sat.k_s_per_s[{i}]"),
                a.k_s_per_s[i],
                "must not exceed controller.lambda_cap_per_s (the sampled loop's rate cap)",
            ));
        }
        positive(&format!("controller.arc_sat.gamma_theta_per_s2[{i}]"), a.gamma_theta_per_s2[i])?;
        positive(&format!("controller.arc_sat.theta_max_frac[{i}]"), a.theta_max_frac[i])?;
        if a.theta_max_frac[i] >= 1.0 {
            return Err(err(
                &format!("controller.arc_sat.theta_max_frac[{i}]"),
                a.theta_max_frac[i],
                "must be < 1 (the disturbance estimate may not claim the whole actuator)",
            ));
        }
    }
    positive("controller.arc_sat.alpha_max", a.alpha_max)?;
    if k.law == crate::Law::ArcSat && a.alpha_max >= k.alpha_hat_max {
        return Err(err(
            "controller.arc_sat.alpha_max",
            a.alpha_max,
            "must be below controller.alpha_hat_max (the projection keeps alpha-hat inside the clamp)",
        ));
    }
    if k.law == crate::Law::ArcSat && k.alpha_hat0 >= a.alpha_max {
        return Err(err(
            "controller.alpha_hat0",
            k.alpha_hat0,
            "must be below controller.arc_sat.alpha_max for arc-sat",
        ));
    }
    positive("controller.arc_sat.k_alpha_per_rad", a.k_alpha_per_rad)?;
    let f = a.shaping_budget_frac;
    if !(f > 0.0 && f <= 1.0) {
        return Err(err("controller.arc_sat.shaping_budget_frac", f, "must be in (0, 1]"));
    }
    let r = a.feedback_reserve_frac;
    if !(r > 0.0 && r < 1.0) {
        return Err(err("controller.arc_sat.feedback_reserve_frac", r, "must be in (0, 1)"));
    }
    let q = a.surface_accel_frac;
    if !(q > 0.0 && q <= 1.0) {
        return Err(err("controller.arc_sat.surface_accel_frac", q, "must be in (0, 1]"));
    }
    let g = a.road_share_frac;
    if !(g > 0.0 && g <= 1.0) {
        return Err(err("controller.arc_sat.road_share_frac", g, "must be in (0, 1]"));
    }
    if k.reference_shaping == crate::ReferenceShaping::On && !matches!(k.law, crate::Law::Arc | crate::Law::ArcSat) {
        return Err(err(
            "controller.reference_shaping",
            "\"on\"",
            &format!("the trajectory generator feeds arc and arc-sat only, not {}", k.law.as_str()),
        ));
    }
    Ok(())
}

pub(crate) fn validate(c: &Config) -> Result<(), ConfigError> {
    validate_base(c)?;
    crate::live::validate_schedule(c)
}

/// Every rule but the schedule's (which applies changes and validates each result with this).
pub(crate) fn validate_base(c: &Config) -> Result<(), ConfigError> {
    validate_scenario_and_plant(c)?;
    validate_controller(c)?;
    validate_rt(c)?;
    validate_outcome_and_run(c)
}

/// `[scenario]`, `[plant]` and `[truth]`.
fn validate_scenario_and_plant(c: &Config) -> Result<(), ConfigError> {
    let s = &c.scenario;
    reference("scenario.reference1", &s.reference1)?;
    reference("scenario.reference2", &s.reference2)?;
    for i in 0..2 {
        finite(&format!("scenario.theta_hat0_rad[{i}]"), s.theta_hat0_rad[i])?;
        finite(&format!("scenario.theta_hat_dot0_rad_s[{i}]"), s.theta_hat_dot0_rad_s[i])?;
    }
    let u = &s.uncertainty;
    for (name, p) in [
        ("j_rel", &u.j_rel),
        ("bm_rel", &u.bm_rel),
        ("ba_rel", &u.ba_rel),
        ("bb_rel", &u.bb_rel),
        ("dt_nm", &u.dt_nm),
        ("d1_nm", &u.d1_nm),
        ("d2_nm", &u.d2_nm),
        ("ft_nm", &u.ft_nm),
    ] {
        sinusoid(&format!("scenario.uncertainty.{name}"), p)?;
    }
    for (name, p) in [("j_rel", &u.j_rel), ("bm_rel", &u.bm_rel), ("ba_rel", &u.ba_rel), ("bb_rel", &u.bb_rel)] {
        if p.enabled && p.amplitude.abs() >= 1.0 {
            return Err(err(
                &format!("scenario.uncertainty.{name}.amplitude"),
                p.amplitude,
                "a relative variation must stay below 1 in magnitude (the parameter must stay positive)",
            ));
        }
    }
    sinusoid("scenario.road1", &s.road1)?;
    sinusoid("scenario.road2", &s.road2)?;

    plant("plant", &c.plant)?;
    if c.plant.watchdog_periods == 0 {
        return Err(err("plant.watchdog_periods", 0, "must be >= 1"));
    }
    let truth = overlay(&c.plant, &c.truth)?;
    plant("truth", &truth)?;
    timing(&s.timing)?;
    sensor(&s.sensor)?;
    Ok(())
}

/// `[controller]`: the gains, the design (Lyapunov, Q), the cap against the delay, the limits, arc-sat's keys.
fn validate_controller(c: &Config) -> Result<(), ConfigError> {
    let k = &c.controller;
    positive("controller.gamma", k.gamma)?;
    positive("controller.k1", k.k1)?;
    positive("controller.k2", k.k2)?;
    finite("controller.alpha_hat0", k.alpha_hat0)?;
    if k.alpha_hat0 < 0.0 {
        return Err(err("controller.alpha_hat0", k.alpha_hat0, "must be >= 0 (alpha-hat estimates a bound)"));
    }
    positive("controller.alpha_hat_max", k.alpha_hat_max)?;
    if k.alpha_hat_max <= k.alpha_hat0 {
        return Err(err("controller.alpha_hat_max", k.alpha_hat_max, "must exceed controller.alpha_hat0"));
    }
    for i in 0..2 {
        let (a, b) = (k.a[i], k.b[i]);
        finite(&format!("controller.a[{i}]"), a)?;
        finite(&format!("controller.b[{i}]"), b)?;
        if !(a > 0.0 && b > 0.0) {
            return Err(err(
                &format!("controller.a[{i}], controller.b[{i}]"),
                format!("({a}, {b})"),
                "A = [0 1; -a -b] must be Hurwitz, which needs a > 0 and b > 0 \
                 (the paper's printed a1 = 0, b1 = -1 is not: see docs/design.md section 2)",
            ));
        }
    }
    spd("controller.q1", &k.q1)?;
    spd("controller.q2", &k.q2)?;
    positive("controller.lambda_cap_per_s", k.lambda_cap_per_s)?;
    let lambda_t = k.lambda_cap_per_s * c.rt.period_s();
    // The bound follows the delay from a state to its command (rt.timing): 1 period under next-period timing.
    let delay = c.rt.command_delay_frac();
    let max_lambda_t = crate::delay::max_stable_cap_product(delay).unwrap_or(1.0);
    if lambda_t >= max_lambda_t {
        let why = match c.rt.timing {
            crate::CommandTiming::NextPeriod => "with the one-sample delay of the real-time loop".to_string(),
            crate::CommandTiming::SamePeriod => format!("with the command {delay} of a period after its state"),
        };
        return Err(err(
            "controller.lambda_cap_per_s",
            k.lambda_cap_per_s,
            &format!(
                "lambda_cap * T = {lambda_t} must be < {max_lambda_t}: {why} the sampled boundary layer is \
                 unstable beyond that (docs/design.md section 3)"
            ),
        ));
    }
    positive("controller.um_max_v", k.um_max_v)?;
    positive("controller.uc_max_v", k.uc_max_v)?;
    for i in 0..4 {
        positive(&format!("controller.lqr_q_diag[{i}]"), k.lqr_q_diag[i])?;
    }
    for i in 0..2 {
        positive(&format!("controller.lqr_r_diag[{i}]"), k.lqr_r_diag[i])?;
    }
    if k.watchdog_periods == 0 {
        return Err(err("controller.watchdog_periods", 0, "must be >= 1"));
    }
    positive("controller.max_abs_angle_rad", k.max_abs_angle_rad)?;
    positive("controller.max_abs_rate_rad_s", k.max_abs_rate_rad_s)?;
    arc_sat(k)?;
    Ok(())
}

/// `[rt]`: the period, both timings' keys, priorities, the IPC directory, the operator group, the prefix.
fn validate_rt(c: &Config) -> Result<(), ConfigError> {
    let r = &c.rt;
    if r.period_ns == 0 || !r.period_ns.is_multiple_of(1000) {
        return Err(err("rt.period_ns", r.period_ns, "must be a positive whole number of microseconds"));
    }
    if r.period_ns < 100_000 {
        return Err(err("rt.period_ns", r.period_ns, "must be >= 100000 (100 us): this VM cannot hold a faster loop"));
    }
    if !(r.same_period_delay_frac > 0.0 && r.same_period_delay_frac < 1.0) {
        return Err(err("rt.same_period_delay_frac", r.same_period_delay_frac, "must be in (0, 1)"));
    }
    if !(r.same_period_deadline_frac > r.same_period_delay_frac && r.same_period_deadline_frac < 1.0) {
        return Err(err(
            "rt.same_period_deadline_frac",
            r.same_period_deadline_frac,
            "must be in (rt.same_period_delay_frac, 1): the modelled delay falls before the deadline",
        ));
    }
    // The controller polls from t_k - lead to at most the deadline; the next wake-up must come after that.
    let deadline_ns = (r.same_period_deadline_frac * r.period_ns as f64) as u64;
    if r.same_period_lead_ns == 0 || r.same_period_lead_ns.saturating_add(deadline_ns) >= r.period_ns {
        return Err(err(
            "rt.same_period_lead_ns",
            r.same_period_lead_ns,
            &format!(
                "must be in (0, rt.period_ns - rt.same_period_deadline_frac T) = (0, {}): the controller's poll \
                 for state k ends by the deadline, before its wake-up for state k + 1",
                r.period_ns.saturating_sub(deadline_ns)
            ),
        ));
    }
    if r.phase_ns == 0 || r.phase_ns >= r.period_ns {
        return Err(err("rt.phase_ns", r.phase_ns, "must be in (0, rt.period_ns)"));
    }
    for (name, prio) in [("controller_priority", r.controller_priority), ("plant_priority", r.plant_priority)] {
        if !(1..=99).contains(&prio) {
            return Err(err(&format!("rt.{name}"), prio, "a SCHED_FIFO priority must be in 1..=99"));
        }
    }
    if r.plant_priority >= r.controller_priority {
        return Err(err("rt.plant_priority", r.plant_priority, "must be below rt.controller_priority"));
    }
    if !r.ipc_root_dir.is_empty() && !r.ipc_root_dir.starts_with('/') {
        return Err(err(
            "rt.ipc_root_dir",
            format!("{:?}", r.ipc_root_dir),
            "must be an absolute path (or empty for iceoryx2's default)",
        ));
    }
    // The group itself is looked up where the controller runs (it starts only if it exists there).
    let g = &r.operator_group;
    let named_well =
        g.len() <= 32 && g.chars().all(|ch| ch.is_ascii_alphanumeric() || "-_.".contains(ch)) && !g.starts_with('-');
    if !named_well {
        return Err(err(
            "rt.operator_group",
            format!("{g:?}"),
            "must be empty, a group name ([A-Za-z0-9-_.], at most 32, not starting with -) or a numeric gid",
        ));
    }
    if r.service_prefix.is_empty()
        || !r.service_prefix.chars().all(|ch| ch.is_ascii_alphanumeric() || "-_./".contains(ch))
    {
        return Err(err("rt.service_prefix", format!("{:?}", r.service_prefix), "must be non-empty [A-Za-z0-9-_./]"));
    }

    crate::envelope::validate(&c.envelope)?;
    Ok(())
}

/// `[outcome]` and `[run]`.
fn validate_outcome_and_run(c: &Config) -> Result<(), ConfigError> {
    let o = &c.outcome;
    finite("outcome.settle_s", o.settle_s)?;
    if o.settle_s < 0.0 {
        return Err(err("outcome.settle_s", o.settle_s, "must be >= 0"));
    }
    positive("outcome.bound_rad", o.bound_rad)?;

    let run = &c.run;
    positive("run.duration_s", run.duration_s)?;
    if run.out_dir.is_empty() {
        return Err(err("run.out_dir", "\"\"", "must not be empty"));
    }
    if run.trace_decimate == 0 {
        return Err(err("run.trace_decimate", 0, "must be at least 1 (1 keeps every cycle)"));
    }
    if run.trace_rotate_kib.checked_mul(1024).is_none() {
        return Err(err("run.trace_rotate_kib", run.trace_rotate_kib, "is too large (over 2^54 KiB)"));
    }
    finite("run.trace_rotate_s", run.trace_rotate_s)?;
    if run.trace_rotate_s < 0.0 {
        return Err(err("run.trace_rotate_s", run.trace_rotate_s, "must be >= 0 (0 = no time bound)"));
    }
    if run.trace_rotate_s > 0.0 && run.trace_rotate_s * 1e9 < c.rt.period_ns as f64 {
        return Err(err(
            "run.trace_rotate_s",
            run.trace_rotate_s,
            &format!("must be 0 (off) or at least one period (rt.period_ns = {} ns)", c.rt.period_ns),
        ));
    }
    if run.trace_keep_segments > 0 && !run.trace_rotates() {
        return Err(err(
            "run.trace_keep_segments",
            run.trace_keep_segments,
            "needs rotation: set run.trace_rotate_kib or run.trace_rotate_s too (0 keeps every segment)",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::Config;

    fn refused(toml: &str) -> crate::ConfigError {
        Config::from_toml_str(toml).expect_err("should be refused")
    }

    #[test]
    fn defaults_are_valid_and_round_trip() {
        let c = Config::default();
        c.validate().unwrap();
        let back = Config::from_toml_str(&c.to_toml_string()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn empty_file_is_the_defaults() {
        assert_eq!(Config::from_toml_str("").unwrap(), Config::default());
    }

    #[test]
    fn operator_group_is_a_name_or_a_gid() {
        for ok in ["", "turret-ops", "4300", "ops_1.x"] {
            Config::from_toml_str(&format!("[rt]\noperator_group = \"{ok}\"\n")).unwrap();
        }
        for bad in ["-ops", "a b", "ops:x", &"g".repeat(33)] {
            let e = refused(&format!("[rt]\noperator_group = \"{bad}\"\n"));
            assert_eq!(e.key, "rt.operator_group", "{e}");
        }
    }

    #[test]
    fn unknown_key_is_named() {
        let e = refused("[controller]\ngama = 3\n");
        assert_eq!((e.key.as_str(), e.value.as_str()), ("controller.gama", "3"), "{e}");
        assert!(e.rule.contains("unknown field") && !e.to_string().contains('\n'), "{e}");
    }

    #[test]
    fn wrong_type_is_named() {
        let e = refused("[controller]\ngamma = \"big\"\n");
        assert_eq!(e.key, "controller.gamma", "{e}");
        assert!(e.rule.contains("invalid type") && !e.to_string().contains('\n'), "{e}");
    }

    #[test]
    fn the_plan_may_use_the_whole_limit_and_no_more() {
        let set = |f: &str| format!("[controller.arc_sat]\nshaping_budget_frac = {f}\n");
        Config::from_toml_str(&set("1.0")).unwrap();
        for bad in ["1.01", "0.0", "-0.5", "nan"] {
            let e = refused(&set(bad));
            assert_eq!(e.key, "controller.arc_sat.shaping_budget_frac", "{bad}: {e}");
            assert!(e.to_string().contains("(0, 1]"), "{e}");
        }
    }

    #[test]
    fn lambda_cap_beyond_delay_rule_is_refused() {
        let e = refused("[controller]\nlambda_cap_per_s = 1000.0\n");
        assert_eq!(e.key, "controller.lambda_cap_per_s");
        assert!(e.rule.contains("< 1"), "{e}");
        // The same cap is fine at a faster rate.
        Config::from_toml_str("[controller]\nlambda_cap_per_s = 1000.0\n[rt]\nperiod_ns = 500000\nphase_ns = 250000\n")
            .unwrap();
    }

    #[test]
    fn the_cap_rule_follows_the_command_delay() {
        // lambda_cap T = 1.5: unstable one period late, stable 1 % of a period late (bound 2.04).
        let e = refused("[controller]\nlambda_cap_per_s = 1500.0\n");
        assert!(e.rule.contains("< 1:"), "{e}");
        let c =
            Config::from_toml_str("[controller]\nlambda_cap_per_s = 1500.0\n[rt]\ntiming = \"same-period\"\n").unwrap();
        assert_eq!(c.rt.command_delay_frac(), 0.01);
        let e = refused("[controller]\nlambda_cap_per_s = 2100.0\n[rt]\ntiming = \"same-period\"\n");
        assert!(e.rule.contains("< 2.04") && e.rule.contains("0.01 of a period"), "{e}");
        for bad in ["0.0", "1.0", "-0.5", "nan"] {
            let e = refused(&format!("[rt]\nsame_period_delay_frac = {bad}\n"));
            assert_eq!(e.key, "rt.same_period_delay_frac", "{bad}: {e}");
        }
        for (bad, key) in [
            ("same_period_deadline_frac = 0.005", "rt.same_period_deadline_frac"),
            ("same_period_deadline_frac = 1.0", "rt.same_period_deadline_frac"),
            ("same_period_lead_ns = 0", "rt.same_period_lead_ns"),
            ("same_period_lead_ns = 500000", "rt.same_period_lead_ns"),
        ] {
            let e = refused(&format!("[rt]\n{bad}\n"));
            assert_eq!(e.key, key, "{bad}: {e}");
        }
        Config::from_toml_str("[rt]\nsame_period_deadline_frac = 0.8\nsame_period_lead_ns = 199000\n").unwrap();
        let e = refused("[rt]\ntiming = \"this-period\"\n");
        assert!(e.to_string().contains("timing"), "{e}");
    }

    #[test]
    fn printed_non_hurwitz_choice_is_refused() {
        let e = refused("[controller]\na = [0.0, 1.0]\nb = [-1.0, 2.0]\n");
        assert!(e.key.contains("controller.a[0]"), "{e}");
        assert!(e.rule.contains("Hurwitz"), "{e}");
    }

    #[test]
    fn period_must_be_whole_microseconds() {
        let e = refused("[rt]\nperiod_ns = 1000500\n");
        assert_eq!(e.key, "rt.period_ns");
    }

    #[test]
    fn priority_out_of_range_is_refused() {
        let e = refused("[rt]\ncontroller_priority = 120\n");
        assert_eq!(e.key, "rt.controller_priority");
    }

    #[test]
    fn non_positive_duration_is_refused() {
        assert_eq!(refused("[run]\nduration_s = 0.0\n").key, "run.duration_s");
        assert_eq!(refused("[run]\nduration_s = -3.0\n").key, "run.duration_s");
        assert_eq!(refused("[run]\ntrace_decimate = 0\n").key, "run.trace_decimate");
        for (toml, key) in [
            ("[run]\ntrace_rotate_kib = 18014398509481984\n", "run.trace_rotate_kib"),
            ("[run]\ntrace_rotate_s = -1.0\n", "run.trace_rotate_s"),
            ("[run]\ntrace_rotate_s = nan\n", "run.trace_rotate_s"),
            ("[run]\ntrace_rotate_s = 1e-4\n", "run.trace_rotate_s"),
            ("[run]\ntrace_keep_segments = 3\n", "run.trace_keep_segments"),
            ("[run]\ntrace_rotate_kib = -1\n", "run.trace_rotate_kib"),
        ] {
            let e = refused(toml);
            assert_eq!(e.key, key, "{toml}: {e}");
            assert!(e.to_string().contains(key), "{e}");
        }
        for ok in [
            "[run]\ntrace_rotate_kib = 65536\ntrace_keep_segments = 24\n",
            "[run]\ntrace_rotate_s = 3600.0\ntrace_keep_segments = 168\ntrace_decimate = 10\n",
        ] {
            Config::from_toml_str(ok).unwrap_or_else(|e| panic!("{ok}: {e}"));
        }
    }

    #[test]
    fn non_spd_q_is_refused() {
        assert_eq!(refused("[controller]\nq1 = [[1.0, 2.0], [2.0, 1.0]]\n").key, "controller.q1");
    }

    #[test]
    fn reference_kinds_parse() {
        let c = Config::from_toml_str(
            "[scenario.reference1]\nkind = \"smooth-step\"\nfrom_rad = 0.0\nto_rad = 1.0\nstart_s = 0.0\nduration_s = 2.0\n\
             [scenario.reference2]\nkind = \"sine\"\noffset_rad = 1.0\namplitude_rad = 0.5\nfreq_rad_s = 2.0\n",
        )
        .unwrap();
        assert!(matches!(c.scenario.reference1, crate::Reference::SmoothStep { .. }));
        assert!(matches!(c.scenario.reference2, crate::Reference::Sine { .. }));
    }

    #[test]
    fn truth_overlays_the_plant_and_is_printed() {
        let c = Config::from_toml_str("[truth]\nm1_kg = 6760.0\nm2_kg = 1670.52\n").unwrap();
        let t = c.truth_plant();
        assert_eq!((t.m1_kg, t.m2_kg, t.r1_m), (6760.0, 1670.52, c.plant.r1_m));
        assert_eq!(c.plant, crate::PlantConfig::default(), "the nominal model keeps [plant]");
        let text = c.to_toml_string();
        assert!(text.contains("[truth]") && text.contains("m1_kg = 6760.0"), "{text}");
        assert_eq!(Config::from_toml_str(&text).unwrap(), c);
        assert_eq!(Config::default().truth_plant(), crate::PlantConfig::default());
    }

    #[test]
    fn bad_truth_keys_and_values_are_refused() {
        let e = refused("[truth]\nm3_kg = 1.0\n");
        assert_eq!(e.key, "truth.m3_kg", "{e}");
        assert!(e.rule.contains("[truth] takes"), "{e}");
        assert_eq!(refused("[truth]\nwatchdog_periods = 3.0\n").key, "truth.watchdog_periods");
        let e = refused("[truth]\nm2_kg = -5.0\n");
        assert_eq!((e.key.as_str(), e.rule.as_str()), ("truth.m2_kg", "must be > 0"), "{e}");
        assert_eq!(refused("[truth]\neta = 1.5\n").key, "truth.eta");
        assert_eq!(refused("[truth]\nm1_kg = \"heavy\"\n").key, "truth.m1_kg");
    }

    #[test]
    fn timing_and_sensor_rules() {
        assert_eq!(refused("[scenario.timing]\ndrop_state_prob = -0.1\n").key, "scenario.timing.drop_state_prob");
        assert_eq!(refused("[scenario.timing]\nstall_prob = 1.5\n").key, "scenario.timing.stall_prob");
        assert_eq!(refused("[scenario.timing]\nstall_periods = [5, 2]\n").key, "scenario.timing.stall_periods");
        assert_eq!(refused("[scenario.sensor]\nrate_noise_rad_s = -1.0\n").key, "scenario.sensor.rate_noise_rad_s");
        let c = Config::from_toml_str("[scenario.timing]\nseed = 3\nlate_command_prob = 0.01\n").unwrap();
        assert!(c.scenario.timing.enabled() && !c.scenario.sensor.enabled());
        assert_eq!(
            Config::from_toml_str("[controller]\nalpha_hat_under_saturation = \"freeze\"\n")
                .unwrap()
                .controller
                .alpha_hat_under_saturation,
            crate::AlphaHatUnderSaturation::Freeze
        );
    }
}
