//! Plane geometry in f32: points, segments, and the three queries the world
//! needs (ray against segment, ray against circle, point-to-segment distance).

use core::ops::{Add, Mul, Sub};

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vec2 {
    pub x: f32,
    pub y: f32,
}

pub const fn v2(x: f32, y: f32) -> Vec2 {
    Vec2 { x, y }
}

impl Vec2 {
    pub fn dot(self, o: Vec2) -> f32 {
        self.x * o.x + self.y * o.y
    }
    /// z of the 3D cross product.
    pub fn cross(self, o: Vec2) -> f32 {
        self.x * o.y - self.y * o.x
    }
    pub fn len2(self) -> f32 {
        self.dot(self)
    }
    pub fn len(self) -> f32 {
        self.len2().sqrt()
    }
    pub fn dist(self, o: Vec2) -> f32 {
        (self - o).len()
    }
    /// Unit vector at angle `a` (radians, CCW from +x).
    pub fn from_angle(a: f32) -> Vec2 {
        let (s, c) = a.sin_cos();
        v2(c, s)
    }
    /// Rotated CCW by the angle whose (cos, sin) are given.
    pub fn rotate_cs(self, c: f32, s: f32) -> Vec2 {
        v2(c * self.x - s * self.y, s * self.x + c * self.y)
    }
    pub fn min(self, o: Vec2) -> Vec2 {
        v2(self.x.min(o.x), self.y.min(o.y))
    }
    pub fn max(self, o: Vec2) -> Vec2 {
        v2(self.x.max(o.x), self.y.max(o.y))
    }
}

impl Add for Vec2 {
    type Output = Vec2;
    fn add(self, o: Vec2) -> Vec2 {
        v2(self.x + o.x, self.y + o.y)
    }
}
impl Sub for Vec2 {
    type Output = Vec2;
    fn sub(self, o: Vec2) -> Vec2 {
        v2(self.x - o.x, self.y - o.y)
    }
}
impl Mul<f32> for Vec2 {
    type Output = Vec2;
    fn mul(self, k: f32) -> Vec2 {
        v2(self.x * k, self.y * k)
    }
}

/// A wall edge from `a` to `b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    pub a: Vec2,
    pub b: Vec2,
}

impl Segment {
    pub fn new(a: Vec2, b: Vec2) -> Segment {
        Segment { a, b }
    }
}

/// Distance along the unit ray `o + t d` to segment `s`, if it is hit at t >= 0.
/// Parallel rays never hit (the edges of a wall's outline meet them instead).
#[inline]
pub fn ray_segment(o: Vec2, d: Vec2, s: &Segment) -> Option<f32> {
    let e = s.b - s.a;
    let denom = d.cross(e);
    if denom.abs() < 1e-12 {
        return None;
    }
    let ao = s.a - o;
    let t = ao.cross(e) / denom;
    let u = ao.cross(d) / denom;
    if t >= 0.0 && (0.0..=1.0).contains(&u) {
        Some(t)
    } else {
        None
    }
}

/// Distance along the unit ray `o + t d` to the circle (c, r), if hit at t >= 0.
/// A ray starting inside the circle hits at 0.
#[inline]
pub fn ray_circle(o: Vec2, d: Vec2, c: Vec2, r: f32) -> Option<f32> {
    let oc = o - c;
    let b = oc.dot(d);
    let cc = oc.len2() - r * r;
    if cc <= 0.0 {
        return Some(0.0);
    }
    if b > 0.0 {
        return None; // circle behind the origin
    }
    let disc = b * b - cc;
    if disc < 0.0 {
        return None;
    }
    Some(-b - disc.sqrt())
}

/// Squared distance from `p` to segment `s`.
#[inline]
pub fn point_segment_dist2(p: Vec2, s: &Segment) -> f32 {
    let e = s.b - s.a;
    let l2 = e.len2();
    let t = if l2 > 0.0 {
        ((p - s.a).dot(e) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (s.a + e * t - p).len2()
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(a: f32) -> f32 {
    use core::f32::consts::{PI, TAU};
    let mut r = a % TAU;
    if r <= -PI {
        r += TAU;
    } else if r > PI {
        r -= TAU;
    }
    r
}

/// Even-odd point-in-polygon test (closed polygon, vertices in order).
pub fn point_in_polygon(p: Vec2, poly: &[Vec2]) -> bool {
    let mut inside = false;
    let n = poly.len();
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_hits_segment_at_the_right_distance() {
        let s = Segment::new(v2(2.0, -1.0), v2(2.0, 1.0));
        assert!((ray_segment(v2(0.0, 0.0), v2(1.0, 0.0), &s).unwrap() - 2.0).abs() < 1e-6);
        assert_eq!(ray_segment(v2(0.0, 0.0), v2(-1.0, 0.0), &s), None);
        assert_eq!(ray_segment(v2(0.0, 1.5), v2(1.0, 0.0), &s), None);
        let d = Vec2::from_angle(core::f32::consts::FRAC_PI_4);
        let long = Segment::new(v2(2.0, -3.0), v2(2.0, 3.0));
        let t = ray_segment(v2(0.0, 0.0), d, &long).unwrap();
        assert!((t - 2.0 * 2f32.sqrt()).abs() < 1e-5);
    }

    #[test]
    fn ray_hits_circle_front_not_back() {
        let t = ray_circle(v2(0.0, 0.0), v2(1.0, 0.0), v2(3.0, 0.0), 0.5).unwrap();
        assert!((t - 2.5).abs() < 1e-6);
        assert_eq!(
            ray_circle(v2(0.0, 0.0), v2(-1.0, 0.0), v2(3.0, 0.0), 0.5),
            None
        );
        assert_eq!(
            ray_circle(v2(0.0, 0.0), v2(0.0, 1.0), v2(3.0, 0.0), 0.5),
            None
        );
        assert_eq!(
            ray_circle(v2(3.1, 0.0), v2(0.0, 1.0), v2(3.0, 0.0), 0.5),
            Some(0.0)
        );
    }

    #[test]
    fn distances_and_polygons() {
        let s = Segment::new(v2(0.0, 0.0), v2(1.0, 0.0));
        assert!((point_segment_dist2(v2(0.5, 2.0), &s) - 4.0).abs() < 1e-6);
        assert!((point_segment_dist2(v2(-3.0, 4.0), &s) - 25.0).abs() < 1e-5);
        let sq = [v2(0.0, 0.0), v2(1.0, 0.0), v2(1.0, 1.0), v2(0.0, 1.0)];
        assert!(point_in_polygon(v2(0.5, 0.5), &sq));
        assert!(!point_in_polygon(v2(1.5, 0.5), &sq));
        assert!((wrap_angle(3.0 * core::f32::consts::PI) - core::f32::consts::PI).abs() < 1e-5);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-7);
    }
}
