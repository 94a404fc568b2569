//! A batch of whole envelope frames stored flat in one buffer: robots' inboxes,
//! the frames a step sends to the cloud. Reused between steps, so moving frames
//! allocates nothing once the buffers have grown.

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FrameBatch {
    bytes: Vec<u8>,
    ends: Vec<u32>,
}

impl FrameBatch {
    pub fn push(&mut self, frame: &[u8]) {
        self.bytes.extend_from_slice(frame);
        self.ends.push(self.bytes.len() as u32);
    }
    pub fn clear(&mut self) {
        self.bytes.clear();
        self.ends.clear();
    }
    pub fn len(&self) -> usize {
        self.ends.len()
    }
    pub fn is_empty(&self) -> bool {
        self.ends.is_empty()
    }
    /// The frames, in the order they were pushed.
    pub fn iter(&self) -> impl Iterator<Item = &[u8]> + '_ {
        let mut start = 0usize;
        self.ends.iter().map(move |&e| {
            let s = &self.bytes[start..e as usize];
            start = e as usize;
            s
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_come_back_whole_and_in_order() {
        let mut b = FrameBatch::default();
        b.push(&[1, 2, 3]);
        b.push(&[]);
        b.push(&[4]);
        assert_eq!(
            b.iter().collect::<Vec<_>>(),
            vec![&[1u8, 2, 3][..], &[][..], &[4][..]]
        );
        assert_eq!(b.len(), 3);
        b.clear();
        assert!(b.is_empty() && b.iter().next().is_none());
    }
}
