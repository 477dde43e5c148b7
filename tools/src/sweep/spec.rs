//! The sweep file: what a campaign draws and how it judges a run. Unknown keys, inverted ranges and
//! probabilities outside [0, 1] are refused naming the key, like every configuration of the project.

use serde::{Deserialize, Serialize};
use turret_config::{AlphaHatUnderSaturation, CommandTiming, ConfigError, ControllerConfig, Law, OutcomeConfig};

/// A law the campaign can run: its name in `campaign.laws` and `--laws`, and what it sets in `[controller]`.
pub struct SweepLaw {
    pub name: &'static str,
    pub about: &'static str,
    pub law: Law,
    pub alpha_hat_under_saturation: AlphaHatUnderSaturation,
}

/// Every law a campaign can run side by side; a new one is one line here.
pub const LAWS: &[SweepLaw] = &[
    SweepLaw {
        name: "arc",
        about: "sampled ARC with the gain cap, the paper's adaptive law",
        law: Law::Arc,
        alpha_hat_under_saturation: AlphaHatUnderSaturation::Paper,
    },
    SweepLaw {
        name: "arc-freeze",
        about: "sampled ARC, alpha-hat frozen while the command is clipped",
        law: Law::Arc,
        alpha_hat_under_saturation: AlphaHatUnderSaturation::Freeze,
    },
    SweepLaw {
        name: "lqr",
        about: "the LQR baseline",
        law: Law::Lqr,
        alpha_hat_under_saturation: AlphaHatUnderSaturation::Paper,
    },
    SweepLaw {
        name: "arc-sat",
        about: "saturation-aware ARC on a shaped reference, docs/arc-sat.md",
        law: Law::ArcSat,
        alpha_hat_under_saturation: AlphaHatUnderSaturation::Paper,
    },
];

/// The law of `LAWS` named `name`.
pub fn sweep_law(name: &str) -> Option<&'static SweepLaw> {
    LAWS.iter().find(|l| l.name == name)
}

impl SweepLaw {
    /// Sets the law in a scenario's controller configuration.
    pub fn apply(&self, c: &mut ControllerConfig) {
        c.law = self.law;
        c.alpha_hat_under_saturation = self.alpha_hat_under_saturation;
    }
}

/// The built-in campaign, also what `--print-default` shows.
pub const DEFAULT_SWEEP: &str = include_str!("default_sweep.toml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    pub campaign: Campaign,
    pub outcome: OutcomeConfig,
    pub draw: Draw,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Campaign {
    pub count: u64,
    pub seed: u64,
    pub duration_s: f64,
    /// Names of `LAWS`, every one run on every scenario.
    pub laws: Vec<String>,
    pub worst: usize,
    /// When a command meets the plant in every scenario (`rt.timing`; a file without the key runs the
    /// real-time loop's next-period timing).
    #[serde(default)]
    pub timing: CommandTiming,
}

pub type Range = [f64; 2];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Draw {
    pub truth_rel_spread: f64,
    pub uncertainty_amplitude_scale: Range,
    pub uncertainty_freq_scale: Range,
    pub road_amplitude_rad: Range,
    pub road_freq_rad_s: Range,
    pub theta_hat0_rad: Range,
    pub reference_kinds: Vec<RefKind>,
    pub reference_rad: Range,
    pub smooth_step_duration_s: Range,
    pub sine_amplitude_rad: Range,
    pub sine_freq_rad_s: Range,
    pub drop_state_prob: Range,
    pub late_command_prob: Range,
    pub stall_prob: Range,
    pub stall_periods: [u32; 2],
    pub angle_quantum_rad: Range,
    pub angle_noise_rad: Range,
    pub rate_noise_rad_s: Range,
    pub um_limit_rel: Range,
    pub uc_limit_rel: Range,
    pub lambda_cap_per_s: Range,
    pub gamma_scale: Range,
    pub k1_scale: Range,
    pub k2_scale: Range,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RefKind {
    Constant,
    SmoothStep,
    Sine,
}

impl RefKind {
    pub fn as_str(self) -> &'static str {
        match self {
            RefKind::Constant => "constant",
            RefKind::SmoothStep => "smooth-step",
            RefKind::Sine => "sine",
        }
    }
}

fn err(key: &str, value: impl std::fmt::Display, rule: &str) -> ConfigError {
    ConfigError { key: key.to_string(), value: value.to_string(), rule: rule.to_string() }
}

fn range(key: &str, r: Range, min: f64, max: f64, positive: bool) -> Result<(), ConfigError> {
    let shown = format!("[{}, {}]", r[0], r[1]);
    if !(r[0].is_finite() && r[1].is_finite()) {
        return Err(err(key, shown, "must be finite numbers [min, max]"));
    }
    if r[0] > r[1] {
        return Err(err(key, shown, "is inverted: min must be <= max"));
    }
    if r[0] < min || r[1] > max {
        return Err(err(key, shown, &format!("must lie within [{min}, {max}]")));
    }
    if positive && r[0] <= 0.0 {
        return Err(err(key, shown, "is drawn log-uniformly: min must be > 0"));
    }
    Ok(())
}

impl Spec {
    /// Parses and validates a sweep file (the whole file: the built-in one is the template).
    pub fn from_toml_str(text: &str) -> Result<Spec, ConfigError> {
        let spec: Spec = toml::from_str(text).map_err(|e| turret_config::toml_refusal(text, &e))?;
        spec.validate()?;
        Ok(spec)
    }

    pub fn builtin() -> Spec {
        // The embedded file is covered by a test; a broken one is a build defect.
        Spec::from_toml_str(DEFAULT_SWEEP).expect("built-in sweep file is valid")
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        let c = &self.campaign;
        if c.count == 0 {
            return Err(err("campaign.count", 0, "must be >= 1"));
        }
        if c.seed >= 1 << 63 {
            return Err(err("campaign.seed", c.seed, "must be below 2^63"));
        }
        if !(c.duration_s.is_finite() && c.duration_s > 0.0) {
            return Err(err("campaign.duration_s", c.duration_s, "must be > 0"));
        }
        let names = || LAWS.iter().map(|l| format!("{} ({})", l.name, l.about)).collect::<Vec<_>>().join(", ");
        if c.laws.is_empty() {
            return Err(err("campaign.laws", "[]", &format!("must name at least one of {}", names())));
        }
        for (i, l) in c.laws.iter().enumerate() {
            if sweep_law(l).is_none() {
                return Err(err("campaign.laws", format!("{l:?}"), &format!("is not a law: one of {}", names())));
            }
            if c.laws[..i].contains(l) {
                return Err(err("campaign.laws", format!("{l:?}"), "is named twice"));
            }
        }
        let o = &self.outcome;
        if !(o.settle_s.is_finite() && o.settle_s >= 0.0 && o.settle_s < c.duration_s) {
            return Err(err("outcome.settle_s", o.settle_s, "must be in [0, campaign.duration_s)"));
        }
        if !(o.bound_rad.is_finite() && o.bound_rad > 0.0) {
            return Err(err("outcome.bound_rad", o.bound_rad, "must be > 0"));
        }
        let d = &self.draw;
        if !(d.truth_rel_spread.is_finite() && (0.0..1.0).contains(&d.truth_rel_spread)) {
            return Err(err("draw.truth_rel_spread", d.truth_rel_spread, "must be in [0, 1)"));
        }
        let inf = f64::INFINITY;
        range("draw.uncertainty_amplitude_scale", d.uncertainty_amplitude_scale, 0.0, inf, false)?;
        range("draw.uncertainty_freq_scale", d.uncertainty_freq_scale, 0.0, inf, false)?;
        range("draw.road_amplitude_rad", d.road_amplitude_rad, 0.0, inf, false)?;
        range("draw.road_freq_rad_s", d.road_freq_rad_s, 0.0, inf, false)?;
        range("draw.theta_hat0_rad", d.theta_hat0_rad, -inf, inf, false)?;
        if d.reference_kinds.is_empty() {
            return Err(err("draw.reference_kinds", "[]", "must name at least one kind"));
        }
        range("draw.reference_rad", d.reference_rad, -inf, inf, false)?;
        range("draw.smooth_step_duration_s", d.smooth_step_duration_s, 0.0, inf, true)?;
        range("draw.sine_amplitude_rad", d.sine_amplitude_rad, -inf, inf, false)?;
        range("draw.sine_freq_rad_s", d.sine_freq_rad_s, 0.0, inf, false)?;
        for (k, r) in [
            ("drop_state_prob", d.drop_state_prob),
            ("late_command_prob", d.late_command_prob),
            ("stall_prob", d.stall_prob),
        ] {
            range(&format!("draw.{k}"), r, 0.0, 1.0, false)?;
        }
        let [lo, hi] = d.stall_periods;
        if lo == 0 || lo > hi {
            return Err(err("draw.stall_periods", format!("[{lo}, {hi}]"), "must be [min, max] with 1 <= min <= max"));
        }
        range("draw.angle_quantum_rad", d.angle_quantum_rad, 0.0, inf, false)?;
        range("draw.angle_noise_rad", d.angle_noise_rad, 0.0, inf, false)?;
        range("draw.rate_noise_rad_s", d.rate_noise_rad_s, 0.0, inf, false)?;
        range("draw.um_limit_rel", d.um_limit_rel, 0.0, inf, true)?;
        range("draw.uc_limit_rel", d.uc_limit_rel, 0.0, inf, true)?;
        range("draw.lambda_cap_per_s", d.lambda_cap_per_s, 0.0, inf, true)?;
        range("draw.gamma_scale", d.gamma_scale, 0.0, inf, true)?;
        range("draw.k1_scale", d.k1_scale, 0.0, inf, true)?;
        range("draw.k2_scale", d.k2_scale, 0.0, inf, true)?;
        Ok(())
    }

    /// The campaign's identity as text (what `merge` checks shards against).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# could not serialise the sweep: {e}\n"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refused(edit: &str, with: &str) -> ConfigError {
        assert!(DEFAULT_SWEEP.contains(edit), "{edit}");
        Spec::from_toml_str(&DEFAULT_SWEEP.replace(edit, with)).expect_err("should be refused")
    }

    #[test]
    fn builtin_is_valid_and_round_trips() {
        let s = Spec::builtin();
        assert_eq!(Spec::from_toml_str(&s.to_toml_string()).unwrap(), s);
        assert_eq!(s.campaign.count, 1000);
    }

    #[test]
    fn bad_sweep_files_are_refused_naming_the_key() {
        let e = refused("[draw]\n", "[draw]\nmass_spread = 0.1\n");
        assert_eq!((e.key.as_str(), e.value.as_str()), ("draw.mass_spread", "0.1"), "{e}");
        let e = refused("road_freq_rad_s = [0.2, 5.0]", "road_freq_rad_s = [5.0, 0.2]");
        assert_eq!(e.key, "draw.road_freq_rad_s", "{e}");
        assert!(e.rule.contains("inverted"), "{e}");
        let e = refused("late_command_prob = [0.0, 0.02]", "late_command_prob = [-0.1, 0.02]");
        assert_eq!(e.key, "draw.late_command_prob", "{e}");
        assert!(e.to_string().contains("-0.1"), "{e}");
        assert_eq!(refused("bound_rad = 0.5", "bound_rad = -1.0").key, "outcome.bound_rad");
        assert_eq!(refused("settle_s = 20.0", "settle_s = 50.0").key, "outcome.settle_s");
        assert_eq!(refused("gamma_scale = [0.1, 10.0]", "gamma_scale = [0.0, 10.0]").key, "draw.gamma_scale");
        let e = refused("laws = [", "laws = [\"arc-paper\", ");
        assert_eq!((e.key.as_str(), e.value.as_str()), ("campaign.laws", "\"arc-paper\""), "{e}");
        assert_eq!(refused("laws = [", "laws = [\"lqr\", ").key, "campaign.laws");
    }
}
