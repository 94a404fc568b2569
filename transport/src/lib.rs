//! transport: moves whole envelope frames (bytes produced by `shared::encode`)
//! between the robots' side (sim-host) and the cloud (host-trainer).
//!
//! The traits are deliberately tiny so the sim and the trainer do not know
//! whether they talk in-process ([`mem_pair`]) or across processes (iceoryx2).

pub mod bench;
pub mod iox2;
pub mod mem;
pub mod process;

pub use iox2::{open_sim_side, open_trainer_side, Iox2Rx, Iox2Tx};
pub use mem::{mem_pair, MemRx, MemTx};

/// Transport failures. Receivers never fail on bad bytes: frames are passed on
/// as they arrived and the decoder judges them.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("the other side is gone: {0}")]
    Disconnected(String),
    #[error("frame of {len} bytes exceeds the service's maximum of {max}")]
    TooLarge { len: usize, max: usize },
    #[error("transport setup failed: {0}")]
    Setup(String),
    #[error("an in-place write produced no bytes (empty frames go through `send`)")]
    EmptyWrite,
}

/// Sends whole frames.
pub trait FrameTx {
    fn send(&mut self, frame: &[u8]) -> Result<(), TransportError>;

    /// Sends several frames; the receiver's `drain` yields them one by one, in
    /// order. A transport that can pack them into one delivery does (iceoryx2:
    /// one shared-memory sample, so a sim step's transitions cost one loan and one
    /// notification); the default sends each. Returns the deliveries made.
    fn send_batch(&mut self, frames: &[&[u8]]) -> Result<usize, TransportError> {
        for f in frames {
            self.send(f)?;
        }
        Ok(frames.len())
    }
}

/// Receives whole frames.
pub trait FrameRx {
    /// Calls `f` for every frame received since the last call; returns how many.
    fn drain(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<usize, TransportError>;
}
