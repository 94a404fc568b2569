//! The collision test, computed geometrically (not sampled from lidar beams):
//! a robot collides when a wall, or another robot's body, comes within the
//! collision distance (docs/paper-facts.md#episodes: 0.18 m, the code's `min laser <= 0.18`)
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

/// What a colliding robot touched (for the evaluation's collision accounting: a wall and a robot
/// at once is possible, so both are reported).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Contact {
    /// A wall (static obstacle) within the collision distance.
    pub wall: bool,
    /// The nearest other robot whose body is within the collision distance, if any.
    pub robot: Option<u16>,
}

impl Contact {
    /// "wall", "robot" or "wall+robot" (what the eval reports).
    pub fn kind(&self) -> &'static str {
        match (self.wall, self.robot.is_some()) {
            (true, true) => "wall+robot",
            (false, true) => "robot",
            _ => "wall",
        }
    }
}

/// What robot `me` at `p` touches, with the same thresholds as [`collides`]; `None` if nothing.
pub fn contact(
    p: Vec2,
    me: usize,
    dist: f32,
    walls: &WallIndex,
    robots: &RobotIndex,
) -> Option<Contact> {
    let wall = walls.nearest_within2(p, dist) <= dist * dist;
    let mut robot: Option<(u16, f32)> = None;
    robots.for_each_within(p, dist + ROBOT_RADIUS, |k, q| {
        if k != me {
            let d2 = (q - p).len2();
            if robot.is_none_or(|(_, b)| d2 < b) {
                robot = Some((k.min(u16::MAX as usize) as u16, d2));
            }
        }
    });
    (wall || robot.is_some()).then_some(Contact {
        wall,
        robot: robot.map(|r| r.0),
    })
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
        // contact() agrees with collides() and says what was touched.
        assert_eq!(
            contact(v2(0.0, 0.0), 0, 0.18, &walls, &robots),
            Some(Contact {
                wall: false,
                robot: Some(1)
            })
        );
        robots.rebuild([v2(0.0, 0.0), v2(-0.3, 0.0), v2(0.83, 0.5)].into_iter());
        assert_eq!(contact(v2(0.0, 0.0), 0, 0.18, &walls, &robots), None);
        let c = contact(v2(0.83, 0.5), 2, 0.18, &walls, &robots);
        assert_eq!(c.map(|c| c.kind()), Some("wall"));
        robots.rebuild([v2(0.83, 0.5), v2(0.83, 0.25)].into_iter());
        let c = contact(v2(0.83, 0.5), 0, 0.18, &walls, &robots);
        assert_eq!(c.map(|c| c.kind()), Some("wall+robot"));
    }
}
