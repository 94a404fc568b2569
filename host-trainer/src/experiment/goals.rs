//! The paper's goals, judged on an experiment's results.

use super::records::Results;
use super::stats::{group, median, test_medians, test_values};
use host_trainer::learners::{self, LearnerInfo};

/// A goal from the paper's table and whether the results meet it (None: no data).
#[derive(Debug, Clone, PartialEq)]
pub struct Goal {
    pub text: String,
    pub met: Option<bool>,
    pub detail: String,
}

/// The paper's goals for its method (the learner in paper column 0, CMA-SA&CC), judged on the
/// median over seeds. The paper plan names each variant after its learner, so a learner's runs
/// are the variant of its name.
pub fn goals(r: &Results) -> Vec<Goal> {
    let mut g = Vec::new();
    let cols = learners::paper_learners();
    let Some(own) = cols.first() else {
        return g;
    };
    let med = |env: &str, var: &str, set: &str| median(&test_medians(&group(r, env, var), set));
    for (env, set, target) in [
        ("env1", "training", 0.67),
        ("env1", "centre", 0.69),
        ("env2", "training", 0.91),
    ] {
        let m = med(env, own.name, set);
        g.push(Goal {
            text: format!(
                "{} {env} test median from the {set} start >= {:.0}%",
                own.label,
                100.0 * target
            ),
            met: m.map(|m| m >= target),
            detail: m
                .map(|m| format!("{:.1}%", 100.0 * m))
                .unwrap_or_else(|| "no data".into()),
        });
        let u = median(&test_values(&group(r, env, own.name), set, |e| {
            e.median_team_success_episode_cut
        }));
        if let Some(u) = u {
            g.push(Goal {
                text: format!(
                    "{} {env} episode-cut test median from the {set} start >= {:.0}% \
                     (the tests cut into 500-step episodes; for comparison)",
                    own.label,
                    100.0 * target
                ),
                met: Some(u >= target),
                detail: format!("{:.1}%", 100.0 * u),
            });
        }
    }
    let envs: Vec<String> = {
        let mut e: Vec<String> = r.runs.iter().map(|x| x.env.clone()).collect();
        e.dedup();
        e.sort();
        e.dedup();
        e
    };
    let labels = |sep: &str, of: &dyn Fn(&LearnerInfo) -> &str| {
        cols.iter().map(|l| of(l)).collect::<Vec<_>>().join(sep)
    };
    let baselines = if cols.len() == 3 {
        "both baselines"
    } else {
        "every baseline"
    };
    for env in &envs {
        // Per 1000 environment steps: the learners run at different speeds within one budget.
        let coll = |v: &str| {
            median(
                &group(r, env, v)
                    .iter()
                    .filter(|x| x.env_steps > 0)
                    .map(|x| 1000.0 * x.collisions as f64 / x.env_steps as f64)
                    .collect::<Vec<_>>(),
            )
        };
        let c: Vec<Option<f64>> = cols.iter().map(|l| coll(l.name)).collect();
        // The paper's method below every baseline.
        let met = c
            .iter()
            .copied()
            .collect::<Option<Vec<f64>>>()
            .map(|c| c[1..].iter().all(|&b| c[0] < b));
        g.push(Goal {
            text: format!(
                "{} {env}: fewer training collisions (per env step) than {baselines}",
                own.label
            ),
            met,
            detail: format!(
                "training collisions per 1000 env steps {} ({})",
                c.iter().map(|&x| opt(x)).collect::<Vec<_>>().join(" / "),
                labels(" / ", &|l| l.paper.map_or(l.label, |p| p.short))
            ),
        });
        let sets: Vec<String> = {
            let mut s: Vec<String> = group(r, env, own.name)
                .iter()
                .flat_map(|x| x.evals.iter().map(|e| e.start_set.clone()))
                .collect();
            s.sort();
            s.dedup();
            s
        };
        for set in sets {
            let m: Vec<Option<f64>> = cols.iter().map(|l| med(env, l.name, &set)).collect();
            // The paper's ranking: each column above the next.
            let met = m
                .iter()
                .copied()
                .collect::<Option<Vec<f64>>>()
                .map(|m| m.windows(2).all(|w| w[0] > w[1]));
            let p = |x: Option<f64>| {
                x.map(|x| format!("{:.1}%", 100.0 * x))
                    .unwrap_or_else(|| "-".into())
            };
            g.push(Goal {
                text: format!(
                    "ranking {}, {env} test from {set}",
                    labels(" > ", &|l| l.label)
                ),
                met,
                detail: m.iter().map(|&x| p(x)).collect::<Vec<_>>().join(" / "),
            });
        }
    }
    g
}

fn opt(x: Option<f64>) -> String {
    x.map(|x| format!("{x:.1}")).unwrap_or_else(|| "-".into())
}
