//! The safety shield (`crate::shield`): it checks the executed action last.

use serde::{Deserialize, Serialize};

/// The shield: before the robot executes any action (policy, advice, exploration, collision
/// controller), it is checked against the lidar hit points and the neighbours' forecasts and
/// replaced by the safe action closest to it when it would come within `collision_range` plus
/// `margin_m` (rule: `shield` module doc). Deviation (every collision of a trained policy on
/// unseen maps was an action nothing checked), docs/agent-core.md.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShieldConfig {
    /// The shield on/off. false = the paper's behaviour. With the shield on, the static-obstacle
    /// guard (`CollisionConfig::wall_clearance_m`) is off.
    pub on: bool,
    /// The shield's margin (m) on top of `collision_range` (default 0.04 m: covers the lidar's
    /// 15-degree beam spacing, where a wall between two hit points is up to a few cm nearer than
    /// both, and a neighbour turning off its forecast line).
    pub margin_m: f32,
    /// How far ahead (s) the shield extrapolates the neighbours' forecasts: the action's arc is
    /// checked against their positions at the same times, the escape circle after it against their
    /// path up to this time (default 0.5 s, two control periods; at least one control period is
    /// used).
    pub horizon_s: f32,
    /// The shield counts the map patch's occupied cells (earlier scans' hits, the known map's
    /// tiles) as obstacles beside the current scan's hit points (default true; `shield` module
    /// doc). false: the scan's hit points alone (a smaller step on the MCU).
    pub map: bool,
    /// The shield may rotate the robot in place (v = 0 at Table I's sharpest turn rate) where no
    /// Table I action is safe (default true; `shield` module doc). Table I has no zero-speed
    /// action: without it the sharpest turn (0.12 m/s) is the nearest to stopping, and a robot
    /// boxed in by walls or neighbours keeps moving. false: Table I actions only.
    pub rotate: bool,
    /// Breaking a stand-off the shield itself holds (`shield` module doc, "Unsticking"): after
    /// this many consecutive rotations in place, for as many steps, an arc-clear Table I action
    /// whose end spot keeps the limit (the robot can rotate there) counts as safe, not only one
    /// ending on a clear sharpest-turn circle. 0 = off (the default). 20 (5 s) is the value measured
    /// on the crowd scenes (docs/agent-core.md, "Stand-offs in crowds"): two robots side by side in
    /// a 1 m door each find only a rotation safe and turn on the spot for good. Off by default:
    /// the spot it accepts leaves no turning circle, and in 8-robot tests of a 0.6 m corridor
    /// robots collided with actions it let through.
    pub unstick_steps: u16,
    /// Narrow passages (`shield` module doc, "Narrow passages"): with `rotate`, straight on (Table
    /// I action 2), when chosen or, where no Table I action is safe, advised, also counts as
    /// recoverable when its end spot keeps the limit against the walls and a turning circle's room
    /// more against the neighbours, so the robot can drive straight through a door narrower than
    /// 0.76 m (0.22 m + a 0.16 m turning circle on either side: below that no turning circle fits
    /// and, without this, no pose in the door is recoverable). Default false: the validation worlds
    /// do not favour it (docs/agent-core.md).
    pub pass_straight: bool,
}

impl Default for ShieldConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl ShieldConfig {
    /// The defaults (off: the paper), usable in `const` context.
    pub const DEFAULT: ShieldConfig = ShieldConfig {
        on: false,
        margin_m: 0.04,
        horizon_s: 0.5,
        map: true,
        rotate: true,
        unstick_steps: 0,
        pass_straight: false,
    };
}
