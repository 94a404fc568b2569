//! Byte layout of the trace (input) and output files. All integers and floats
//! little endian; floats as their IEEE-754 bits, so a replay sees exactly the
//! values the recorder saw.
//!
//! Trace file: [`TraceHeader`] then `n_steps` step records:
//!
//! | size | field |
//! |---|---|
//! | 4 | step (u32) |
//! | 12 | pose x, y, yaw (f32) |
//! | 4 x N_BEAMS | ranges (f32, metres) |
//! | 8 | goal x, y (f32) |
//! | 1 | flags: bit 0 collided, bit 1 goal_reached, bit 2 episode_start |
//! | 2 | inbox frame count k (u16) |
//! | k x (2 + len) | each frame: length (u16), envelope bytes |
//!
//! Output file: [`OUT_MAGIC`], then one record per step: step (u32), action
//! (u8), source (u8), dropped-message counters, outbox frame count (u16), then
//! each frame as channel (u8: 0 cloud, 1 radio), length (u16), envelope bytes.
//! The exact record is written by the replay loop (see `replay.rs`).

/// First bytes of a trace file (format version 1).
pub const TRACE_MAGIC: [u8; 8] = *b"CMATRC01";
/// First bytes of an output file (format version 1).
pub const OUT_MAGIC: [u8; 8] = *b"CMAOUT01";
/// Lidar beams in a record (must equal `shared::N_BEAMS`; checked by the replay).
pub const BEAMS: usize = 24;
/// Bytes of the fixed part of a step record (before the inbox frames).
pub const STEP_FIXED_BYTES: usize = 4 + 12 + 4 * BEAMS + 8 + 1 + 2;
/// Bytes of the trace header.
pub const HEADER_BYTES: usize = 8 + 2 + 2 + 8 + 32 + 4 + 4;
/// Largest number of inbox frames one step may carry in a trace.
pub const MAX_INBOX_FRAMES: usize = 96;
/// Largest total inbox bytes of one step (the recorder spreads policy chunks
/// over steps to stay below this; see docs/firmware.md).
pub const MAX_INBOX_BYTES: usize = 64 * 1024;

/// Sensor-frame flag bits in a step record.
pub mod flag {
    pub const COLLIDED: u8 = 1 << 0;
    pub const GOAL_REACHED: u8 = 1 << 1;
    pub const EPISODE_START: u8 = 1 << 2;
}

/// Output channel of an outbox frame.
pub mod channel {
    pub const CLOUD: u8 = 0;
    pub const RADIO: u8 = 1;
}

/// Trace file header.
///
/// | size | field |
/// |---|---|
/// | 8 | [`TRACE_MAGIC`] |
/// | 2 | robot id (u16) |
/// | 2 | number of robots in the recorded run (u16, informational) |
/// | 8 | run id (u64) |
/// | 32 | the run's HMAC key |
/// | 4 | step count (u32) |
/// | 4 | seed of the recorded run (u32, informational) |
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TraceHeader {
    pub robot: u16,
    pub n_robots: u16,
    pub run_id: u64,
    pub key: [u8; 32],
    pub n_steps: u32,
    pub seed: u32,
}

/// Why a trace could not be read. `at` is the byte offset in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TraceError {
    /// The file does not start with [`TRACE_MAGIC`].
    BadMagic,
    /// The file ended inside a record.
    Truncated { at: u64 },
    /// A step carries more than [`MAX_INBOX_FRAMES`] frames or [`MAX_INBOX_BYTES`] bytes.
    InboxTooLarge {
        step_index: u32,
        frames: usize,
        bytes: usize,
    },
    /// The AgentConfig block after the header is too long or does not decode.
    BadConfig { at: u64 },
    /// Writing the output failed.
    Write,
}

impl core::fmt::Display for TraceError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TraceError::BadMagic => write!(f, "not a trace file (magic is not CMATRC01)"),
            TraceError::Truncated { at } => write!(f, "trace ends inside a record at byte {at}"),
            TraceError::InboxTooLarge { step_index, frames, bytes } => write!(
                f,
                "step record {step_index}: {frames} frames / {bytes} bytes (at most {MAX_INBOX_FRAMES} frames, {MAX_INBOX_BYTES} bytes)"
            ),
            TraceError::BadConfig { at } => {
                write!(f, "the AgentConfig block at byte {at} is too long or not a postcard AgentConfig")
            }
            TraceError::Write => write!(f, "writing the output failed"),
        }
    }
}

impl TraceHeader {
    pub fn to_bytes(&self) -> [u8; HEADER_BYTES] {
        let mut b = [0u8; HEADER_BYTES];
        b[0..8].copy_from_slice(&TRACE_MAGIC);
        b[8..10].copy_from_slice(&self.robot.to_le_bytes());
        b[10..12].copy_from_slice(&self.n_robots.to_le_bytes());
        b[12..20].copy_from_slice(&self.run_id.to_le_bytes());
        b[20..52].copy_from_slice(&self.key);
        b[52..56].copy_from_slice(&self.n_steps.to_le_bytes());
        b[56..60].copy_from_slice(&self.seed.to_le_bytes());
        b
    }

    pub fn from_bytes(b: &[u8; HEADER_BYTES]) -> Result<Self, TraceError> {
        if b[0..8] != TRACE_MAGIC {
            return Err(TraceError::BadMagic);
        }
        let mut key = [0u8; 32];
        key.copy_from_slice(&b[20..52]);
        Ok(TraceHeader {
            robot: u16::from_le_bytes([b[8], b[9]]),
            n_robots: u16::from_le_bytes([b[10], b[11]]),
            run_id: u64::from_le_bytes([b[12], b[13], b[14], b[15], b[16], b[17], b[18], b[19]]),
            key,
            n_steps: u32::from_le_bytes([b[52], b[53], b[54], b[55]]),
            seed: u32::from_le_bytes([b[56], b[57], b[58], b[59]]),
        })
    }
}

/// The sensor part of a step record, field for field `agent_core::SensorFrame`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorRecord {
    pub step: u32,
    pub pose: [f32; 3],
    pub ranges: [f32; BEAMS],
    pub goal: [f32; 2],
    pub flags: u8,
}

impl SensorRecord {
    /// The fixed part of a step record with `n_frames` inbox frames following.
    pub fn to_bytes(&self, n_frames: u16) -> [u8; STEP_FIXED_BYTES] {
        let mut b = [0u8; STEP_FIXED_BYTES];
        let mut at = 0;
        let mut put = |bytes: &[u8]| {
            b[at..at + bytes.len()].copy_from_slice(bytes);
            at += bytes.len();
        };
        put(&self.step.to_le_bytes());
        for v in self
            .pose
            .iter()
            .chain(self.ranges.iter())
            .chain(self.goal.iter())
        {
            put(&v.to_bits().to_le_bytes());
        }
        put(&[self.flags]);
        put(&n_frames.to_le_bytes());
        b
    }

    /// Parses the fixed part; returns the record and the inbox frame count.
    pub fn from_bytes(b: &[u8; STEP_FIXED_BYTES]) -> (Self, u16) {
        let u32_at = |at: usize| u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]);
        let f32_at = |at: usize| f32::from_bits(u32_at(at));
        let mut r = SensorRecord {
            step: u32_at(0),
            ..Default::default()
        };
        for (k, v) in r.pose.iter_mut().enumerate() {
            *v = f32_at(4 + 4 * k);
        }
        for (k, v) in r.ranges.iter_mut().enumerate() {
            *v = f32_at(16 + 4 * k);
        }
        let g = 16 + 4 * BEAMS;
        r.goal = [f32_at(g), f32_at(g + 4)];
        r.flags = b[g + 8];
        let n = u16::from_le_bytes([b[g + 9], b[g + 10]]);
        (r, n)
    }
}

/// Byte source (a host file over semihosting, or a slice on the host).
pub trait Input {
    /// Fills `buf` completely; false if the input ended first.
    fn read_exact(&mut self, buf: &mut [u8]) -> bool;
}

/// Byte sink.
pub trait Output {
    /// Writes all of `data`; false on failure.
    fn write_all(&mut self, data: &[u8]) -> bool;
}

/// Reads from a byte slice (host side).
pub struct SliceInput<'a> {
    pub data: &'a [u8],
    pub pos: usize,
}

impl Input for SliceInput<'_> {
    fn read_exact(&mut self, buf: &mut [u8]) -> bool {
        match self.data.get(self.pos..self.pos + buf.len()) {
            Some(s) => {
                buf.copy_from_slice(s);
                self.pos += buf.len();
                true
            }
            None => false,
        }
    }
}

/// Counts the bytes through an [`Input`] so errors can say where.
pub struct Counted<I> {
    pub inner: I,
    pub pos: u64,
}

impl<I: Input> Counted<I> {
    pub fn new(inner: I) -> Self {
        Counted { inner, pos: 0 }
    }
    pub fn read(&mut self, buf: &mut [u8]) -> Result<(), TraceError> {
        if self.inner.read_exact(buf) {
            self.pos += buf.len() as u64;
            Ok(())
        } else {
            Err(TraceError::Truncated { at: self.pos })
        }
    }
}

/// One step's inbox, read into fixed buffers.
pub struct Inbox {
    pub bytes: [u8; MAX_INBOX_BYTES],
    /// (start, end) of each frame in `bytes`.
    pub spans: [(u32, u32); MAX_INBOX_FRAMES],
    pub n: usize,
}

impl Inbox {
    pub const fn new() -> Self {
        Inbox {
            bytes: [0; MAX_INBOX_BYTES],
            spans: [(0, 0); MAX_INBOX_FRAMES],
            n: 0,
        }
    }
    /// Frame `i` (empty if out of range).
    pub fn frame(&self, i: usize) -> &[u8] {
        match self.spans.get(i) {
            Some(&(a, b)) if i < self.n => self.bytes.get(a as usize..b as usize).unwrap_or(&[]),
            _ => &[],
        }
    }
}

impl Default for Inbox {
    fn default() -> Self {
        Self::new()
    }
}

/// Reads one step record (sensor part and inbox frames) into `inbox`.
pub fn read_step<I: Input>(
    input: &mut Counted<I>,
    step_index: u32,
    inbox: &mut Inbox,
) -> Result<SensorRecord, TraceError> {
    let mut fixed = [0u8; STEP_FIXED_BYTES];
    input.read(&mut fixed)?;
    let (rec, n) = SensorRecord::from_bytes(&fixed);
    let n = n as usize;
    if n > MAX_INBOX_FRAMES {
        return Err(TraceError::InboxTooLarge {
            step_index,
            frames: n,
            bytes: 0,
        });
    }
    let mut used = 0usize;
    inbox.n = 0;
    for i in 0..n {
        let mut len = [0u8; 2];
        input.read(&mut len)?;
        let len = u16::from_le_bytes(len) as usize;
        if used + len > MAX_INBOX_BYTES {
            return Err(TraceError::InboxTooLarge {
                step_index,
                frames: n,
                bytes: used + len,
            });
        }
        input.read(&mut inbox.bytes[used..used + len])?;
        inbox.spans[i] = (used as u32, (used + len) as u32);
        used += len;
        inbox.n = i + 1;
    }
    Ok(rec)
}
