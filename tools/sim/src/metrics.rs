//! The figures of one closed-loop run that a campaign compares, accumulated cycle by cycle, and its outcome.
//! `turret sweep` computes them for every scenario and `turret sim` for its own run (`metrics.json`), with
//! this one accumulator, so a scenario's reproducer gives back its row exactly.

use crate::divergence::Divergence;
use serde::{Deserialize, Serialize};
use turret_config::OutcomeConfig;
use turret_telemetry::{TraceRow, TraceStats, flags, in_band_since};

/// What became of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, PartialOrd, Ord, Hash)]
#[serde(rename_all = "kebab-case")]
pub enum Outcome {
    /// A quantity blew up (non-finite, |u| > 1e12 V, |x| > 1e6, alpha-hat above its bound).
    Diverged,
    /// |e_i| above `outcome.bound_rad` at some time after `outcome.settle_s`.
    Unbounded,
    Bounded,
}

impl Outcome {
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Diverged => "diverged",
            Outcome::Unbounded => "unbounded",
            Outcome::Bounded => "bounded",
        }
    }

    pub fn parse(s: &str) -> Option<Outcome> {
        [Outcome::Diverged, Outcome::Unbounded, Outcome::Bounded].into_iter().find(|o| o.as_str() == s)
    }
}

/// One run's figures. Times in s, errors in rad, voltages in V; `None` where a figure does not exist
/// (never settled, never diverged).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub outcome: Outcome,
    #[serde(rename = "S_e1")]
    pub s_e1: f64,
    #[serde(rename = "S_e2")]
    pub s_e2: f64,
    pub settling_e1_s: Option<f64>,
    pub settling_e2_s: Option<f64>,
    /// From when on both |e_i| <= outcome.bound_rad to the run's end: the time of the last sample outside
    /// (0 when never outside; `None` when the run ends outside). Like for like with the scenario's `t_min_s`,
    /// a lower bound on entering the same band.
    pub in_bound_s: Option<f64>,
    /// The same of the reference the law tracked against the user's (the plan's own in-bound time, 0 without
    /// shaping): `in_bound_s` less this is the time the law took beyond its plan.
    pub plan_in_bound_s: Option<f64>,
    /// max |e_i| over t >= outcome.settle_s (the ultimate error).
    pub max_abs_e1_after_settle_rad: f64,
    pub max_abs_e2_after_settle_rad: f64,
    pub e1_final_rad: f64,
    pub e2_final_rad: f64,
    pub alpha_hat_peak: f64,
    pub u_m_peak_v: f64,
    pub u_c_peak_v: f64,
    pub capped_cycles: u64,
    pub saturated_cycles: u64,
    pub dropped_states: u64,
    pub late_commands: u64,
    pub stalled_cycles: u64,
    pub cycles: u64,
    pub diverged_at_s: Option<f64>,
    pub diverged_quantity: Option<String>,
    /// How far past its target each axis went, rad: for an axis whose first error is outside
    /// `outcome.bound_rad`, the largest error of the other sign since (0 when it never crossed); `None` for an
    /// axis that starts inside the band. A set point's overshoot; with a moving reference, the largest error
    /// on the far side of it.
    pub overshoot_e1_rad: Option<f64>,
    pub overshoot_e2_rad: Option<f64>,
}

/// Accumulates [`Metrics`] over the rows of a run, every cycle.
#[derive(Debug, Clone)]
pub struct MetricsAcc {
    outcome: OutcomeConfig,
    stats: TraceStats,
    max_after: [f64; 2],
    u_peak: [f64; 2],
    counts: [u64; 5],
    cycles: u64,
    /// The last sample's time with an |e_i| > outcome.bound_rad.
    last_out_of_bound_s: Option<f64>,
    /// The same for the tracked reference against the user's.
    plan_last_out_of_bound_s: Option<f64>,
    /// The user's references when the law tracked a shaped one: errors are then judged against these.
    targets: Option<[turret_config::Reference; 2]>,
    /// Per axis, the sign of the first error when it is outside the band (0: inside, no overshoot), and the
    /// largest error of the other sign since.
    start_sign: [f64; 2],
    overshoot_rad: [f64; 2],
}

impl MetricsAcc {
    pub fn new(outcome: &OutcomeConfig) -> Self {
        MetricsAcc {
            outcome: outcome.clone(),
            stats: TraceStats::default(),
            max_after: [0.0; 2],
            u_peak: [0.0; 2],
            counts: [0; 5],
            cycles: 0,
            last_out_of_bound_s: None,
            plan_last_out_of_bound_s: None,
            targets: None,
            start_sign: [0.0; 2],
            overshoot_rad: [0.0; 2],
        }
    }

    /// Judges the errors against the user's references `targets` instead of the reference the law tracked
    /// (the trace's x): with reference shaping the law tracks the generator's output, and a run is only as good
    /// as its distance from what the user asked for. Identical to [`push`](Self::push)'s errors without shaping.
    pub fn against_targets(mut self, targets: [turret_config::Reference; 2]) -> Self {
        self.targets = Some(targets);
        self
    }

    #[inline]
    pub fn push(&mut self, row: &TraceRow) {
        let judged;
        let row = match &self.targets {
            Some(targets) => {
                let mut x = row.x;
                let mut plan_out = false;
                for i in 0..2 {
                    let r = targets[i].eval(row.t_s);
                    plan_out |= outside(row.theta_d_rad[i] - r.theta_d_rad, self.outcome.bound_rad);
                    x[2 * i] = row.theta_hat_rad[i] - r.theta_d_rad;
                    x[2 * i + 1] = row.x[2 * i + 1] + row.theta_d_dot_rad_s[i] - r.theta_d_dot_rad_s;
                }
                if plan_out {
                    self.plan_last_out_of_bound_s = Some(row.t_s);
                }
                judged = TraceRow { x, ..*row };
                &judged
            }
            None => row,
        };
        self.stats.push(row);
        for (i, e) in [row.x[0], row.x[2]].into_iter().enumerate() {
            if self.cycles == 0 {
                // A NaN first error fails the comparison and leaves the axis without an overshoot.
                self.start_sign[i] = if e.abs() > self.outcome.bound_rad { e.signum() } else { 0.0 };
            }
            if self.start_sign[i] != 0.0 {
                self.overshoot_rad[i] = self.overshoot_rad[i].max(-self.start_sign[i] * e);
            }
        }
        self.cycles += 1;
        if outside(row.x[0], self.outcome.bound_rad) || outside(row.x[2], self.outcome.bound_rad) {
            self.last_out_of_bound_s = Some(row.t_s);
        }
        if row.t_s >= self.outcome.settle_s {
            for (i, e) in [row.x[0], row.x[2]].into_iter().enumerate() {
                self.max_after[i] = self.max_after[i].max(e.abs());
            }
        }
        for i in 0..2 {
            self.u_peak[i] = self.u_peak[i].max(row.u_v[i].abs());
        }
        for (n, bit) in self.counts.iter_mut().zip([
            flags::GAIN_CAPPED,
            flags::SATURATED,
            flags::STALE_INPUT,
            flags::DEADLINE_MISS,
            flags::OVERRUN_SKIPPED,
        ]) {
            *n += u64::from(row.flags & bit != 0);
        }
    }

    pub fn finish(&self, divergence: Option<&Divergence>) -> Metrics {
        let t = self.stats.tracking();
        let alpha = self.stats.alpha(f64::INFINITY);
        let bound = self.outcome.bound_rad;
        let outcome = if divergence.is_some() {
            Outcome::Diverged
        } else if self.max_after[0] > bound || self.max_after[1] > bound {
            Outcome::Unbounded
        } else {
            Outcome::Bounded
        };
        Metrics {
            outcome,
            s_e1: t.s_e1,
            s_e2: t.s_e2,
            settling_e1_s: t.settling_e1_s,
            settling_e2_s: t.settling_e2_s,
            in_bound_s: in_band_since(self.last_out_of_bound_s, self.stats.last_t_s()),
            plan_in_bound_s: in_band_since(self.plan_last_out_of_bound_s, self.stats.last_t_s()),
            max_abs_e1_after_settle_rad: self.max_after[0],
            max_abs_e2_after_settle_rad: self.max_after[1],
            e1_final_rad: t.e1_final,
            e2_final_rad: t.e2_final,
            alpha_hat_peak: if self.cycles == 0 { 0.0 } else { alpha.max },
            u_m_peak_v: self.u_peak[0],
            u_c_peak_v: self.u_peak[1],
            capped_cycles: self.counts[0],
            saturated_cycles: self.counts[1],
            dropped_states: self.counts[2],
            late_commands: self.counts[3],
            stalled_cycles: self.counts[4],
            cycles: self.cycles,
            diverged_at_s: divergence.map(|d| d.t_s),
            diverged_quantity: divergence.map(|d| d.quantity.clone()),
            overshoot_e1_rad: (self.start_sign[0] != 0.0).then_some(self.overshoot_rad[0]),
            overshoot_e2_rad: (self.start_sign[1] != 0.0).then_some(self.overshoot_rad[1]),
        }
    }
}

/// Beyond the bound, or NaN (which no comparison puts inside).
fn outside(e: f64, bound_rad: f64) -> bool {
    e.is_nan() || e.abs() > bound_rad
}

/// Metric columns of `sweep.csv`, in order, as text (round-trip precision; empty = none).
pub const METRIC_COLUMNS: [&str; 25] = [
    "outcome",
    "S_e1",
    "S_e2",
    "settling_e1_s",
    "settling_e2_s",
    "max_abs_e1_after_settle_rad",
    "max_abs_e2_after_settle_rad",
    "e1_final_rad",
    "e2_final_rad",
    "alpha_hat_peak",
    "u_m_peak_v",
    "u_c_peak_v",
    "capped_cycles",
    "saturated_cycles",
    "dropped_states",
    "late_commands",
    "stalled_cycles",
    "cycles",
    "diverged_at_s",
    "diverged_quantity",
    "worst_abs_e_after_settle_rad",
    "in_bound_s",
    "plan_in_bound_s",
    "overshoot_e1_rad",
    "overshoot_e2_rad",
];

fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| v.to_string())
}

impl Metrics {
    /// The larger ultimate error of the two axes (what ranks the worst scenarios after the divergences).
    pub fn worst_after_settle_rad(&self) -> f64 {
        self.max_abs_e1_after_settle_rad.max(self.max_abs_e2_after_settle_rad)
    }

    /// The larger overshoot of the two axes, rad (0 where neither has one).
    pub fn overshoot_rad(&self) -> f64 {
        self.overshoot_e1_rad.unwrap_or(0.0).max(self.overshoot_e2_rad.unwrap_or(0.0))
    }

    pub fn to_fields(&self) -> Vec<String> {
        vec![
            self.outcome.as_str().to_string(),
            self.s_e1.to_string(),
            self.s_e2.to_string(),
            opt(self.settling_e1_s),
            opt(self.settling_e2_s),
            self.max_abs_e1_after_settle_rad.to_string(),
            self.max_abs_e2_after_settle_rad.to_string(),
            self.e1_final_rad.to_string(),
            self.e2_final_rad.to_string(),
            self.alpha_hat_peak.to_string(),
            self.u_m_peak_v.to_string(),
            self.u_c_peak_v.to_string(),
            self.capped_cycles.to_string(),
            self.saturated_cycles.to_string(),
            self.dropped_states.to_string(),
            self.late_commands.to_string(),
            self.stalled_cycles.to_string(),
            self.cycles.to_string(),
            opt(self.diverged_at_s),
            self.diverged_quantity.clone().unwrap_or_default(),
            self.worst_after_settle_rad().to_string(),
            opt(self.in_bound_s),
            opt(self.plan_in_bound_s),
            opt(self.overshoot_e1_rad),
            opt(self.overshoot_e2_rad),
        ]
    }

    /// Reads the fields written by [`to_fields`](Self::to_fields); the error names the column.
    pub fn from_fields(f: &[&str]) -> Result<Metrics, String> {
        if f.len() != METRIC_COLUMNS.len() {
            return Err(format!("expected {} metric columns, found {}", METRIC_COLUMNS.len(), f.len()));
        }
        let num = |i: usize| f[i].parse::<f64>().map_err(|_| format!("column `{}`: {:?}", METRIC_COLUMNS[i], f[i]));
        let int = |i: usize| f[i].parse::<u64>().map_err(|_| format!("column `{}`: {:?}", METRIC_COLUMNS[i], f[i]));
        let opt = |i: usize| if f[i].is_empty() { Ok(None) } else { num(i).map(Some) };
        Ok(Metrics {
            outcome: Outcome::parse(f[0]).ok_or_else(|| format!("column `outcome`: {:?}", f[0]))?,
            s_e1: num(1)?,
            s_e2: num(2)?,
            settling_e1_s: opt(3)?,
            settling_e2_s: opt(4)?,
            in_bound_s: opt(21)?,
            plan_in_bound_s: opt(22)?,
            max_abs_e1_after_settle_rad: num(5)?,
            max_abs_e2_after_settle_rad: num(6)?,
            e1_final_rad: num(7)?,
            e2_final_rad: num(8)?,
            alpha_hat_peak: num(9)?,
            u_m_peak_v: num(10)?,
            u_c_peak_v: num(11)?,
            capped_cycles: int(12)?,
            saturated_cycles: int(13)?,
            dropped_states: int(14)?,
            late_commands: int(15)?,
            stalled_cycles: int(16)?,
            cycles: int(17)?,
            diverged_at_s: opt(18)?,
            diverged_quantity: if f[19].is_empty() { None } else { Some(f[19].to_string()) },
            overshoot_e1_rad: opt(23)?,
            overshoot_e2_rad: opt(24)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The in-bound time of a run whose errors are `e` (one row per ms, both axes) with a 0.5 rad bound.
    fn in_bound(e: &[[f64; 2]]) -> Option<f64> {
        let mut acc = MetricsAcc::new(&OutcomeConfig { settle_s: 0.0, bound_rad: 0.5 });
        for (k, e) in e.iter().enumerate() {
            acc.push(&TraceRow { t_s: k as f64 * 1e-3, x: [e[0], 0.0, e[1], 0.0], ..TraceRow::default() });
        }
        acc.finish(None).in_bound_s
    }

    #[test]
    fn the_in_bound_time_is_the_last_excursion_of_either_axis() {
        assert_eq!(in_bound(&[[0.1, -0.2], [0.5, -0.5], [0.0, 0.0]]), Some(0.0), "never outside (the edge is in)");
        assert_eq!(in_bound(&[[2.0, 0.0], [0.4, 0.0], [0.0, 0.7], [0.0, 0.1], [0.1, 0.1]]), Some(0.002));
        assert_eq!(in_bound(&[[-0.6, 0.0], [0.0, 0.0], [0.0, 0.0]]), Some(0.0));
        assert_eq!(in_bound(&[[0.0, 0.0], [0.0, 0.0], [0.0, -0.51]]), None, "ends outside");
        assert_eq!(in_bound(&[[0.0, 0.0], [f64::NAN, 0.0], [0.0, 0.0]]), Some(0.001), "a NaN error is outside");
        assert_eq!(in_bound(&[]), None, "no rows");
    }

    /// The overshoots of a run whose errors are `e` (one row per ms, both axes) with a 0.5 rad bound.
    fn overshoot(e: &[[f64; 2]]) -> (Option<f64>, Option<f64>) {
        let mut acc = MetricsAcc::new(&OutcomeConfig { settle_s: 0.0, bound_rad: 0.5 });
        for (k, e) in e.iter().enumerate() {
            acc.push(&TraceRow { t_s: k as f64 * 1e-3, x: [e[0], 0.0, e[1], 0.0], ..TraceRow::default() });
        }
        let m = acc.finish(None);
        let fields = m.to_fields();
        let back = Metrics::from_fields(&fields.iter().map(String::as_str).collect::<Vec<_>>()).unwrap();
        // (Not the whole row: a NaN error makes other figures NaN, which no equality holds.)
        assert_eq!((back.overshoot_e1_rad, back.overshoot_e2_rad), (m.overshoot_e1_rad, m.overshoot_e2_rad));
        (m.overshoot_e1_rad, m.overshoot_e2_rad)
    }

    #[test]
    fn the_overshoot_is_the_largest_error_past_the_target_of_an_axis_that_starts_outside_the_band() {
        // The turret starts 2 rad above and swings 0.3 below; the barrel starts inside the band: no overshoot.
        assert_eq!(overshoot(&[[2.0, 0.1], [0.4, 0.3], [-0.3, -0.9], [-0.1, 0.0]]), (Some(0.3), None));
        // Either sign of start; a swing inside the band still counts.
        assert_eq!(overshoot(&[[-1.0, 0.6], [-0.2, -0.7], [0.05, 0.0]]), (Some(0.05), Some(0.7)));
        // Never past the target: 0; a NaN first error gives none, a NaN later is passed over.
        assert_eq!(overshoot(&[[-0.6, f64::NAN], [-0.1, 2.0]]), (Some(0.0), None));
        assert_eq!(overshoot(&[[1.0, 0.0], [f64::NAN, 0.0], [-0.2, 0.0]]), (Some(0.2), None));
        assert_eq!(overshoot(&[[0.5, -0.5], [-0.4, 0.4]]), (None, None), "a first error on the band's edge is inside");
        assert_eq!(overshoot(&[]), (None, None), "no rows");
    }

    /// The figures of a run whose errors are `e` (one row per ms, both axes) under `outcome`.
    fn judged(outcome: OutcomeConfig, e: &[[f64; 2]]) -> Metrics {
        let mut acc = MetricsAcc::new(&outcome);
        for (k, e) in e.iter().enumerate() {
            acc.push(&TraceRow { t_s: k as f64 * 1e-3, x: [e[0], 0.0, e[1], 0.0], ..TraceRow::default() });
        }
        acc.finish(None)
    }

    #[test]
    fn the_outcome_and_the_ultimate_error_count_from_the_settle_time_on() {
        // Judged from t = 2 ms: the large errors before do not count, either axis beyond the bound after does,
        // and the bound's edge is inside.
        let oc = OutcomeConfig { settle_s: 0.002, bound_rad: 0.5 };
        let m = judged(oc.clone(), &[[3.0, -3.0], [2.0, 1.0], [0.4, -0.3], [0.1, 0.2]]);
        assert_eq!(m.outcome, Outcome::Bounded);
        assert_eq!((m.max_abs_e1_after_settle_rad, m.max_abs_e2_after_settle_rad), (0.4, 0.3));
        assert_eq!(judged(oc.clone(), &[[0.0, 0.0], [0.0, 0.0], [0.6, 0.0]]).outcome, Outcome::Unbounded);
        assert_eq!(judged(oc.clone(), &[[0.0, 0.0], [0.0, 0.0], [0.0, -0.6]]).outcome, Outcome::Unbounded);
        assert_eq!(judged(oc, &[[0.0, 0.0], [0.0, 0.0], [0.5, -0.5]]).outcome, Outcome::Bounded, "the edge is in");
    }

    #[test]
    fn each_flag_is_counted_in_its_own_figure_and_alpha_hat_s_peak_kept() {
        let mut acc = MetricsAcc::new(&OutcomeConfig::default());
        assert_eq!(acc.finish(None).alpha_hat_peak, 0.0, "no rows: no peak");
        let rows = [
            flags::GAIN_CAPPED,
            flags::SATURATED | flags::STALE_INPUT,
            flags::SATURATED,
            0,
            flags::DEADLINE_MISS | flags::OVERRUN_SKIPPED | flags::SATURATED,
        ];
        for (k, &f) in rows.iter().enumerate() {
            let alpha_hat = [0.5, 2.5, 1.0, 0.0, 0.25][k];
            acc.push(&TraceRow { t_s: k as f64 * 1e-3, flags: f, alpha_hat, ..TraceRow::default() });
        }
        let m = acc.finish(None);
        assert_eq!(
            (m.capped_cycles, m.saturated_cycles, m.dropped_states, m.late_commands, m.stalled_cycles, m.cycles),
            (1, 3, 1, 1, 1, 5)
        );
        assert_eq!(m.alpha_hat_peak, 2.5);
    }

    #[test]
    fn a_shaped_run_s_errors_are_each_axis_own_against_its_target() {
        // Axis 1 against a constant, axis 2 against a sine (a moving target): each row's joint and plan
        // differ per axis, so an index or a sign off anywhere shows.
        let targets = [
            turret_config::Reference::Constant { value_rad: 1.0 },
            turret_config::Reference::Sine { offset_rad: 0.0, amplitude_rad: 2.0, freq_rad_s: 1.0, phase_rad: 0.0 },
        ];
        let mut acc = MetricsAcc::new(&OutcomeConfig { settle_s: 0.0, bound_rad: 10.0 }).against_targets(targets);
        let t_s = 0.5;
        acc.push(&TraceRow {
            t_s,
            x: [0.0, 0.25, 0.0, -0.5],
            theta_hat_rad: [1.5, 0.25],
            theta_d_rad: [1.2, 0.5],
            theta_d_dot_rad_s: [0.75, 3.0],
            ..TraceRow::default()
        });
        let m = acc.finish(None);
        let want2 = 0.25 - 2.0 * t_s.sin();
        assert!((m.e1_final_rad - 0.5).abs() < 1e-12, "{}", m.e1_final_rad);
        assert!((m.e2_final_rad - want2).abs() < 1e-12, "{} against {want2}", m.e2_final_rad);
    }

    #[test]
    fn the_in_bound_time_survives_the_csv_fields() {
        let mut acc = MetricsAcc::new(&OutcomeConfig::default());
        for k in 0..5 {
            let e = if k < 2 { 1.0 } else { 0.0 };
            acc.push(&TraceRow { t_s: k as f64 * 1e-3, x: [e, 0.0, 0.0, 0.0], ..TraceRow::default() });
        }
        let m = acc.finish(None);
        assert_eq!(m.in_bound_s, Some(0.001));
        let fields = m.to_fields();
        let back = Metrics::from_fields(&fields.iter().map(String::as_str).collect::<Vec<_>>()).unwrap();
        assert_eq!(back, m);
        assert_eq!(m.plan_in_bound_s, Some(0.0), "unshaped, the plan is the reference");
    }

    #[test]
    fn a_shaped_run_is_judged_against_the_target_and_its_plan_timed() {
        // The target is 1 rad on both axes; the plan ramps there over 10 ms and the joint lags it by 0.1 rad.
        let target = turret_config::Reference::Constant { value_rad: 1.0 };
        let mut acc = MetricsAcc::new(&OutcomeConfig { settle_s: 0.0, bound_rad: 0.5 }).against_targets([target; 2]);
        for k in 0..20 {
            let plan = (k as f64 / 10.0).min(1.0);
            let joint = plan - 0.1;
            acc.push(&TraceRow {
                t_s: k as f64 * 1e-3,
                x: [joint - plan, 0.0, joint - plan, 0.0],
                theta_hat_rad: [joint; 2],
                theta_d_rad: [plan; 2],
                ..TraceRow::default()
            });
        }
        let m = acc.finish(None);
        // The plan is within 0.5 of 1 from k = 5 on, the joint from k = 6.
        assert_eq!((m.plan_in_bound_s, m.in_bound_s), (Some(0.004), Some(0.005)));
        assert!((m.e1_final_rad + 0.1).abs() < 1e-12, "the error against the target, not the plan");
    }
}
