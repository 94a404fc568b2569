//! The paper's numbers (docs/paper-facts.md#results, Sec. V), to set beside ours.

use host_trainer::learners;

/// The paper's number for `learner` (as fractions); `None` for a learner without a paper column
/// (`LearnerInfo::paper`) or a measure the paper does not give. `measure` is one of `train` (team
/// training success), `collisions` (Env1 training collisions), `test:<start set>`.
pub fn paper_value(learner: &str, env: &str, measure: &str) -> Option<f64> {
    let col = learners::find(learner)?.paper?.column;
    // One column per learner of the paper, in `PaperColumn::column` order.
    let row: [f64; 3] = match (env, measure) {
        ("env1", "train") => [0.5453, 0.4498, 0.35],
        ("env2", "train") => [0.5776, 0.2261, 0.1101],
        ("env1", "collisions") => [427390.0, 837078.0, 813172.0],
        ("env1", "test:training") => [0.67, 0.42, 0.36],
        ("env1", "test:centre") => [0.69, 0.61, 0.20],
        ("env2", "test:training") => [0.91, 0.13, 0.0001],
        _ => return None,
    };
    row.get(col).copied()
}

pub(super) fn paper_pct(v: Option<f64>) -> String {
    v.map(|x| format!("{:.2}%", 100.0 * x))
        .unwrap_or_else(|| "-".into())
}
