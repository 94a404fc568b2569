//! Semihosting: the image's only I/O. The debugger (here QEMU with
//! `-semihosting-config enable=on,target=native`) services a trap and does the
//! operation on the host: open/read/write host files, read the command line,
//! exit with a status.
//!
//! Operation numbers and parameter blocks are those of the Arm "Semihosting for
//! AArch32 and AArch64" specification (v3); RISC-V semihosting reuses them with a
//! different trap sequence. Only what the trace replay needs is here.

/// Operation numbers (Arm semihosting spec, section 6).
mod op {
    pub const SYS_OPEN: usize = 0x01;
    pub const SYS_CLOSE: usize = 0x02;
    pub const SYS_WRITE0: usize = 0x04;
    pub const SYS_WRITE: usize = 0x05;
    pub const SYS_READ: usize = 0x06;
    pub const SYS_GET_CMDLINE: usize = 0x15;
    pub const SYS_EXIT: usize = 0x18;
    pub const SYS_EXIT_EXTENDED: usize = 0x20;
}

/// `ADP_Stopped_ApplicationExit`: the reason code for a normal exit.
const ADP_STOPPED_APPLICATION_EXIT: usize = 0x20026;

/// One semihosting call: `op` in r0/a0, pointer to the parameter block in r1/a1.
///
/// # Safety
/// `arg` must point to a parameter block valid for `op` (or be the plain value
/// the operation takes).
#[cfg(target_arch = "arm")]
unsafe fn call(op: usize, arg: usize) -> isize {
    let r: usize;
    core::arch::asm!("bkpt #0xAB", inout("r0") op => r, in("r1") arg, options(nostack));
    r as isize
}

/// RISC-V trap sequence (RISC-V semihosting spec): the uncompressed
/// `slli x0,x0,0x1f; ebreak; srai x0,x0,7` triple, which must not straddle a page.
#[cfg(target_arch = "riscv32")]
unsafe fn call(op: usize, arg: usize) -> isize {
    let r: usize;
    core::arch::asm!(
        ".balign 16",
        ".option push",
        ".option norvc",
        "slli x0, x0, 0x1f",
        "ebreak",
        "srai x0, x0, 7",
        ".option pop",
        inout("a0") op => r,
        in("a1") arg,
        options(nostack)
    );
    r as isize
}

/// A host file handle.
#[derive(Debug, Clone, Copy)]
pub struct File(usize);

/// How a file is opened (`SYS_OPEN` mode numbers: ISO C `fopen` modes).
#[derive(Debug, Clone, Copy)]
pub enum Mode {
    /// "rb"
    ReadBinary = 1,
    /// "wb"
    WriteBinary = 5,
}

/// Opens a host file. `path` is the path bytes without a terminating NUL; at
/// most 255 bytes.
pub fn open(path: &[u8], mode: Mode) -> Option<File> {
    let mut name = [0u8; 256];
    if path.len() >= name.len() {
        return None;
    }
    name[..path.len()].copy_from_slice(path);
    let block = [name.as_ptr() as usize, mode as usize, path.len()];
    // SAFETY: block is the SYS_OPEN parameter block; name is NUL terminated.
    let h = unsafe { call(op::SYS_OPEN, block.as_ptr() as usize) };
    if h < 0 {
        None
    } else {
        Some(File(h as usize))
    }
}

impl File {
    /// Reads up to `buf.len()` bytes; returns how many were read (0 at end of file).
    pub fn read(&self, buf: &mut [u8]) -> usize {
        let block = [self.0, buf.as_mut_ptr() as usize, buf.len()];
        // SAFETY: SYS_READ writes at most len bytes into buf. Returns bytes NOT read.
        let not_read = unsafe { call(op::SYS_READ, block.as_ptr() as usize) };
        if not_read < 0 || not_read as usize > buf.len() {
            0
        } else {
            buf.len() - not_read as usize
        }
    }

    /// Reads exactly `buf.len()` bytes; false on a short read.
    pub fn read_exact(&self, buf: &mut [u8]) -> bool {
        let mut done = 0;
        while done < buf.len() {
            let n = self.read(&mut buf[done..]);
            if n == 0 {
                return false;
            }
            done += n;
        }
        true
    }

    /// Writes all of `data`; false if the host wrote less.
    pub fn write_all(&self, data: &[u8]) -> bool {
        if data.is_empty() {
            return true;
        }
        let block = [self.0, data.as_ptr() as usize, data.len()];
        // SAFETY: SYS_WRITE reads len bytes from data. Returns bytes NOT written.
        let not_written = unsafe { call(op::SYS_WRITE, block.as_ptr() as usize) };
        not_written == 0
    }

    pub fn close(self) {
        let block = [self.0];
        // SAFETY: SYS_CLOSE takes a one-word block with the handle.
        unsafe {
            call(op::SYS_CLOSE, block.as_ptr() as usize);
        }
    }
}

/// Writes text to the host's console (stderr side of QEMU's semihosting console).
pub fn print(s: &str) {
    // SYS_WRITE0 needs a NUL-terminated string: copy in pieces.
    let mut buf = [0u8; 129];
    for piece in s.as_bytes().chunks(128) {
        buf[..piece.len()].copy_from_slice(piece);
        buf[piece.len()] = 0;
        // SAFETY: buf is NUL terminated.
        unsafe {
            call(op::SYS_WRITE0, buf.as_ptr() as usize);
        }
    }
}

/// Reads the command line (QEMU: the `arg=` items of `-semihosting-config`,
/// joined by spaces) into `buf`; returns its length.
pub fn cmdline(buf: &mut [u8]) -> Option<usize> {
    let mut block = [buf.as_mut_ptr() as usize, buf.len()];
    // SAFETY: SYS_GET_CMDLINE writes at most block[1] bytes (NUL included) and
    // stores the length in block[1].
    let r = unsafe { call(op::SYS_GET_CMDLINE, block.as_mut_ptr() as usize) };
    if r != 0 || block[1] > buf.len() {
        return None;
    }
    Some(block[1])
}

/// Ends the program with exit status `code` (0 = success).
pub fn exit(code: u32) -> ! {
    let block = [ADP_STOPPED_APPLICATION_EXIT, code as usize];
    // SAFETY: SYS_EXIT_EXTENDED takes {reason, subcode}; QEMU exits with subcode.
    unsafe {
        call(op::SYS_EXIT_EXTENDED, block.as_ptr() as usize);
        // Fallback for hosts without the extension: plain SYS_EXIT (status 0/1).
        #[cfg(target_arch = "arm")]
        call(
            op::SYS_EXIT,
            if code == 0 {
                ADP_STOPPED_APPLICATION_EXIT
            } else {
                0x20023
            },
        );
        #[cfg(target_arch = "riscv32")]
        call(op::SYS_EXIT, block.as_ptr() as usize);
    }
    #[allow(clippy::empty_loop)]
    loop {}
}
