//! The side file of measurements the image writes next to its output (not part
//! of the same-bytes comparison): text lines `key value`, one per figure, and
//! one `step_instr <n>` line per control step.

/// Writes `key value\n` into `buf`; returns the bytes used (0 if `buf` is too small).
pub fn line(buf: &mut [u8], key: &str, value: u64) -> usize {
    let mut digits = [0u8; 20];
    let mut n = 0;
    let mut v = value;
    loop {
        digits[n] = b'0' + (v % 10) as u8;
        n += 1;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    let need = key.len() + 1 + n + 1;
    if buf.len() < need {
        return 0;
    }
    buf[..key.len()].copy_from_slice(key.as_bytes());
    buf[key.len()] = b' ';
    for i in 0..n {
        buf[key.len() + 1 + i] = digits[n - 1 - i];
    }
    buf[need - 1] = b'\n';
    need
}

#[cfg(test)]
mod tests {
    #[test]
    fn formats_lines() {
        let mut b = [0u8; 32];
        let n = super::line(&mut b, "stack_bytes", 10240);
        assert_eq!(&b[..n], b"stack_bytes 10240\n");
        let n = super::line(&mut b, "x", 0);
        assert_eq!(&b[..n], b"x 0\n");
        assert_eq!(super::line(&mut b[..3], "x", 123), 0);
    }
}
