//! Message `Repr` structs: what travels between robots and the cloud.
//!
//! Each struct is encoded with postcard inside an [`crate::envelope`]; the
//! envelope's kind byte says which struct follows. `validate` checks ranges that
//! serde cannot (finite floats, action indices), so a decoded message is always
//! usable without further checks.

use crate::consts::*;
use heapless::Vec;
use serde::{Deserialize, Serialize};

/// A planar pose: position in metres, yaw in radians (world frame).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
}

impl Pose2 {
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.yaw.is_finite()
    }
}

/// Flags of a transition (bit set in [`Transition::flags`]).
pub mod flags {
    /// The episode ended with this transition (collision or 500-step timeout).
    pub const DONE: u8 = 1 << 0;
    /// The robot collided during this step.
    pub const COLLISION: u8 = 1 << 1;
    /// The robot reached its goal during this step.
    pub const GOAL: u8 = 1 << 2;
    /// The episode hit its step limit (paper Sec. IV-A: 500 steps).
    pub const TIMEOUT: u8 = 1 << 3;
    /// The collision controller (Phase 3) replaced the policy's action.
    pub const CC_OVERRIDE: u8 = 1 << 4;
    /// The executed action came from advice-guided exploration.
    pub const EXPLORED: u8 = 1 << 5;
    pub const ALL: u8 = 0b0011_1111;
}

/// One transition (s_t, a_t, r_t, a^j_t, s_{t+1}) sent by a robot (Algorithm 1, line 14).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    pub robot: u16,
    /// Robot-local control step at which `obs` was taken.
    pub step: u32,
    pub episode: u32,
    pub obs: [f32; OBS_DIM],
    pub next_obs: [f32; OBS_DIM],
    /// Action executed a_t (after the collision controller).
    pub action: u8,
    /// The policy's own argmax action pi(s_t).
    pub policy_action: u8,
    /// Self-advice action a^j_t (Phase 2).
    pub advised_action: u8,
    pub reward: f32,
    pub flags: u8,
    /// Odometry pose at `step` (for the Phase 1 map).
    pub pose: Pose2,
    /// Raw lidar ranges in millimetres at `step` (for the Phase 1 map).
    pub ranges_mm: [u16; N_BEAMS],
    /// Version of the policy that chose `policy_action`.
    pub policy_version: u32,
}

impl Transition {
    pub fn validate(&self) -> bool {
        (self.action as usize) < N_ACTIONS
            && (self.policy_action as usize) < N_ACTIONS
            && (self.advised_action as usize) < N_ACTIONS
            && self.flags & !flags::ALL == 0
            && self.pose.is_finite()
    }
}

/// Shape and quantisation of one layer of the actor (see [`crate::quant`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LayerShape {
    pub inputs: u16,
    pub outputs: u16,
}

/// Announces a new policy: its version, shape, total blob length and SHA-256.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PolicyHeader {
    /// Robot this policy is for, or [`ALL_ROBOTS`] (STAPP sends one policy per robot).
    pub target: u16,
    pub version: u32,
    pub layers: Vec<LayerShape, MAX_LAYERS>,
    /// Fixed-point scale of the input layer: obs value x maps to round(x * 2^input_shift).
    pub input_shift: u8,
    pub blob_len: u32,
    pub chunk_count: u16,
    pub blob_sha256: [u8; 32],
}

/// One slice of a policy blob.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PolicyChunk {
    /// Robot this chunk is for, or [`ALL_ROBOTS`].
    pub target: u16,
    pub version: u32,
    pub index: u16,
    pub count: u16,
    pub bytes: Vec<u8, CHUNK_BYTES>,
}

/// Cell state of the Phase 1 map (2 bits per cell on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Cell {
    Unknown = 0,
    Free = 1,
    Occupied = 2,
}

/// A square window of the cloud's global map (Algorithm 2, line 16).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MapTile {
    pub version: u32,
    /// Global cell index of the tile's lower-left cell.
    pub origin_x: i16,
    pub origin_y: i16,
    pub width: u8,
    pub height: u8,
    /// Cell states, row-major from the origin, 2 bits each, 4 cells per byte (LSB first).
    pub cells: Vec<u8, TILE_BYTES>,
}

impl MapTile {
    pub fn validate(&self) -> bool {
        let n = self.width as usize * self.height as usize;
        self.width as usize <= TILE_CELLS
            && self.height as usize <= TILE_CELLS
            && self.cells.len() == n.div_ceil(4)
    }
    /// State of cell (cx, cy) of the tile; `None` outside. Value 3 reads as Unknown.
    pub fn cell(&self, cx: usize, cy: usize) -> Option<Cell> {
        if cx >= self.width as usize || cy >= self.height as usize {
            return None;
        }
        let i = cy * self.width as usize + cx;
        let b = *self.cells.get(i / 4)?;
        Some(match (b >> ((i % 4) * 2)) & 3 {
            1 => Cell::Free,
            2 => Cell::Occupied,
            _ => Cell::Unknown,
        })
    }
}

/// Why a robot asks for a policy at once (Algorithm 1, line 16).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum UpdateReason {
    Collision,
    Startup,
    MissingChunks,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct UpdateRequest {
    pub robot: u16,
    pub reason: UpdateReason,
    pub have_version: u32,
}

/// Robot-to-robot over the simulated radio: where I am and where I will be in
/// t_a = 0.2 s (paper Eq. 11-23), plus my priority tag (Phase 3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseForecast {
    pub robot: u16,
    pub step: u32,
    pub x: f32,
    pub y: f32,
    pub pred_x: f32,
    pub pred_y: f32,
    pub priority: bool,
}

impl PoseForecast {
    pub fn validate(&self) -> bool {
        [self.x, self.y, self.pred_x, self.pred_y].iter().all(|v| v.is_finite())
    }
}

/// Who sent a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Role {
    Sim,
    Trainer,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Heartbeat {
    pub role: Role,
    pub step: u64,
    pub time_ms: u64,
}

/// Any message, as decoded from an envelope.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    Transition(Transition),
    PolicyHeader(PolicyHeader),
    PolicyChunk(PolicyChunk),
    MapTile(MapTile),
    UpdateRequest(UpdateRequest),
    PoseForecast(PoseForecast),
    Heartbeat(Heartbeat),
}
