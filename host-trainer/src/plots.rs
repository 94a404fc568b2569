//! PNG figures of a run (plotters, bitmap backend):
//!
//! - `success_ratio.png`: success ratio per robot and for the team over training, a moving
//!   window over goal attempts (the paper's Fig. 7/8);
//! - `heatmap.png`: visited positions (log-scaled counts per bin) with collision points (Fig. 9/10);
//! - `trajectories.png`: each robot's last successful path to a goal;
//! - `eval_box.png`: the evaluation's success rate per run, per robot and team, as box plots
//!   (Fig. 11-13).

use crate::metrics::{Attempt, Footprint, Outcome};
use plotters::prelude::*;
use std::path::Path;

/// What plots need of the map: solid polygons and the bounding box.
#[derive(Debug, Clone, Default)]
pub struct MapOutline {
    pub solids: Vec<Vec<(f32, f32)>>,
    pub min: (f32, f32),
    pub max: (f32, f32),
}

const ROBOT_COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];

fn robot_color(r: usize) -> RGBColor {
    ROBOT_COLORS[r % ROBOT_COLORS.len()]
}

type PlotResult = anyhow::Result<()>;

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("plotting: {e}")
}

/// Moving-window success ratio: for each attempt i of a series, successes / attempts over the
/// last `window` attempts of that series, at the env step the attempt ended.
pub fn moving_success(rows: &[&Attempt], window: usize) -> Vec<(f64, f64)> {
    let window = window.max(1);
    let mut out = Vec::with_capacity(rows.len());
    let mut succ = 0usize;
    for (i, a) in rows.iter().enumerate() {
        succ += (a.outcome == Outcome::Success) as usize;
        if i >= window {
            succ -= (rows[i - window].outcome == Outcome::Success) as usize;
        }
        let n = (i + 1).min(window);
        out.push((a.env_step as f64, succ as f64 / n as f64));
    }
    out
}

/// Fig. 7/8: success ratio per robot and team over training.
pub fn success_ratio(path: &Path, rows: &[Attempt], n_robots: usize, title: &str) -> PlotResult {
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let max_step = rows.iter().map(|a| a.env_step).max().unwrap_or(1).max(1) as f64;
    let window = (rows.len() / (10 * n_robots.max(1))).clamp(10, 200);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{title}: success ratio (window {window} attempts)"),
            ("sans-serif", 24),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..max_step, 0f64..1f64)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("environment step")
        .y_desc("success ratio")
        .draw()
        .map_err(err)?;
    for r in 0..n_robots {
        let series: Vec<&Attempt> = rows.iter().filter(|a| a.robot as usize == r).collect();
        let c = robot_color(r);
        chart
            .draw_series(LineSeries::new(
                moving_success(&series, window),
                c.stroke_width(2),
            ))
            .map_err(err)?
            .label(format!("robot {r}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    let all: Vec<&Attempt> = rows.iter().collect();
    chart
        .draw_series(LineSeries::new(
            moving_success(&all, window * n_robots.max(1)),
            BLACK.stroke_width(3),
        ))
        .map_err(err)?
        .label("team")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(3)));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

type MapCoords =
    Cartesian2d<plotters::coord::types::RangedCoordf32, plotters::coord::types::RangedCoordf32>;

fn map_chart<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    map: &MapOutline,
    caption: &str,
) -> anyhow::Result<ChartContext<'a, BitMapBackend<'b>, MapCoords>> {
    let pad = 0.2;
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 22))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(
            map.min.0 - pad..map.max.0 + pad,
            map.min.1 - pad..map.max.1 + pad,
        )
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()
        .map_err(err)?;
    draw_walls(&mut chart, map)?;
    Ok(chart)
}

/// The map's walls, filled grey (drawn again over a heat map so bins never hide them).
fn draw_walls(
    chart: &mut ChartContext<'_, BitMapBackend<'_>, MapCoords>,
    map: &MapOutline,
) -> PlotResult {
    chart
        .draw_series(
            map.solids
                .iter()
                .map(|p| Polygon::new(p.clone(), RGBColor(90, 90, 90).filled())),
        )
        .map_err(err)?;
    Ok(())
}

/// Square-ish pixel size for a map plot of about 800 pixels wide.
fn map_size(map: &MapOutline) -> (u32, u32) {
    let w = (map.max.0 - map.min.0 + 0.4).max(0.5);
    let h = (map.max.1 - map.min.1 + 0.4).max(0.5);
    let px = 800.0;
    (px as u32 + 60, (px * h / w) as u32 + 90)
}

/// Fig. 9/10: visits per bin (log colour scale) with collision points.
pub fn heatmap(path: &Path, map: &MapOutline, fp: &Footprint, title: &str) -> PlotResult {
    let root = BitMapBackend::new(path, map_size(map)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = map_chart(
        &root,
        map,
        &format!("{title}: visited positions and collisions (x)"),
    )?;
    let bins = fp.bins();
    let max = bins.iter().map(|b| b.2).max().unwrap_or(1).max(1) as f64;
    let b = fp.bin_m.max(1e-3);
    chart
        .draw_series(bins.iter().map(|&(ix, iy, n)| {
            let v = ((n as f64).ln_1p() / max.ln_1p()).clamp(0.0, 1.0);
            let (x0, y0) = (ix as f32 * b, iy as f32 * b);
            Rectangle::new([(x0, y0), (x0 + b, y0 + b)], heat(v).filled())
        }))
        .map_err(err)?;
    draw_walls(&mut chart, map)?;
    chart
        .draw_series(
            fp.collisions
                .iter()
                .map(|&(_, x, y)| Cross::new((x, y), 4, RED.stroke_width(2))),
        )
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

/// White -> yellow -> red -> dark red.
fn heat(v: f64) -> RGBColor {
    let v = v.clamp(0.0, 1.0);
    let (r, g, b) = if v < 0.5 {
        let t = v * 2.0;
        (255.0, 255.0 - 80.0 * t, 200.0 * (1.0 - t))
    } else {
        let t = (v - 0.5) * 2.0;
        (255.0 - 120.0 * t, 175.0 * (1.0 - t), 0.0)
    };
    RGBColor(r as u8, g as u8, b as u8)
}

/// Each robot's last successful path to a goal (start: circle, goal: star).
pub fn trajectories(path: &Path, map: &MapOutline, fp: &Footprint, title: &str) -> PlotResult {
    let root = BitMapBackend::new(path, map_size(map)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = map_chart(
        &root,
        map,
        &format!("{title}: last path to a goal per robot"),
    )?;
    for (&r, pts) in &fp.last_success_path {
        let c = robot_color(r as usize);
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(3)))
            .map_err(err)?
            .label(format!("robot {r} ({} steps)", pts.len()))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
        if let (Some(&s), Some(&g)) = (pts.first(), pts.last()) {
            chart
                .draw_series([Circle::new(s, 6, c.filled())])
                .map_err(err)?;
            chart
                .draw_series([TriangleMarker::new(g, 9, BLACK.filled())])
                .map_err(err)?;
        }
    }
    if !fp.last_success_path.is_empty() {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Fig. 11-13: box plot of success rate per evaluation run, per robot and team.
/// `per_run[k]` holds one run's (per-robot rates, team rate); NaN: no data, left out.
pub fn eval_box(path: &Path, per_run: &[(Vec<f64>, f64)], title: &str) -> PlotResult {
    let n_robots = per_run.iter().map(|r| r.0.len()).max().unwrap_or(0);
    let mut groups: Vec<(String, Vec<f64>)> = (0..n_robots)
        .map(|r| {
            (
                format!("robot {r}"),
                per_run
                    .iter()
                    .filter_map(|p| p.0.get(r).copied())
                    .filter(|v| v.is_finite())
                    .collect(),
            )
        })
        .collect();
    groups.push((
        "team".into(),
        per_run
            .iter()
            .map(|p| p.1)
            .filter(|v| v.is_finite())
            .collect(),
    ));
    let root = BitMapBackend::new(path, (800, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let labels: Vec<String> = groups.iter().map(|g| g.0.clone()).collect();
    let fmt = |v: &SegmentValue<usize>| match v {
        SegmentValue::CenterOf(i) | SegmentValue::Exact(i) => {
            labels.get(*i).cloned().unwrap_or_default()
        }
        SegmentValue::Last => String::new(),
    };
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{title}: evaluation success rate ({} runs)", per_run.len()),
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d((0..groups.len()).into_segmented(), 0f32..1.05f32)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_label_formatter(&fmt)
        .y_desc("success rate")
        .draw()
        .map_err(err)?;
    for (i, (_, vals)) in groups.iter().enumerate() {
        if vals.is_empty() {
            continue;
        }
        let q = Quartiles::new(vals);
        let c = if i < n_robots { robot_color(i) } else { BLACK };
        chart
            .draw_series([Boxplot::new_vertical(SegmentValue::CenterOf(i), &q)
                .width(50)
                .whisker_width(0.5)
                .style(c.stroke_width(2))])
            .map_err(err)?;
        chart
            .draw_series(
                vals.iter()
                    .map(|&v| Circle::new((SegmentValue::CenterOf(i), v as f32), 4, c.filled())),
            )
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn att(i: u64, robot: u16, ok: bool) -> Attempt {
        Attempt {
            attempt: i,
            env_step: i * 10,
            robot,
            episode: 0,
            outcome: if ok {
                Outcome::Success
            } else {
                Outcome::Collision
            },
            steps: 10,
            reward: 0.0,
            path_m: 1.0,
        }
    }

    #[test]
    fn moving_window_ratio() {
        let rows: Vec<Attempt> = (0..6).map(|i| att(i, 0, i >= 3)).collect();
        let refs: Vec<&Attempt> = rows.iter().collect();
        let m = moving_success(&refs, 3);
        let ys: Vec<f64> = m.iter().map(|p| p.1).collect();
        assert_eq!(ys, vec![0.0, 0.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]);
        assert_eq!(m[5].0, 50.0);
    }

    fn png_ok(p: &Path) {
        let b = std::fs::read(p).unwrap();
        assert!(b.starts_with(b"\x89PNG"), "{} is a PNG", p.display());
        assert!(b.len() > 2000, "{} has content", p.display());
    }

    #[test]
    fn all_plots_render() {
        let dir = tempfile::tempdir().unwrap();
        let rows: Vec<Attempt> = (0..300)
            .map(|i| att(i, (i % 2) as u16, (i * 7) % 10 < (i / 40)))
            .collect();
        success_ratio(&dir.path().join("s.png"), &rows, 2, "test").unwrap();
        let map = MapOutline {
            solids: vec![vec![(-1.0, -1.0), (1.0, -1.0), (1.0, -0.9), (-1.0, -0.9)]],
            min: (-1.0, -1.0),
            max: (1.0, 1.0),
        };
        let mut fp = Footprint::new(0.1);
        fp.visits.insert("0,0".into(), 50);
        fp.visits.insert("-3,2".into(), 3);
        fp.collisions.push((0, 0.5, 0.5));
        fp.last_success_path
            .insert(0, vec![(0.0, 0.0), (0.3, 0.2), (0.5, 0.6)]);
        heatmap(&dir.path().join("h.png"), &map, &fp, "test").unwrap();
        trajectories(&dir.path().join("t.png"), &map, &fp, "test").unwrap();
        let runs = vec![
            (vec![0.5, 0.7], 0.6),
            (vec![0.4, 0.9], 0.65),
            (vec![0.2, 0.8], 0.5),
        ];
        eval_box(&dir.path().join("e.png"), &runs, "test").unwrap();
        for f in ["s.png", "h.png", "t.png", "e.png"] {
            png_ok(&dir.path().join(f));
            // To look at them: PLOTS_OUT=/some/dir cargo test -p host-trainer plots
            if let Ok(out) = std::env::var("PLOTS_OUT") {
                std::fs::copy(dir.path().join(f), Path::new(&out).join(f)).unwrap();
            }
        }
    }
}
