//! The plan file of an experiment (`configs/experiments/*.toml`): environments, variants, budgets,
//! and the settings a run of it takes from the command line.

use super::Options;
use anyhow::{bail, Context};
use host_trainer::learners::{self, LearnerInfo};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One environment of a plan.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSpec {
    pub name: String,
    /// Train config (configs/env1.toml), relative to the working directory.
    pub config: PathBuf,
    /// Map for `eval --map`.
    pub map: PathBuf,
    /// Start sets to evaluate from (`eval --start-set`).
    pub eval_start_sets: Vec<String>,
}

/// One variant: a learner and config overrides.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct VariantSpec {
    pub name: String,
    /// The registered learner this variant trains (`learner.algorithm`), with the robot setup it
    /// asks for (`LearnerInfo::robots`); also the paper column the report sets beside it.
    pub learner: String,
    /// `train --set` overrides, `section.key=value` in TOML syntax, applied after the learner's.
    #[serde(default)]
    pub sets: Vec<String>,
}

impl VariantSpec {
    /// The registered learner this variant names.
    pub fn learner_info(&self) -> anyhow::Result<&'static LearnerInfo> {
        learners::find(&self.learner).ok_or_else(|| {
            anyhow::anyhow!(
                "variant {}: learner {:?} is not registered; registered: {}",
                self.name,
                self.learner,
                learners::names().join(", ")
            )
        })
    }

    /// Every `train --set` of this variant, in order (a later one wins): its learner, the robot
    /// setup the learner asks for, then the variant's own `sets`.
    pub fn train_sets(&self) -> anyhow::Result<Vec<String>> {
        let info = self.learner_info()?;
        let mut s = vec![format!("learner.algorithm={:?}", info.name)];
        s.extend(info.robots.sets());
        s.extend(self.sets.iter().cloned());
        Ok(s)
    }
}

/// Refuses a plan whose variants name an unregistered learner, before anything runs.
pub fn check_variants(path: &std::path::Path, variants: &[VariantSpec]) -> anyhow::Result<()> {
    for v in variants {
        v.learner_info()
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    }
    Ok(())
}

/// A plan file (`configs/experiments/*.toml`).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    pub name: String,
    pub title: String,
    pub budget_minutes: f64,
    pub quick_budget_minutes: f64,
    pub seeds: u32,
    pub eval_runs: u32,
    pub eval_minutes: f64,
    pub env: Vec<EnvSpec>,
    pub variant: Vec<VariantSpec>,
}

/// Loads a plan by kind name (configs/experiments/<kind>.toml) or path.
pub fn load_plan(kind: &str) -> anyhow::Result<Plan> {
    let path = if kind.ends_with(".toml") {
        PathBuf::from(kind)
    } else {
        match kind {
            "paper" | "ablations" | "scaling" => {
                PathBuf::from(format!("configs/experiments/{kind}.toml"))
            }
            _ => bail!(
                "experiment `{kind}`: expected paper, ablations, scaling or a plan .toml file"
            ),
        }
    };
    let plan: Plan = read_plan(&path)?;
    check_variants(&path, &plan.variant)?;
    Ok(plan)
}

/// Reads and parses a plan file, naming the file in every error.
pub(super) fn read_plan<T: serde::de::DeserializeOwned>(path: &Path) -> anyhow::Result<T> {
    let text = std::fs::read_to_string(path).with_context(|| {
        format!(
            "reading plan {} (run from the repository root)",
            path.display()
        )
    })?;
    toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Whether `kind` names the built-in plan `name`, or a plan file with the top-level key `key`
/// (how each plan kind tells its files apart).
pub(super) fn names_plan(kind: &str, name: &str, key: &str) -> bool {
    kind == name
        || (kind.ends_with(".toml")
            && std::fs::read_to_string(kind)
                .ok()
                .and_then(|t| t.parse::<toml::Table>().ok())
                .is_some_and(|t| t.contains_key(key)))
}

/// Where and how an experiment runs, from its command line and its plan's values.
pub(super) struct RunSettings {
    pub seeds: u32,
    /// Training budget per run, minutes.
    pub budget: f64,
    /// The output directory (created, with `logs/`, and made absolute).
    pub out: PathBuf,
    /// `out/runs`: the runs' directories.
    pub runs_dir: PathBuf,
    /// This executable, which the experiment starts as its `train` children.
    pub exe: PathBuf,
    /// `out/results.json`.
    pub results_path: PathBuf,
}

/// The [`RunSettings`] of an experiment: `--seeds`, `--budget-minutes`, `--quick` and `--out` over
/// the plan's values.
pub(super) fn run_settings(
    opts: &Options,
    plan_name: &str,
    plan_seeds: u32,
    budget_minutes: f64,
    quick_budget_minutes: f64,
) -> anyhow::Result<RunSettings> {
    let seeds = opts
        .seeds
        .unwrap_or(if opts.quick { 1 } else { plan_seeds })
        .max(1);
    let budget = opts.budget_minutes.unwrap_or(if opts.quick {
        quick_budget_minutes
    } else {
        budget_minutes
    });
    if !(budget > 0.0 && budget.is_finite()) {
        bail!("--budget-minutes {budget}: expected a positive number of minutes");
    }
    let out = opts.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "experiments/{plan_name}{}",
            if opts.quick { "-quick" } else { "" }
        ))
    });
    std::fs::create_dir_all(out.join("logs"))
        .with_context(|| format!("creating {}", out.display()))?;
    let out = out.canonicalize()?;
    Ok(RunSettings {
        seeds,
        budget,
        runs_dir: out.join("runs"),
        exe: std::env::current_exe().context("locating host-trainer")?,
        results_path: out.join("results.json"),
        out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn shipped_plans_parse() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        for k in ["paper", "ablations", "scaling", "twin-critics", "learners"] {
            let p = root.join(format!("configs/experiments/{k}.toml"));
            let plan = load_plan(p.to_str().unwrap()).unwrap();
            assert!(!plan.env.is_empty() && !plan.variant.is_empty(), "{k}");
        }
    }

    #[test]
    fn every_learners_train_sets_load_on_every_shipped_config() {
        // A renamed config key in a learner's robot setup fails here, not in a child process.
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        for info in learners::LEARNERS {
            let var = VariantSpec {
                name: info.name.into(),
                learner: info.name.into(),
                sets: Vec::new(),
            };
            let sets = var.train_sets().unwrap();
            assert_eq!(sets[0], format!("learner.algorithm=\"{}\"", info.name));
            for c in ["env1", "env2", "general"] {
                let path = root.join(format!("configs/{c}.toml"));
                let cfg = host_trainer::config::ExperimentConfig::load(&path, &sets)
                    .unwrap_or_else(|e| panic!("{}: {c}: {e:#}", info.name));
                assert_eq!(cfg.learner.algorithm.name(), info.name);
            }
        }
        let bad = VariantSpec {
            name: "x".into(),
            learner: "no-such-learner".into(),
            sets: Vec::new(),
        };
        let e = bad.train_sets().unwrap_err().to_string();
        assert!(
            e.contains("not registered") && e.contains("cma-sa-cc"),
            "{e}"
        );
    }
}
