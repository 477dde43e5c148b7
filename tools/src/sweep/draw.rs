//! One scenario from the campaign seed and its id: a complete configuration and the values drawn for it.
//! The draw depends on nothing else (not on --jobs, the shard or the order of work), so every scenario can
//! be recomputed anywhere, and its configuration file reproduces it.

use super::feasibility::{self, Feasibility};
use super::spec::{Range, RefKind, Spec};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use turret_config::{Config, Reference, Sinusoid};

/// A drawn scenario: its configuration (with the `[controller]` defaults for the law: each law of the
/// campaign is set on a copy), the drawn values, named as the columns of `sweep.csv`, and what physics allows.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub id: u64,
    pub config: Config,
    pub values: Vec<(String, f64)>,
    pub kinds: [RefKind; 2],
    pub feasibility: Feasibility,
}

/// SplitMix64's finaliser: decorrelates (seed, id) pairs before they seed a generator, so scenario i of
/// seed s shares nothing with scenario i + 1 of seed s - 1.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

struct Drawer {
    rng: Xoshiro256PlusPlus,
    values: Vec<(String, f64)>,
}

impl Drawer {
    fn uniform(&mut self, name: &str, r: Range) -> f64 {
        // Always one draw, so a degenerate range does not shift the values after it.
        let u: f64 = self.rng.random();
        let v = r[0] + (r[1] - r[0]) * u;
        self.values.push((name.to_string(), v));
        v
    }

    fn log_uniform(&mut self, name: &str, r: Range) -> f64 {
        let u: f64 = self.rng.random();
        let v = (r[0].ln() + (r[1].ln() - r[0].ln()) * u).exp();
        self.values.push((name.to_string(), v));
        v
    }

    fn seed(&mut self) -> u64 {
        self.rng.random::<u64>() >> 1
    }
}

pub fn scenario(spec: &Spec, id: u64) -> Scenario {
    let d = &spec.draw;
    let mut dr = Drawer {
        rng: Xoshiro256PlusPlus::seed_from_u64(mix(spec.campaign.seed ^ mix(id.wrapping_add(0x9e37_79b9_7f4a_7c15)))),
        values: Vec::with_capacity(64),
    };
    let mut c = Config::default();
    c.run.duration_s = spec.campaign.duration_s;
    c.rt.timing = spec.campaign.timing;
    c.outcome = spec.outcome.clone();

    // Truth: every physical parameter of [plant], in the table's (alphabetical) order.
    let s = d.truth_rel_spread;
    let plant = toml::Table::try_from(&c.plant).unwrap_or_default();
    for (key, v) in plant {
        if let toml::Value::Float(nominal) = v {
            let f = dr.uniform(&format!("truth.{key}_rel"), [1.0 - s, 1.0 + s]);
            let mut value = nominal * f;
            if key == "eta" {
                value = value.min(1.0);
            }
            c.truth.insert(key, value);
        }
    }

    // Uncertainty profiles.
    let u = &mut c.scenario.uncertainty;
    for (name, p, relative) in [
        ("j_rel", &mut u.j_rel, true),
        ("bm_rel", &mut u.bm_rel, true),
        ("ba_rel", &mut u.ba_rel, true),
        ("bb_rel", &mut u.bb_rel, true),
        ("dt_nm", &mut u.dt_nm, false),
        ("d1_nm", &mut u.d1_nm, false),
        ("d2_nm", &mut u.d2_nm, false),
    ] {
        let a = dr.uniform(&format!("uncertainty.{name}.amplitude_scale"), d.uncertainty_amplitude_scale);
        let f = dr.uniform(&format!("uncertainty.{name}.freq_scale"), d.uncertainty_freq_scale);
        p.amplitude *= a;
        if relative {
            p.amplitude = p.amplitude.min(0.9);
        }
        p.freq_rad_s *= f;
    }

    // Road, initial angles, references.
    for (i, road) in [&mut c.scenario.road1, &mut c.scenario.road2].into_iter().enumerate() {
        let a = dr.uniform(&format!("road{}.amplitude_rad", i + 1), d.road_amplitude_rad);
        let w = dr.uniform(&format!("road{}.freq_rad_s", i + 1), d.road_freq_rad_s);
        *road = Sinusoid::new(a, w);
    }
    for i in 0..2 {
        c.scenario.theta_hat0_rad[i] = dr.uniform(&format!("theta_hat0_{}_rad", i + 1), d.theta_hat0_rad);
    }
    let mut kinds = [RefKind::Constant; 2];
    for i in 0..2 {
        let n = d.reference_kinds.len();
        // One uniform draw whatever n is, so the draws after it never shift.
        let u: f64 = dr.rng.random();
        let pick = ((u * n as f64) as usize).min(n - 1);
        kinds[i] = d.reference_kinds[pick];
        let axis = i + 1;
        let target = dr.uniform(&format!("reference{axis}_rad"), d.reference_rad);
        let step_s = dr.uniform(&format!("reference{axis}_step_duration_s"), d.smooth_step_duration_s);
        let amp = dr.uniform(&format!("reference{axis}_sine_amplitude_rad"), d.sine_amplitude_rad);
        let w = dr.uniform(&format!("reference{axis}_sine_freq_rad_s"), d.sine_freq_rad_s);
        let r = match kinds[i] {
            RefKind::Constant => Reference::Constant { value_rad: target },
            RefKind::SmoothStep => Reference::SmoothStep {
                from_rad: c.scenario.theta_hat0_rad[i],
                to_rad: target,
                start_s: 0.0,
                duration_s: step_s,
            },
            RefKind::Sine => Reference::Sine { offset_rad: target, amplitude_rad: amp, freq_rad_s: w, phase_rad: 0.0 },
        };
        if i == 0 {
            c.scenario.reference1 = r;
        } else {
            c.scenario.reference2 = r;
        }
    }

    // Timing faults and sensor realism, each with its own seed.
    let t = &mut c.scenario.timing;
    t.seed = dr.seed();
    t.drop_state_prob = dr.uniform("timing.drop_state_prob", d.drop_state_prob);
    t.late_command_prob = dr.uniform("timing.late_command_prob", d.late_command_prob);
    t.stall_prob = dr.uniform("timing.stall_prob", d.stall_prob);
    t.stall_periods = d.stall_periods;
    let mean_stall = 0.5 * f64::from(d.stall_periods[0] + d.stall_periods[1]);
    let rate = t.drop_state_prob + t.late_command_prob + t.stall_prob * mean_stall;
    let sn = &mut c.scenario.sensor;
    sn.seed = dr.seed();
    sn.angle_quantum_rad = dr.uniform("sensor.angle_quantum_rad", d.angle_quantum_rad);
    sn.angle_noise_rad = dr.uniform("sensor.angle_noise_rad", d.angle_noise_rad);
    sn.rate_noise_rad_s = dr.uniform("sensor.rate_noise_rad_s", d.rate_noise_rad_s);

    // Actuator limits relative to this scenario's needs (physics only; everything they depend on is drawn).
    let axes = feasibility::axes(&c);
    let need = feasibility::needs_on(&c, &axes);
    let k = &mut c.controller;
    k.saturate = true;
    let um_rel = dr.log_uniform("um_limit_rel", d.um_limit_rel);
    let uc_rel = dr.log_uniform("uc_limit_rel", d.uc_limit_rel);
    k.um_max_v = um_rel * need[0].v();
    k.uc_max_v = uc_rel * need[1].v();
    k.lambda_cap_per_s = dr.uniform("lambda_cap_per_s", d.lambda_cap_per_s);
    k.gamma *= dr.log_uniform("gamma_scale", d.gamma_scale);
    k.k1 *= dr.log_uniform("k1_scale", d.k1_scale);
    k.k2 *= dr.log_uniform("k2_scale", d.k2_scale);

    let mut values = dr.values;
    // Derived, for the maps: the expected fraction of cycles without a fresh command at the plant.
    values.push(("timing_fault_rate".to_string(), rate));
    values.push(("um_need_v".to_string(), need[0].v()));
    values.push(("uc_need_v".to_string(), need[1].v()));
    let feasibility = feasibility::judge_on(&c, &axes, &need);
    Scenario { id, config: c, values, kinds, feasibility }
}
