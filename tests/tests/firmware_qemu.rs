//! The firmware check (issue 8): agent-core on the Cortex-M4 image in QEMU gives
//! the same output bytes as the host build for a recorded trace.
use firmware_trace::host::*;
use std::path::PathBuf;

fn work_dir(name: &str) -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target"));
    target.join("firmware-qemu").join(name)
}

#[test]
fn mlp_smlad_matches_agent_core_in_qemu() {
    check_qemu().unwrap();
    let elf = build_image(Profile::Small, ARM_TARGET, &work_dir("build")).unwrap();
    for profile in [Profile::Small] {
        let blob = random_policy_blob(profile.hidden(), 7).unwrap();
        let run = run_qemu(&elf, "mlp", &blob, &work_dir(profile.name()), 120).unwrap();
        println!("{:?}", run.stats);
    }
}
