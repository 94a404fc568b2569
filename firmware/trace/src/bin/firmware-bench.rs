//! `firmware-bench [--json] [--steps N] [--trace crossing|crowd]`: the firmware figures for both
//! profiles. Builds the Cortex-M4 images, records a scenario (the crossing of three robots, or
//! the crowd of seventeen: `firmware_trace::world::Trace`), replays
//! it on the host and in QEMU (`-icount shift=0`), runs the MLP bench image, and
//! prints per profile: `identical_steps`, `instr_per_step`, `instr_per_mac`,
//! `flash_bytes`, `ram_bytes`, `stack_bytes` (and more; see docs/firmware.md).
//! Run through `scripts/firmware-bench.sh`.
use firmware_trace::host::*;
use firmware_trace::world::Trace;
use std::path::PathBuf;
use std::process::ExitCode;

struct Figures {
    profile: Profile,
    steps: u32,
    identical_steps: usize,
    instr_per_step: f64,
    instr_per_step_max: u64,
    instr_per_mac: f64,
    instr_per_mac_smlad: f64,
    inner_loop_instr_per_mac_smlad: f64,
    forward_instr: f64,
    forward_instr_smlad: f64,
    flash_bytes: u64,
    ram_bytes: u64,
    stack_bytes: u64,
    stack_step_bytes: u64,
    agent_bytes: u64,
    policy_storage_bytes: u64,
    cc_overrides: u64,
    /// Steps whose action the safety shield replaced (host replay).
    shield_overrides: u32,
    policy_swaps: u64,
    instr_per_step_median: u64,
    instr_per_step_p99: u64,
    /// A* runs in the replay (host), and why.
    plans: u32,
    expansions: u32,
    plan_reasons: agent_core::self_advice::PlanReasons,
}

/// The `q`-quantile (0..=1) of `v` (nearest rank).
fn quantile(v: &[u64], q: f64) -> u64 {
    let mut s = v.to_vec();
    s.sort_unstable();
    if s.is_empty() {
        return 0;
    }
    let k = ((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1;
    s[k]
}

fn measure(
    profile: Profile,
    trace_kind: Trace,
    steps: u32,
    dir: &std::path::Path,
) -> Result<Figures, String> {
    let elf = build_image(profile, ARM_TARGET, &dir.join("build"))?;
    let bench = elf.with_file_name("mlp-bench");
    let trace = record_trace(profile, trace_kind, steps)?;
    let (host_out, summary) = replay_on_host(profile, &trace)?;
    let run = run_qemu(&elf, &trace, &dir.join(profile.name()), 600)?;
    let identical = identical_steps(&host_out, &run.output)?;
    let per_step = run.stats.all("step_instr");
    let blob = random_policy_blob(profile.hidden(), 7)?;
    let mlp = run_qemu(
        &bench,
        &blob,
        &dir.join(format!("mlp-{}", profile.name())),
        600,
    )?;
    let macs = mlp.stats.one("mlp_macs_total")? as f64;
    let reps = mlp.stats.one("mlp_reps")? as f64;
    let hidden_macs = mlp.stats.one("mlp_smlad_hidden_layer_macs_total")? as f64;
    let sizes = elf_sizes(&elf)?;
    Ok(Figures {
        profile,
        steps,
        identical_steps: identical,
        instr_per_step: per_step.iter().sum::<u64>() as f64 / per_step.len().max(1) as f64,
        instr_per_step_max: per_step.iter().copied().max().unwrap_or(0),
        instr_per_mac: mlp.stats.one("mlp_core_instr_total")? as f64 / macs,
        instr_per_mac_smlad: mlp.stats.one("mlp_smlad_instr_total")? as f64 / macs,
        inner_loop_instr_per_mac_smlad: mlp.stats.one("mlp_smlad_hidden_layer_instr_total")? as f64
            / hidden_macs,
        forward_instr: mlp.stats.one("mlp_core_instr_total")? as f64 / reps,
        forward_instr_smlad: mlp.stats.one("mlp_smlad_instr_total")? as f64 / reps,
        flash_bytes: sizes.flash,
        ram_bytes: sizes.ram,
        stack_bytes: run.stats.one("stack_bytes")?,
        stack_step_bytes: run.stats.one("stack_step_bytes")?,
        agent_bytes: run.stats.one("agent_bytes")?,
        policy_storage_bytes: run.stats.one("policy_storage_bytes")?,
        cc_overrides: run.stats.one("cc_overrides")?,
        shield_overrides: summary.shield_overrides,
        policy_swaps: run.stats.one("policy_swaps")?,
        instr_per_step_median: quantile(per_step, 0.5),
        instr_per_step_p99: quantile(per_step, 0.99),
        plans: summary.plans,
        expansions: summary.expansions,
        plan_reasons: summary.plan_reasons,
    })
}

/// RISC-V (optional): the small profile's replay on QEMU virt, if installed.
struct Riscv {
    identical_steps: usize,
    steps: u32,
    instr_per_step: f64,
    flash_bytes: u64,
    ram_bytes: u64,
    stack_bytes: u64,
}

fn measure_riscv(
    trace_kind: Trace,
    steps: u32,
    dir: &std::path::Path,
) -> Result<Option<Riscv>, String> {
    if !has_qemu_riscv() {
        return Ok(None);
    }
    let elf = build_image(Profile::Small, RISCV_TARGET, &dir.join("build-riscv"))?;
    let trace = record_trace(Profile::Small, trace_kind, steps)?;
    let (host_out, _) = replay_on_host(Profile::Small, &trace)?;
    let run = run_qemu_riscv(&elf, &trace, &dir.join("riscv-small"), 600)?;
    let per_step = run.stats.all("step_instr");
    let sizes = elf_sizes(&elf)?;
    Ok(Some(Riscv {
        identical_steps: identical_steps(&host_out, &run.output)?,
        steps,
        instr_per_step: per_step.iter().sum::<u64>() as f64 / per_step.len().max(1) as f64,
        flash_bytes: sizes.flash,
        ram_bytes: sizes.ram,
        stack_bytes: run.stats.one("stack_bytes")?,
    }))
}

fn reasons_json(r: &agent_core::self_advice::PlanReasons) -> String {
    format!(
        "{{\"no_path\": {}, \"window\": {}, \"goal\": {}, \"age\": {}, \"off_path\": {}, \"blocked\": {}, \"failed\": {}, \"failed_reused\": {}}}",
        r.no_path, r.window, r.goal, r.age, r.off_path, r.blocked, r.failed, r.failed_reused
    )
}

fn json(fs: &[Figures], qemu: &str, trace_kind: Trace, rv: &Option<Riscv>) -> String {
    let mut s = format!(
        "{{\n  \"qemu\": {qemu:?},\n  \"icount\": \"shift=0\",\n  \"trace\": {:?},\n  \"profiles\": {{\n",
        trace_kind.name()
    );
    for (i, f) in fs.iter().enumerate() {
        s += &format!(
            "    \"{}\": {{\"steps\": {}, \"identical_steps\": {}, \"instr_per_step\": {:.0}, \"instr_per_step_max\": {}, \
             \"instr_per_mac\": {:.3}, \"instr_per_mac_scope\": \"whole forward pass of agent-core's Mlp::act (all layers, requantisation, argmax)\", \
             \"instr_per_mac_hidden_layer\": {:.3}, \"instr_per_mac_smlad\": {:.3}, \"inner_loop_instr_per_mac_smlad\": {:.3}, \
             \"forward_instr\": {:.0}, \"forward_instr_smlad\": {:.0}, \"flash_bytes\": {}, \"ram_bytes\": {}, \
             \"stack_bytes\": {}, \"stack_step_bytes\": {}, \"agent_bytes\": {}, \"policy_storage_bytes\": {}, \"cc_overrides\": {}, \"shield_overrides\": {}, \"policy_swaps\": {}, \
             \"instr_per_step_median\": {}, \"instr_per_step_p99\": {}, \"astar_plans\": {}, \"astar_expansions\": {}, \"astar_plan_reasons\": {}}}{}\n",
            f.profile.name(),
            f.steps,
            f.identical_steps,
            f.instr_per_step,
            f.instr_per_step_max,
            f.instr_per_mac,
            f.inner_loop_instr_per_mac_smlad,
            f.instr_per_mac_smlad,
            f.inner_loop_instr_per_mac_smlad,
            f.forward_instr,
            f.forward_instr_smlad,
            f.flash_bytes,
            f.ram_bytes,
            f.stack_bytes,
            f.stack_step_bytes,
            f.agent_bytes,
            f.policy_storage_bytes,
            f.cc_overrides,
            f.shield_overrides,
            f.policy_swaps,
            f.instr_per_step_median,
            f.instr_per_step_p99,
            f.plans,
            f.expansions,
            reasons_json(&f.plan_reasons),
            if i + 1 < fs.len() { "," } else { "" }
        );
    }
    s += "  }";
    if let Some(r) = rv {
        s += &format!(
            ",\n  \"riscv32imac_small\": {{\"machine\": \"qemu-system-riscv32 virt\", \"steps\": {}, \"identical_steps\": {}, \
             \"instr_per_step\": {:.0}, \"flash_bytes\": {}, \"ram_bytes\": {}, \"stack_bytes\": {}}}",
            r.steps, r.identical_steps, r.instr_per_step, r.flash_bytes, r.ram_bytes, r.stack_bytes
        );
    }
    s + "\n}"
}

/// `--profile`: where the control step's instructions go (PC sampling).
fn profile_run(
    trace_kind: Trace,
    steps: u32,
    dir: &std::path::Path,
    only: Option<Profile>,
) -> Result<(), String> {
    for p in profiles(only) {
        let elf = build_image_with(p, ARM_TARGET, &dir.join("build-pc-sample"), &["pc-sample"])?;
        let trace = record_trace(p, trace_kind, steps)?;
        let run = run_qemu(&elf, &trace, &dir.join(format!("pc-{}", p.name())), 600)?;
        let (inner, agent) = profile_by_function(&elf, &run.stats)?;
        let total: u64 = inner.iter().map(|x| x.1).sum();
        println!(
            "{} profile: {total} samples (one per 4000 instructions)",
            p.name()
        );
        println!("  innermost function:");
        for (f, c) in inner.iter().take(45) {
            println!("    {:5.1}%  {f}", 100.0 * *c as f64 / total.max(1) as f64);
        }
        println!(
            "  by agent-core module (innermost agent-core frame of the inline chain) or library:"
        );
        for (f, c) in agent.iter().take(15) {
            println!("    {:5.1}%  {f}", 100.0 * *c as f64 / total.max(1) as f64);
        }
    }
    Ok(())
}

/// Both profiles, or the one `--only` names.
fn profiles(only: Option<Profile>) -> Vec<Profile> {
    match only {
        Some(p) => vec![p],
        None => vec![Profile::Small, Profile::Paper],
    }
}

fn main() -> ExitCode {
    let mut as_json = false;
    let mut profile = false;
    let mut steps = 600u32;
    let mut only: Option<Profile> = None;
    let mut trace_kind = Trace::Crossing;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--json" => as_json = true,
            "--profile" => profile = true,
            "--only" => match args.next().as_deref() {
                Some("small") => only = Some(Profile::Small),
                Some("paper") => only = Some(Profile::Paper),
                _ => {
                    eprintln!("firmware-bench: --only needs `small` or `paper`");
                    return ExitCode::from(2);
                }
            },
            "--trace" => match args.next().as_deref() {
                Some("crossing") => trace_kind = Trace::Crossing,
                Some("crowd") => trace_kind = Trace::Crowd,
                _ => {
                    eprintln!("firmware-bench: --trace needs `crossing` or `crowd`");
                    return ExitCode::from(2);
                }
            },
            "--steps" => match args.next().and_then(|v| v.parse().ok()) {
                Some(n) if n > 0 => steps = n,
                _ => {
                    eprintln!("firmware-bench: --steps needs a positive integer");
                    return ExitCode::from(2);
                }
            },
            other => {
                eprintln!("firmware-bench: unknown argument {other:?}; usage: firmware-bench [--json | --profile] [--steps N] [--only small|paper] [--trace crossing|crowd]");
                return ExitCode::from(2);
            }
        }
    }
    let qemu = match check_qemu() {
        Ok(v) => v,
        Err(e) => {
            eprintln!("firmware-bench: {e}");
            return ExitCode::FAILURE;
        }
    };
    let dir = std::env::var_os("FIRMWARE_BENCH_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| firmware_dir().join("target").join("bench"));
    if profile {
        return match profile_run(trace_kind, steps, &dir, only) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("firmware-bench: {e}");
                ExitCode::FAILURE
            }
        };
    }
    let mut figs = Vec::new();
    for p in profiles(only) {
        match measure(p, trace_kind, steps, &dir) {
            Ok(f) => figs.push(f),
            Err(e) => {
                eprintln!("firmware-bench: {} profile: {e}", p.name());
                return ExitCode::FAILURE;
            }
        }
    }
    let rv = match if only.is_some() {
        Ok(None)
    } else {
        measure_riscv(trace_kind, steps, &dir)
    } {
        Ok(r) => r,
        Err(e) => {
            eprintln!("firmware-bench: riscv32imac: {e}");
            return ExitCode::FAILURE;
        }
    };
    if as_json {
        println!("{}", json(&figs, &qemu, trace_kind, &rv));
    } else {
        println!(
            "{qemu}, -icount shift=0, {steps} steps of the {} trace",
            trace_kind.name()
        );
        for f in &figs {
            println!(
                "{:>6}: identical {}/{} steps, {:.0} instr/step (max {}), {:.2} instr/MAC (SMLAD {:.2}, inner loop {:.3}), \
                 flash {} B, RAM {} B, stack {} B, median {} instr/step, {} A* plans ({}), {} cells expanded",
                f.profile.name(),
                f.identical_steps,
                f.steps,
                f.instr_per_step,
                f.instr_per_step_max,
                f.instr_per_mac,
                f.instr_per_mac_smlad,
                f.inner_loop_instr_per_mac_smlad,
                f.flash_bytes,
                f.ram_bytes,
                f.stack_bytes,
                f.instr_per_step_median,
                f.plans,
                reasons_json(&f.plan_reasons),
                f.expansions
            );
        }
    }
    if let (false, Some(r)) = (as_json, &rv) {
        println!(
            "riscv32imac small (QEMU virt): identical {}/{} steps, {:.0} instr/step, flash {} B, RAM {} B, stack {} B",
            r.identical_steps, r.steps, r.instr_per_step, r.flash_bytes, r.ram_bytes, r.stack_bytes
        );
    }
    let all_same = figs.iter().all(|f| f.identical_steps == f.steps as usize)
        && rv
            .as_ref()
            .is_none_or(|r| r.identical_steps == r.steps as usize);
    if all_same {
        ExitCode::SUCCESS
    } else {
        eprintln!("firmware-bench: host and QEMU outputs differ");
        ExitCode::FAILURE
    }
}
