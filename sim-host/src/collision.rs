//! The collision test, computed geometrically (not sampled from lidar beams):
//! a robot collides when a wall, or another robot's body, comes within the
//! collision distance (reference-facts: 0.18 m, the code's `min laser <= 0.18`)
//! of its centre.

use crate::body::ROBOT_RADIUS;
use crate::geometry::Vec2;
use crate::spatial_index::RobotIndex;
use crate::wall_index::WallIndex;

/// Does robot `me` at `p` touch a wall or another robot? `dist` is the collision distance.
#[inline]
pub fn collides(p: Vec2, me: usize, dist: f32, walls: &WallIndex, robots: &RobotIndex) -> bool {
    if walls.nearest_within2(p, dist) <= dist * dist {
        return true;
    }
    let mut hit = false;
    robots.for_each_within(p, dist + ROBOT_RADIUS, |k, _| hit |= k != me);
    hit
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{v2, Segment};

    #[test]
    fn wall_and_robot_thresholds() {
        let walls = WallIndex::new(
            &[Segment::new(v2(1.0, -1.0), v2(1.0, 1.0))],
            (v2(-2.0, -2.0), v2(2.0, 2.0)),
            0.25,
        );
        let mut robots = RobotIndex::new((v2(-2.0, -2.0), v2(2.0, 2.0)), 2.0);
        robots.rebuild([v2(0.0, 0.0), v2(-0.3, 0.0), v2(0.83, 0.5)].into_iter());
        assert!(!collides(v2(0.0, 0.0), 0, 0.18, &walls, &robots)); // robot 1 at 0.30 > 0.285
        assert!(collides(v2(0.83, 0.5), 2, 0.18, &walls, &robots)); // wall at 0.17
        robots.rebuild([v2(0.0, 0.0), v2(-0.28, 0.0)].into_iter());
        assert!(collides(v2(0.0, 0.0), 0, 0.18, &walls, &robots)); // body at 0.175
        assert!(collides(v2(-0.28, 0.0), 1, 0.18, &walls, &robots));
    }
}
