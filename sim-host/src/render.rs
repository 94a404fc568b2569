//! `sim-host render`: a PNG of the map (solids grey, wall outlines black),
//! the start poses (small squares), every robot (a disc in its colour with a
//! heading tick), its goal (a ring in the same colour) and its lidar rays
//! (light lines to the hit points). Written atomically (temp file + rename).

use crate::geometry::{point_in_polygon, v2, Vec2};
use crate::map::Map;
use crate::world::World;
use std::path::Path;

pub struct Image {
    pub width: usize,
    pub height: usize,
    /// RGB, row-major, top row first.
    pub rgb: Vec<u8>,
    origin: Vec2,
    scale: f32,
}

const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [214, 39, 40],
    [44, 160, 44],
    [148, 103, 189],
    [255, 127, 14],
    [23, 190, 207],
    [227, 119, 194],
    [140, 86, 75],
];

impl Image {
    fn new(bounds: (Vec2, Vec2), max_px: usize) -> Image {
        let size = bounds.1 - bounds.0;
        let margin = 0.1;
        let scale = ((max_px as f32) / (size.x.max(size.y) + 2.0 * margin)).min(120.0);
        let width = ((size.x + 2.0 * margin) * scale).ceil() as usize;
        let height = ((size.y + 2.0 * margin) * scale).ceil() as usize;
        Image {
            width,
            height,
            rgb: vec![255; width * height * 3],
            origin: bounds.0 - v2(margin, margin),
            scale,
        }
    }
    /// Pixel coordinates of world point `p` (y up in the world, down in the image).
    fn px(&self, p: Vec2) -> (f32, f32) {
        (
            (p.x - self.origin.x) * self.scale,
            self.height as f32 - (p.y - self.origin.y) * self.scale,
        )
    }
    /// World point at the centre of pixel (i, j).
    fn world(&self, i: usize, j: usize) -> Vec2 {
        v2(
            self.origin.x + (i as f32 + 0.5) / self.scale,
            self.origin.y + (self.height as f32 - j as f32 - 0.5) / self.scale,
        )
    }
    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let k = (y as usize * self.width + x as usize) * 3;
            self.rgb[k..k + 3].copy_from_slice(&c);
        }
    }
    fn line(&mut self, a: Vec2, b: Vec2, c: [u8; 3]) {
        let (pa, pb) = (self.px(a), self.px(b));
        let n = (pb.0 - pa.0).abs().max((pb.1 - pa.1).abs()).ceil().max(1.0) as usize;
        for k in 0..=n {
            let t = k as f32 / n as f32;
            let x = pa.0 + (pb.0 - pa.0) * t;
            let y = pa.1 + (pb.1 - pa.1) * t;
            self.put(x as i64, y as i64, c);
        }
    }
    fn disc(&mut self, c: Vec2, r: f32, col: [u8; 3], ring: bool) {
        let (cx, cy) = self.px(c);
        let rp = r * self.scale;
        let inner = if ring { (rp - 2.0).max(0.0) } else { -1.0 };
        for y in (cy - rp).floor() as i64..=(cy + rp).ceil() as i64 {
            for x in (cx - rp).floor() as i64..=(cx + rp).ceil() as i64 {
                let d = ((x as f32 + 0.5 - cx).powi(2) + (y as f32 + 0.5 - cy).powi(2)).sqrt();
                if d <= rp && d >= inner {
                    self.put(x, y, col);
                }
            }
        }
    }
    fn fill_polygon(&mut self, poly: &[Vec2], c: [u8; 3]) {
        let Some((lo, hi)) = crate::map::bbox(poly.iter().copied()) else {
            return;
        };
        let (x0, y1) = self.px(lo);
        let (x1, y0) = self.px(hi);
        for j in (y0.floor().max(0.0) as usize)..(y1.ceil().max(0.0) as usize).min(self.height) {
            for i in (x0.floor().max(0.0) as usize)..(x1.ceil().max(0.0) as usize).min(self.width) {
                if point_in_polygon(self.world(i, j), poly) {
                    self.put(i as i64, j as i64, c);
                }
            }
        }
    }

    /// Writes the image as PNG, atomically.
    pub fn save_png(&self, path: &Path) -> anyhow::Result<()> {
        let tmp = path.with_extension("png.tmp");
        {
            let f = std::fs::File::create(&tmp)?;
            let mut enc = png::Encoder::new(
                std::io::BufWriter::new(f),
                self.width as u32,
                self.height as u32,
            );
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header()?;
            w.write_image_data(&self.rgb)?;
            w.finish()?;
        }
        std::fs::rename(&tmp, path)?;
        Ok(())
    }
}

/// Draws `map` and, if given, the robots of `world` with goals and lidar rays.
pub fn draw(map: &Map, world: Option<&World>, max_px: usize) -> Image {
    let mut img = Image::new(map.bounds, max_px);
    if let Some(g) = &map.grid {
        for j in 0..img.height {
            for i in 0..img.width {
                if g.is_solid(img.world(i, j)) {
                    img.put(i as i64, j as i64, [170, 170, 170]);
                }
            }
        }
    }
    for poly in &map.solids {
        img.fill_polygon(poly, [170, 170, 170]);
    }
    for s in &map.walls {
        img.line(s.a, s.b, [0, 0, 0]);
    }
    for set in &map.start_sets {
        for p in &set.poses {
            let c = v2(p.x, p.y);
            let h = 0.04;
            for (a, b) in [
                (v2(-h, -h), v2(h, -h)),
                (v2(h, -h), v2(h, h)),
                (v2(h, h), v2(-h, h)),
                (v2(-h, h), v2(-h, -h)),
            ] {
                img.line(c + a, c + b, [90, 90, 90]);
            }
        }
    }
    for g in &map.goals {
        img.disc(*g, 0.03, [200, 200, 200], false);
    }
    let Some(w) = world else {
        return img;
    };
    let offsets = crate::lidar::beam_offsets();
    for (i, r) in w.robots().iter().enumerate() {
        let col = PALETTE[i % PALETTE.len()];
        let light = col.map(|v| ((v as u16 + 2 * 255) / 3) as u8);
        let o = v2(r.pose.x, r.pose.y);
        let (s, c) = r.pose.yaw.sin_cos();
        for (k, &(bc, bs)) in offsets.iter().enumerate() {
            let d = v2(c * bc - s * bs, s * bc + c * bs);
            img.line(o, o + d * r.ranges[k], light);
        }
    }
    for (i, r) in w.robots().iter().enumerate() {
        let col = PALETTE[i % PALETTE.len()];
        let o = v2(r.pose.x, r.pose.y);
        img.disc(r.goal, 0.3, col, true);
        img.disc(o, crate::body::ROBOT_RADIUS, col, false);
        img.line(o, o + Vec2::from_angle(r.pose.yaw) * 0.2, [0, 0, 0]);
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walls_are_black_and_robots_coloured() {
        let m = crate::map::load(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../maps/env1.toml"),
        )
        .unwrap();
        let w = World::new(&m, &crate::SimConfig::default(), 2, 1).unwrap();
        let img = draw(&m, Some(&w), 400);
        assert!(img.width <= 400 && img.height <= 400 && img.width > 300);
        let at = |p: Vec2| {
            let (x, y) = img.px(p);
            let k = (y as usize * img.width + x as usize) * 3;
            [img.rgb[k], img.rgb[k + 1], img.rgb[k + 2]]
        };
        assert_eq!(
            at(v2(2.0, 1.86)),
            PALETTE[0],
            "robot 0 at its start (off its heading tick)"
        );
        assert_eq!(at(v2(2.0, -1.86)), PALETTE[1]);
        assert_eq!(at(v2(-2.495, 0.5)), [170, 170, 170], "left wall filled");
        let dir = std::env::temp_dir().join(format!("simhost-render-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.png");
        img.save_png(&p).unwrap();
        let back = crate::map::image::load(&p).unwrap();
        assert_eq!((back.width, back.height), (img.width, img.height));
        std::fs::remove_dir_all(&dir).ok();
    }
}
