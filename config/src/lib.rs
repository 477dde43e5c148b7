#![warn(missing_docs)]
//! The one configuration of turret-arc, shared by `controller`, `plant-emu` and `turret`.
//!
//! Every section has embedded defaults: the paper's Section VI scenario and parameters, docs/design.md's
//! sampled-data and timing defaults. A TOML file only needs the keys it changes; an unknown key, a wrong
//! type or a value that breaks a rule is refused with a [`ConfigError`] that names the key and the rule.
//!
//! This crate is pure data plus the closed-form profiles (references, uncertainty, road excitation) that
//! both the plant and the controller evaluate, so both sides read them from one definition.

use serde::{Deserialize, Serialize};
use std::fmt;

pub mod delay;
pub mod envelope;
mod faults;
pub mod live;
mod profile;
mod validate;

pub use envelope::Envelope;
pub use faults::{CycleFaults, SensorModel, TimingFaults};
pub use live::{Change, LiveParams, ScheduleEntry, live_bits};
pub use profile::{Reference, ReferenceSample, Sinusoid};

/// Effective configuration of a run. `Config::default()` is the paper's Section VI.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// `[scenario]`: references, initial state, uncertainty, road excitation, timing faults and sensor model.
    pub scenario: ScenarioConfig,
    /// `[plant]`: the nominal physical parameters (the controller's model) and the emulator's fault policy.
    pub plant: PlantConfig,
    /// The truth plant's parameters where they differ from the controller's nominal model: any physical key
    /// of `[plant]` (an f64), overlaid on `[plant]` for the plant (plant-emu, `turret sim`, `turret sweep`)
    /// while the controller keeps `[plant]`. Empty = the truth equals the nominal model.
    pub truth: std::collections::BTreeMap<String, f64>,
    /// `[controller]`: the control law and its parameters.
    pub controller: ControllerConfig,
    /// `[rt]`: the real-time settings of both processes and the shared time grid.
    pub rt: RtConfig,
    /// `[run]`: the length of a run and what it writes.
    pub run: RunConfig,
    /// Changes applied at given model times (`[[schedule]]` with `at_s`, `key`, `value`), honoured alike by
    /// `turret sim`, lock-step and clocked runs.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub schedule: Vec<ScheduleEntry>,
    /// How a run is judged (`turret sim`'s metrics.json, `turret sweep`'s outcome).
    pub outcome: OutcomeConfig,
    /// `[envelope]`: what a live change or a `[[schedule]]` entry may ask for, fixed at start (docs/envelope.md).
    pub envelope: Envelope,
}

/// What the plant is asked to do and what disturbs it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScenarioConfig {
    /// Desired base-space angle of the turret, theta_1^d(t).
    pub reference1: Reference,
    /// Desired base-space angle of the barrel, theta_2^d(t).
    pub reference2: Reference,
    /// Measured (base-space) angles at t = 0, theta_hat(0) = theta(0) + theta_bar(0).
    pub theta_hat0_rad: [f64; 2],
    /// Base-space rates at t = 0; the joint rates start at this minus theta_bar'(0).
    pub theta_hat_dot0_rad_s: [f64; 2],
    /// `scenario.uncertainty`: the modelling error and external disturbances of Section VI.
    pub uncertainty: UncertaintyConfig,
    /// Road excitation theta_bar_i(t) of the turret (index 0) and barrel (index 1).
    pub road1: Sinusoid,
    /// `scenario.road2`: road excitation theta_bar_2(t) of the barrel, rad.
    pub road2: Sinusoid,
    /// Timing faults of the deterministic loop (off by default).
    pub timing: TimingConfig,
    /// Encoder quantisation and measurement noise (off by default).
    pub sensor: SensorConfig,
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        Self {
            reference1: Reference::Constant { value_rad: 5.0 },
            reference2: Reference::Constant { value_rad: 5.0 },
            theta_hat0_rad: [10.0, 10.0],
            theta_hat_dot0_rad_s: [0.0, 0.0],
            uncertainty: UncertaintyConfig::default(),
            road1: Sinusoid::new(0.1, 1.0),
            road2: Sinusoid::new(0.1, 1.0),
            timing: TimingConfig::default(),
            sensor: SensorConfig::default(),
        }
    }
}

/// Seeded timing faults of the sampled loop, as the real-time loop suffers them: per cycle, the controller
/// may see no new state (`drop_state_prob`: it acts as on a stale real-time cycle, no law update and no
/// command), its command may miss the plant's latch (`late_command_prob`: the plant holds what it applied),
/// or a stall burst may start (`stall_prob`: `stall_periods` = [min, max] consecutive periods without any
/// command). All probabilities 0 = off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TimingConfig {
    /// Seed of the fault draws (below 2^63, as TOML integers are signed).
    pub seed: u64,
    /// `scenario.timing.drop_state_prob`: probability per cycle that the controller sees no new state.
    pub drop_state_prob: f64,
    /// `scenario.timing.late_command_prob`: probability per cycle that the command misses the plant's latch.
    pub late_command_prob: f64,
    /// Probability per cycle that a stall burst starts.
    pub stall_prob: f64,
    /// Length range of a stall burst, periods, inclusive.
    pub stall_periods: [u32; 2],
}

impl Default for TimingConfig {
    fn default() -> Self {
        Self { seed: 0, drop_state_prob: 0.0, late_command_prob: 0.0, stall_prob: 0.0, stall_periods: [2, 10] }
    }
}

impl TimingConfig {
    /// Whether any timing fault is on (a probability above 0).
    pub fn enabled(&self) -> bool {
        self.drop_state_prob > 0.0 || self.late_command_prob > 0.0 || self.stall_prob > 0.0
    }
}

/// What the encoders and rate sensors add to the true joint angles and rates: quantisation of the angle to
/// `angle_quantum_rad` (rad per count; 0 = none) and white Gaussian noise of the given standard deviations
/// (0 = none), drawn from `seed`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// `scenario.sensor.seed`: seed of the noise draws.
    pub seed: u64,
    /// `scenario.sensor.angle_quantum_rad`: encoder quantum of the joint angles, rad per count; 0 = none.
    pub angle_quantum_rad: f64,
    /// `scenario.sensor.angle_noise_rad`: standard deviation of the angle noise, rad; 0 = none.
    pub angle_noise_rad: f64,
    /// `scenario.sensor.rate_noise_rad_s`: standard deviation of the rate noise, rad/s; 0 = none.
    pub rate_noise_rad_s: f64,
}

impl SensorConfig {
    /// Whether quantisation or any noise is on.
    pub fn enabled(&self) -> bool {
        self.angle_quantum_rad > 0.0 || self.angle_noise_rad > 0.0 || self.rate_noise_rad_s > 0.0
    }
}

/// Modelling error and external disturbances of Section VI. Relative profiles multiply the nominal
/// parameter: J(t) = J_nominal (1 + j_rel(t)); absolute ones are torques in N m.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UncertaintyConfig {
    /// `scenario.uncertainty.j_rel`: relative variation of the motor inertia J.
    pub j_rel: Sinusoid,
    /// `scenario.uncertainty.bm_rel`: relative variation of the motor viscous friction Bm.
    pub bm_rel: Sinusoid,
    /// `scenario.uncertainty.ba_rel`: relative variation of the viscous friction Ba.
    pub ba_rel: Sinusoid,
    /// `scenario.uncertainty.bb_rel`: relative variation of the viscous friction Bb.
    pub bb_rel: Sinusoid,
    /// Transmission error d_t of the turret gear, N m.
    pub dt_nm: Sinusoid,
    /// External disturbance on the turret, N m.
    pub d1_nm: Sinusoid,
    /// External disturbance on the barrel, N m.
    pub d2_nm: Sinusoid,
    /// Section VI's f_t has no place in the model (docs/design.md section 2); when enabled it is added to d2.
    pub ft_nm: Sinusoid,
}

impl Default for UncertaintyConfig {
    fn default() -> Self {
        Self {
            j_rel: Sinusoid::new(0.1, 10.0),
            bm_rel: Sinusoid::new(0.1, 10.0),
            ba_rel: Sinusoid::new(0.1, 10.0),
            bb_rel: Sinusoid::new(0.1, 10.0),
            dt_nm: Sinusoid::new(10.0, 10.0),
            d1_nm: Sinusoid::new(10.0, 10.0),
            d2_nm: Sinusoid::new(10.0, 10.0),
            ft_nm: Sinusoid { enabled: false, ..Sinusoid::new(10.0, 10.0) },
        }
    }
}

impl UncertaintyConfig {
    /// Every uncertainty off: the truth plant equals the nominal model.
    pub fn none() -> Self {
        let off = Sinusoid::off();
        Self { j_rel: off, bm_rel: off, ba_rel: off, bb_rel: off, dt_nm: off, d1_nm: off, d2_nm: off, ft_nm: off }
    }
}

/// What the plant emulator does when it sees no fresh command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SafeCommand {
    /// Zero volts on both actuators.
    Zero,
    /// Keep the last good command.
    Hold,
}

/// Nominal physical parameters (Section VI, constant parts) and the emulator's fault policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantConfig {
    /// `plant.m1_kg`: turret mass m1, kg.
    pub m1_kg: f64,
    /// `plant.m2_kg`: barrel mass m2, kg.
    pub m2_kg: f64,
    /// `plant.r1_m`: R1 of (1a), m.
    pub r1_m: f64,
    /// `plant.r2_m`: R2 of (1b), m.
    pub r2_m: f64,
    /// `plant.g_m_s2`: gravity g, m/s^2.
    pub g_m_s2: f64,
    /// Turret gear ratio N.
    pub n_gear: f64,
    /// `plant.kt_nm_per_a`: motor torque constant kt, N m/A.
    pub kt_nm_per_a: f64,
    /// `plant.ke_v_s_per_rad`: motor back-EMF constant ke, V s/rad.
    pub ke_v_s_per_rad: f64,
    /// `plant.j_kg_m2`: motor inertia J (nominal; `scenario.uncertainty.j_rel` varies it), kg m^2.
    pub j_kg_m2: f64,
    /// `plant.bm_nm_s_per_rad`: motor viscous friction Bm (nominal), N m s/rad.
    pub bm_nm_s_per_rad: f64,
    /// `plant.ja_kg_m2`: inertia Ja of the electric cylinder (Ja + Jb enters s2 of (19)), kg m^2.
    pub ja_kg_m2: f64,
    /// `plant.jb_kg_m2`: inertia Jb of the electric cylinder (Ja + Jb enters s2 of (19)), kg m^2.
    pub jb_kg_m2: f64,
    /// Electric cylinder transmission ratio N~.
    pub n_tilde: f64,
    /// Screw lead P_h.
    pub ph_m: f64,
    /// `plant.km_nm_per_a`: torque constant km of the electric cylinder (enters s1 of (19)), N m/A.
    pub km_nm_per_a: f64,
    /// `plant.eta`: transmission efficiency eta of the electric cylinder, in (0, 1].
    pub eta: f64,
    /// `plant.ldt_m`: linkage length ldt of (12), m.
    pub ldt_m: f64,
    /// `plant.la_m`: linkage length la of (12), m.
    pub la_m: f64,
    /// `plant.a0_rad`: linkage angle a0 of (12) (phi = theta_2 + a0), rad.
    pub a0_rad: f64,
    /// `plant.ba_nm_s_per_rad`: viscous friction Ba (nominal), N m s/rad.
    pub ba_nm_s_per_rad: f64,
    /// `plant.bb_nm_s_per_rad`: viscous friction Bb (nominal), N m s/rad.
    pub bb_nm_s_per_rad: f64,
    /// Silence window: ticks the emulator ran on time without a fresh command before it applies `safe_command`
    /// (the controller's death is seen at once, whatever this is). 200: twice the longest stall of one process
    /// measured on the 2-vCPU VM (100 ms), so a stall of the controller alone is not taken for a lost one
    /// (docs/faults.md, "The watchdog").
    pub watchdog_periods: u32,
    /// `plant.safe_command`: what the emulator applies once its watchdog fires (`zero` or `hold`).
    pub safe_command: SafeCommand,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            m1_kg: 5200.0,
            m2_kg: 2088.15,
            r1_m: 4.12,
            r2_m: 8.5,
            g_m_s2: 9.8,
            n_gear: 20.0,
            kt_nm_per_a: 1.85,
            ke_v_s_per_rad: 23.7725,
            j_kg_m2: 0.021,
            bm_nm_s_per_rad: 0.0088,
            ja_kg_m2: 0.0495,
            jb_kg_m2: 0.012,
            n_tilde: 12.0,
            ph_m: 0.2,
            km_nm_per_a: 2.7e-3,
            eta: 0.8,
            ldt_m: 0.4,
            la_m: 0.5,
            a0_rad: 0.6f64.asin(),
            ba_nm_s_per_rad: 0.0153,
            bb_nm_s_per_rad: 0.0063,
            watchdog_periods: 200,
            safe_command: SafeCommand::Zero,
        }
    }
}

impl PlantConfig {
    /// The linkage constants [s1, s2, s3] of (19) of the electric cylinder: the ONE computation, used by the
    /// truth physics and by the controller's nominal model alike.
    pub fn linkage_constants(&self) -> [f64; 3] {
        use std::f64::consts::PI;
        let k = 4.0 * PI * PI * self.eta * self.n_tilde * self.n_tilde * self.la_m * self.ldt_m * self.ldt_m
            / (self.ph_m * self.ph_m);
        let s1 = 2.0 * PI * self.eta * self.n_tilde * self.ldt_m * self.km_nm_per_a / self.ph_m;
        [s1, k * (self.ja_kg_m2 + self.jb_kg_m2), k]
    }
}

/// The control law run by the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Law {
    /// Sampled ARC with the per-axis gain cap of docs/design.md section 3.
    Arc,
    /// The paper's continuous-time law (69)-(81) as printed; diverges when sampled.
    ArcPaper,
    /// LQR baseline (100)-(102).
    Lqr,
    /// Saturation-aware ARC (docs/arc-sat.md): desired compensation, projected estimates, saturated robust
    /// feedback, adaptation blind to saturation-caused error, on a shaped reference.
    ArcSat,
}

impl Law {
    /// Every law, in the order `--help` lists them.
    pub const ALL: [Law; 4] = [Law::Arc, Law::ArcPaper, Law::Lqr, Law::ArcSat];

    /// The law named `name` as the configuration spells it.
    pub fn from_name(name: &str) -> Option<Law> {
        Law::ALL.into_iter().find(|l| l.as_str() == name)
    }

    /// One line on the law, for `--help`.
    pub fn help(self) -> &'static str {
        match self {
            Law::Arc => "Sampled ARC with the per-axis gain cap (docs/design.md section 3)",
            Law::ArcPaper => "The paper's law (69)-(81) as printed: diverges when sampled",
            Law::Lqr => "LQR baseline (100)-(102)",
            Law::ArcSat => "Saturation-aware ARC on a shaped reference (docs/arc-sat.md)",
        }
    }

    /// The law's name as the configuration spells it (`arc`, `arc-paper`, `lqr`, `arc-sat`).
    pub fn as_str(self) -> &'static str {
        match self {
            Law::Arc => "arc",
            Law::ArcPaper => "arc-paper",
            Law::Lqr => "lqr",
            Law::ArcSat => "arc-sat",
        }
    }
}

/// Whether the law follows the user's reference as given or as shaped by the trajectory generator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReferenceShaping {
    /// On for `arc-sat`, off for the other laws (the paper's laws follow the reference as printed).
    Auto,
    /// Shaped (`arc` and `arc-sat`).
    On,
    /// The user's reference as given.
    Off,
}

/// `[controller.arc_sat]`: the parameters of the saturation-aware ARC law and its trajectory generator
/// (docs/arc-sat.md). Per-axis arrays are [turret, barrel].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArcSatConfig {
    /// Slope of the sliding variable s_i = e_i' + lambda_i e_i: e_i decays at this rate once s_i is held at 0, 1/s.
    pub lambda_per_s: [f64; 2],
    /// Base rate of the robust feedback, acceleration per unit s_i, 1/s; alpha-hat scales it by (1 + alpha-hat),
    /// and the total never exceeds controller.lambda_cap_per_s.
    pub k_s_per_s: [f64; 2],
    /// The known bound of alpha-hat: the projection keeps alpha-hat in [0, alpha_max) (strictly below, and
    /// below controller.alpha_hat_max, so the clamp there is never reached).
    pub alpha_max: f64,
    /// Growth rate of alpha-hat per unit |s~_i| (rad/s) of the saturation-free error, 1/rad; leakage is controller.k2.
    pub k_alpha_per_rad: f64,
    /// Known bound of the lumped-disturbance estimates theta-hat_i as a fraction of the acceleration each
    /// actuator limit gives (|theta-hat_i| <= frac * limit_i * B_i,min).
    pub theta_max_frac: [f64; 2],
    /// Adaptation rate of theta-hat_i, (rad/s^2) per unit s~_i per second, 1/s^2.
    pub gamma_theta_per_s2: [f64; 2],
    /// Fraction of each actuator limit the shaped reference's nominal compensation may use at the nominal
    /// model's worst case (largest inertia, the rate's cost). In (0, 1]. The feedback's share is kept by
    /// `feedback_reserve_frac`, which cuts the compensation itself, so the plan need not keep a second one: 1
    /// since 2026-12-24 (0.75 before; on three campaign seeds 1 bounds more and settles sooner, docs/arc-sat.md).
    pub shaping_budget_frac: f64,
    /// Fraction of each actuator limit the compensation may never take: when the desired motion (a road the
    /// turret cannot counter, a reference beyond the limit) asks more, the compensation is cut to
    /// (1 - frac) x limit, so the feedback always keeps this much to hold the error. In (0, 1).
    pub feedback_reserve_frac: f64,
    /// Fraction of the feedback's acceleration (its budget times the input gain) the sliding surface's braking
    /// curve asks for beyond its linear zone (the proximate time-optimal surface; docs/arc-sat.md). In (0, 1].
    pub surface_accel_frac: f64,
    /// Fraction of each actuator limit that countering the road may use at least: it may use more where the
    /// plan leaves the compensation's share idle (at rest, all of it but the barrel's gravity). A road that
    /// asks more is countered in proportion (the axis rides with the vehicle for the rest, its base-space
    /// error bounded by that part of the road). In (0, 1].
    pub road_share_frac: f64,
    /// Learn each axis' input gain from the nominal model's prediction errors and plan with what the data make
    /// significant (docs/arc-sat.md item 11); false plans on the nominal model.
    pub learn_gain: bool,
}

impl Default for ArcSatConfig {
    fn default() -> Self {
        Self {
            lambda_per_s: [10.0, 10.0],
            k_s_per_s: [50.0, 50.0],
            alpha_max: 4.0,
            k_alpha_per_rad: 2.0,
            theta_max_frac: [0.25, 0.25],
            gamma_theta_per_s2: [200.0, 200.0],
            shaping_budget_frac: 1.0,
            feedback_reserve_frac: 0.25,
            surface_accel_frac: 0.5,
            road_share_frac: 0.25,
            learn_gain: true,
        }
    }
}

/// What the adaptive law does while an actuator is saturated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AlphaHatUnderSaturation {
    /// The paper's law (80) regardless of saturation (the reference).
    Paper,
    /// Conditional integration: on a cycle whose command was clipped, alpha-hat may decay but not grow.
    Freeze,
}

/// What the controller does after its watchdog fired and the safe command went out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PeerLossPolicy {
    /// Keep publishing the safe command and resume when states come back.
    Wait,
    /// Exit with a distinct code.
    Exit,
}

/// The control law and its parameters (`[controller]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// `controller.law`: the control law the controller runs (`arc`, `arc-paper`, `lqr` or `arc-sat`).
    pub law: Law,
    /// `controller.reference_shaping`: follow the trajectory generator's shaped reference (`auto`: for
    /// arc-sat only; `on`; `off`).
    pub reference_shaping: ReferenceShaping,
    /// `[controller.arc_sat]`: the saturation-aware law's parameters.
    pub arc_sat: ArcSatConfig,
    /// gamma of (81).
    pub gamma: f64,
    /// k1, k2 of the adaptive law (80).
    pub k1: f64,
    /// `controller.k2`: the leakage gain k2 of the adaptive law (80).
    pub k2: f64,
    /// `controller.alpha_hat0`: the initial alpha_hat, alpha_hat(0) (>= 0).
    pub alpha_hat0: f64,
    /// alpha_hat is clamped to [0, alpha_hat_max]; hitting the bound is a counted fault.
    pub alpha_hat_max: f64,
    /// f_i2bar = -a_i x_i1 - b_i x_i2, i = 1 (turret), 2 (barrel); both must be > 0 (Hurwitz).
    pub a: [f64; 2],
    /// `controller.b`: b_i of f_i2bar, turret then barrel (> 0).
    pub b: [f64; 2],
    /// Q_i of A_i^T P_i + P_i A_i + Q_i = 0 (symmetric positive definite).
    pub q1: [[f64; 2]; 2],
    /// `controller.q2`: Q_2, the barrel's Q (symmetric positive definite).
    pub q2: [[f64; 2]; 2],
    /// Closed-loop rate cap of the sampled ARC, 1/s; lambda_cap * T must be < 1 (one-sample delay).
    pub lambda_cap_per_s: f64,
    /// Actuator saturation |u_m| <= um_max_v, |u_c| <= uc_max_v (off by default, as in the paper).
    pub saturate: bool,
    /// `controller.um_max_v`: the turret motor's voltage limit Um, V (applied when `saturate`).
    pub um_max_v: f64,
    /// `controller.uc_max_v`: the electric cylinder's voltage limit Uc, V (applied when `saturate`).
    pub uc_max_v: f64,
    /// Beyond the paper: the adaptive law while saturated (`paper` by default).
    pub alpha_hat_under_saturation: AlphaHatUnderSaturation,
    /// LQR weights: Q~ = diag(lqr_q_diag), R~ = diag(lqr_r_diag).
    pub lqr_q_diag: [f64; 4],
    /// `controller.lqr_r_diag`: the diagonal of the LQR weight R~.
    pub lqr_r_diag: [f64; 2],
    /// Silence window: cycles the controller ran on time without a fresh state before it publishes the safe
    /// command (the plant's death is seen at once, whatever this is). Default 200, as `plant.watchdog_periods`.
    pub watchdog_periods: u32,
    /// `controller.on_peer_loss`: what the controller does after its watchdog fired (`wait` or `exit`).
    pub on_peer_loss: PeerLossPolicy,
    /// `controller.max_abs_angle_rad`: a state with a larger |joint angle| or |road angle theta_bar| is
    /// rejected as out of range, rad.
    pub max_abs_angle_rad: f64,
    /// `controller.max_abs_rate_rad_s`: a state with a larger |joint rate| or |road rate| is rejected, rad/s.
    pub max_abs_rate_rad_s: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            law: Law::Arc,
            reference_shaping: ReferenceShaping::Auto,
            arc_sat: ArcSatConfig::default(),
            gamma: 100.0,
            k1: 0.01,
            k2: 1.0,
            alpha_hat0: 0.0,
            alpha_hat_max: 1.0e6,
            a: [1.0, 1.0],
            b: [2.0, 2.0],
            q1: [[2.0, 0.0], [0.0, 2.0]],
            q2: [[2.0, 0.0], [0.0, 2.0]],
            lambda_cap_per_s: 250.0,
            saturate: false,
            um_max_v: 1000.0,
            uc_max_v: 1000.0,
            alpha_hat_under_saturation: AlphaHatUnderSaturation::Paper,
            lqr_q_diag: [1.0; 4],
            lqr_r_diag: [1.0; 2],
            watchdog_periods: 200,
            on_peer_loss: PeerLossPolicy::Wait,
            max_abs_angle_rad: 1.0e3,
            max_abs_rate_rad_s: 1.0e3,
        }
    }
}

/// Real-time settings of both processes and the shared time grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RtConfig {
    /// Control period T, ns; a whole number of microseconds.
    pub period_ns: u64,
    /// Controller release offset after each tick t_k, ns; 0 < phase < period.
    pub phase_ns: u64,
    /// `rt.controller_cpu`: the CPU core the controller's real-time thread is pinned to.
    pub controller_cpu: usize,
    /// `rt.plant_cpu`: the CPU core the plant's real-time thread is pinned to.
    pub plant_cpu: usize,
    /// SCHED_FIFO priorities, 1..=99; the plant runs below the controller.
    pub controller_priority: u8,
    /// `rt.plant_priority`: the plant's SCHED_FIFO priority, below `rt.controller_priority`.
    pub plant_priority: u8,
    /// `rt.mlockall`: lock all current and future pages of each process (mlockall).
    pub mlockall: bool,
    /// Hold /dev/cpu_dma_latency at 0 while running.
    pub cpu_dma_latency: bool,
    /// Refuse to run when any RT setting cannot be applied (otherwise best effort, recorded).
    pub require_rt: bool,
    /// Every iceoryx2 service name starts with this prefix (one per run or test).
    pub service_prefix: String,
    /// Directory where iceoryx2 keeps its node and service state; empty = iceoryx2's default
    /// (/tmp/iceoryx2). A non-root deployment points this at a directory its user owns.
    pub ipc_root_dir: String,
    /// `rt.operator_group`: a group (a name in /etc/group, or a numeric gid) whose members may change the
    /// running controller (`turret set`) besides its own user and root; empty = nobody else
    /// (docs/authorization.md).
    pub operator_group: String,
    /// `rt.timing`: when a command meets the plant. `next-period` (the real-time processes): command k,
    /// answering state k, is applied on [t_(k+1), t_(k+2)). `same-period`: it is applied from
    /// t_k + `rt.same_period_delay_frac` T on (the deterministic twins), or from its arrival at the plant (a
    /// clocked run), within the period of its state (docs/design.md section 4).
    pub timing: CommandTiming,
    /// `rt.same_period_delay_frac`: under `rt.timing = "same-period"`, the fraction of a period between a
    /// state and its command at the plant as `turret sim`, `turret sweep` and lock-step model it, in (0, 1).
    pub same_period_delay_frac: f64,
    /// `rt.same_period_deadline_frac`: under same-period timing, command k must reach the plant before
    /// t_k + this fraction of a period, else it is late (the plant keeps the previous command); the controller
    /// waits for state k up to the same instant. In (`same_period_delay_frac`, 1).
    pub same_period_deadline_frac: f64,
    /// `rt.same_period_lead_ns`: under same-period timing, how long before t_k the controller wakes to poll for
    /// state k (it answers on arrival). Covers the VM's usual wake-up latency; what it costs is CPU (the poll).
    pub same_period_lead_ns: u64,
}

/// When a command meets the plant (`rt.timing`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CommandTiming {
    /// Command k applied one period after its state: on [t_(k+1), t_(k+2)).
    #[default]
    NextPeriod,
    /// Command k applied `rt.same_period_delay_frac` of a period after its state.
    SamePeriod,
}

impl ControllerConfig {
    /// Whether the law follows the generator's shaped reference.
    pub fn shapes_reference(&self) -> bool {
        match self.reference_shaping {
            ReferenceShaping::Auto => self.law == Law::ArcSat,
            ReferenceShaping::On => true,
            ReferenceShaping::Off => false,
        }
    }
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            period_ns: 1_000_000,
            phase_ns: 500_000,
            controller_cpu: 1,
            plant_cpu: 0,
            controller_priority: 80,
            plant_priority: 70,
            mlockall: true,
            cpu_dma_latency: true,
            require_rt: false,
            service_prefix: "turret".to_string(),
            ipc_root_dir: String::new(),
            operator_group: String::new(),
            timing: CommandTiming::NextPeriod,
            same_period_delay_frac: 0.01,
            same_period_deadline_frac: 0.5,
            same_period_lead_ns: 100_000,
        }
    }
}

impl RtConfig {
    /// The delay from a state to its command at the plant, in periods: 1 under next-period timing, else
    /// `same_period_delay_frac`.
    pub fn command_delay_frac(&self) -> f64 {
        match self.timing {
            CommandTiming::NextPeriod => 1.0,
            CommandTiming::SamePeriod => self.same_period_delay_frac,
        }
    }

    /// The command's deadline after its state's tick t_k, ns: T under next-period timing (the plant latches at
    /// t_(k+1)), `same_period_deadline_frac` T under same-period timing.
    pub fn command_deadline_after_ns(&self) -> u64 {
        match self.timing {
            CommandTiming::NextPeriod => self.period_ns,
            CommandTiming::SamePeriod => (self.same_period_deadline_frac * self.period_ns as f64) as u64,
        }
    }

    /// The timing's name in the configuration (`next-period`, `same-period`).
    pub fn timing_name(&self) -> &'static str {
        match self.timing {
            CommandTiming::NextPeriod => "next-period",
            CommandTiming::SamePeriod => "same-period",
        }
    }

    /// The control period T, s.
    pub fn period_s(&self) -> f64 {
        self.period_ns as f64 * 1e-9
    }
}

/// The length of a run and what it writes (`[run]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Length of a run (simulated or real), s.
    pub duration_s: f64,
    /// Parent directory of run directories.
    pub out_dir: String,
    /// Write trace.csv (`turret run/sim --no-trace` sets false: summary, hlogs and report only).
    pub trace: bool,
    /// Keep every N-th cycle in trace.csv, and every cycle flagged with an event (`--decimate N`).
    pub trace_decimate: u64,
    /// Rotation: write the trace as segments `trace-000000.csv`, ... (no `trace.csv`), a new one before a
    /// segment would exceed this many KiB; 0 = no size bound (with `trace_rotate_s` 0 too: one trace.csv).
    /// The rotation keys cut inputs.bin (`inputs-000000.bin`, at the trace's cycles) and the interval logs too.
    pub trace_rotate_kib: u64,
    /// Rotation: a new segment for each span of this many seconds of model time; 0 = no time bound.
    pub trace_rotate_s: f64,
    /// With rotation, keep only the newest K segments (older ones are deleted as new ones start), so the
    /// trace stays bounded on disk; 0 = keep all.
    pub trace_keep_segments: u64,
    /// Above this estimated output, MiB, `turret run` and `turret sim` warn before they start.
    pub output_warn_mib: u64,
    /// The plant side `turret run` starts: empty = plant-emu, else a shell command of a driver that follows
    /// docs/driver-contract.md (it gets plant-emu's arguments appended and the same values in the environment).
    pub plant_command: String,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            duration_s: 10.0,
            out_dir: "runs".to_string(),
            trace: true,
            trace_decimate: 1,
            trace_rotate_kib: 0,
            trace_rotate_s: 0.0,
            trace_keep_segments: 0,
            output_warn_mib: 1024,
            plant_command: String::new(),
        }
    }
}

impl RunConfig {
    /// Number of control periods in a run of `duration_s` with period `period_ns`.
    pub fn cycles(&self, period_ns: u64) -> u64 {
        (self.duration_s * 1e9 / period_ns as f64).round() as u64
    }

    /// Whether the trace is written as rotated segments.
    pub fn trace_rotates(&self) -> bool {
        self.trace_rotate_kib > 0 || self.trace_rotate_s > 0.0
    }
}

/// The outcome of a run: unbounded when |e_i| exceeds `bound_rad` at some t >= `settle_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutcomeConfig {
    /// `outcome.settle_s`: the time from which |e_i| is checked against `bound_rad`, s.
    pub settle_s: f64,
    /// `outcome.bound_rad`: the bound on |e_i| from `settle_s` on, rad.
    pub bound_rad: f64,
}

impl Default for OutcomeConfig {
    fn default() -> Self {
        Self { settle_s: 5.0, bound_rad: 0.5 }
    }
}

/// A refused configuration: which key, what value, which rule.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// Dotted key, e.g. `controller.lambda_cap_per_s`; empty when the file as a whole is unreadable.
    pub key: String,
    /// The refused value as text.
    pub value: String,
    /// The rule the value breaks, or why the file is unreadable.
    pub rule: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}", self.rule)
        } else {
            write!(f, "config key `{}` = {}: {}", self.key, self.value, self.rule)
        }
    }
}

impl std::error::Error for ConfigError {}

/// A TOML error as one line that names the dotted key (from the table header above the offending line) and
/// the value, so a refusal reads like every other: "config key `controller.gama` = 3: unknown field ...".
pub fn toml_refusal(text: &str, e: &toml::de::Error) -> ConfigError {
    let message = e.message().trim().replace('\n', " ");
    let Some(span) = e.span() else {
        return ConfigError {
            key: String::new(),
            value: String::new(),
            rule: format!("invalid configuration: {message}"),
        };
    };
    let start = span.start.min(text.len());
    let line_no = text[..start].matches('\n').count() + 1;
    let line = text.lines().nth(line_no - 1).unwrap_or("").trim();
    let table = text[..start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('[') && l.ends_with(']'))
        .map(|l| l.trim_matches(|c| c == '[' || c == ']').trim().to_string());
    match line.split_once('=') {
        Some((k, v)) if !line.starts_with('[') => {
            let k = k.trim();
            let key = match table {
                Some(t) if !t.is_empty() => format!("{t}.{k}"),
                _ => k.to_string(),
            };
            ConfigError { key, value: v.trim().to_string(), rule: format!("{message} (line {line_no})") }
        }
        // The error is about a table itself (`[controller.a]` where a is a number): the header names the key.
        _ if line.starts_with('[') && line.ends_with(']') => ConfigError {
            key: line.trim_matches(|c| c == '[' || c == ']').trim().to_string(),
            value: "a table".into(),
            rule: format!("{message} (line {line_no})"),
        },
        _ => ConfigError {
            key: String::new(),
            value: String::new(),
            rule: format!("invalid configuration at line {line_no} `{line}`: {message}"),
        },
    }
}

impl Config {
    /// Parses a TOML document over the embedded defaults and validates the result.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let config: Config = toml::from_str(text).map_err(|e| toml_refusal(text, &e))?;
        config.validate()?;
        Ok(config)
    }

    /// The defaults overlaid by the TOML file `path`, validated; None: the defaults. The ONE loader of a
    /// configuration file (the RT binaries and `turret` alike); a file that cannot be read is refused naming it.
    pub fn load(path: Option<&std::path::Path>) -> Result<Self, ConfigError> {
        let Some(path) = path else { return Ok(Config::default()) };
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            key: String::new(),
            value: String::new(),
            rule: format!("cannot read configuration file {}: {e}", path.display()),
        })?;
        Config::from_toml_str(&text)
    }

    /// The full effective configuration as TOML, defaults filled in (what `turret config` prints).
    pub fn to_toml_string(&self) -> String {
        // Serialising plain data with finite numbers cannot fail; a NaN would be refused by validate().
        toml::to_string(self).unwrap_or_else(|e| format!("# could not serialise configuration: {e}\n"))
    }

    /// The truth plant's parameters: `[plant]` overlaid by `[truth]`. A key `[truth]` does not know is refused
    /// by [`validate`](Self::validate); here it is ignored.
    pub fn truth_plant(&self) -> PlantConfig {
        validate::overlay(&self.plant, &self.truth).unwrap_or_else(|_| self.plant.clone())
    }

    /// Checks every rule; the first broken one is returned.
    pub fn validate(&self) -> Result<(), ConfigError> {
        validate::validate(self)
    }
}
