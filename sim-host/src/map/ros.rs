//! ROS map_server maps: a YAML file naming an image plus its `resolution`,
//! `origin`, `negate`, `occupied_thresh`, `free_thresh` (and `mode`).
//!
//! Cell classification follows map_server exactly: with brightness x in [0, 1],
//! p = 1 - x (or p = x when `negate` is 1); p > occupied_thresh is occupied,
//! p < free_thresh is free, anything else unknown. The image's top row is the
//! map's highest y; `origin` (x, y, yaw) is the pose of the lower-left pixel's
//! corner. This sim treats occupied and unknown cells, and everything outside
//! the image, as solid (a robot must not drive into unmapped space).

use super::{image, Map, MapError, OccGrid};
use crate::geometry::{v2, Segment};
use std::path::Path;

/// The settings of a map YAML.
#[derive(Debug, Clone, PartialEq)]
pub struct RosYaml {
    pub image: String,
    pub resolution: f32,
    pub origin: [f32; 3],
    pub negate: bool,
    pub occupied_thresh: f32,
    pub free_thresh: f32,
}

const ACCEPTED: &str = "image, resolution, origin, negate, occupied_thresh, free_thresh, mode";

fn parse_list(v: &str) -> Option<Vec<f32>> {
    let v = v.trim().strip_prefix('[')?.strip_suffix(']')?;
    v.split(',').map(|x| x.trim().parse::<f32>().ok()).collect()
}

/// Parses the map_server YAML subset (one `key: value` per line, `#` comments).
pub fn parse_yaml(path: &Path, text: &str) -> Result<RosYaml, MapError> {
    let (mut image, mut res, mut origin, mut negate, mut occ, mut free) =
        (None, None, None, false, None, None);
    for (ln, raw) in text.lines().enumerate() {
        let ln = ln + 1;
        let line = match raw.find('#') {
            Some(i) => &raw[..i],
            None => raw,
        }
        .trim();
        if line.is_empty() || line == "---" {
            continue;
        }
        let err = |field: &str, msg: &str| {
            MapError::new(path, format!("line {ln}, field {field}"), msg.to_string())
        };
        let (k, v) = line
            .split_once(':')
            .ok_or_else(|| MapError::new(path, format!("line {ln}"), "expected `key: value`"))?;
        let (k, v) = (k.trim(), v.trim());
        let float = |msg: &str| {
            v.parse::<f32>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| err(k, msg))
        };
        match k {
            "image" => {
                let s = v.trim_matches(|c| c == '"' || c == '\'');
                if s.is_empty() {
                    return Err(err(k, "must name an image file (PGM or PNG)"));
                }
                image = Some(s.to_string());
            }
            "resolution" => {
                let r = float("must be a positive number (metres per cell)")?;
                if r <= 0.0 {
                    return Err(err(k, "must be a positive number (metres per cell)"));
                }
                res = Some(r);
            }
            "origin" => {
                let l = parse_list(v)
                    .filter(|l| l.len() == 3 && l.iter().all(|x| x.is_finite()))
                    .ok_or_else(|| err(k, "must be [x, y, yaw]"))?;
                origin = Some([l[0], l[1], l[2]]);
            }
            "negate" => {
                negate = match v {
                    "0" | "false" | "False" => false,
                    "1" | "true" | "True" => true,
                    _ => return Err(err(k, "must be 0 or 1")),
                }
            }
            "occupied_thresh" | "free_thresh" => {
                let t = float("must be a number in [0, 1]")?;
                if !(0.0..=1.0).contains(&t) {
                    return Err(err(k, "must be a number in [0, 1]"));
                }
                if k == "free_thresh" {
                    free = Some(t)
                } else {
                    occ = Some(t)
                }
            }
            "mode" => {
                if !matches!(v, "trinary" | "scale") {
                    return Err(err(
                        k,
                        "accepted modes are trinary and scale (raw is not supported)",
                    ));
                }
            }
            _ => {
                return Err(err(k, &format!("unknown key; accepted keys: {ACCEPTED}")));
            }
        }
    }
    let missing = |k: &str| MapError::new(path, format!("field {k}"), "missing (required)");
    let (occupied_thresh, free_thresh) = (
        occ.ok_or_else(|| missing("occupied_thresh"))?,
        free.ok_or_else(|| missing("free_thresh"))?,
    );
    if free_thresh > occupied_thresh {
        return Err(MapError::new(
            path,
            "field free_thresh",
            "must not exceed occupied_thresh",
        ));
    }
    Ok(RosYaml {
        image: image.ok_or_else(|| missing("image"))?,
        resolution: res.ok_or_else(|| missing("resolution"))?,
        origin: origin.ok_or_else(|| missing("origin"))?,
        negate,
        occupied_thresh,
        free_thresh,
    })
}

/// Occupancy class of a pixel of brightness `x` (map_server semantics).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellClass {
    Free,
    Occupied,
    Unknown,
}

pub fn classify(x: f32, y: &RosYaml) -> CellClass {
    let p = if y.negate { x } else { 1.0 - x };
    if p > y.occupied_thresh {
        CellClass::Occupied
    } else if p < y.free_thresh {
        CellClass::Free
    } else {
        CellClass::Unknown
    }
}

/// Loads the YAML and its image into a grid of solid cells.
pub fn load_grid(path: &Path) -> Result<OccGrid, MapError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| MapError::new(path, "file", format!("cannot read: {e}")))?;
    let y = parse_yaml(path, &text)?;
    let img_path = path.parent().unwrap_or(Path::new(".")).join(&y.image);
    let img = image::load(&img_path)?;
    let (w, h) = (img.width, img.height);
    let mut solid = vec![false; w * h];
    for row in 0..h {
        let j = h - 1 - row; // image top row is the highest y
        for i in 0..w {
            solid[j * w + i] = classify(img.pixels[row * w + i], &y) != CellClass::Free;
        }
    }
    Ok(OccGrid {
        origin: v2(y.origin[0], y.origin[1]),
        yaw: y.origin[2],
        resolution: y.resolution,
        width: w,
        height: h,
        solid,
    })
}

/// Outline edges between solid and free cells (outside the grid is solid),
/// collinear neighbours merged into one segment. Each edge runs with the free
/// side on its right (as the edges of the TOML solids, which are CCW).
pub fn grid_edges(g: &OccGrid) -> Vec<Segment> {
    let s = |i: isize, j: isize| -> bool {
        i < 0
            || j < 0
            || i as usize >= g.width
            || j as usize >= g.height
            || g.solid[j as usize * g.width + i as usize]
    };
    let mut out = Vec::new();
    let (w, h) = (g.width as isize, g.height as isize);
    // Horizontal grid lines y = j, between rows j-1 (below) and j (above).
    for j in 0..=h {
        // Run start and whether the solid side is below.
        let mut run: Option<(usize, bool)> = None;
        for i in 0..=w {
            let here = (i < w && s(i, j - 1) != s(i, j)).then(|| s(i, j - 1));
            if run.map(|r| r.1) != here {
                if let Some((i0, solid_below)) = run {
                    let (a, b) = (g.corner(i0, j as usize), g.corner(i as usize, j as usize));
                    // Free above: walk right-to-left to keep it on the right.
                    out.push(if solid_below {
                        Segment::new(b, a)
                    } else {
                        Segment::new(a, b)
                    });
                }
                run = here.map(|o| (i as usize, o));
            }
        }
    }
    // Vertical grid lines x = i, between columns i-1 (left) and i (right).
    for i in 0..=w {
        let mut run: Option<(usize, bool)> = None;
        for j in 0..=h {
            let here = (j < h && s(i - 1, j) != s(i, j)).then(|| s(i - 1, j));
            if run.map(|r| r.1) != here {
                if let Some((j0, solid_left)) = run {
                    let (a, b) = (g.corner(i as usize, j0), g.corner(i as usize, j as usize));
                    // Free to the right when walking up.
                    out.push(if solid_left {
                        Segment::new(a, b)
                    } else {
                        Segment::new(b, a)
                    });
                }
                run = here.map(|o| (j as usize, o));
            }
        }
    }
    out
}

/// Axis-aligned box around the whole grid.
pub fn grid_bounds(g: &OccGrid) -> (crate::geometry::Vec2, crate::geometry::Vec2) {
    let c = [
        g.corner(0, 0),
        g.corner(g.width, 0),
        g.corner(0, g.height),
        g.corner(g.width, g.height),
    ];
    super::bbox(c.into_iter()).unwrap_or_default()
}

/// A bare ROS map used as `--map`: geometry only; starts and goals are sampled
/// in free space by the sim (or given on the command line).
pub fn load_map(path: &Path) -> Result<Map, MapError> {
    let g = load_grid(path)?;
    let walls = grid_edges(&g);
    let bounds = grid_bounds(&g);
    Ok(Map {
        name: path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        source: path.to_path_buf(),
        walls,
        solids: Vec::new(),
        grid: Some(g),
        bounds,
        start_sets: Vec::new(),
        goals: Vec::new(),
        first_goals: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn yaml(extra: &str) -> String {
        format!("image: m.pgm\nresolution: 0.5\norigin: [-1.0, -2.0, 0.0]\noccupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}")
    }

    #[test]
    fn classification_follows_map_server() {
        let y = parse_yaml(Path::new("m.yaml"), &yaml("negate: 0\n")).unwrap();
        assert_eq!(classify(0.0, &y), CellClass::Occupied); // black
        assert_eq!(classify(1.0, &y), CellClass::Free); // white
        assert_eq!(classify(205.0 / 255.0, &y), CellClass::Unknown); // map_saver grey
        let n = RosYaml {
            negate: true,
            ..y.clone()
        };
        assert_eq!(classify(0.0, &n), CellClass::Free);
        assert_eq!(classify(1.0, &n), CellClass::Occupied);
        // Thresholds are strict: p == occupied_thresh is not occupied.
        assert_eq!(classify(1.0 - 0.65, &y), CellClass::Unknown);
    }

    #[test]
    fn yaml_errors_name_line_field_and_accepted() {
        let p = Path::new("m.yaml");
        let e = parse_yaml(p, &yaml("negate: 2\n")).unwrap_err();
        assert_eq!(e.location, "line 6, field negate");
        let e = parse_yaml(p, &yaml("colour: red\n")).unwrap_err();
        assert!(e.message.contains("accepted keys"), "{e}");
        let e = parse_yaml(p, "image: m.pgm\n").unwrap_err();
        assert!(e.message.contains("missing"), "{e}");
        let e = parse_yaml(p, &yaml("mode: raw\n")).unwrap_err();
        assert!(e.message.contains("trinary"), "{e}");
        let e = parse_yaml(p, &yaml("").replace("[-1.0, -2.0, 0.0]", "[1, 2]")).unwrap_err();
        assert_eq!(e.location, "line 3, field origin");
    }

    #[test]
    fn a_pgm_map_loads_with_origin_and_resolution() {
        let dir = std::env::temp_dir().join(format!("simhost-ros-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // 4 x 3 image: black border column on the left, white elsewhere, one grey.
        let mut pgm = b"P5 4 3 255\n".to_vec();
        pgm.extend_from_slice(&[0, 255, 255, 255, 0, 255, 205, 255, 0, 255, 255, 255]);
        std::fs::write(dir.join("m.pgm"), pgm).unwrap();
        std::fs::write(dir.join("m.yaml"), yaml("negate: 0\n")).unwrap();
        let m = crate::map::load(dir.join("m.yaml")).unwrap();
        let g = m.grid.as_ref().unwrap();
        assert_eq!((g.width, g.height), (4, 3));
        // Cell (0, *) black -> solid; image row 1 col 2 grey -> unknown -> solid (j = 1).
        assert!(m.is_solid(v2(-1.0 + 0.25, -2.0 + 0.25)));
        assert!(m.is_solid(v2(-1.0 + 1.25, -2.0 + 0.75)));
        assert!(!m.is_solid(v2(-1.0 + 0.75, -2.0 + 0.25)));
        assert!(m.is_solid(v2(5.0, 5.0)));
        // Outline: the free cells are bounded; clearance of a free cell centre is 0.25.
        assert!((m.clearance(v2(-1.0 + 0.75, -2.0 + 0.25)) - 0.25).abs() < 1e-5);
        assert!((m.bounds.0.x + 1.0).abs() < 1e-6 && (m.bounds.1.y - (-0.5)).abs() < 1e-6);
        // Every edge has free space on its right.
        for e in &m.walls {
            let mid = (e.a + e.b) * 0.5;
            let d = e.b - e.a;
            let right = mid + v2(d.y, -d.x) * (0.1 / d.len());
            let left = mid + v2(-d.y, d.x) * (0.1 / d.len());
            assert!(!m.is_solid(right) && m.is_solid(left), "{e:?}");
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    /// What map_saver and the published maps write: `#` comment lines in the PGM header (before
    /// and after the size), `mode: trinary`, and the grey 205 of unknown space around the map.
    #[test]
    fn map_saver_files_comments_trinary_and_unknown_border() {
        let dir = std::env::temp_dir().join(format!("simhost-rossaver-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // 3 x 3: a grey (205) border around one white (254) cell.
        let mut pgm =
            b"P5\n# CREATOR: map_saver.cpp 0.050 m/pix\n3 3\n# a second comment\n255\n".to_vec();
        pgm.extend_from_slice(&[205, 205, 205, 205, 254, 205, 205, 205, 205]);
        std::fs::write(dir.join("m.pgm"), &pgm).unwrap();
        let y = |free: &str| {
            format!("image: m.pgm\nmode: trinary\nresolution: 0.05\norigin: [0.0, 0.0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: {free}\n\n# CREATOR: map_saver\n")
        };
        std::fs::write(dir.join("m.yaml"), y("0.196")).unwrap();
        let g = load_grid(&dir.join("m.yaml")).unwrap();
        assert_eq!((g.width, g.height), (3, 3));
        // p(205) = 50/255 = 0.19608, not < 0.196: unknown, so solid; 254 is free.
        let free: Vec<usize> = (0..9).filter(|&k| !g.solid[k]).collect();
        assert_eq!(free, vec![4]);
        // The Nav2 depot's free_thresh 0.25 makes the same grey free (map_server's rule).
        std::fs::write(dir.join("m.yaml"), y("0.25")).unwrap();
        assert!(load_grid(&dir.join("m.yaml"))
            .unwrap()
            .solid
            .iter()
            .all(|s| !s));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn png_map_with_yaw_and_negate() {
        let dir = std::env::temp_dir().join(format!("simhost-rospng-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // 2 x 1 grey PNG: left pixel white, right black; negate 1 swaps them.
        {
            let f = std::fs::File::create(dir.join("m.png")).unwrap();
            let mut e = png::Encoder::new(f, 2, 1);
            e.set_color(png::ColorType::Grayscale);
            e.set_depth(png::BitDepth::Eight);
            e.write_header()
                .unwrap()
                .write_image_data(&[255, 0])
                .unwrap();
        }
        let y = "image: m.png\nresolution: 1.0\norigin: [0.0, 0.0, 1.5707963]\nnegate: 1\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";
        std::fs::write(dir.join("m.yaml"), y).unwrap();
        let g = load_grid(&dir.join("m.yaml")).unwrap();
        // negate: white (x = 1) -> p = 1 -> occupied; black -> free.
        assert_eq!(g.solid, vec![true, false]);
        // yaw pi/2: cell (i, 0) lies along +y, at x in [-1, 0].
        assert!(g.is_solid(v2(-0.5, 0.5)));
        assert!(!g.is_solid(v2(-0.5, 1.5)));
        assert!(g.is_solid(v2(0.5, 1.5)), "outside the rotated grid");
        std::fs::remove_dir_all(&dir).ok();
    }
}
