//! `turret sim --figures`: the paper's comparison (Section VI-B, Figs 6-13) in one command. Runs continuous
//! ARC (the paper's law), the 1 kHz sampled ARC of the real-time system and the LQR baseline into
//! DIR/<case>/, writes every figure's data as CSV under DIR/figures/, draws them overlaid, and prints our
//! numbers next to the paper's claims.

use super::{Args, Case, DelaySamples, Outcome, build_config, run_case};
use anyhow::Context;
use std::fmt::Write as _;
use std::path::Path;
use turret_config::{Config, Law};
use turret_telemetry::TraceRow;

struct CaseSpec {
    name: &'static str,
    title: &'static str,
    law: Law,
    continuous: bool,
}

const CASES: [CaseSpec; 3] = [
    CaseSpec { name: "arc-continuous", title: "ARC (paper law, continuous)", law: Law::ArcPaper, continuous: true },
    CaseSpec { name: "arc-1khz", title: "ARC (1 kHz, capped, 1-sample delay)", law: Law::Arc, continuous: false },
    CaseSpec { name: "lqr", title: "LQR (continuous)", law: Law::Lqr, continuous: true },
];

/// One figure: a quantity per row, from each case.
pub struct Figure {
    pub file: &'static str,
    pub title: &'static str,
    pub y_label: &'static str,
    /// Voltages span ~1e-2..1e10 V: plotted on a symmetric log axis.
    pub symlog: bool,
    /// The plotted quantity of a row, given the accumulated error S_e up to it.
    pub value: fn(&TraceRow, &[f64; 2]) -> f64,
}

pub const FIGURES: [Figure; 9] = [
    Figure {
        file: "fig06_e1",
        title: "Fig. 6: tracking error e1",
        y_label: "e1 (rad)",
        symlog: false,
        value: |r, _| r.x[0],
    },
    Figure {
        file: "fig07_e2",
        title: "Fig. 7: tracking error e2",
        y_label: "e2 (rad)",
        symlog: false,
        value: |r, _| r.x[2],
    },
    Figure {
        file: "fig08_theta_hat1",
        title: "Fig. 8: angular position theta_hat1",
        y_label: "theta_hat1 (rad)",
        symlog: false,
        value: |r, _| r.theta_hat_rad[0],
    },
    Figure {
        file: "fig09_theta_hat2",
        title: "Fig. 9: angular position theta_hat2",
        y_label: "theta_hat2 (rad)",
        symlog: false,
        value: |r, _| r.theta_hat_rad[1],
    },
    Figure {
        file: "fig10_u_m",
        title: "Fig. 10: motor input u_m",
        y_label: "sign(u_m) log10(1 + |u_m| / 1 V)",
        symlog: true,
        value: |r, _| r.u_v[0],
    },
    Figure {
        file: "fig11_u_c",
        title: "Fig. 11: cylinder input u_c",
        y_label: "sign(u_c) log10(1 + |u_c| / 1 V)",
        symlog: true,
        value: |r, _| r.u_v[1],
    },
    Figure {
        file: "fig12_alpha_hat",
        title: "Fig. 12: adaptive parameter alpha_hat",
        y_label: "alpha_hat",
        symlog: false,
        value: |r, _| r.alpha_hat,
    },
    Figure {
        file: "fig13_S_e1",
        title: "Fig. 13: accumulated error S_e1",
        y_label: "S_e1 (rad s)",
        symlog: false,
        value: |_, s| s[0],
    },
    Figure {
        file: "fig13_S_e2",
        title: "Fig. 13: accumulated error S_e2",
        y_label: "S_e2 (rad s)",
        symlog: false,
        value: |_, s| s[1],
    },
];

/// sign(v) log10(1 + |v|): readable over 1e-2..1e10 V with both signs.
pub fn symlog(v: f64) -> f64 {
    v.signum() * v.abs().ln_1p() / std::f64::consts::LN_10
}

/// S_e = integral of |e_i| dt up to each row (rectangle rule, as TraceStats).
pub fn accumulated_error(rows: &[TraceRow]) -> Vec<[f64; 2]> {
    let mut out = Vec::with_capacity(rows.len());
    let mut s = [0.0; 2];
    for (k, r) in rows.iter().enumerate() {
        if k > 0 {
            let dt = r.t_s - rows[k - 1].t_s;
            s[0] += rows[k - 1].x[0].abs() * dt;
            s[1] += rows[k - 1].x[2].abs() * dt;
        }
        out.push(s);
    }
    out
}

/// One series of a figure: (t, y) points of one case.
pub type Series = (String, Vec<(f64, f64)>);

fn figure_series(fig: &Figure, outcomes: &[(&CaseSpec, Outcome)]) -> Vec<Series> {
    outcomes
        .iter()
        .map(|(spec, o)| {
            let acc = accumulated_error(&o.rows);
            let pts = o
                .rows
                .iter()
                .zip(&acc)
                .map(|(r, s)| {
                    let v = (fig.value)(r, s);
                    (r.t_s, if fig.symlog { symlog(v) } else { v })
                })
                .collect();
            (spec.title.to_string(), pts)
        })
        .collect()
}

fn write_csv(path: &Path, fig: &Figure, outcomes: &[(&CaseSpec, Outcome)]) -> anyhow::Result<()> {
    // Raw values (not symlog) in one column per case; rows on the 1 ms grid, empty after a case stopped.
    let n = outcomes.iter().map(|(_, o)| o.rows.len()).max().unwrap_or(0);
    let acc: Vec<Vec<[f64; 2]>> = outcomes.iter().map(|(_, o)| accumulated_error(&o.rows)).collect();
    let mut text = String::from("t");
    for (spec, _) in outcomes {
        let _ = write!(text, ",{}", spec.name);
    }
    text.push('\n');
    for k in 0..n {
        let t = outcomes.iter().find_map(|(_, o)| o.rows.get(k).map(|r| r.t_s)).unwrap_or(0.0);
        let _ = write!(text, "{t}");
        for (i, (_, o)) in outcomes.iter().enumerate() {
            match o.rows.get(k) {
                Some(r) => {
                    let _ = write!(text, ",{}", (fig.value)(r, &acc[i][k]));
                }
                None => text.push(','),
            }
        }
        text.push('\n');
    }
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// Mean and max |.| of a quantity over rows with t in [t0, t1).
fn window(rows: &[TraceRow], t0: f64, t1: f64, f: impl Fn(&TraceRow) -> f64) -> Option<(f64, f64)> {
    let vals: Vec<f64> = rows.iter().filter(|r| r.t_s >= t0 && r.t_s < t1).map(f).collect();
    if vals.is_empty() {
        return None;
    }
    let mean = vals.iter().sum::<f64>() / vals.len() as f64;
    let max_abs = vals.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    Some((mean, max_abs))
}

/// First time |e_axis| is inside `band`.
fn first_entry(rows: &[TraceRow], axis: usize, band: f64) -> Option<f64> {
    rows.iter().find(|r| r.x[2 * axis].abs() <= band).map(|r| r.t_s)
}

/// Largest |e_axis| from `t0` on.
fn max_after(rows: &[TraceRow], axis: usize, t0: f64) -> Option<f64> {
    rows.iter().filter(|r| r.t_s >= t0).map(|r| r.x[2 * axis].abs()).reduce(f64::max)
}

fn at(rows: &[TraceRow], t: f64) -> Option<&TraceRow> {
    rows.iter().find(|r| r.t_s >= t - 1e-9)
}

fn table(outcomes: &[(&CaseSpec, Outcome)], duration_s: f64) -> String {
    let mut s = String::new();
    let settle = |v: Option<f64>| v.map_or("never".to_string(), |v| format!("{v:.3} s"));
    let opt = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |v| format!("{v:.p$}"));
    let half = duration_s / 2.0;
    let _ = writeln!(s, "Section VI-B comparison ({duration_s} s; settling band = 2 % of |e(0)| = 0.1 rad)");
    for (spec, o) in outcomes {
        let t = &o.summary.tracking;
        let r = &o.rows;
        let _ = writeln!(s, "\n{} [{}]:", spec.title, spec.name);
        if let Some(d) = &o.divergence {
            let _ = writeln!(s, "  STOPPED: {d}");
        }
        let _ = writeln!(
            s,
            "  settling e1 {}, e2 {}   |   e1(4 s) = {}, e2(3.8 s) = {}",
            settle(t.settling_e1_s),
            settle(t.settling_e2_s),
            opt(at(r, 4.0).map(|r| r.x[0]), 4),
            opt(at(r, 3.8).map(|r| r.x[2]), 4)
        );
        let w_e1 = window(r, half, duration_s, |r| r.x[0]);
        let w_e2 = window(r, half, duration_s, |r| r.x[2]);
        let w_th2 = window(r, half, duration_s, |r| r.theta_hat_rad[1]);
        let _ = writeln!(
            s,
            "  over [{half}, {duration_s}) s: max|e1| {}, mean e2 {}, mean theta_hat2 {}",
            opt(w_e1.map(|w| w.1), 4),
            opt(w_e2.map(|w| w.0), 4),
            opt(w_th2.map(|w| w.0), 4)
        );
        let u_max = r.iter().fold([0.0f64; 2], |m, r| [m[0].max(r.u_v[0].abs()), m[1].max(r.u_v[1].abs())]);
        let _ = writeln!(
            s,
            "  final e1 {:.4e}, e2 {:.4e}; S_e1 {:.4}, S_e2 {:.4}; alpha_hat [{:.4e}, {:.4e}] final {:.4e}; \
             max|u_m| {:.3e} V, max|u_c| {:.3e} V; wall {:.2} s",
            t.e1_final,
            t.e2_final,
            t.s_e1,
            t.s_e2,
            o.summary.alpha_hat.min,
            o.summary.alpha_hat.max,
            o.summary.alpha_hat.final_value,
            u_max[0],
            u_max[1],
            o.wall_s
        );
        if let Some(i) = &o.integrator {
            let _ = writeln!(
                s,
                "  integrator: {} accepted + {} rejected steps, {} f evals, h in [{:.2e}, {:.2e}] s",
                i.accepted, i.rejected, i.rhs_evals, i.h_min_accepted, i.h_max_accepted
            );
        }
    }
    let _ = writeln!(s, "\nAgainst the paper's claims:");
    for (spec, o) in outcomes {
        let t = &o.summary.tracking;
        let verdict = |ok: bool| if ok { "reproduces" } else { "does NOT reproduce" };
        if spec.law == Law::Lqr {
            let e1_late = window(&o.rows, half, duration_s, |r| r.x[0]).map(|w| w.1);
            let e1_early = window(&o.rows, 0.0, 1.0, |r| r.x[0]).map(|w| w.1);
            let diverging = o.divergence.is_some() || matches!((e1_late, e1_early), (Some(l), Some(e)) if l > e);
            let e2 = window(&o.rows, half, duration_s, |r| r.x[2]).map(|w| w.0);
            let th2 = window(&o.rows, half, duration_s, |r| r.theta_hat_rad[1]).map(|w| w.0);
            let _ = writeln!(
                s,
                "  {}: paper: e1 diverges -> ours: max|e1| {} over the 2nd half vs {} in the 1st s: {}",
                spec.name,
                opt(e1_late, 3),
                opt(e1_early, 3),
                verdict(diverging)
            );
            let _ = writeln!(
                s,
                "  {}: paper: e2 -> ~7.5 after 10 s -> ours: mean e2 {}: {}",
                spec.name,
                opt(e2, 3),
                verdict(e2.is_some_and(|v| (v - 7.5).abs() < 0.75))
            );
            let _ = writeln!(
                s,
                "  {}: paper: theta_hat2 -> ~14 -> ours: mean theta_hat2 {}: {}",
                spec.name,
                opt(th2, 3),
                verdict(th2.is_some_and(|v| (v - 14.0).abs() < 1.4))
            );
        } else {
            let band = t.settling_band_rad;
            let stopped = o.divergence.is_some();
            for (axis, claim_s) in [(0usize, 4.0), (1usize, 3.8)] {
                let settled = if axis == 0 { t.settling_e1_s } else { t.settling_e2_s };
                let entry = first_entry(&o.rows, axis, band[axis]);
                let after = entry.and_then(|e| max_after(&o.rows, axis, e));
                let ok = !stopped && settled.is_some_and(|v| v < claim_s);
                let near = !stopped && entry.is_some_and(|v| v < claim_s);
                let _ = writeln!(
                    s,
                    "  {}: paper: e{} near 0 before {claim_s} s -> ours: enters |e{}| <= {} rad at {}, stays in it: \
                     {}, max |e{}| afterwards {} rad: {}",
                    spec.name,
                    axis + 1,
                    axis + 1,
                    band[axis],
                    settle(entry),
                    settled.map_or("never".to_string(), |v| format!("from {v:.3} s")),
                    axis + 1,
                    opt(after, 4),
                    if ok {
                        "reproduces"
                    } else if near {
                        "reaches the band in time but leaves it again (bounded, see the max)"
                    } else {
                        "does NOT reproduce (see the times)"
                    }
                );
            }
        }
    }
    s
}

pub fn main(base: &Config, args: &Args, out: &Path) -> anyhow::Result<()> {
    let trace = super::TraceOut::from_args(args.output.no_trace, args.output.decimate);
    let mut cases = Vec::new();
    for spec in &CASES {
        let duration = args.duration.unwrap_or(super::DEFAULT_DURATION_S);
        let mut config = build_config(base, Some(spec.law), super::DEFAULT_RATE_HZ, spec.continuous, duration)?;
        trace.record_in(&mut config);
        let case = Case {
            config,
            continuous: spec.continuous,
            delay: DelaySamples::One,
            rtol: args.rtol,
            atol: args.atol,
            trace,
            keep_rows: true,
        };
        crate::rundir::claim_check(&out.join(spec.name), args.output.overwrite)?;
        cases.push((spec, case));
    }
    // The three traces, and the figure CSVs (a row per 1 ms of each case).
    let est = crate::estimate::Estimate {
        trace_rows: cases.iter().map(|(_, c)| c.trace.rows_of(c.output_rows()) + c.output_rows()).sum(),
        row_bytes: turret_telemetry::estimated_row_bytes(false),
        hlog_lines: 0,
        input_records: cases.iter().map(|(_, c)| c.input_records()).sum(),
    };
    let warn = base.run.output_warn_mib;
    if let Some(w) = crate::estimate::check(out, &est, warn, "three traces and the figure data")? {
        errln!("{w}");
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut outcomes = Vec::new();
    for (spec, case) in cases {
        crate::rundir::claim(&out.join(spec.name), args.output.overwrite)?;
        errln!("sim --figures: running {} ...", spec.title);
        let o = run_case(&case, &out.join(spec.name), spec.name)?;
        super::print_outcome(spec.name, &o, &case.config);
        outcomes.push((spec, o));
    }
    let fig_dir = out.join("figures");
    std::fs::create_dir_all(&fig_dir).with_context(|| format!("cannot create {}", fig_dir.display()))?;
    for fig in &FIGURES {
        write_csv(&fig_dir.join(format!("{}.csv", fig.file)), fig, &outcomes)?;
        if !args.no_plots {
            let series = figure_series(fig, &outcomes);
            plot(&fig_dir, fig, &series)?;
        }
    }
    let text = table(&outcomes, args.duration.unwrap_or(super::DEFAULT_DURATION_S));
    out!("\n{text}");
    std::fs::write(out.join("comparison.txt"), &text)
        .with_context(|| format!("cannot write {}", out.join("comparison.txt").display()))?;
    outln!("\nfigures and data in {}", fig_dir.display());
    // The ARC cases must run through; a diverging LQR is one of the findings, not a failure of the command.
    if let Some((spec, o)) = outcomes.iter().find(|(s, o)| s.law != Law::Lqr && o.divergence.is_some()) {
        anyhow::bail!(
            "{} did not complete: {}",
            spec.name,
            o.divergence.as_ref().map(|d| d.to_string()).unwrap_or_default()
        );
    }
    Ok(())
}

fn plot(dir: &Path, fig: &Figure, series: &[Series]) -> anyhow::Result<()> {
    let series: Vec<crate::plot::Series> =
        series.iter().map(|(name, pts)| crate::plot::Series::new(name.clone(), pts.clone())).collect();
    crate::plot::line_chart(&dir.join(fig.file), fig.title, "t (s)", fig.y_label, &series, false)?;
    Ok(())
}
