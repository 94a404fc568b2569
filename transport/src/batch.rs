//! Several frames in one delivery: the packing every carrier uses for [`crate::FrameTx::send_batch`].
//!
//! A delivery holds either one raw frame (its carrier header says 1 frame) or n > 1 frames, each
//! preceded by its length as u16 LE (the header says n). One layout for iceoryx2 samples and Zenoh
//! samples, so a change to it is made once and both receivers agree with both senders.

use std::mem::MaybeUninit;

/// Splits `frames` greedily into deliveries of at most `max` bytes, in order, and hands each to
/// `deliver` with its packed length ([`packed_len`]). A delivery of one frame is sent raw (no
/// prefix; the carrier's header says 1 frame): a frame that does not fit with its prefix still goes
/// alone, and the carrier refuses it if it is too large. Several frames are sent packed. Returns
/// the deliveries made; stops at the first error.
pub fn for_each_delivery<E>(
    frames: &[&[u8]],
    max: usize,
    mut deliver: impl FnMut(&[&[u8]], usize) -> Result<(), E>,
) -> Result<usize, E> {
    let mut deliveries = 0;
    let mut i = 0;
    while i < frames.len() {
        let mut len = 0;
        let mut j = i;
        while j < frames.len() && len + 2 + frames[j].len() <= max {
            len += 2 + frames[j].len();
            j += 1;
        }
        // Nothing fits with a prefix: that frame goes alone.
        let j = j.max(i + 1);
        deliver(&frames[i..j], packed_len(&frames[i..j]))?;
        i = j;
        deliveries += 1;
    }
    Ok(deliveries)
}

/// Bytes `frames` take packed: each frame plus its 2-byte length.
pub fn packed_len(frames: &[&[u8]]) -> usize {
    frames.iter().map(|f| 2 + f.len()).sum()
}

/// Writes `frames` length-prefixed into the front of `out` and returns the bytes written. Stops
/// before the first frame that does not fit, so a short `out` gives a short count (callers compare
/// it with [`packed_len`] before they send). Frames must be at most `u16::MAX` bytes
/// ([`for_each_delivery`] with `max <= u16::MAX` ensures it).
pub fn pack_into(frames: &[&[u8]], out: &mut [MaybeUninit<u8>]) -> usize {
    let mut at = 0;
    for f in frames {
        let Ok(len) = u16::try_from(f.len()) else {
            break;
        };
        let Some(dst) = out.get_mut(at..at + 2 + f.len()) else {
            break;
        };
        let (prefix, body) = dst.split_at_mut(2);
        let n = len.to_le_bytes();
        prefix[0].write(n[0]);
        prefix[1].write(n[1]);
        for (d, s) in body.iter_mut().zip(f.iter()) {
            d.write(*s);
        }
        at += 2 + f.len();
    }
    at
}

/// `frames` packed into a new vector (a carrier that sends owned buffers, such as Zenoh).
pub fn pack_to_vec(frames: &[&[u8]]) -> Vec<u8> {
    let len = packed_len(frames);
    let mut v = Vec::with_capacity(len);
    let n = pack_into(frames, &mut v.spare_capacity_mut()[..len]);
    // SAFETY: `pack_into` initialised the first `n` bytes of the spare capacity, and
    // `n <= len <= capacity`.
    unsafe { v.set_len(n) };
    v
}

/// Hands the frames of one delivery to `f`, in order: `count <= 1` means `payload` is one raw
/// frame, n > 1 means n length-prefixed frames. Returns the frames handed out and whether the
/// prefixes did not add up (fewer than `count` frames parsed, or bytes left over); then the
/// remainder is handed on whole, for the decoder to reject (a foreign or broken publisher: the
/// receiver counts it as `malformed`, it never panics on it).
pub fn unpack(payload: &[u8], count: u64, f: &mut dyn FnMut(&[u8])) -> (usize, bool) {
    if count <= 1 {
        f(payload);
        return (1, false);
    }
    let mut rest = payload;
    let mut got = 0u64;
    let mut n = 0;
    while got < count && rest.len() >= 2 {
        let len = u16::from_le_bytes([rest[0], rest[1]]) as usize;
        let Some(frame) = rest.get(2..2 + len) else {
            break;
        };
        f(frame);
        n += 1;
        got += 1;
        rest = &rest[2 + len..];
    }
    let malformed = got < count || !rest.is_empty();
    if !rest.is_empty() {
        f(rest);
        n += 1;
    }
    (n, malformed)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn collect(payload: &[u8], count: u64) -> (Vec<Vec<u8>>, bool) {
        let mut got = Vec::new();
        let (n, bad) = unpack(payload, count, &mut |f| got.push(f.to_vec()));
        assert_eq!(n, got.len());
        (got, bad)
    }

    #[test]
    fn packing_round_trips_and_splits_at_the_maximum() {
        let frames: Vec<Vec<u8>> = (0..10u8).map(|i| vec![i; 1 + i as usize]).collect();
        let refs: Vec<&[u8]> = frames.iter().map(|v| v.as_slice()).collect();
        let mut deliveries: Vec<(Vec<u8>, u64)> = Vec::new();
        let n = for_each_delivery::<()>(&refs, 20, |fs, len| {
            if let [f] = fs {
                deliveries.push((f.to_vec(), 1));
            } else {
                let v = pack_to_vec(fs);
                assert_eq!(v.len(), len);
                assert!(len <= 20);
                deliveries.push((v, fs.len() as u64));
            }
            Ok(())
        })
        .unwrap();
        assert_eq!(n, deliveries.len());
        assert!(n > 1 && n < 10, "split into several packed deliveries: {n}");
        let mut out = Vec::new();
        for (d, count) in &deliveries {
            let (got, bad) = collect(d, *count);
            assert!(!bad);
            out.extend(got);
        }
        assert_eq!(out, frames);
    }

    #[test]
    fn a_frame_too_large_to_pack_goes_alone_and_an_error_stops() {
        let big = vec![1u8; 30];
        let small = [2u8; 3];
        let mut singles = Vec::new();
        let r = for_each_delivery(&[&small, &big, &small], 20, |fs, _| {
            assert_eq!(fs.len(), 1, "neither pair fits in 20 bytes");
            singles.push(fs[0].len());
            if fs[0].len() > 20 {
                Err("too large")
            } else {
                Ok(())
            }
        });
        assert_eq!(r, Err("too large"));
        assert_eq!(
            singles,
            vec![3, 30],
            "the first alone, then the big one; nothing after"
        );
    }

    #[test]
    fn short_buffers_and_bad_prefixes_are_reported_not_panicked_on() {
        let frames: [&[u8]; 2] = [&[1, 2, 3], &[4]];
        let mut short = [MaybeUninit::new(0u8); 6];
        assert_eq!(
            pack_into(&frames, &mut short),
            5,
            "only the first frame fits"
        );
        // Five frames claimed, prefixes that do not add up.
        let (got, bad) = collect(&[3, 0, 1, 2, 3, 200, 9], 5);
        assert!(bad);
        assert_eq!(got, vec![vec![1, 2, 3], vec![200, 9]]);
        let (got, bad) = collect(&[1, 0, 7, 9, 9], 2);
        assert!(bad, "one frame short and bytes left over");
        assert_eq!(got, vec![vec![7], vec![9, 9]]);
        let (got, bad) = collect(&[], 3);
        assert!(bad && got.is_empty());
    }
}
