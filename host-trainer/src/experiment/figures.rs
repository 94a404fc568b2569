//! The figures of an experiment report (PNG, plotters).

use super::paper::paper_value;
use super::records::{Results, RunRecord};
use super::stats::{envs_in_order, group, test_medians, variants_in_order};
use anyhow::bail;
use host_trainer::{learners, plots};
use std::collections::BTreeMap;
use std::path::Path;

/// Figures: the test medians per variant (one dot per seed), box plots of the evaluation runs
/// (host-trainer's `plots::eval_box`), and for more than one robot count the cost against robots.
/// Plot errors are reported in the file list as missing figures, never fatal.
pub(super) fn write_figures(out: &Path, r: &Results) -> Vec<String> {
    let mut figs = Vec::new();
    for env in envs_in_order(r) {
        for var in variants_in_order(r) {
            let g = group(r, &env, &var);
            let mut by_set: BTreeMap<String, Vec<(Vec<f64>, f64)>> = BTreeMap::new();
            for x in &g {
                for e in x.evals.iter().filter(|e| e.error.is_none()) {
                    let runs = by_set.entry(e.start_set.clone()).or_default();
                    for (i, t) in e.team_success_per_run.iter().enumerate() {
                        runs.push((
                            e.per_run_agent_success.get(i).cloned().unwrap_or_default(),
                            t.unwrap_or(f64::NAN),
                        ));
                    }
                }
            }
            for (set, per_run) in by_set {
                let name = format!("box-{env}-{var}-{set}.png");
                let title = format!("{var} on {env} from {set} (all seeds)");
                if plots::eval_box(&out.join(&name), &per_run, &title).is_ok() {
                    figs.push(name);
                }
            }
        }
        let name = format!("tests-{env}.png");
        if test_dots(&out.join(&name), r, &env).is_ok() {
            figs.push(name);
        }
    }
    let robots: Vec<u64> = {
        let mut v: Vec<u64> = r.runs.iter().map(|x| x.robots).collect();
        v.sort();
        v.dedup();
        v
    };
    if robots.len() > 1 && scaling_plot(&out.join("scaling.png"), r).is_ok() {
        figs.push("scaling.png".into());
    }
    figs
}

fn perr<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("plotting: {e}")
}

/// Test median per (variant, start set), one dot per seed, with the paper's value as a cross.
fn test_dots(path: &Path, r: &Results, env: &str) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let mut cols: Vec<(String, String, Vec<f64>, Option<f64>)> = Vec::new();
    for var in variants_in_order(r) {
        let g = group(r, env, &var);
        let learner = g.first().map(|x| x.learner.clone()).unwrap_or_default();
        let mut sets: Vec<String> = g
            .iter()
            .flat_map(|x| x.evals.iter().map(|e| e.start_set.clone()))
            .collect();
        sets.sort();
        sets.dedup();
        for set in sets {
            let v = test_medians(&g, &set);
            cols.push((
                format!("{var}/{set}"),
                set.clone(),
                v,
                paper_value(&learner, env, &format!("test:{set}")),
            ));
        }
    }
    if cols.is_empty() {
        bail!("no tests");
    }
    let root = BitMapBackend::new(path, (300 + 140 * cols.len() as u32, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{env}: test median team success per seed (x = paper)"),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(-0.5f64..cols.len() as f64 - 0.5, 0f64..1.05f64)
        .map_err(perr)?;
    let labels: Vec<String> = cols.iter().map(|c| c.0.clone()).collect();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(cols.len())
        .x_label_formatter(&|x: &f64| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                labels.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc("median team success")
        .draw()
        .map_err(perr)?;
    for (i, (_, _, v, p)) in cols.iter().enumerate() {
        chart
            .draw_series(
                v.iter()
                    .map(|&y| Circle::new((i as f64, y), 5, BLUE.filled())),
            )
            .map_err(perr)?;
        if let Some(p) = p {
            chart
                .draw_series([Cross::new((i as f64, *p), 8, RED.stroke_width(2))])
                .map_err(perr)?;
        }
    }
    root.present().map_err(perr)?;
    Ok(())
}

/// Peak RSS and ms per update against robot count, one line per learner.
fn scaling_plot(path: &Path, r: &Results) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let root = BitMapBackend::new(path, (1200, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let areas = root.split_evenly((1, 2));
    // In the registry's display order; a name it does not know after those, by name.
    let mut learners: Vec<String> = r.runs.iter().map(|x| x.learner.clone()).collect();
    let rank = |l: &String| learners::names().iter().position(|n| n == l);
    learners.sort_by(|a, b| (rank(a).is_none(), rank(a), a).cmp(&(rank(b).is_none(), rank(b), b)));
    learners.dedup();
    let max_n = r.runs.iter().map(|x| x.robots).max().unwrap_or(1) as f64;
    type Getter = fn(&RunRecord) -> Option<f64>;
    let panels: [(&str, Getter); 2] = [
        ("trainer peak RSS (MB)", |x| {
            (x.max_rss_kb > 0).then(|| x.max_rss_kb as f64 / 1024.0)
        }),
        ("wall ms per update", |x| {
            (x.updates_per_s > 0.0).then(|| 1000.0 / x.updates_per_s)
        }),
    ];
    for (area, (label, get)) in areas.iter().zip(panels) {
        let ymax = r
            .runs
            .iter()
            .filter(|x| x.error.is_none())
            .filter_map(get)
            .fold(1.0f64, f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(area)
            .caption(label, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..max_n + 1.0, 0f64..ymax)
            .map_err(perr)?;
        chart
            .configure_mesh()
            .x_desc("robots")
            .y_desc(label)
            .draw()
            .map_err(perr)?;
        for (i, l) in learners.iter().enumerate() {
            let c = Palette99::pick(i).to_rgba();
            let mut pts: Vec<(f64, f64)> = r
                .runs
                .iter()
                .filter(|x| &x.learner == l && x.error.is_none())
                .filter_map(|x| get(x).map(|y| (x.robots as f64, y)))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                .map_err(perr)?
                .label(l.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
                .map_err(perr)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(perr)?;
    }
    root.present().map_err(perr)?;
    Ok(())
}
