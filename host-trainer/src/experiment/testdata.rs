//! Synthetic results for the report and goal tests.

use super::records::{EvalRecord, Results, RunRecord};

pub fn run(
    env: &str,
    var: &str,
    seed: u64,
    train: f64,
    coll: u64,
    tests: &[(&str, f64)],
) -> RunRecord {
    RunRecord {
        name: format!("{var}-{env}-s{seed}"),
        env: env.into(),
        variant: var.into(),
        learner: var.into(),
        seed,
        robots: 2,
        stop_reason: "budget".into(),
        wall_s: 180.0,
        env_steps: 1500,
        env_steps_per_s: 8.3,
        updates: 1400,
        updates_per_s: 7.8,
        attempts: 30,
        team_success: train,
        per_robot_success: vec![train, train],
        collisions: coll,
        max_rss_kb: 300_000,
        evals: tests
            .iter()
            .map(|(set, m)| EvalRecord {
                start_set: (*set).into(),
                median_team_success: Some(*m),
                team_success_per_run: vec![Some(*m); 5],
                per_agent_success: vec![*m, *m],
                per_run_agent_success: vec![vec![*m, *m]; 5],
                collisions: 10,
                goals: 20,
                lazy_index: 0.5,
                mean_path_length: 2.5,
                median_team_success_episode_cut: Some((*m + 0.25).min(1.0)),
                error: None,
            })
            .collect(),
        ..Default::default()
    }
}

pub fn synthetic() -> Results {
    let mut runs = Vec::new();
    for seed in 1..=3 {
        // CMA-SA&CC meets Env1 training start (0.70 >= 0.67) but not centre (0.50 < 0.69).
        runs.push(run(
            "env1",
            "cma-sa-cc",
            seed,
            0.6,
            100,
            &[("training", 0.70), ("centre", 0.50)],
        ));
        runs.push(run(
            "env1",
            "madpg-tdec",
            seed,
            0.4,
            200,
            &[("training", 0.40), ("centre", 0.60)],
        ));
        runs.push(run(
            "env1",
            "stapp",
            seed,
            0.3,
            300,
            &[("training", 0.30), ("centre", 0.10)],
        ));
    }
    let mut failed = run("env2", "cma-sa-cc", 1, 0.0, 0, &[]);
    failed.error = Some("train exited non-zero".into());
    runs.push(failed);
    Results {
        plan: "paper".into(),
        title: "test".into(),
        quick: true,
        budget_minutes: 3.0,
        seeds: 3,
        runs,
    }
}
