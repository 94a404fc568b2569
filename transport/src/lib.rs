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
}

/// Sends whole frames.
pub trait FrameTx {
    fn send(&mut self, frame: &[u8]) -> Result<(), TransportError>;
}

/// Receives whole frames.
pub trait FrameRx {
    /// Calls `f` for every frame received since the last call; returns how many.
    fn drain(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<usize, TransportError>;
}
