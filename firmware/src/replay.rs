//! `replay` mode: the trace through `agent_core::Agent::step`, output records
//! and per-step instruction counts out.
use crate::icount::{self, Scale};
use crate::out::{error, Error, StatsFile};
use crate::semihosting::File;
use agent_core::{Agent, Outbox, PolicyStorage, StepResult};
use core::mem::MaybeUninit;
use firmware_trace::replay::{self, Meter};
use firmware_trace::{Counted, Inbox, Input, Output};

#[cfg(feature = "big")]
use firmware_trace::replay::profile::{PAPER_B as B, PAPER_S as S};
#[cfg(not(feature = "big"))]
use firmware_trace::replay::profile::{SMALL_B as B, SMALL_S as S};

type RobotAgent = Agent<&'static mut PolicyStorage<B>, B, S>;

static mut STORAGE: PolicyStorage<B> = PolicyStorage::new();
static mut AGENT: MaybeUninit<RobotAgent> = MaybeUninit::uninit();
static mut INBOX: Inbox = Inbox::new();
static mut OUTBOX: Outbox = Outbox::new();
static mut READ_BUF: [u8; IO_BUF] = [0; IO_BUF];
static mut WRITE_BUF: [u8; IO_BUF] = [0; IO_BUF];

/// Semihosting transfer size (fewer, larger host calls).
const IO_BUF: usize = 8192;

/// Buffered semihosting reader.
struct Reader {
    file: File,
    buf: &'static mut [u8; IO_BUF],
    pos: usize,
    len: usize,
}

impl Input for Reader {
    fn read_exact(&mut self, out: &mut [u8]) -> bool {
        let mut done = 0;
        while done < out.len() {
            if self.pos == self.len {
                // Large reads bypass the buffer.
                if out.len() - done >= IO_BUF {
                    return self.file.read_exact(&mut out[done..]);
                }
                self.len = self.file.read(self.buf);
                self.pos = 0;
                if self.len == 0 {
                    return false;
                }
            }
            let n = (self.len - self.pos).min(out.len() - done);
            out[done..done + n].copy_from_slice(&self.buf[self.pos..self.pos + n]);
            self.pos += n;
            done += n;
        }
        true
    }
}

/// Buffered semihosting writer.
struct Writer {
    file: File,
    buf: &'static mut [u8; IO_BUF],
    len: usize,
    ok: bool,
}

impl Writer {
    fn flush(&mut self) -> bool {
        self.ok &= self.file.write_all(&self.buf[..self.len]);
        self.len = 0;
        self.ok
    }
}

impl Output for Writer {
    fn write_all(&mut self, data: &[u8]) -> bool {
        if self.len + data.len() > IO_BUF && !self.flush() {
            return false;
        }
        if data.len() > IO_BUF {
            self.ok &= self.file.write_all(data);
            return self.ok;
        }
        self.buf[self.len..self.len + data.len()].copy_from_slice(data);
        self.len += data.len();
        true
    }
}

/// Counts instructions around each step and writes them to the stats file.
struct StepMeter<'a> {
    stats: &'a mut StatsFile,
    scale: Scale,
    t0: u32,
    total: u64,
    max: u64,
}

impl Meter for StepMeter<'_> {
    #[inline(always)]
    fn before_step(&mut self) {
        self.t0 = icount::now();
    }
    #[inline(always)]
    fn after_step(&mut self, _index: u32, _r: &StepResult) {
        let ticks = icount::ticks_between(self.t0, icount::now());
        let n = self.scale.instr(ticks as u64);
        self.total += n;
        self.max = self.max.max(n);
        self.stats.put("step_instr", n);
    }
}

/// Builds the agent in its static slot. Not inlined: `Agent::new`'s value (the whole agent, tens of
/// KB) is a temporary in this frame, which is gone before the steps run, so the step's stack figure
/// is the step's own.
#[inline(never)]
fn init_agent(
    slot: &'static mut MaybeUninit<RobotAgent>,
    cfg: agent_core::AgentConfig,
    storage: &'static mut PolicyStorage<B>,
) -> &'static mut RobotAgent {
    slot.write(Agent::new(cfg, storage))
}

pub fn run(input: File, output: File, stats: &mut StatsFile, scale: &Scale) -> Result<(), Error> {
    // SAFETY: `run` is called once from `main`; these statics are used only here
    // and the image is single threaded.
    let (storage, agent_slot, inbox, outbox, rbuf, wbuf) = unsafe {
        (
            &mut *core::ptr::addr_of_mut!(STORAGE),
            &mut *core::ptr::addr_of_mut!(AGENT),
            &mut *core::ptr::addr_of_mut!(INBOX),
            &mut *core::ptr::addr_of_mut!(OUTBOX),
            &mut *core::ptr::addr_of_mut!(READ_BUF),
            &mut *core::ptr::addr_of_mut!(WRITE_BUF),
        )
    };
    let mut input = Counted::new(Reader {
        file: input,
        buf: rbuf,
        pos: 0,
        len: 0,
    });
    let (header, cfg) =
        replay::read_start(&mut input).map_err(|e| error(format_args!("trace: {e}")))?;
    let agent = init_agent(agent_slot, cfg, storage);
    // The whole-run high-water mark so far (boot, Agent::new's temporary), then
    // paint again so `stack_step_bytes` covers the control steps only.
    let boot_stack = crate::stack::high_water_bytes();
    crate::stack::paint();
    let mut out = Writer {
        file: output,
        buf: wbuf,
        len: 0,
        ok: true,
    };
    let mut meter = StepMeter {
        stats,
        scale: *scale,
        t0: 0,
        total: 0,
        max: 0,
    };
    let summary = replay::replay(
        &mut input, &header, agent, inbox, outbox, &mut out, &mut meter,
    )
    .map_err(|e| error(format_args!("replay: {e}")))?;
    if !out.flush() {
        return Err(error(format_args!("writing the output file failed")));
    }
    out.file.close();
    let (total, max) = (meter.total, meter.max);
    stats.put("steps", summary.steps as u64);
    stats.put("step_instr_total", total);
    stats.put("step_instr_max", max);
    stats.put("cc_overrides", summary.cc_overrides as u64);
    stats.put("policy_swaps", summary.swaps as u64);
    stats.put("policy_steps", summary.policy_steps as u64);
    let step_stack = crate::stack::high_water_bytes();
    stats.put("stack_init_bytes", boot_stack as u64);
    stats.put("stack_step_bytes", step_stack as u64);
    stats.put("agent_bytes", core::mem::size_of::<RobotAgent>() as u64);
    stats.put(
        "policy_storage_bytes",
        core::mem::size_of::<PolicyStorage<B>>() as u64,
    );
    Ok(())
}
