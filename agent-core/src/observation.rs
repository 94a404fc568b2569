//! The 29-value observation (docs/architecture.md, "The observation"), built from the robot's own
//! sensor frame and the nearest heard neighbour's forecast. Floats are fine here; the conversion to
//! the actor's fixed point ([`to_fixed`]) is the boundary to the integer-only MLP.

use nalgebra::{Point2, UnitComplex, Vector2};
use shared::{Pose2, N_BEAMS, OBS_DIM};

/// Index of the heading-error entry.
pub const IDX_HEADING: usize = 24;
/// Index of the goal-distance ratio entry.
pub const IDX_GOAL_RATIO: usize = 25;
/// Index of the minimum-beam entry.
pub const IDX_MIN_BEAM: usize = 26;
/// Index of the neighbour's x (robot frame); y follows.
pub const IDX_NEIGHBOUR: usize = 27;

/// Wraps an angle to [-pi, pi]; NaN stays NaN.
pub fn wrap_angle(a: f32) -> f32 {
    use core::f32::consts::PI;
    if !a.is_finite() {
        return a;
    }
    let mut r = libm::fmodf(a + PI, 2.0 * PI);
    if r < 0.0 {
        r += 2.0 * PI;
    }
    r - PI
}

/// A lidar reading usable by every consumer: NaN, negative or beyond `max` read as `max`
/// ("no return"), which is what a lidar reports for an invalid beam.
pub fn sanitize_range(r: f32, max: f32) -> f32 {
    if r.is_nan() || r > max {
        max
    } else if r < 0.0 {
        0.0
    } else {
        r
    }
}

/// sin and cos of `a` in f32 arithmetic only (the Cortex-M4F's FPU is single precision; libm's
/// `sinf`/`cosf` compute in f64, i.e. soft-float there). Range reduction by k pi/2 in three parts
/// (Cody-Waite: the first part has 8 significant bits, so k * part is exact for |k| < 2^15), then
/// the minimax polynomials of musl's `__sindf`/`__cosdf` on [-pi/4, pi/4] evaluated in f32.
/// Largest error against the exact value: below 3e-7 for |a| <= 1e4 (test `sin_cos_is_accurate`);
/// beyond that (never an angle of this crate) it uses libm. NaN/inf give NaN.
#[allow(clippy::excessive_precision)]
pub fn sin_cos(a: f32) -> (f32, f32) {
    if !a.is_finite() {
        return (f32::NAN, f32::NAN);
    }
    if a.abs() > 1.0e4 {
        return (libm::sinf(a), libm::cosf(a));
    }
    const P1: f32 = 1.570_312_5;
    const P2: f32 = 4.837_513e-4;
    const P3: f32 = 7.549_79e-8;
    let k = libm::roundf(a * core::f32::consts::FRAC_2_PI);
    let r = ((a - k * P1) - k * P2) - k * P3;
    let z = r * r;
    let sin_r = r + r
        * z
        * (-0.166_666_67 + z * (8.333_329_4e-3 + z * (-1.983_933_5e-4 + z * 2.718_311_5e-6)));
    let cos_r = 1.0 + z * (-0.5 + z * (4.166_662_3e-2 + z * (-1.388_676_4e-3 + z * 2.439_045e-5)));
    match (k as i32) & 3 {
        0 => (sin_r, cos_r),
        1 => (cos_r, -sin_r),
        2 => (-sin_r, -cos_r),
        _ => (-cos_r, sin_r),
    }
}

/// (cos, sin) of beam k's angle k * 15 degrees in the robot frame (24 beams, beam 0 straight ahead,
/// counter-clockwise), so a beam's world direction is one rotation by the yaw ([`beam_end`])
/// instead of a sin and a cos per beam.
#[allow(clippy::excessive_precision)]
pub const BEAM_DIRS: [(f32, f32); N_BEAMS] = [
    (1.000000000, 0.0),
    (0.965925826, 0.258819045),
    (0.866025404, 0.500000000),
    (
        core::f32::consts::FRAC_1_SQRT_2,
        core::f32::consts::FRAC_1_SQRT_2,
    ),
    (0.500000000, 0.866025404),
    (0.258819045, 0.965925826),
    (0.0, 1.000000000),
    (-0.258819045, 0.965925826),
    (-0.500000000, 0.866025404),
    (
        -core::f32::consts::FRAC_1_SQRT_2,
        core::f32::consts::FRAC_1_SQRT_2,
    ),
    (-0.866025404, 0.500000000),
    (-0.965925826, 0.258819045),
    (-1.000000000, 0.0),
    (-0.965925826, -0.258819045),
    (-0.866025404, -0.500000000),
    (
        -core::f32::consts::FRAC_1_SQRT_2,
        -core::f32::consts::FRAC_1_SQRT_2,
    ),
    (-0.500000000, -0.866025404),
    (-0.258819045, -0.965925826),
    (0.0, -1.000000000),
    (0.258819045, -0.965925826),
    (0.500000000, -0.866025404),
    (
        core::f32::consts::FRAC_1_SQRT_2,
        -core::f32::consts::FRAC_1_SQRT_2,
    ),
    (0.866025404, -0.500000000),
    (0.965925826, -0.258819045),
];

/// The world point at range `r` along beam `k` from `pose`, given `(sin, cos)` of the yaw: the pose
/// plus the yaw's rotation of the beam's direction, scaled by `r`.
pub fn beam_end(pose: &Pose2, yaw_sc: (f32, f32), k: usize, r: f32) -> (f32, f32) {
    let (ck, sk) = BEAM_DIRS[k % N_BEAMS];
    let (sy, cy) = yaw_sc;
    let rot = UnitComplex::from_cos_sin_unchecked(cy, sy);
    let p = Point2::new(pose.x, pose.y) + (rot * Vector2::new(ck, sk)) * r;
    (p.x, p.y)
}

/// `sqrt(x^2 + y^2)` in f32 (libm's `hypotf` computes in f64). No overflow guard is needed for
/// the metre-scale values of this crate (overflow only beyond 1e19).
pub fn hypot(x: f32, y: f32) -> f32 {
    crate::fmath::sqrt(x * x + y * y)
}

/// Bearing to the goal minus yaw, wrapped to [-pi, pi].
pub fn heading_error(pose: &Pose2, goal: (f32, f32)) -> f32 {
    wrap_angle(libm::atan2f(goal.1 - pose.y, goal.0 - pose.x) - pose.yaw)
}

/// Euclidean distance from the pose to the goal.
pub fn goal_distance(pose: &Pose2, goal: (f32, f32)) -> f32 {
    hypot(goal.0 - pose.x, goal.1 - pose.y)
}

/// A world point in the robot frame (x ahead, y to the left): the inverse of the yaw's rotation
/// applied to the offset from the pose.
pub fn to_robot_frame(pose: &Pose2, p: (f32, f32)) -> (f32, f32) {
    let (s, c) = sin_cos(pose.yaw);
    let rot = UnitComplex::from_cos_sin_unchecked(c, s);
    let v = rot.inverse() * (Point2::new(p.0, p.1) - Point2::new(pose.x, pose.y));
    (v.x, v.y)
}

fn clamp_or(v: f32, lo: f32, hi: f32, nan: f32) -> f32 {
    if v.is_nan() {
        nan
    } else {
        v.clamp(lo, hi)
    }
}

/// Builds the observation. `heading_to` is the point the heading entry faces: the goal (the paper),
/// or the global route's waypoint toward it (`AdviceConfig::route_heading`); the distance ratio is
/// always the goal's. `goal_dist0` is the distance when the goal was set; `neighbour_pred` is
/// the nearest heard neighbour's predicted position (world frame). Every entry is finite and in its
/// documented range for any input (NaN inputs map to the "far / neutral" value).
pub fn build(
    pose: &Pose2,
    ranges: &[f32; N_BEAMS],
    goal: (f32, f32),
    heading_to: (f32, f32),
    goal_dist0: f32,
    neighbour_pred: Option<(f32, f32)>,
    max_range: f32,
) -> [f32; OBS_DIM] {
    let mut o = [0f32; OBS_DIM];
    let mut min_r = max_range;
    for (k, r) in ranges.iter().enumerate() {
        let r = sanitize_range(*r, max_range);
        min_r = crate::fmath::min(min_r, r);
        o[k] = clamp_or(r / max_range, 0.0, 1.0, 1.0);
    }
    o[IDX_HEADING] = clamp_or(
        heading_error(pose, heading_to) / core::f32::consts::PI,
        -1.0,
        1.0,
        0.0,
    );
    let d0 = if goal_dist0.is_finite() && goal_dist0 > 1e-3 {
        goal_dist0
    } else {
        1e-3
    };
    o[IDX_GOAL_RATIO] = clamp_or(goal_distance(pose, goal) / d0, 0.0, 2.0, 2.0);
    o[IDX_MIN_BEAM] = clamp_or(min_r / max_range, 0.0, 1.0, 1.0);
    let (nx, ny) = match neighbour_pred {
        Some(p) => {
            let (x, y) = to_robot_frame(pose, p);
            (
                clamp_or(x / max_range, -1.0, 1.0, 1.0),
                clamp_or(y / max_range, -1.0, 1.0, 0.0),
            )
        }
        None => (1.0, 0.0),
    };
    o[IDX_NEIGHBOUR] = nx;
    o[IDX_NEIGHBOUR + 1] = ny;
    o
}

/// Converts the observation to the actor's input fixed point (`round(x * 2^shift)`), see
/// `shared::quant::quantize_input`. Entries beyond `out.len()` are dropped; missing ones are 0.
pub fn to_fixed(obs: &[f32; OBS_DIM], shift: u8, out: &mut [i16]) {
    for (i, o) in out.iter_mut().enumerate() {
        *o = obs
            .get(i)
            .map(|v| shared::quant::quantize_input(*v, shift))
            .unwrap_or(0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::PI;

    #[test]
    fn sin_cos_is_accurate() {
        let mut worst = 0f64;
        for i in -200_000..=200_000 {
            let a = i as f32 * 5.0e-5 * 7.0; // -70..70 rad
            let (s, c) = sin_cos(a);
            let (es, ec) = (libm::sin(a as f64), libm::cos(a as f64));
            worst = worst.max((s as f64 - es).abs()).max((c as f64 - ec).abs());
        }
        for a in [1.0e4f32, -9999.5, 3000.25, PI, -PI, 0.0, 1e-30] {
            let (s, c) = sin_cos(a);
            worst = worst
                .max((s as f64 - libm::sin(a as f64)).abs())
                .max((c as f64 - libm::cos(a as f64)).abs());
        }
        assert!(worst < 3e-7, "worst error {worst}");
        assert!(sin_cos(f32::NAN).0.is_nan() && sin_cos(f32::INFINITY).1.is_nan());
        assert!((sin_cos(2e5).0 - libm::sinf(2e5)).abs() < 1e-6);
        assert_eq!(hypot(3.0, 4.0), 5.0);
        let pose = Pose2 {
            x: 1.0,
            y: -2.0,
            yaw: 2.5,
        };
        for (k, d) in BEAM_DIRS.iter().enumerate() {
            let a = k as f64 * core::f64::consts::PI / 12.0;
            assert!(
                (d.0 as f64 - libm::cos(a)).abs() < 1e-7
                    && (d.1 as f64 - libm::sin(a)).abs() < 1e-7
            );
            let e = beam_end(&pose, sin_cos(pose.yaw), k, 2.0);
            let ang = 2.5f64 + a;
            assert!((e.0 as f64 - (1.0 + 2.0 * libm::cos(ang))).abs() < 2e-6);
            assert!((e.1 as f64 - (-2.0 + 2.0 * libm::sin(ang))).abs() < 2e-6);
        }
        assert!(hypot(f32::NAN, 1.0).is_nan());
    }

    #[test]
    fn layout_matches_the_table() {
        let mut ranges = [3.5f32; N_BEAMS];
        ranges[6] = 0.7; // beam at 90 degrees
        let pose = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        let o = build(
            &pose,
            &ranges,
            (0.0, 2.0),
            (0.0, 2.0),
            4.0,
            Some((0.0, -1.75)),
            3.5,
        );
        assert!((o[6] - 0.2).abs() < 1e-6);
        assert_eq!(o[0], 1.0);
        assert!((o[IDX_HEADING] - 0.5).abs() < 1e-6); // goal straight left: +pi/2
        assert!((o[IDX_GOAL_RATIO] - 0.5).abs() < 1e-6);
        assert!((o[IDX_MIN_BEAM] - 0.2).abs() < 1e-6);
        assert!(o[IDX_NEIGHBOUR].abs() < 1e-6 && (o[IDX_NEIGHBOUR + 1] + 0.5).abs() < 1e-6);
        let o = build(&pose, &ranges, (0.0, 2.0), (0.0, 2.0), 4.0, None, 3.5);
        assert_eq!((o[27], o[28]), (1.0, 0.0));
        // A route waypoint straight behind: only the heading entry changes (-pi or +pi).
        let r = build(&pose, &ranges, (0.0, 2.0), (-1.0, 0.0), 4.0, None, 3.5);
        assert!((r[IDX_HEADING].abs() - 1.0).abs() < 1e-6);
        for i in (0..OBS_DIM).filter(|i| *i != IDX_HEADING) {
            assert_eq!(r[i], o[i], "entry {i}");
        }
    }

    #[test]
    fn wrap_is_in_range() {
        for a in [-10.0f32, -PI, -0.1, 0.0, 3.0, PI + 0.2, 100.0] {
            let w = wrap_angle(a);
            assert!((-PI..=PI).contains(&w));
            assert!(
                (libm::sinf(w) - libm::sinf(a)).abs() < 1e-4
                    && (libm::cosf(w) - libm::cosf(a)).abs() < 1e-4
            );
        }
    }

    #[test]
    fn garbage_in_gives_bounded_out() {
        let ranges = [
            f32::NAN,
            -1.0,
            f32::INFINITY,
            1e30,
            0.0,
            2.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
        ];
        let pose = Pose2 {
            x: f32::NAN,
            y: 1e38,
            yaw: f32::INFINITY,
        };
        let o = build(
            &pose,
            &ranges,
            (f32::NAN, 0.0),
            (f32::INFINITY, f32::NAN),
            f32::NAN,
            Some((f32::NAN, f32::INFINITY)),
            3.5,
        );
        for (i, v) in o.iter().enumerate() {
            assert!(v.is_finite() && (-1.0..=2.0).contains(v), "entry {i} = {v}");
        }
    }

    #[test]
    fn robot_frame_rotation() {
        let pose = Pose2 {
            x: 1.0,
            y: 1.0,
            yaw: PI / 2.0,
        };
        let (x, y) = to_robot_frame(&pose, (1.0, 2.0));
        assert!((x - 1.0).abs() < 1e-6 && y.abs() < 1e-6);
        let (x, y) = to_robot_frame(&pose, (0.0, 1.0));
        assert!(x.abs() < 1e-6 && (y - 1.0).abs() < 1e-6);
    }
}
