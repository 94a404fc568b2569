//! An in-process frame pair over a std mpsc channel: for tests and for
//! single-process runs (eval).

use crate::{FrameRx, FrameTx, TransportError};
use std::sync::mpsc::{channel, Receiver, Sender, TryRecvError};

pub struct MemTx(Sender<Vec<u8>>);
pub struct MemRx(Receiver<Vec<u8>>);

/// A connected (sender, receiver) pair.
pub fn mem_pair() -> (MemTx, MemRx) {
    let (tx, rx) = channel();
    (MemTx(tx), MemRx(rx))
}

impl FrameTx for MemTx {
    fn send(&mut self, frame: &[u8]) -> Result<(), TransportError> {
        self.0
            .send(frame.to_vec())
            .map_err(|_| TransportError::Disconnected("in-process receiver dropped".into()))
    }
}

impl FrameRx for MemRx {
    fn drain(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<usize, TransportError> {
        let mut n = 0;
        loop {
            match self.0.try_recv() {
                Ok(frame) => {
                    f(&frame);
                    n += 1;
                }
                Err(TryRecvError::Empty) => return Ok(n),
                Err(TryRecvError::Disconnected) if n > 0 => return Ok(n),
                Err(TryRecvError::Disconnected) => {
                    return Err(TransportError::Disconnected(
                        "in-process sender dropped".into(),
                    ))
                }
            }
        }
    }
}

/// A sender that keeps every frame it is given, in order: for handing a component frames instead
/// of a link (eval gives the robots the trainer's policy and map frames this way) and for tests.
#[derive(Debug, Default)]
pub struct Collected(pub Vec<Vec<u8>>);

impl FrameTx for Collected {
    fn send(&mut self, frame: &[u8]) -> Result<(), TransportError> {
        self.0.push(frame.to_vec());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_arrive_whole_and_in_order() {
        let (mut tx, mut rx) = mem_pair();
        tx.send(&[1, 2, 3]).unwrap();
        tx.send(&[4]).unwrap();
        let mut got = Vec::new();
        assert_eq!(rx.drain(&mut |f| got.push(f.to_vec())).unwrap(), 2);
        assert_eq!(got, vec![vec![1, 2, 3], vec![4]]);
        // The trait's default batch: one delivery per frame, in order.
        assert_eq!(tx.send_batch(&[&[5], &[6, 7]]).unwrap(), 2);
        got.clear();
        rx.drain(&mut |f| got.push(f.to_vec())).unwrap();
        assert_eq!(got, vec![vec![5], vec![6, 7]]);
        drop(tx);
        assert!(rx.drain(&mut |_| {}).is_err());
        let mut c = Collected::default();
        c.send(&[8]).unwrap();
        c.send_batch(&[&[9], &[]]).unwrap();
        assert_eq!(c.0, vec![vec![8], vec![9], vec![]]);
    }
}
