//! The robot's actions: one definition of what each action index drives, read by the robots
//! (agent-core's pose prediction, collision controller and shield) and by the simulated body.
//!
//! Indices `0..N_ACTIONS` are the paper's Table I, the learned policy's action space. Two more
//! exist only as executed actions: the safety shield may rotate the robot in place
//! ([`ROTATE_LEFT`], [`ROTATE_RIGHT`]) where no Table I action is safe (Table I has no zero-speed
//! action; every one of them moves the robot at least 0.12 m/s). A rotation never enters the
//! learner: a transition records [`learner_action`] of the executed action.

use crate::N_ACTIONS;

/// Linear and angular velocity (v m/s, w rad/s) of each Table I action (docs/paper-facts.md#robot:
/// 0.12 / 0.15 m/s, not Table I's 1.2 / 1.5 m/s, which do not fit a 4.7 m arena at 0.25 s steps).
pub const ACTIONS: [(f32, f32); N_ACTIONS] = [
    (0.12, 1.5),
    (0.12, 0.75),
    (0.15, 0.0),
    (0.12, -0.75),
    (0.12, -1.5),
];

/// Executed only (safety shield): rotate left in place at Table I's sharpest turn rate.
pub const ROTATE_LEFT: u8 = N_ACTIONS as u8;
/// Executed only (safety shield): rotate right in place at Table I's sharpest turn rate.
pub const ROTATE_RIGHT: u8 = N_ACTIONS as u8 + 1;
/// Number of executable action indices (Table I and the two rotations).
pub const N_EXECUTED: usize = N_ACTIONS + 2;

/// Straight on (Table I action 2): what an unknown index drives, so a faulty sender cannot stop
/// or crash a world.
pub const STRAIGHT: u8 = 2;

/// (v, w) of any executable action; an unknown index reads as [`STRAIGHT`].
pub const fn velocity(a: u8) -> (f32, f32) {
    let sharpest = ACTIONS[0].1;
    match a {
        ROTATE_LEFT => (0.0, sharpest),
        ROTATE_RIGHT => (0.0, -sharpest),
        a if (a as usize) < N_ACTIONS => ACTIONS[a as usize],
        _ => ACTIONS[STRAIGHT as usize],
    }
}

/// The Table I action an executed action stands for in a transition: a rotation is the sharpest
/// turn to the same side (0 or 4), an unknown index is [`STRAIGHT`].
pub const fn learner_action(a: u8) -> u8 {
    match a {
        ROTATE_LEFT => 0,
        ROTATE_RIGHT => N_ACTIONS as u8 - 1,
        a if (a as usize) < N_ACTIONS => a,
        _ => STRAIGHT,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotations_stand_still_and_map_to_the_sharpest_turns() {
        assert_eq!(velocity(ROTATE_LEFT), (0.0, 1.5));
        assert_eq!(velocity(ROTATE_RIGHT), (0.0, -1.5));
        assert_eq!(velocity(4), (0.12, -1.5));
        assert_eq!(velocity(200), (0.15, 0.0));
        assert_eq!(learner_action(ROTATE_LEFT), 0);
        assert_eq!(learner_action(ROTATE_RIGHT), 4);
        assert_eq!(learner_action(3), 3);
        assert_eq!(learner_action(9), 2);
        assert_eq!(N_EXECUTED, 7);
    }
}
