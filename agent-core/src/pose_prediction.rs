//! Pose prediction for the collision controller (paper Eq. 11-23).
//!
//! The velocities are the average of the previous and the chosen action (Eq. 11, 12) and the robot
//! follows a unicycle for the horizon t_a. Eq. 18 is the straight case (w = 0): p + l R_v with
//! l = v t_a (Eq. 16) and R_v the heading unit vector (Eq. 13-15). Eq. 19-23 are the arc case: the
//! robot turns about the centre c_r = p + r R_sigma at distance r = v / w from it (R_sigma = R_v
//! rotated by +-pi/2, Eq. 21), by the angle zeta = w t_a (Eq. 20). Written out, both are the
//! closed-form unicycle solution used here:
//!
//! straight: x' = x + v t cos(psi),                     y' = y + v t sin(psi)
//! arc:      x' = x + (v/w) (sin(psi + w t) - sin(psi)), y' = y - (v/w) (cos(psi + w t) - cos(psi))
//!
//! (The paper writes theta = -psi and zeta = -w t_a for its rotation-matrix convention; the signs
//! cancel, and the result is the same point.)

use crate::observation::sin_cos;
use shared::actions::velocity;
use shared::Pose2;

/// Below this |w| (rad/s) the straight formula (Eq. 18) is used; the arc formula's v / w would lose
/// precision. At 1e-6 rad/s over 0.2 s the two differ by < 1e-12 m.
pub const STRAIGHT_EPS: f32 = 1e-6;

/// Averaged (v, w) of the previous and the chosen action (Eq. 11, 12); the shield's rotations in
/// place have v = 0. Unknown indices read as action 2 (straight), the safest assumption for
/// prediction.
pub fn averaged_velocity(prev_action: u8, action: u8) -> (f32, f32) {
    let (v0, w0) = velocity(prev_action);
    let (v1, w1) = velocity(action);
    ((v0 + v1) * 0.5, (w0 + w1) * 0.5)
}

/// Pose after driving (v, w) for `t` seconds from `pose` (the closed-form unicycle).
pub fn integrate(pose: Pose2, v: f32, w: f32, t: f32) -> Pose2 {
    let psi = pose.yaw;
    if libm::fabsf(w) < STRAIGHT_EPS {
        // Eq. 16, 18.
        let l = v * t;
        let (s, c) = sin_cos(psi);
        Pose2 {
            x: pose.x + l * c,
            y: pose.y + l * s,
            yaw: psi,
        }
    } else {
        // Eq. 19-23.
        let r = v / w;
        let psi1 = psi + w * t;
        let ((s0, c0), (s1, c1)) = (sin_cos(psi), sin_cos(psi1));
        Pose2 {
            x: pose.x + r * (s1 - s0),
            y: pose.y - r * (c1 - c0),
            yaw: psi1,
        }
    }
}

/// Predicted pose after t_a when `action` follows `prev_action` (Eq. 11-23).
pub fn predict(pose: Pose2, prev_action: u8, action: u8, t_a: f32) -> Pose2 {
    let (v, w) = averaged_velocity(prev_action, action);
    integrate(pose, v, w, t_a)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference: many small Euler steps (converges to the exact unicycle solution).
    fn euler(p: Pose2, v: f32, w: f32, t: f32) -> (f64, f64) {
        let n = 200_000;
        let dt = t as f64 / n as f64;
        let (mut x, mut y, mut th) = (p.x as f64, p.y as f64, p.yaw as f64);
        for _ in 0..n {
            let mid = th + 0.5 * w as f64 * dt;
            x += v as f64 * dt * mid.cos();
            y += v as f64 * dt * mid.sin();
            th += w as f64 * dt;
        }
        (x, y)
    }

    #[test]
    fn averages_previous_and_chosen_action() {
        assert_eq!(averaged_velocity(2, 2), (0.15, 0.0));
        let (v, w) = averaged_velocity(0, 2);
        assert!((v - 0.135).abs() < 1e-6 && (w - 0.75).abs() < 1e-6);
        let (v, w) = averaged_velocity(0, 4);
        assert!((v - 0.12).abs() < 1e-6 && w.abs() < 1e-6);
    }

    #[test]
    fn straight_case_is_exact() {
        let p = Pose2 {
            x: 1.0,
            y: -0.5,
            yaw: 0.3,
        };
        let q = predict(p, 2, 2, 0.2);
        assert!((q.x - (1.0 + 0.03 * 0.3f32.cos())).abs() < 1e-6);
        assert!((q.y - (-0.5 + 0.03 * 0.3f32.sin())).abs() < 1e-6);
        assert_eq!(q.yaw, 0.3);
    }

    #[test]
    fn arc_case_matches_closed_form_and_fine_integration() {
        for prev in 0..5u8 {
            for a in 0..5u8 {
                for yaw in [-3.0f32, -1.2, 0.0, 0.7, 2.9] {
                    let p = Pose2 {
                        x: 0.4,
                        y: 1.1,
                        yaw,
                    };
                    let q = predict(p, prev, a, 0.2);
                    let (v, w) = averaged_velocity(prev, a);
                    let (ex, ey) = euler(p, v, w, 0.2);
                    let err = ((q.x as f64 - ex).powi(2) + (q.y as f64 - ey).powi(2)).sqrt();
                    assert!(err < 1e-5, "prev {prev} a {a} yaw {yaw}: err {err}");
                }
            }
        }
    }

    #[test]
    fn left_turn_goes_left() {
        let q = predict(
            Pose2 {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
            0,
            0,
            1.0,
        );
        assert!(q.y > 0.0 && q.yaw > 1.4);
        let q = predict(
            Pose2 {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
            4,
            4,
            1.0,
        );
        assert!(q.y < 0.0 && q.yaw < -1.4);
    }

    #[test]
    fn non_finite_pose_never_panics() {
        let q = predict(
            Pose2 {
                x: f32::NAN,
                y: f32::INFINITY,
                yaw: f32::NAN,
            },
            9,
            200,
            0.2,
        );
        assert!(!q.x.is_finite());
    }
}
