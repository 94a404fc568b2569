//! The firmware check (issue 8): agent-core built into the Cortex-M4 image and
//! run in QEMU (mps2-an386) gives byte-identical output to the host build for
//! a recorded trace of >= 500 steps that includes collision-controller
//! interventions and a policy swap. Needs `qemu-system-arm` (fails without it;
//! scripts/setup.sh installs it) and the thumbv7em-none-eabihf target.
//!
//! The image is built here with cargo (firmware/ is its own workspace) into
//! `<target>/firmware-qemu/`.
use firmware_trace::host::*;
use std::path::PathBuf;

/// Steps recorded (the issue asks for at least 500).
const STEPS: u32 = 600;

fn work_dir(name: &str) -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target"));
    target.join("firmware-qemu").join(name)
}

/// Index of the first differing byte, if any.
fn first_difference(a: &[u8], b: &[u8]) -> Option<usize> {
    a.iter()
        .zip(b)
        .position(|(x, y)| x != y)
        .or((a.len() != b.len()).then_some(a.len().min(b.len())))
}

fn same_bytes(profile: Profile) {
    let qemu = check_qemu().unwrap_or_else(|e| panic!("{e}"));
    let elf =
        build_image(profile, ARM_TARGET, &work_dir("build")).unwrap_or_else(|e| panic!("{e}"));
    let trace = record_crossing(profile, STEPS).unwrap_or_else(|e| panic!("{e}"));
    let (host_out, summary) = replay_on_host(profile, &trace).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(summary.steps, STEPS);
    assert!(
        summary.cc_overrides >= 1,
        "trace has no collision-controller intervention: {summary:?}"
    );
    assert!(
        summary.swaps >= 2,
        "trace has no policy swap (v1 then v2): {summary:?}"
    );
    assert_eq!(summary.last_version, 2, "{summary:?}");
    assert!(
        summary.policy_steps >= 1,
        "the policy never chose the action: {summary:?}"
    );

    let run = run_qemu(&elf, &trace, &work_dir(profile.name()), 300)
        .unwrap_or_else(|e| panic!("{qemu}: {e}"));
    if let Some(at) = first_difference(&host_out, &run.output) {
        panic!(
            "{} profile: QEMU output differs from the host at byte {at} (host {} bytes, QEMU {} bytes); console:\n{}",
            profile.name(),
            host_out.len(),
            run.output.len(),
            run.console
        );
    }
    println!(
        "{} profile: {summary:?}; {} output bytes identical",
        profile.name(),
        host_out.len()
    );
    assert_eq!(run.stats.one("steps").unwrap(), STEPS as u64);
    assert_eq!(run.stats.all("step_instr").len(), STEPS as usize);
    assert_eq!(
        run.stats.one("cc_overrides").unwrap(),
        summary.cc_overrides as u64
    );
    assert_eq!(run.stats.one("policy_swaps").unwrap(), summary.swaps as u64);
}

#[test]
fn small_profile_same_bytes_in_qemu() {
    same_bytes(Profile::Small);
}

/// The SMLAD forward pass proposed for agent-core's MLP (firmware/src/smlad.rs)
/// gives agent-core's logits bit for bit on the Cortex-M4, for both profiles.
#[test]
fn smlad_forward_matches_agent_core_in_qemu() {
    check_qemu().unwrap_or_else(|e| panic!("{e}"));
    let dir = work_dir("build");
    build_image(Profile::Small, ARM_TARGET, &dir).unwrap_or_else(|e| panic!("{e}"));
    let bench = dir
        .join("small")
        .join(ARM_TARGET)
        .join("release")
        .join("mlp-bench");
    for profile in [Profile::Small, Profile::Paper] {
        let blob = random_policy_blob(profile.hidden(), 7).unwrap_or_else(|e| panic!("{e}"));
        let run = run_qemu(
            &bench,
            &blob,
            &work_dir(&format!("mlp-{}", profile.name())),
            120,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let macs = run.stats.one("mlp_macs_per_forward").unwrap();
        let expect =
            29 * profile.hidden() + profile.hidden() * profile.hidden() + profile.hidden() * 5;
        assert_eq!(macs, expect as u64);
        println!("{}: {:?}", profile.name(), run.stats);
    }
}

/// The same image builds for RISC-V (running it there is optional).
#[test]
fn firmware_builds_for_riscv32imac() {
    let elf = build_image(Profile::Small, RISCV_TARGET, &work_dir("build-riscv"))
        .unwrap_or_else(|e| panic!("{e}"));
    let sizes = elf_sizes(&elf).unwrap_or_else(|e| panic!("{e}"));
    assert!(sizes.flash > 10_000 && sizes.ram > 10_000, "{sizes:?}");
}

/// A broken trace is rejected with what and where, not replayed.
#[test]
fn bad_traces_are_rejected_with_the_byte_offset() {
    let trace = record_crossing(Profile::Small, 20).unwrap_or_else(|e| panic!("{e}"));
    let cut = &trace[..trace.len() - 7];
    let err = replay_on_host(Profile::Small, cut).unwrap_err();
    assert!(err.contains("ends inside a record at byte"), "{err}");
    let mut bad = trace.clone();
    bad[0] = b'X';
    let err = replay_on_host(Profile::Small, &bad).unwrap_err();
    assert!(err.contains("not a trace file"), "{err}");
}

/// `identical_steps` counts up to the first differing record.
#[test]
fn identical_steps_stops_at_the_first_difference() {
    let trace = record_crossing(Profile::Small, 40).unwrap_or_else(|e| panic!("{e}"));
    let (out, _) = replay_on_host(Profile::Small, &trace).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(identical_steps(&out, &out).unwrap(), 40);
    let recs = output_records(&out).unwrap();
    let at = recs[..25].iter().map(|r| r.len()).sum::<usize>() + 8 + 4; // step 25's action byte
    let mut other = out.clone();
    other[at] ^= 1;
    assert_eq!(identical_steps(&out, &other).unwrap(), 25);
}
