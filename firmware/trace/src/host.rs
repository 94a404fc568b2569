//! Host side (feature `std`): writing traces, building the image, running it
//! in QEMU, reading the ELF's section sizes and the image's stats file. Used by
//! `tests/tests/firmware_qemu.rs` and by `scripts/firmware-bench.sh`.
extern crate std;

use crate::format::{SensorRecord, TraceHeader, HEADER_BYTES, MAX_INBOX_BYTES, MAX_INBOX_FRAMES};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::string::{String, ToString};
use std::vec::Vec;
use std::{format, fs};

/// A trace being recorded in memory.
pub struct TraceWriter {
    bytes: Vec<u8>,
    steps: u32,
}

impl TraceWriter {
    /// A trace of robot `header.robot` running with `cfg` (its auth key is not
    /// written: the header carries the run's key).
    pub fn new(header: &TraceHeader, cfg: &agent_core::AgentConfig) -> Result<Self, String> {
        let mut bytes = header.to_bytes().to_vec();
        let mut c = [0u8; crate::replay::MAX_CONFIG_BYTES + 2];
        let n = crate::replay::encode_config(cfg, &mut c)
            .map_err(|e| format!("encoding the AgentConfig: {e}"))?;
        bytes.extend_from_slice(&c[..n]);
        Ok(TraceWriter { bytes, steps: 0 })
    }

    /// Appends one step. Fails if the inbox exceeds what the image can buffer.
    pub fn push(&mut self, rec: &SensorRecord, inbox: &[&[u8]]) -> Result<(), String> {
        let total: usize = inbox.iter().map(|f| f.len()).sum();
        if inbox.len() > MAX_INBOX_FRAMES
            || total > MAX_INBOX_BYTES
            || inbox.iter().any(|f| f.len() > u16::MAX as usize)
        {
            return Err(format!(
                "step {}: inbox of {} frames / {total} bytes exceeds the image's {MAX_INBOX_FRAMES} frames / {MAX_INBOX_BYTES} bytes",
                rec.step,
                inbox.len()
            ));
        }
        self.bytes
            .extend_from_slice(&rec.to_bytes(inbox.len() as u16));
        for f in inbox {
            self.bytes
                .extend_from_slice(&(f.len() as u16).to_le_bytes());
            self.bytes.extend_from_slice(f);
        }
        self.steps += 1;
        Ok(())
    }

    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// The finished file (the header's step count set to the steps pushed).
    pub fn finish(mut self) -> Vec<u8> {
        self.bytes[52..56].copy_from_slice(&self.steps.to_le_bytes());
        self.bytes
    }
}

/// Reads the header of a trace file's bytes.
pub fn read_header(bytes: &[u8]) -> Result<TraceHeader, String> {
    let h: &[u8; HEADER_BYTES] = bytes
        .get(..HEADER_BYTES)
        .and_then(|s| s.try_into().ok())
        .ok_or_else(|| {
            format!(
                "trace is {} bytes, shorter than its {HEADER_BYTES}-byte header",
                bytes.len()
            )
        })?;
    TraceHeader::from_bytes(h).map_err(|e| e.to_string())
}

/// Which image: the policy storage it is built for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Profile {
    /// 29-64-64-5 (storage `POLICY_BLOB_SMALL`).
    Small,
    /// The paper's 29-512-512-5 (storage `POLICY_BLOB_MAX`).
    Paper,
}

impl Profile {
    pub fn name(self) -> &'static str {
        match self {
            Profile::Small => "small",
            Profile::Paper => "paper",
        }
    }
    /// Hidden width of the profile's actor.
    pub fn hidden(self) -> usize {
        match self {
            Profile::Small => 64,
            Profile::Paper => 512,
        }
    }
    fn features(self) -> &'static str {
        match self {
            Profile::Small => "",
            Profile::Paper => "big",
        }
    }
}

/// The MCU targets the crate builds for.
pub const ARM_TARGET: &str = "thumbv7em-none-eabihf";
pub const RISCV_TARGET: &str = "riscv32imac-unknown-none-elf";

/// The `firmware/` directory (beside this crate).
pub fn firmware_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Builds the image (release) for `target` into `target_dir`; returns the ELF path.
pub fn build_image(profile: Profile, target: &str, target_dir: &Path) -> Result<PathBuf, String> {
    build_image_with(profile, target, target_dir, &[])
}

/// [`build_image`] with extra cargo features of the firmware crate (e.g. `pc-sample`).
pub fn build_image_with(
    profile: Profile,
    target: &str,
    target_dir: &Path,
    extra: &[&str],
) -> Result<PathBuf, String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let dir = firmware_dir();
    let mut cmd = Command::new(&cargo);
    cmd.current_dir(&dir)
        .args(["build", "--release", "--target", target, "--target-dir"])
        .arg(target_dir.join(profile.name()));
    let features: Vec<&str> = core::iter::once(profile.features())
        .chain(extra.iter().copied())
        .filter(|f| !f.is_empty())
        .collect();
    if !features.is_empty() {
        cmd.args(["--features", &features.join(",")]);
    }
    // Do not inherit the host test build's flags (coverage, sanitizers, ...).
    for v in [
        "RUSTFLAGS",
        "CARGO_ENCODED_RUSTFLAGS",
        "CARGO_BUILD_TARGET",
        "CARGO_TARGET_DIR",
    ] {
        cmd.env_remove(v);
    }
    let out = cmd
        .output()
        .map_err(|e| format!("running {cargo} in {}: {e}", dir.display()))?;
    if !out.status.success() {
        return Err(format!(
            "building the firmware ({} profile, {target}) failed:\n{}",
            profile.name(),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    Ok(target_dir
        .join(profile.name())
        .join(target)
        .join("release")
        .join("firmware"))
}

/// QEMU's program for the Cortex-M4 image.
pub const QEMU_ARM: &str = "qemu-system-arm";

/// Fails with an install hint when `qemu-system-arm` is missing.
pub fn check_qemu() -> Result<String, String> {
    match Command::new(QEMU_ARM).arg("--version").output() {
        Ok(o) if o.status.success() => Ok(String::from_utf8_lossy(&o.stdout)
            .lines()
            .next()
            .unwrap_or("")
            .to_string()),
        _ => Err(format!(
            "{QEMU_ARM} not found: the firmware check runs the Cortex-M4 image in QEMU. Install it \
             (Debian/Ubuntu: `apt-get install qemu-system-arm`; scripts/setup.sh does this)"
        )),
    }
}

/// What one QEMU run left behind.
pub struct QemuRun {
    pub output: Vec<u8>,
    pub stats: Stats,
    pub console: String,
}

/// Runs `elf` (the `firmware` replay image: trace in, output and stats out; or
/// `mlp-bench`: policy blob in, stats out) on QEMU mps2-an386 with
/// `-icount shift=0`, in `work_dir`.
pub fn run_qemu(
    elf: &Path,
    input: &[u8],
    work_dir: &Path,
    timeout_s: u64,
) -> Result<QemuRun, String> {
    let machine = ["-machine", "mps2-an386", "-cpu", "cortex-m4"];
    run_qemu_on(QEMU_ARM, &machine, elf, input, work_dir, timeout_s)
}

/// QEMU's program for the RISC-V image (Debian package `qemu-system-misc`).
pub const QEMU_RISCV: &str = "qemu-system-riscv32";

/// Whether `qemu-system-riscv32` is installed (running the RISC-V image is optional).
pub fn has_qemu_riscv() -> bool {
    Command::new(QEMU_RISCV)
        .arg("--version")
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false)
}

/// As [`run_qemu`] for the RISC-V image on QEMU `virt` (RAM at 0x8000_0000, no firmware).
pub fn run_qemu_riscv(
    elf: &Path,
    input: &[u8],
    work_dir: &Path,
    timeout_s: u64,
) -> Result<QemuRun, String> {
    let machine = ["-machine", "virt", "-cpu", "rv32", "-bios", "none"];
    run_qemu_on(QEMU_RISCV, &machine, elf, input, work_dir, timeout_s)
}

fn run_qemu_on(
    qemu: &str,
    machine: &[&str],
    elf: &Path,
    input: &[u8],
    work_dir: &Path,
    timeout_s: u64,
) -> Result<QemuRun, String> {
    fs::create_dir_all(work_dir).map_err(|e| format!("{}: {e}", work_dir.display()))?;
    let inp = work_dir.join("in.bin");
    let out = work_dir.join("out.bin");
    let stats = work_dir.join("stats.txt");
    let _ = fs::remove_file(&out);
    let _ = fs::remove_file(&stats);
    fs::write(&inp, input).map_err(|e| format!("{}: {e}", inp.display()))?;
    // The image reads its arguments over semihosting (SYS_GET_CMDLINE); paths
    // are relative to QEMU's working directory, so they have no spaces.
    let sh = "enable=on,target=native,arg=firmware,arg=in.bin,arg=out.bin,arg=stats.txt";
    let o = Command::new("timeout")
        .arg(timeout_s.to_string())
        .arg(qemu)
        .args(machine)
        .args(["-nographic", "-monitor", "none", "-serial", "none"])
        .args(["-icount", "shift=0", "-semihosting-config", sh, "-kernel"])
        .arg(elf)
        .current_dir(work_dir)
        .output()
        .map_err(|e| format!("running {qemu}: {e}"))?;
    let console = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    if !o.status.success() {
        return Err(format!(
            "QEMU exited with {} (124 = timeout after {timeout_s} s); console:\n{console}",
            o.status
        ));
    }
    let output = fs::read(&out).unwrap_or_default();
    let text = fs::read_to_string(&stats)
        .map_err(|e| format!("{}: {e}; console:\n{console}", stats.display()))?;
    Ok(QemuRun {
        output,
        stats: Stats::parse(&text)?,
        console,
    })
}

/// The image's stats file: `key value` lines; a key may repeat (per-step values).
#[derive(Debug, Default, Clone)]
pub struct Stats(pub BTreeMap<String, Vec<u64>>);

impl Stats {
    pub fn parse(text: &str) -> Result<Stats, String> {
        let mut m: BTreeMap<String, Vec<u64>> = BTreeMap::new();
        for (i, line) in text.lines().enumerate() {
            let mut it = line.split_whitespace();
            let (Some(k), Some(v), None) = (it.next(), it.next(), it.next()) else {
                return Err(format!("stats line {}: {line:?} is not `key value`", i + 1));
            };
            let v: u64 = v
                .parse()
                .map_err(|_| format!("stats line {}: {v:?} is not an unsigned integer", i + 1))?;
            m.entry(k.to_string()).or_default().push(v);
        }
        Ok(Stats(m))
    }
    /// The single value of `key`.
    pub fn one(&self, key: &str) -> Result<u64, String> {
        match self.0.get(key).map(|v| v.as_slice()) {
            Some([v]) => Ok(*v),
            _ => Err(format!("stats: expected one `{key}` line")),
        }
    }
    pub fn all(&self, key: &str) -> &[u64] {
        self.0.get(key).map(|v| v.as_slice()).unwrap_or(&[])
    }
}

/// Section sizes of an ELF32 image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageSizes {
    /// `.vector_table` + `.text` + `.rodata` (what sits in flash besides `.data`'s load image).
    pub flash: u64,
    /// `.data` + `.bss` + `.uninit` (statically allocated RAM; the stack is extra).
    pub ram: u64,
}

/// Reads the section headers of a 32-bit little-endian ELF.
pub fn elf_sizes(path: &Path) -> Result<ImageSizes, String> {
    let b = fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let bad = |what: &str| {
        format!(
            "{}: not a 32-bit little-endian ELF ({what})",
            path.display()
        )
    };
    if b.len() < 52 || &b[0..4] != b"\x7fELF" || b[4] != 1 || b[5] != 1 {
        return Err(bad("header"));
    }
    let u16_at = |o: usize| {
        b.get(o..o + 2)
            .map(|s| u16::from_le_bytes([s[0], s[1]]) as usize)
    };
    let u32_at = |o: usize| {
        b.get(o..o + 4)
            .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]) as u64)
    };
    let shoff = u32_at(32).ok_or_else(|| bad("e_shoff"))? as usize;
    let shentsize = u16_at(46).ok_or_else(|| bad("e_shentsize"))?;
    let shnum = u16_at(48).ok_or_else(|| bad("e_shnum"))?;
    let shstrndx = u16_at(50).ok_or_else(|| bad("e_shstrndx"))?;
    let sh = |i: usize, field: usize| u32_at(shoff + i * shentsize + field);
    let strtab = sh(shstrndx, 16).ok_or_else(|| bad("shstrtab"))? as usize;
    let mut sizes = ImageSizes { flash: 0, ram: 0 };
    for i in 0..shnum {
        let name_off = sh(i, 0).ok_or_else(|| bad("section name"))? as usize;
        let size = sh(i, 20).ok_or_else(|| bad("section size"))?;
        let name: Vec<u8> = b
            .get(strtab + name_off..)
            .unwrap_or(&[])
            .iter()
            .take_while(|c| **c != 0)
            .copied()
            .collect();
        match name.as_slice() {
            b".vector_table" | b".text" | b".rodata" | b".init" | b".trap" | b".srodata" => {
                sizes.flash += size
            }
            b".data" | b".bss" | b".uninit" | b".sdata" | b".sbss" => sizes.ram += size,
            _ => {}
        }
    }
    Ok(sizes)
}

/// A deterministic random actor of `OBS_DIM`-`hidden`-`hidden`-`N_ACTIONS`
/// (weights uniform in +-1/sqrt(inputs), like a fresh initialisation),
/// quantised with `shared::quant::quantize_into` as the trainer does.
pub fn random_policy_blob(hidden: usize, seed: u64) -> Result<Vec<u8>, String> {
    use shared::quant::{blob_len, quantize_into, FloatLayer};
    use shared::{LayerShape, N_ACTIONS, OBS_DIM};
    let mut s = seed | 1;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
    };
    let dims = [(OBS_DIM, hidden), (hidden, hidden), (hidden, N_ACTIONS)];
    let mut ws: Vec<Vec<f32>> = Vec::new();
    let mut bs: Vec<Vec<f32>> = Vec::new();
    for &(i, o) in &dims {
        let a = 1.0 / (i as f32).sqrt();
        ws.push((0..i * o).map(|_| rnd() * a).collect());
        bs.push((0..o).map(|_| rnd() * 0.1).collect());
    }
    let layers: Vec<FloatLayer<'_>> = dims
        .iter()
        .enumerate()
        .map(|(l, &(i, o))| FloatLayer {
            inputs: i,
            outputs: o,
            weights: &ws[l],
            bias: &bs[l],
        })
        .collect();
    // Calibration observations in the observation's documented ranges.
    let calib: Vec<[f32; OBS_DIM]> = (0..64)
        .map(|_| {
            core::array::from_fn(|k| {
                if k < 24 || k == 26 {
                    0.5 + 0.5 * rnd()
                } else {
                    rnd()
                }
            })
        })
        .collect();
    let shapes: Vec<LayerShape> = dims
        .iter()
        .map(|&(i, o)| LayerShape {
            inputs: i as u16,
            outputs: o as u16,
        })
        .collect();
    let mut blob = std::vec![0u8; blob_len(&shapes)];
    let info = quantize_into(&layers, &calib, &mut blob)
        .map_err(|e| format!("quantising the random actor: {e}"))?;
    blob.truncate(info.blob_len);
    Ok(blob)
}

/// The frames the trainer would send for `blob`: a `PolicyHeader` then its
/// `PolicyChunk`s, HMAC-SHA256'd under `key`, sequence numbers from `seq`.
pub fn policy_frames(
    blob: &[u8],
    version: u32,
    target: u16,
    run_id: u64,
    key: &shared::AuthKey,
    seq: u64,
) -> Result<Vec<Vec<u8>>, String> {
    use sha2::{Digest, Sha256};
    use shared::quant::BlobView;
    use shared::{encode, Message, PolicyChunk, PolicyHeader, CHUNK_BYTES, MAX_FRAME};
    let view = BlobView::parse(blob).map_err(|e| format!("policy blob: {e}"))?;
    let count =
        shared::messages::chunk_count_for(blob.len() as u32).ok_or("policy blob too large")?;
    let mut layers = heapless::Vec::new();
    for s in view.shapes() {
        layers.push(*s).map_err(|_| "too many layers")?;
    }
    let header = PolicyHeader {
        target,
        version,
        layers,
        input_shift: view.input_shift(),
        blob_len: blob.len() as u32,
        chunk_count: count,
        blob_sha256: Sha256::digest(blob).into(),
    };
    let mut frames = Vec::new();
    let mut buf = [0u8; MAX_FRAME];
    let mut put = |m: &Message, seq: u64| -> Result<(), String> {
        let n = encode(m, run_id, seq, key, &mut buf)
            .map_err(|e| format!("encoding a policy frame: {e}"))?;
        frames.push(buf[..n].to_vec());
        Ok(())
    };
    put(&Message::PolicyHeader(header), seq)?;
    for (i, part) in blob.chunks(CHUNK_BYTES).enumerate() {
        let mut bytes = heapless::Vec::new();
        bytes
            .extend_from_slice(part)
            .map_err(|_| "chunk too large")?;
        let chunk = PolicyChunk {
            target,
            version,
            index: i as u16,
            count,
            bytes,
        };
        put(&Message::PolicyChunk(chunk), seq + 1 + i as u64)?;
    }
    Ok(frames)
}

/// Replays `trace` through the host build of agent-core with the profile's
/// `B`/`S`; returns the output file's bytes and the summary.
pub fn replay_on_host(
    profile: Profile,
    trace: &[u8],
) -> Result<(Vec<u8>, crate::replay::Summary), String> {
    use crate::replay::profile::*;
    match profile {
        Profile::Small => replay_with::<SMALL_B, SMALL_S>(trace),
        Profile::Paper => replay_with::<PAPER_B, PAPER_S>(trace),
    }
}

/// An output file in memory.
#[derive(Debug, Default, Clone)]
pub struct VecOut(pub Vec<u8>);

impl VecOut {
    /// An empty output file (its magic written).
    pub fn with_magic() -> Self {
        VecOut(crate::format::OUT_MAGIC.to_vec())
    }
}

impl crate::format::Output for VecOut {
    fn write_all(&mut self, d: &[u8]) -> bool {
        self.0.extend_from_slice(d);
        true
    }
}

fn replay_with<const B: usize, const S: usize>(
    trace: &[u8],
) -> Result<(Vec<u8>, crate::replay::Summary), String> {
    use agent_core::{Agent, Outbox, PolicyStorage};
    use std::boxed::Box;
    let mut input = crate::format::Counted::new(crate::format::SliceInput {
        data: trace,
        pos: 0,
    });
    let (header, cfg) = crate::replay::read_start(&mut input).map_err(|e| format!("trace: {e}"))?;
    let mut agent: Box<Agent<Box<PolicyStorage<B>>, B, S>> =
        Box::new(Agent::new(cfg, Box::new(PolicyStorage::new())));
    let mut inbox = Box::new(crate::format::Inbox::new());
    let mut outbox = Outbox::new();
    let mut out = VecOut(Vec::new());
    let s = crate::replay::replay(
        &mut input,
        &header,
        &mut agent,
        &mut inbox,
        &mut outbox,
        &mut out,
        &mut crate::replay::NoMeter,
    )
    .map_err(|e| format!("host replay: {e}"))?;
    Ok((out.0, s))
}

/// Records the crossing scenario ([`crate::world::Scenario::crossing`]) for `profile`.
pub fn record_crossing(profile: Profile, steps: u32) -> Result<Vec<u8>, String> {
    record_trace(profile, crate::world::Trace::Crossing, steps)
}

/// Records the scenario `trace` for `profile`.
pub fn record_trace(
    profile: Profile,
    trace: crate::world::Trace,
    steps: u32,
) -> Result<Vec<u8>, String> {
    use crate::replay::profile::*;
    let sc = trace.scenario(steps, profile.hidden());
    match profile {
        Profile::Small => crate::world::record::<SMALL_B, SMALL_S>(&sc),
        Profile::Paper => crate::world::record::<PAPER_B, PAPER_S>(&sc),
    }
}

/// Splits an output file (see `replay.rs`) into its step records.
pub fn output_records(out: &[u8]) -> Result<Vec<&[u8]>, String> {
    use crate::replay::DROP_FIELDS;
    if out.get(..8) != Some(&crate::format::OUT_MAGIC[..]) {
        return Err("output does not start with CMAOUT01".into());
    }
    let fixed = 17 + 4 * DROP_FIELDS + 2;
    let mut recs = Vec::new();
    let mut at = 8;
    while at < out.len() {
        let start = at;
        let head = out
            .get(at..at + fixed)
            .ok_or_else(|| format!("output record at byte {at} is truncated"))?;
        let frames = head[fixed - 2] as usize + head[fixed - 1] as usize;
        at += fixed;
        for _ in 0..frames {
            let len = out
                .get(at..at + 2)
                .ok_or_else(|| format!("frame length at byte {at} is truncated"))?;
            at += 2 + u16::from_le_bytes([len[0], len[1]]) as usize;
        }
        if at > out.len() {
            return Err(format!("output record at byte {start} is truncated"));
        }
        recs.push(&out[start..at]);
    }
    Ok(recs)
}

/// Steps whose output records are byte-identical in `a` and `b`, counted from the
/// start up to the first difference (a divergence makes every later step suspect).
pub fn identical_steps(a: &[u8], b: &[u8]) -> Result<usize, String> {
    let (ra, rb) = (output_records(a)?, output_records(b)?);
    Ok(ra.iter().zip(rb.iter()).take_while(|(x, y)| x == y).count())
}

/// Names with sample counts, largest first.
pub type Ranked = Vec<(String, u64)>;

/// Aggregates the PC samples of a `pc-sample` run by function with
/// `llvm-symbolizer`: (innermost inlined function, samples) and (agent-core
/// module of the innermost agent-core frame in the inline chain, or the
/// library the sample fell in, samples), both sorted by samples.
pub fn profile_by_function(elf: &Path, stats: &Stats) -> Result<(Ranked, Ranked), String> {
    use std::io::Write;
    let pcs = stats.all("pc");
    let counts = stats.all("pc_count");
    if pcs.len() != counts.len() {
        return Err("stats: pc and pc_count lines do not pair up".into());
    }
    let mut child = Command::new("llvm-symbolizer")
        .arg(format!("--obj={}", elf.display()))
        .args(["--inlines", "--demangle"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| format!("running llvm-symbolizer (apt-get install llvm): {e}"))?;
    {
        let mut stdin = child.stdin.take().ok_or("llvm-symbolizer stdin")?;
        for pc in pcs {
            writeln!(stdin, "0x{pc:x}").map_err(|e| e.to_string())?;
        }
    }
    let out = child.wait_with_output().map_err(|e| e.to_string())?;
    let text = String::from_utf8_lossy(&out.stdout);
    let mut inner: BTreeMap<String, u64> = BTreeMap::new();
    let mut agent: BTreeMap<String, u64> = BTreeMap::new();
    for (block, count) in text.split("\n\n").zip(counts) {
        let funcs: Vec<String> = block
            .lines()
            .step_by(2)
            .map(|f| {
                // Strip the legacy mangling hash `::h0123...`.
                match f.rfind("::h") {
                    Some(i) if f.len() - i == 19 => f[..i].to_string(),
                    _ => f.to_string(),
                }
            })
            .collect();
        let first = funcs.first().cloned().unwrap_or_else(|| "?".into());
        *inner.entry(first.clone()).or_default() += count;
        let module = |f: &str| -> Option<String> {
            let m = f.strip_prefix("agent_core::")?;
            Some(format!("agent_core::{}", m.split("::").next().unwrap_or(m)))
        };
        let group = funcs.iter().find_map(|f| module(f)).unwrap_or_else(|| {
            if first.starts_with("shared::quant") {
                "shared::quant (MLP kernel)".into()
            } else if first.starts_with("sha2") || first.contains("hmac") {
                "sha2 / hmac (policy authentication)".into()
            } else if first.contains("compiler_builtins::float") || first.contains("__aeabi_d") {
                "soft-float f64 (compiler_builtins)".into()
            } else if first.contains("memcpy")
                || first.contains("memset")
                || first.contains("memclr")
            {
                "memcpy / memset".into()
            } else if first.starts_with("shared::")
                || first.starts_with("postcard")
                || first.starts_with("crc")
            {
                "shared (wire encode/decode)".into()
            } else {
                format!("other ({first})")
            }
        });
        *agent.entry(group).or_default() += count;
    }
    let sorted = |m: BTreeMap<String, u64>| {
        let mut v: Vec<(String, u64)> = m.into_iter().collect();
        v.sort_by_key(|x| core::cmp::Reverse(x.1));
        v
    };
    Ok((sorted(inner), sorted(agent)))
}
