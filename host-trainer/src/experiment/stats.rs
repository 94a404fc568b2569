//! Statistics over seeds: medians, "median [min-max]" cells, and the runs and tests of one
//! environment and variant.

use super::records::{EvalRecord, Results, RunRecord};

/// The median over seeds (`eval`'s one definition); `None` when there is no value.
pub(super) fn median(v: &[f64]) -> Option<f64> {
    host_trainer::eval::median_of(v)
}

/// "median [min-max]" over seeds, as percent.
pub(super) fn pct_spread(v: &[f64]) -> String {
    match median(v) {
        None => "no data".into(),
        Some(m) if v.len() == 1 => format!("{:.1}%", 100.0 * m),
        Some(m) => {
            let lo = v.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            format!("{:.1}% [{:.1}-{:.1}]", 100.0 * m, 100.0 * lo, 100.0 * hi)
        }
    }
}

pub(super) fn num_spread(v: &[f64], prec: usize) -> String {
    match median(v) {
        None => "-".into(),
        Some(m) if v.len() == 1 => format!("{m:.prec$}"),
        Some(m) => {
            let lo = v.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            format!("{m:.prec$} [{lo:.prec$}-{hi:.prec$}]")
        }
    }
}

/// Successful runs of (env, variant).
pub(super) fn group<'a>(r: &'a Results, env: &str, variant: &str) -> Vec<&'a RunRecord> {
    r.runs
        .iter()
        .filter(|x| x.env == env && x.variant == variant && x.error.is_none())
        .collect()
}

pub(super) fn test_medians(runs: &[&RunRecord], set: &str) -> Vec<f64> {
    test_values(runs, set, |e| e.median_team_success)
}

pub(super) fn test_values(
    runs: &[&RunRecord],
    set: &str,
    value: impl Fn(&EvalRecord) -> Option<f64>,
) -> Vec<f64> {
    runs.iter()
        .filter_map(|r| {
            r.evals
                .iter()
                .find(|e| e.start_set == set && e.error.is_none())
                .and_then(&value)
        })
        .collect()
}

pub(super) fn variants_in_order(r: &Results) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for x in &r.runs {
        if !v.contains(&x.variant) {
            v.push(x.variant.clone());
        }
    }
    v
}
pub(super) fn envs_in_order(r: &Results) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for x in &r.runs {
        if !v.contains(&x.env) {
            v.push(x.env.clone());
        }
    }
    v
}
