//! The Cortex-M4 image's parts (QEMU mps2-an386; also builds for riscv32imac):
//! semihosting I/O, instruction counting, stack painting, the trace replay and
//! the SMLAD forward-pass proposal. The binaries are `firmware` (the replay
//! image, `src/main.rs`) and `mlp-bench` (`src/bin/mlp-bench.rs`). See
//! docs/firmware.md.
#![no_std]

pub mod icount;
pub mod mlp_bench;
pub mod out;
#[cfg(all(feature = "pc-sample", target_arch = "arm"))]
pub mod pc_sample;
pub mod replay;
pub mod semihosting;
/// The SMLAD forward pass is agent-core's own (`agent_core::mlp_smlad`, feature `dsp`): the bench
/// measures exactly the kernel the control step runs.
pub use agent_core::mlp_smlad as smlad;
pub mod stack;

use out::{error, Error, StatsFile};
use semihosting::{File, Mode};

/// The command line split at spaces (at most 8 words).
pub struct Args {
    buf: [u8; 512],
    words: [(usize, usize); 8],
    n: usize,
}

impl Args {
    pub fn read() -> Result<Args, Error> {
        let mut a = Args {
            buf: [0; 512],
            words: [(0, 0); 8],
            n: 0,
        };
        let len = semihosting::cmdline(&mut a.buf)
            .ok_or_else(|| error(format_args!("no semihosting command line")))?;
        let mut start = None;
        for i in 0..=len.min(a.buf.len() - 1) {
            let end = i == len || a.buf[i] == 0;
            let sep = end || a.buf[i] == b' ';
            match (sep, start) {
                (false, None) => start = Some(i),
                (true, Some(s)) => {
                    if a.n < a.words.len() {
                        a.words[a.n] = (s, i);
                        a.n += 1;
                    }
                    start = None;
                }
                _ => {}
            }
            if end {
                break;
            }
        }
        Ok(a)
    }
    pub fn len(&self) -> usize {
        self.n
    }
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
    pub fn get(&self, i: usize) -> &[u8] {
        if i < self.n {
            let (s, e) = self.words[i];
            &self.buf[s..e]
        } else {
            &[]
        }
    }
}

/// Opens a host file or says which and why not.
pub fn open(path: &[u8], mode: Mode, what: &str) -> Result<File, Error> {
    semihosting::open(path, mode).ok_or_else(|| {
        error(format_args!(
            "cannot open {what} file {:?}",
            core::str::from_utf8(path).unwrap_or("<non-utf8>")
        ))
    })
}

/// The common frame of both images: `<prog> <in> <out> <stats>` on the command
/// line, calibration, `body`, then stack and exit status.
pub fn main_with(body: fn(File, &[u8], &mut StatsFile, &icount::Scale) -> Result<(), Error>) -> ! {
    stack::paint();
    icount::start();
    match run(body) {
        Ok(()) => semihosting::exit(0),
        Err(e) => {
            semihosting::print("firmware: error: ");
            semihosting::print(e.as_str());
            semihosting::print("\n");
            semihosting::exit(1)
        }
    }
}

fn run(
    body: fn(File, &[u8], &mut StatsFile, &icount::Scale) -> Result<(), Error>,
) -> Result<(), Error> {
    let args = Args::read()?;
    if args.len() != 4 {
        return Err(error(format_args!(
            "{} words on the command line; usage: <prog> <in> <out> <stats>",
            args.len()
        )));
    }
    let scale = icount::Scale::calibrate();
    let input = open(args.get(1), Mode::ReadBinary, "input")?;
    let mut stats = StatsFile::new(open(args.get(3), Mode::WriteBinary, "stats")?);
    stats.put("cal_instr", icount::CAL_INSTR as u64);
    stats.put("cal_ticks", scale.cal_ticks as u64);
    #[cfg(all(feature = "pc-sample", target_arch = "arm"))]
    pc_sample::start();
    body(input, args.get(2), &mut stats, &scale)?;
    #[cfg(all(feature = "pc-sample", target_arch = "arm"))]
    pc_sample::dump(&mut stats);
    // Worst case over the run: the replay image repaints after set-up and
    // reports both parts; the maximum of what it saw and what is left now.
    stats.put("stack_bytes", stack::worst_bytes() as u64);
    stats.put("stack_region_bytes", stack::region_bytes() as u64);
    if !stats.close() {
        return Err(error(format_args!("writing the stats file failed")));
    }
    Ok(())
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    let mut t = out::Text::<256>::new();
    let _ = core::fmt::Write::write_fmt(&mut t, format_args!("firmware: panic: {info}\n"));
    semihosting::print(t.as_str());
    semihosting::exit(101)
}
