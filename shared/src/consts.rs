//! Dimensions fixed by the protocol. Numbers from the paper or from
//! `docs/paper-facts.md` carry their source.

/// Lidar beams per scan (docs/paper-facts.md#lidar: 24 beams, 15 degrees apart).
pub const N_BEAMS: usize = 24;
/// Discrete actions (paper Table I).
pub const N_ACTIONS: usize = 5;
/// Observation length: 24 beams, heading error, goal-distance ratio, min beam,
/// and the nearest neighbour's predicted position (x, y) in the robot frame.
/// The table of every index: `docs/architecture.md#the-observation`.
pub const OBS_DIM: usize = 29;
/// Bytes of policy blob carried by one `PolicyChunk`.
pub const CHUNK_BYTES: usize = 1024;
/// Side of a square map tile in cells (64 x 64 cells of 0.075 m = 4.8 m).
pub const TILE_CELLS: usize = 64;
/// Packed bytes of a full tile: 2 bits per cell.
pub const TILE_BYTES: usize = TILE_CELLS * TILE_CELLS / 4;
/// Largest number of hidden+output layers a policy may have.
pub const MAX_LAYERS: usize = 4;
/// Protocol version written into every envelope. 2: the `Transition` payload
/// is a fixed little-endian layout (`transition_wire`) instead of postcard.
/// 3: every kind is authenticated (SipHash-2-4-128 replaces CRC-32), the
/// sequence number is a u64 (header 20 bytes), and `Heartbeat` carries the
/// sender's count of rejected frames.
pub const PROTOCOL_VERSION: u8 = 3;
/// `target` of a policy meant for every robot (the shared CMA-SA&CC / MADPG-TDEC policy).
pub const ALL_ROBOTS: u16 = u16::MAX;
