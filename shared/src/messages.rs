//! Message `Repr` structs: what travels between robots and the cloud.
//!
//! Each struct is encoded with postcard inside an [`crate::envelope`] (except
//! [`Transition`]: a fixed layout, [`crate::transition_wire`]); the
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
///
/// On the wire (protocol version 2) its payload is the fixed little-endian layout of
/// [`crate::transition_wire`], not postcard: it is the message sent every step, and
/// fixed offsets make encoding and decoding a few copies. The serde derives are kept
/// for tools and logs; the envelope does not use them.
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
    /// True when every action index is below [`N_ACTIONS`], only known
    /// [`flags`] are set, and every float (observations, reward, pose) is
    /// finite: a learner must never see NaN or infinity from the wire.
    pub fn validate(&self) -> bool {
        (self.action as usize) < N_ACTIONS
            && (self.policy_action as usize) < N_ACTIONS
            && (self.advised_action as usize) < N_ACTIONS
            && self.flags & !flags::ALL == 0
            && self.pose.is_finite()
            && self.reward.is_finite()
            && all_finite(&self.obs)
            && all_finite(&self.next_obs)
    }
}

/// True when every value is finite. No early exit, so the compiler checks several
/// lanes at once (SIMD on a host): this runs on every transition sent and received,
/// where all values are finite and an early exit would save nothing.
fn all_finite(v: &[f32]) -> bool {
    v.iter().fold(true, |ok, x| ok & x.is_finite())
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

/// Largest [`PolicyHeader::input_shift`]: `2^input_shift` must fit an `i32`.
pub const MAX_INPUT_SHIFT: u8 = 30;

impl PolicyHeader {
    /// True when the layers chain from [`OBS_DIM`] inputs to [`N_ACTIONS`]
    /// outputs (1..=[`MAX_LAYERS`] layers, no zero-width layer), the blob is
    /// not empty, `chunk_count` is exactly the number of [`CHUNK_BYTES`] chunks
    /// the blob splits into, and `input_shift <= MAX_INPUT_SHIFT`.
    pub fn validate(&self) -> bool {
        let (Some(first), Some(last)) = (self.layers.first(), self.layers.last()) else {
            return false;
        };
        let chained = self
            .layers
            .windows(2)
            .all(|w| matches!(w, [a, b] if a.outputs == b.inputs));
        first.inputs as usize == OBS_DIM
            && last.outputs as usize == N_ACTIONS
            && chained
            && self.layers.iter().all(|l| l.inputs > 0 && l.outputs > 0)
            && self.blob_len > 0
            && chunk_count_for(self.blob_len) == Some(self.chunk_count)
            && self.input_shift <= MAX_INPUT_SHIFT
    }
}

/// Number of [`PolicyChunk`]s a blob of `blob_len` bytes splits into, or
/// `None` when that does not fit the `u16` chunk count.
pub fn chunk_count_for(blob_len: u32) -> Option<u16> {
    u16::try_from((blob_len as usize).div_ceil(CHUNK_BYTES)).ok()
}

/// One slice of a policy blob.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PolicyChunk {
    /// Robot this chunk is for, or [`ALL_ROBOTS`].
    pub target: u16,
    pub version: u32,
    pub index: u16,
    pub count: u16,
    /// Blob bytes `index * CHUNK_BYTES ..`: exactly [`CHUNK_BYTES`] in every
    /// chunk but the last, which holds the 1..=[`CHUNK_BYTES`] remaining ones.
    pub bytes: Vec<u8, CHUNK_BYTES>,
}

impl PolicyChunk {
    /// True when `index < count` and `bytes` has the length its position in
    /// the blob implies (full unless last, never empty), so a receiver can
    /// place it at offset `index * CHUNK_BYTES` without further checks.
    pub fn validate(&self) -> bool {
        let last = self.count.checked_sub(1);
        match last {
            None => false,
            Some(last) if self.index > last => false,
            Some(last) if self.index == last => !self.bytes.is_empty(),
            Some(_) => self.bytes.len() == CHUNK_BYTES,
        }
    }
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

impl Cell {
    /// The 2-bit wire code of a cell; 3 is not a cell state.
    pub fn from_bits(b: u8) -> Option<Cell> {
        match b {
            0 => Some(Cell::Unknown),
            1 => Some(Cell::Free),
            2 => Some(Cell::Occupied),
            _ => None,
        }
    }
}

impl MapTile {
    /// An all-[`Cell::Unknown`] tile of `width` x `height` cells, or `None`
    /// when that size or position would not [`validate`](Self::validate).
    pub fn new(
        version: u32,
        origin_x: i16,
        origin_y: i16,
        width: u8,
        height: u8,
    ) -> Option<MapTile> {
        let n = (width as usize * height as usize).div_ceil(4);
        let mut cells = Vec::new();
        cells.resize(n, 0).ok()?;
        let tile = MapTile {
            version,
            origin_x,
            origin_y,
            width,
            height,
            cells,
        };
        tile.validate().then_some(tile)
    }

    /// True when the tile is 1..=[`TILE_CELLS`] cells on each side, `cells`
    /// holds exactly `ceil(width * height / 4)` bytes, no cell has the unused
    /// code 3, the padding bits after the last cell are zero, and every cell's
    /// global index (origin + offset) fits an `i16`.
    pub fn validate(&self) -> bool {
        let (w, h) = (self.width as usize, self.height as usize);
        let n = w * h;
        let fits = |origin: i16, len: usize| (origin as i32 + len as i32 - 1) <= i16::MAX as i32;
        (1..=TILE_CELLS).contains(&w)
            && (1..=TILE_CELLS).contains(&h)
            && self.cells.len() == n.div_ceil(4)
            && fits(self.origin_x, w)
            && fits(self.origin_y, h)
            && self.cells.iter().enumerate().all(|(i, &b)| {
                (0..4).all(|k| {
                    let code = (b >> (k * 2)) & 3;
                    if i * 4 + k < n {
                        code != 3
                    } else {
                        code == 0
                    }
                })
            })
    }

    /// Sets cell (cx, cy); returns false (and changes nothing) outside the tile.
    pub fn set_cell(&mut self, cx: usize, cy: usize, cell: Cell) -> bool {
        if cx >= self.width as usize || cy >= self.height as usize {
            return false;
        }
        let i = cy * self.width as usize + cx;
        let shift = (i % 4) * 2;
        match self.cells.get_mut(i / 4) {
            Some(b) => {
                *b = (*b & !(3 << shift)) | ((cell as u8) << shift);
                true
            }
            None => false,
        }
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

impl UpdateRequest {
    /// Every field value is meaningful (serde already rejects unknown reasons).
    pub fn validate(&self) -> bool {
        true
    }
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
    /// True when all four coordinates are finite.
    pub fn validate(&self) -> bool {
        [self.x, self.y, self.pred_x, self.pred_y]
            .iter()
            .all(|v| v.is_finite())
    }
}

/// Who sent a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Role {
    Sim,
    Trainer,
}

/// `Heartbeat::step` of a `Sim` heartbeat that reports no step: a robot host waiting to join a
/// run asks the trainer to let it in. Authenticated and replay-checked like every heartbeat, so
/// only a holder of the run key can make the trainer re-send its policy and take a host back.
pub const JOIN_STEP: u64 = u64::MAX;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Heartbeat {
    pub role: Role,
    pub step: u64,
    pub time_ms: u64,
    /// Frames the sender's side has rejected so far (bad tag, wrong run,
    /// replay, ...): for `Sim`, the sim's own and all its robots' drop counts,
    /// so the trainer can report them (`progress.csv`, `summary.json`).
    pub rejected: u64,
}

impl Heartbeat {
    /// Every field value is meaningful (serde already rejects unknown roles).
    pub fn validate(&self) -> bool {
        true
    }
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

impl Message {
    /// The range checks of the inner struct: what [`crate::decode`] accepts and
    /// [`crate::encode`] is willing to send.
    pub fn validate(&self) -> bool {
        match self {
            Message::Transition(m) => m.validate(),
            Message::PolicyHeader(m) => m.validate(),
            Message::PolicyChunk(m) => m.validate(),
            Message::MapTile(m) => m.validate(),
            Message::UpdateRequest(m) => m.validate(),
            Message::PoseForecast(m) => m.validate(),
            Message::Heartbeat(m) => m.validate(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn transition() -> Transition {
        Transition {
            robot: 1,
            step: 2,
            episode: 3,
            obs: [0.5; OBS_DIM],
            next_obs: [0.25; OBS_DIM],
            action: 4,
            policy_action: 0,
            advised_action: 2,
            reward: -1.0,
            flags: flags::DONE | flags::COLLISION,
            pose: Pose2 {
                x: 1.0,
                y: -2.0,
                yaw: 0.5,
            },
            ranges_mm: [3500; N_BEAMS],
            policy_version: 7,
        }
    }

    fn header(layers: &[(u16, u16)], blob_len: u32, chunk_count: u16) -> PolicyHeader {
        let mut v = Vec::new();
        for &(i, o) in layers {
            v.push(LayerShape {
                inputs: i,
                outputs: o,
            })
            .unwrap();
        }
        PolicyHeader {
            target: ALL_ROBOTS,
            version: 1,
            layers: v,
            input_shift: 6,
            blob_len,
            chunk_count,
            blob_sha256: [0; 32],
        }
    }

    #[test]
    fn transition_ranges() {
        assert!(transition().validate());
        let mut t = transition();
        t.action = 5;
        assert!(!t.validate());
        let mut t = transition();
        t.advised_action = 255;
        assert!(!t.validate());
        let mut t = transition();
        t.flags = 1 << 6;
        assert!(!t.validate());
        let mut t = transition();
        t.obs[28] = f32::NAN;
        assert!(!t.validate());
        let mut t = transition();
        t.next_obs[0] = f32::NEG_INFINITY;
        assert!(!t.validate());
        let mut t = transition();
        t.reward = f32::INFINITY;
        assert!(!t.validate());
        let mut t = transition();
        t.pose.yaw = f32::NAN;
        assert!(!t.validate());
    }

    #[test]
    fn policy_header_shapes() {
        let ok = header(&[(29, 64), (64, 64), (64, 5)], 5000, 5);
        assert!(ok.validate());
        assert!(header(&[(29, 5)], 1, 1).validate());
        assert!(!header(&[], 1, 1).validate(), "no layers");
        assert!(
            !header(&[(28, 64), (64, 5)], 5000, 5).validate(),
            "input width"
        );
        assert!(
            !header(&[(29, 64), (64, 4)], 5000, 5).validate(),
            "output width"
        );
        assert!(
            !header(&[(29, 64), (32, 5)], 5000, 5).validate(),
            "broken chain"
        );
        assert!(
            !header(&[(29, 0), (0, 5)], 5000, 5).validate(),
            "zero width"
        );
        assert!(
            !header(&[(29, 5)], 5000, 4).validate(),
            "chunk count too small"
        );
        assert!(
            !header(&[(29, 5)], 5000, 6).validate(),
            "chunk count too large"
        );
        assert!(!header(&[(29, 5)], 0, 0).validate(), "empty blob");
        let mut h = header(&[(29, 5)], 1024, 1);
        assert!(h.validate());
        h.input_shift = MAX_INPUT_SHIFT + 1;
        assert!(!h.validate());
    }

    #[test]
    fn chunk_counts() {
        assert_eq!(chunk_count_for(0), Some(0));
        assert_eq!(chunk_count_for(1), Some(1));
        assert_eq!(chunk_count_for(1024), Some(1));
        assert_eq!(chunk_count_for(1025), Some(2));
        assert_eq!(chunk_count_for(65535 * 1024), Some(65535));
        assert_eq!(chunk_count_for(65535 * 1024 + 1), None);
        assert_eq!(chunk_count_for(u32::MAX), None);
    }

    #[test]
    fn policy_chunk_lengths() {
        let mut full = Vec::new();
        full.resize(CHUNK_BYTES, 0xaa).unwrap();
        let short = Vec::from_slice(&[1, 2, 3]).unwrap();
        let c = |index, count, bytes: &Vec<u8, CHUNK_BYTES>| PolicyChunk {
            target: 0,
            version: 1,
            index,
            count,
            bytes: bytes.clone(),
        };
        assert!(c(0, 2, &full).validate());
        assert!(c(1, 2, &short).validate());
        assert!(c(1, 2, &full).validate());
        assert!(!c(0, 2, &short).validate(), "non-last chunk must be full");
        assert!(!c(2, 2, &full).validate(), "index >= count");
        assert!(!c(0, 0, &full).validate(), "count 0");
        assert!(!c(0, 1, &Vec::new()).validate(), "empty chunk");
    }

    #[test]
    fn map_tile_cells() {
        let mut t = MapTile::new(3, -10, 20, 5, 3).unwrap();
        assert_eq!(t.cells.len(), 4); // 15 cells -> 4 bytes
        assert!(t.validate());
        assert!(t.set_cell(4, 2, Cell::Occupied));
        assert!(t.set_cell(0, 0, Cell::Free));
        assert!(!t.set_cell(5, 0, Cell::Free));
        assert!(!t.set_cell(0, 3, Cell::Free));
        assert_eq!(t.cell(4, 2), Some(Cell::Occupied));
        assert_eq!(t.cell(0, 0), Some(Cell::Free));
        assert_eq!(t.cell(1, 0), Some(Cell::Unknown));
        assert_eq!(t.cell(5, 0), None);
        // cell 0 is bits 0..2 of byte 0, cell 14 is bits 4..6 of byte 3.
        assert_eq!(t.cells[0], 0b01);
        assert_eq!(t.cells[3], 0b10 << 4);
        assert!(t.validate());
        t.set_cell(4, 2, Cell::Free);
        assert_eq!(t.cell(4, 2), Some(Cell::Free));
        assert!(t.validate());
    }

    #[test]
    fn map_tile_sizes_and_positions() {
        assert!(MapTile::new(0, 0, 0, 64, 64).is_some());
        assert_eq!(
            MapTile::new(0, 0, 0, 64, 64).unwrap().cells.len(),
            TILE_BYTES
        );
        assert!(MapTile::new(0, 0, 0, 0, 1).is_none());
        assert!(MapTile::new(0, 0, 0, 1, 0).is_none());
        assert!(MapTile::new(0, 0, 0, 65, 1).is_none());
        assert!(MapTile::new(0, 0, 0, 255, 255).is_none());
        assert!(MapTile::new(0, i16::MAX, 0, 1, 1).is_some());
        assert!(
            MapTile::new(0, i16::MAX, 0, 2, 1).is_none(),
            "x overflows i16"
        );
        assert!(MapTile::new(0, 0, i16::MAX - 63, 1, 64).is_some());
        assert!(
            MapTile::new(0, 0, i16::MAX - 62, 1, 64).is_none(),
            "y overflows i16"
        );
        assert!(MapTile::new(0, i16::MIN, i16::MIN, 64, 64).is_some());
        let mut t = MapTile::new(0, 0, 0, 2, 2).unwrap();
        t.cells[0] = 0b11;
        assert!(!t.validate(), "code 3");
        let mut t = MapTile::new(0, 0, 0, 1, 1).unwrap();
        t.cells[0] = 0b0100;
        assert!(!t.validate(), "padding bits");
        let mut t = MapTile::new(0, 0, 0, 2, 2).unwrap();
        t.cells.push(0).unwrap();
        assert!(!t.validate(), "extra byte");
    }

    #[test]
    fn pose_forecast_finite() {
        let p = PoseForecast {
            robot: 0,
            step: 0,
            x: 0.0,
            y: 0.0,
            pred_x: 1.0,
            pred_y: 1.0,
            priority: true,
        };
        assert!(p.validate());
        for i in 0..4 {
            let mut q = p;
            *[&mut q.x, &mut q.y, &mut q.pred_x, &mut q.pred_y][i] = f32::NAN;
            assert!(!q.validate(), "field {i}");
        }
    }

    #[test]
    fn cell_codes() {
        assert_eq!(Cell::from_bits(0), Some(Cell::Unknown));
        assert_eq!(Cell::from_bits(1), Some(Cell::Free));
        assert_eq!(Cell::from_bits(2), Some(Cell::Occupied));
        assert_eq!(Cell::from_bits(3), None);
    }
}
