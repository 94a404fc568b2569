//! Small no-heap text output: a fixed buffer that implements `core::fmt::Write`
//! (for error messages with their values) and the stats file writer.
use crate::semihosting::File;
use core::fmt::Write;

/// Text into a fixed buffer; what does not fit is cut.
pub struct Text<const N: usize> {
    buf: [u8; N],
    len: usize,
}

impl<const N: usize> Text<N> {
    pub const fn new() -> Self {
        Text {
            buf: [0; N],
            len: 0,
        }
    }
    pub fn as_str(&self) -> &str {
        core::str::from_utf8(&self.buf[..self.len]).unwrap_or("<non-utf8>")
    }
}

impl<const N: usize> Default for Text<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Write for Text<N> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let n = s.len().min(N - self.len);
        self.buf[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        Ok(())
    }
}

/// An error message for the console.
pub type Error = Text<112>;

/// Builds an [`Error`] from format arguments.
pub fn error(args: core::fmt::Arguments<'_>) -> Error {
    let mut e = Error::new();
    let _ = e.write_fmt(args);
    e
}

/// The stats file: `key value` lines (see `firmware_trace::stats`).
pub struct StatsFile {
    file: File,
    ok: bool,
}

impl StatsFile {
    pub fn new(file: File) -> Self {
        StatsFile { file, ok: true }
    }
    pub fn put(&mut self, key: &str, value: u64) {
        let mut b = [0u8; 64];
        let n = firmware_trace::stats::line(&mut b, key, value);
        self.ok &= n > 0 && self.file.write_all(&b[..n]);
    }
    /// False if any write failed.
    pub fn close(self) -> bool {
        self.file.close();
        self.ok
    }
}
