//! The Cortex-M4 image (QEMU mps2-an386): agent-core, unchanged, fed from a
//! recorded trace over semihosting. See docs/firmware.md.
//!
//! Command line (semihosting `SYS_GET_CMDLINE`; QEMU: `-semihosting-config
//! ...,arg=firmware,arg=<mode>,arg=<in>,arg=<out>,arg=<stats>`):
//! - `replay <trace> <out> <stats>`: runs every step of the trace through
//!   `agent_core::Agent::step`, writes the output records to `<out>` and the
//!   measurements to `<stats>`;
//! - `mlp <blob> <out> <stats>`: instructions per MAC of the forward pass
//!   (`<out>` unused).
//!
//! Exit status 0 on success; 1 with a message on the console otherwise.
#![no_std]
#![no_main]

mod icount;
mod mlp_bench;
mod out;
mod semihosting;
mod smlad;
mod stack;

use out::{error, Error, StatsFile};
use semihosting::{File, Mode};

/// agent-core's MLP as the control step runs it (the bench's reference).
pub fn agent_mlp(
    view: &shared::quant::BlobView<'_>,
    x: &[i16],
    a: &mut [i16],
    b: &mut [i16],
) -> Option<[i32; shared::N_ACTIONS]> {
    shared::quant::forward_q(view, x, a, b).ok()
}

#[cfg_attr(target_arch = "arm", cortex_m_rt::entry)]
#[cfg_attr(target_arch = "riscv32", riscv_rt::entry)]
fn main() -> ! {
    stack::paint();
    icount::start();
    match run() {
        Ok(()) => semihosting::exit(0),
        Err(e) => {
            semihosting::print("firmware: error: ");
            semihosting::print(e.as_str());
            semihosting::print("\n");
            semihosting::exit(1)
        }
    }
}

/// The command line split at spaces (at most 8 words).
struct Args {
    buf: [u8; 512],
    words: [(usize, usize); 8],
    n: usize,
}

impl Args {
    fn read() -> Result<Args, Error> {
        let mut a = Args { buf: [0; 512], words: [(0, 0); 8], n: 0 };
        let len = semihosting::cmdline(&mut a.buf).ok_or_else(|| error(format_args!("no semihosting command line")))?;
        let mut start = None;
        for i in 0..=len.min(a.buf.len() - 1) {
            let sep = i == len || a.buf[i] == b' ' || a.buf[i] == 0;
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
            if i == len || a.buf[i] == 0 {
                break;
            }
        }
        Ok(a)
    }
    fn get(&self, i: usize) -> &[u8] {
        if i < self.n {
            let (s, e) = self.words[i];
            &self.buf[s..e]
        } else {
            &[]
        }
    }
}

fn open(path: &[u8], mode: Mode, what: &str) -> Result<File, Error> {
    semihosting::open(path, mode).ok_or_else(|| {
        error(format_args!("cannot open {what} file {:?}", core::str::from_utf8(path).unwrap_or("<non-utf8>")))
    })
}

fn run() -> Result<(), Error> {
    let args = Args::read()?;
    const USAGE: &str = "usage: firmware replay|mlp <in> <out> <stats>";
    if args.n != 5 {
        return Err(error(format_args!("{} words on the command line; {USAGE}", args.n)));
    }
    let scale = icount::Scale::calibrate();
    let input = open(args.get(2), Mode::ReadBinary, "input")?;
    let mut stats = StatsFile::new(open(args.get(4), Mode::WriteBinary, "stats")?);
    stats.put("cal_instr", icount::CAL_INSTR as u64);
    stats.put("cal_ticks", scale.cal_ticks as u64);
    match args.get(1) {
        b"mlp" => mlp_bench::run(input, &mut stats, &scale)?,
        b"replay" => {
            let output = open(args.get(3), Mode::WriteBinary, "output")?;
            replay::run(input, output, &mut stats, &scale)?;
        }
        other => {
            return Err(error(format_args!("mode {:?}; {USAGE}", core::str::from_utf8(other).unwrap_or("?"))));
        }
    }
    input.close();
    stats.put("stack_bytes", stack::high_water_bytes() as u64);
    stats.put("stack_region_bytes", stack::region_bytes() as u64);
    if !stats.close() {
        return Err(error(format_args!("writing the stats file failed")));
    }
    Ok(())
}

mod replay {
    use super::*;
    pub fn run(_i: File, o: File, _s: &mut StatsFile, _c: &icount::Scale) -> Result<(), Error> {
        o.close();
        Err(error(format_args!("replay: not built yet")))
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    let mut t = out::Text::<256>::new();
    let _ = core::fmt::Write::write_fmt(&mut t, format_args!("firmware: panic: {info}\n"));
    semihosting::print(t.as_str());
    semihosting::exit(101)
}
