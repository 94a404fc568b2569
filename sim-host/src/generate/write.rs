//! Writing a generated world: the TOML map format (docs/maps.md) or a ROS map_server YAML + PGM
//! (0.05 m cells, the format `map::ros` reads). Both come from the same cell grid, so they hold
//! the same walls; only the TOML map carries the starts and goals.

use super::grid::{CRect, CELL};
use super::{GenError, GenSpec, Generated};
use crate::body::Pose;
use crate::geometry::Vec2;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Metres of a cell coordinate, as written (three decimals: cells are 0.05 m, centres 0.025 m).
fn m(c: i32) -> String {
    format!("{:.3}", c as f32 * CELL)
}

/// The TOML map of `rects` (solid cells) with `starts` and `goals`.
pub(super) fn toml_text(
    spec: &GenSpec,
    rects: &[CRect],
    starts: &[Pose],
    goals: &[Vec2],
) -> String {
    let mut s = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(
        s,
        "# Generated world (sim-host generate; docs/maps.md, \"Generated worlds\"):\n\
         # kind {}, {} x {} m, seed {}. Solid cells are 0.05 m; the rects cover them.",
        spec.kind.name(),
        super::metres(spec.width),
        super::metres(spec.height),
        spec.seed
    );
    let _ = writeln!(s, "name = \"{}\"", spec.name());
    let _ = writeln!(
        s,
        "\n[bounds]\nmin = [0.0, 0.0]\nmax = [{}, {}]",
        m(super::grid::cells(spec.width)),
        m(super::grid::cells(spec.height))
    );
    for r in rects {
        // Centre in half cells, so odd sizes stay exact.
        let cx = format!("{:.3}", (r.x0 + r.x1) as f32 * CELL / 2.0);
        let cy = format!("{:.3}", (r.y0 + r.y1) as f32 * CELL / 2.0);
        let _ = writeln!(
            s,
            "\n[[rect]]\ncenter = [{cx}, {cy}]\nsize = [{}, {}]",
            m(r.w()),
            m(r.h())
        );
    }
    if !starts.is_empty() {
        let poses: Vec<String> = starts
            .iter()
            .map(|p| format!("[{:.3}, {:.3}, {:.3}]", p.x, p.y, p.yaw))
            .collect();
        let _ = writeln!(
            s,
            "\n[[start_set]]\nname = \"generated\"\nposes = [\n    {},\n]",
            poses.join(",\n    ")
        );
    }
    if !goals.is_empty() {
        let list: Vec<String> = goals
            .iter()
            .map(|g| format!("[{:.3}, {:.3}]", g.x, g.y))
            .collect();
        let _ = writeln!(s, "\n[goals]\nlist = [\n    {},\n]", list.join(",\n    "));
    }
    s
}

fn io(path: &Path, e: std::io::Error) -> GenError {
    GenError::Write {
        path: path.to_path_buf(),
        message: format!("cannot write: {e}"),
    }
}

/// Writes `bytes` to `path` whole or not at all ([`crate::atomic::write_atomic`]).
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), GenError> {
    crate::atomic::write_atomic(path, bytes).map_err(|e| io(path, e))
}

pub(super) fn write(g: &Generated, out: &Path) -> Result<Vec<PathBuf>, GenError> {
    match out.extension().and_then(|e| e.to_str()) {
        Some("toml") => {
            write_atomic(out, g.toml.as_bytes())?;
            Ok(vec![out.to_path_buf()])
        }
        Some("yaml") | Some("yml") => {
            let pgm = out.with_extension("pgm");
            let image = pgm
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            // Image rows from the top (highest y) down; occupied black, free white.
            let (w, h) = (g.grid.w, g.grid.h);
            let mut bytes = format!("P5\n{w} {h}\n255\n").into_bytes();
            for row in 0..h {
                let y = (h - 1 - row) as i32;
                bytes.extend((0..w as i32).map(|x| if g.grid.is_solid(x, y) { 0 } else { 254 }));
            }
            write_atomic(&pgm, &bytes)?;
            let yaml = format!(
                "# Generated world {} (sim-host generate; docs/maps.md). Geometry only.\n\
                 image: {image}\nresolution: {CELL}\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n\
                 occupied_thresh: 0.65\nfree_thresh: 0.196\n",
                g.spec.name()
            );
            write_atomic(out, yaml.as_bytes())?;
            Ok(vec![out.to_path_buf(), pgm])
        }
        _ => Err(GenError::Write {
            path: out.to_path_buf(),
            message: "unknown map type: accepted are a TOML map (.toml) or a ROS map_server \
                      YAML (.yaml, .yml; the PGM is written next to it)"
                .into(),
        }),
    }
}
