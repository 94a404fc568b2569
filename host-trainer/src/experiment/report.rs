//! The markdown report of an experiment and the writing of its outputs.

use super::figures::write_figures;
use super::goals::goals;
use super::paper::{paper_pct, paper_value};
use super::records::{EvalRecord, Results, RunRecord};
use super::stats::{envs_in_order, group, num_spread, pct_spread, variants_in_order};
use host_trainer::run_dir::write_atomic;
use std::path::Path;

/// Writes results.json, report.md and the figures (atomically).
pub fn write_outputs(out: &Path, results: &Results) -> anyhow::Result<()> {
    write_atomic(
        &out.join("results.json"),
        &serde_json::to_vec_pretty(results)?,
    )?;
    let figs = write_figures(out, results);
    let md = render_report(results, &figs);
    write_atomic(&out.join("report.md"), md.as_bytes())
}

/// The markdown report. `figs` are file names (relative to the report) of written figures.
pub fn render_report(r: &Results, figs: &[String]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "# {}\n", r.title);
    let _ = writeln!(
        s,
        "Plan `{}`{}, {} seed(s), {} min of training per run (wall clock, this machine); tests: \
         the paper's protocol (5 runs x 1200 steps of 0.25 s, median team success over runs), \
         then the median over seeds with [min-max] over seeds. A test run is continuous, as the \
         paper's: the 500-step limit applies to each goal attempt (a timeout is 500 steps without \
         reaching the goal); \"episode-cut\" below it is the same test cut into the training's \
         500-step episodes, where each cut attempt counts as a failure (two per robot per run, \
         which cap that number at goals / (goals + 4) for two robots). Paper: 19 h (Env1) / 15 h \
         (Env2) of Gazebo training. Runs finished: {} ({} failed).\n",
        r.plan,
        if r.quick { " (--quick)" } else { "" },
        r.seeds,
        r.budget_minutes,
        r.runs.len(),
        r.runs.iter().filter(|x| x.error.is_some()).count()
    );
    for env in envs_in_order(r) {
        let _ = writeln!(s, "## {env}\n");
        let sets: Vec<String> = {
            let mut v: Vec<String> = Vec::new();
            for x in r.runs.iter().filter(|x| x.env == env) {
                for e in &x.evals {
                    if !v.contains(&e.start_set) {
                        v.push(e.start_set.clone());
                    }
                }
            }
            v
        };
        let mut head = String::from(
            "| variant | runs | train team success (paper) | train per robot | train collisions (paper) | per 1000 steps |",
        );
        let mut sep = String::from("|---|---|---|---|---|---|");
        for set in &sets {
            let _ = write!(head, " test {set} (paper) | test collisions {set} |");
            sep.push_str("---|---|");
        }
        head.push_str(" lazy index | path m/goal | wall s | env steps | steps/s | updates | ms/update | peak RSS MB |");
        sep.push_str("---|---|---|---|---|---|---|---|");
        let _ = writeln!(s, "{head}\n{sep}");
        for var in variants_in_order(r) {
            let all: Vec<&RunRecord> = r
                .runs
                .iter()
                .filter(|x| x.env == env && x.variant == var)
                .collect();
            if all.is_empty() {
                continue;
            }
            let g = group(r, &env, &var);
            let learner = all[0].learner.clone();
            let col =
                |fun: &dyn Fn(&RunRecord) -> f64| g.iter().map(|x| fun(x)).collect::<Vec<f64>>();
            let robots = g
                .iter()
                .map(|x| x.per_robot_success.len())
                .max()
                .unwrap_or(0);
            let per_robot: Vec<String> = (0..robots.min(4))
                .map(|i| {
                    pct_spread(
                        &g.iter()
                            .filter_map(|x| x.per_robot_success.get(i).copied())
                            .collect::<Vec<_>>(),
                    )
                })
                .collect();
            let mut row = format!(
                "| {var} | {}/{} | {} ({}) | {}{} | {} ({}) | {} |",
                g.len(),
                all.len(),
                pct_spread(&col(&|x| x.team_success)),
                paper_pct(paper_value(&learner, &env, "train")),
                per_robot.join(" / "),
                if robots > 4 { " / ..." } else { "" },
                num_spread(&col(&|x| x.collisions as f64), 0),
                paper_value(&learner, &env, "collisions")
                    .map(|v| format!("{v:.0} in 19 h"))
                    .unwrap_or_else(|| "-".into()),
                num_spread(
                    &g.iter()
                        .filter(|x| x.env_steps > 0)
                        .map(|x| 1000.0 * x.collisions as f64 / x.env_steps as f64)
                        .collect::<Vec<_>>(),
                    1
                ),
            );
            let mut lazy = Vec::new();
            let mut path = Vec::new();
            for set in &sets {
                let ev: Vec<&EvalRecord> = g
                    .iter()
                    .filter_map(|x| {
                        x.evals
                            .iter()
                            .find(|e| &e.start_set == set && e.error.is_none())
                    })
                    .collect();
                // The index is undefined without goals (eval reports 0 then).
                lazy.extend(ev.iter().filter(|e| e.goals > 0).map(|e| e.lazy_index));
                path.extend(
                    ev.iter()
                        .filter(|e| e.goals > 0)
                        .map(|e| e.mean_path_length),
                );
                let cut: Vec<f64> = ev
                    .iter()
                    .filter_map(|e| e.median_team_success_episode_cut)
                    .collect();
                let _ = write!(
                    row,
                    " {} ({}){} | {} |",
                    pct_spread(
                        &ev.iter()
                            .filter_map(|e| e.median_team_success)
                            .collect::<Vec<_>>()
                    ),
                    paper_pct(paper_value(&learner, &env, &format!("test:{set}"))),
                    if cut.is_empty() {
                        String::new()
                    } else {
                        format!("<br>episode-cut {}", pct_spread(&cut))
                    },
                    num_spread(
                        &ev.iter().map(|e| e.collisions as f64).collect::<Vec<_>>(),
                        0
                    ),
                );
            }
            let _ = write!(
                row,
                " {} | {} | {} | {} | {} | {} | {} | {} |",
                num_spread(&lazy, 2),
                num_spread(&path, 2),
                num_spread(&col(&|x| x.wall_s), 0),
                num_spread(&col(&|x| x.env_steps as f64), 0),
                num_spread(&col(&|x| x.env_steps_per_s), 1),
                num_spread(&col(&|x| x.updates as f64), 0),
                num_spread(
                    &g.iter()
                        .filter(|x| x.updates_per_s > 0.0)
                        .map(|x| 1000.0 / x.updates_per_s)
                        .collect::<Vec<_>>(),
                    1
                ),
                num_spread(&col(&|x| x.max_rss_kb as f64 / 1024.0), 0),
            );
            let _ = writeln!(s, "{row}");
        }
        s.push('\n');
    }
    let gl = goals(r);
    let _ = writeln!(
        s,
        "## Goals (the paper's table)\n\n| goal | result | value |\n|---|---|---|"
    );
    for g in &gl {
        let flag = match g.met {
            Some(true) => "met",
            Some(false) => "NOT met",
            None => "no data",
        };
        let _ = writeln!(s, "| {} | {flag} | {} |", g.text, g.detail);
    }
    let failed: Vec<&RunRecord> = r.runs.iter().filter(|x| x.error.is_some()).collect();
    if !failed.is_empty() {
        let _ = writeln!(s, "\n## Failed runs\n");
        for x in failed {
            let _ = writeln!(s, "- `{}`: {}", x.name, x.error.as_deref().unwrap_or(""));
        }
    }
    let eval_errs: Vec<String> = r
        .runs
        .iter()
        .flat_map(|x| {
            x.evals.iter().filter_map(move |e| {
                e.error
                    .as_ref()
                    .map(|m| format!("- `{}` {}: {m}", x.name, e.start_set))
            })
        })
        .collect();
    if !eval_errs.is_empty() {
        let _ = writeln!(s, "\n## Failed tests\n\n{}", eval_errs.join("\n"));
    }
    if !figs.is_empty() {
        let _ = writeln!(s, "\n## Figures\n");
        for f in figs {
            let _ = writeln!(s, "![{f}]({f})");
        }
    }
    let _ = writeln!(
        s,
        "\nPer-run training curves, heat maps and trajectories: `runs/<run>/plots/`. Raw numbers: \
         `results.json`; child logs: `logs/`."
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::testdata::synthetic;

    #[test]
    fn report_has_paper_numbers_and_flags_goals() {
        let r = synthetic();
        let md = render_report(&r, &[]);
        // Paper values beside ours.
        assert!(md.contains("70.0% [70.0-70.0] (67.00%)"), "{md}");
        assert!(md.contains("50.0% [50.0-50.0] (69.00%)"), "{md}");
        assert!(md.contains("(54.53%)") && md.contains("(44.98%)") && md.contains("(35.00%)"));
        assert!(md.contains("427390 in 19 h"));
        let g = goals(&r);
        let find = |t: &str| g.iter().find(|x| x.text.contains(t)).map(|x| x.met);
        assert_eq!(find("env1 test median from the training"), Some(Some(true)));
        assert_eq!(find("env1 test median from the centre"), Some(Some(false)));
        // Episode-cut (a second accounting): 75% >= 69%, shown beside the headline number.
        assert_eq!(
            find("env1 episode-cut test median from the centre"),
            Some(Some(true))
        );
        assert!(md.contains("<br>episode-cut 75.0% [75.0-75.0]"), "{md}");
        // Env2's only run failed: no data, not "met".
        assert_eq!(find("env2 test median"), Some(None));
        assert_eq!(find("env1: fewer training collisions"), Some(Some(true)));
        assert_eq!(find("env1 test from training"), Some(Some(true)));
        // centre: 50% < 60% (MADPG): ranking refuted.
        assert_eq!(find("env1 test from centre"), Some(Some(false)));
        assert!(md.contains("| NOT met |") && md.contains("| met |") && md.contains("| no data |"));
        assert!(md.contains("## Failed runs") && md.contains("cma-sa-cc-env2-s1"));
        assert!(md.contains("3/3"));
        // 100 collisions in 1500 steps = 66.7 per 1000.
        assert!(md.contains("| 66.7 [66.7-66.7] |"), "{md}");
    }

    #[test]
    fn outputs_are_written_and_reloadable() {
        let dir = std::env::temp_dir().join(format!("exp-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let r = synthetic();
        write_outputs(&dir, &r).unwrap();
        let back: Results =
            serde_json::from_slice(&std::fs::read(dir.join("results.json")).unwrap()).unwrap();
        assert_eq!(back.runs.len(), r.runs.len());
        let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
        assert!(md.contains("tests-env1.png"), "{md}");
        assert!(dir.join("tests-env1.png").exists());
        assert!(dir.join("box-env1-cma-sa-cc-centre.png").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
