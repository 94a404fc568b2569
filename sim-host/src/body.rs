//! The robot's body: a differential-drive (TurtleBot3 burger class) disc driven
//! by one of five (v, w) commands per control period, integrated exactly along
//! the unicycle arc (not Euler), so the pose does not depend on a sub-step size.

use crate::geometry::wrap_angle;

/// Body radius (docs/paper-facts.md#robot: TurtleBot3 burger, 0.105 m).
pub const ROBOT_RADIUS: f32 = 0.105;
/// Control period in seconds (docs/paper-facts.md#robot; paper Sec. IV: 0.25 s steps).
pub const CONTROL_PERIOD: f32 = 0.25;
/// Linear and angular speed of each action, (v m/s, w rad/s), paper Table I
/// with the speeds of the authors' code (Table I prints 1.2 / 1.5 m/s; the code
/// drives 0.12 / 0.15 m/s, which fits a 4.7 m arena: see docs/sim.md Deviations).
/// One definition with the robots': [`shared::actions`].
pub use shared::actions::ACTIONS;

/// World-frame pose of a body, yaw wrapped to (-pi, pi].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
}

impl Pose {
    pub fn new(x: f32, y: f32, yaw: f32) -> Pose {
        Pose { x, y, yaw }
    }
    pub fn to_shared(self) -> shared::Pose2 {
        shared::Pose2 {
            x: self.x,
            y: self.y,
            yaw: self.yaw,
        }
    }
}

/// (v, w) of action `a` (Table I, and the safety shield's two rotations in
/// place); an unknown index is treated as "drive straight" (action 2) so a
/// faulty agent cannot crash the world.
pub fn action_velocity(a: u8) -> (f32, f32) {
    shared::actions::velocity(a)
}

/// The fastest action's speed, m/s (Table I, action 2): the body's speed limit.
pub fn max_speed() -> f32 {
    ACTIONS.iter().map(|a| a.0).fold(0.0, f32::max)
}

/// The sharpest turn rate, rad/s (Table I, actions 0 and 4): the body's turn-rate limit.
pub fn max_turn_rate() -> f32 {
    ACTIONS.iter().map(|a| a.1.abs()).fold(0.0, f32::max)
}

/// Exact unicycle motion: constant (v, w) for `dt` seconds from `p`.
///
/// x' = x + v/w (sin(th + w dt) - sin th), y' = y - v/w (cos(th + w dt) - cos th),
/// th' = th + w dt; the straight line when w = 0. The same arc the robots' pose
/// prediction uses (paper Eq. 11-23).
pub fn integrate(p: Pose, v: f32, w: f32, dt: f32) -> Pose {
    let th1 = p.yaw + w * dt;
    let (x, y) = if w.abs() < 1e-6 {
        let (s, c) = p.yaw.sin_cos();
        (p.x + v * dt * c, p.y + v * dt * s)
    } else {
        let r = v / w;
        let (s0, c0) = p.yaw.sin_cos();
        let (s1, c1) = th1.sin_cos();
        (p.x + r * (s1 - s0), p.y - r * (c1 - c0))
    };
    Pose::new(x, y, wrap_angle(th1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::PI;

    #[test]
    fn straight_action_moves_0_0375_m_along_heading() {
        let p = integrate(Pose::new(1.0, 2.0, PI / 2.0), 0.15, 0.0, CONTROL_PERIOD);
        assert!((p.x - 1.0).abs() < 1e-6 && (p.y - 2.0375).abs() < 1e-6);
    }

    #[test]
    fn arc_matches_many_small_euler_steps_and_stays_on_the_circle() {
        let (v, w) = action_velocity(0);
        let p0 = Pose::new(0.0, 0.0, 0.3);
        let exact = integrate(p0, v, w, CONTROL_PERIOD);
        let mut e = p0;
        let n = 100_000;
        let dt = CONTROL_PERIOD / n as f32;
        for _ in 0..n {
            e = Pose::new(
                e.x + v * dt * e.yaw.cos(),
                e.y + v * dt * e.yaw.sin(),
                e.yaw + w * dt,
            );
        }
        assert!((exact.x - e.x).abs() < 1e-4 && (exact.y - e.y).abs() < 1e-4);
        // Full turn: a circle of radius v/w brings the robot back.
        let mut p = p0;
        let steps = (2.0 * PI / (w * CONTROL_PERIOD)).round() as usize;
        let per = 2.0 * PI / w / steps as f32;
        for _ in 0..steps {
            p = integrate(p, v, w, per);
        }
        assert!(p.x.abs() < 1e-4 && p.y.abs() < 1e-4);
    }

    #[test]
    fn bad_action_index_drives_straight() {
        assert_eq!(action_velocity(9), (0.15, 0.0));
        assert_eq!(action_velocity(4), (0.12, -1.5));
    }
}
