//! The firmware check: agent-core built into the Cortex-M4 image and
//! run in QEMU (mps2-an386) gives byte-identical output to the host build for
//! a recorded trace of >= 500 steps that includes collision-controller
//! interventions and a policy swap. Needs `qemu-system-arm` (fails without it;
//! scripts/setup.sh installs it) and the thumbv7em-none-eabihf target.
//!
//! The image is built here with cargo (firmware/ is its own workspace) into
//! `<target>/firmware-qemu/`.
use firmware_trace::host::*;
use std::path::PathBuf;

/// Steps recorded (the firmware check wants at least 500).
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

/// Every one of `steps` output records of the QEMU run equals the host's, and so do the bytes.
fn assert_all_steps_identical(host_out: &[u8], run: &QemuRun, steps: u32) {
    assert_eq!(
        identical_steps(host_out, &run.output).unwrap(),
        steps as usize,
        "console:\n{}",
        run.console
    );
    assert_eq!(host_out, &run.output[..]);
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

/// The same crate builds for RISC-V; where `qemu-system-riscv32` is installed
/// (optional: Debian package `qemu-system-misc`) the RISC-V image also gives the
/// host's bytes for the small profile's trace.
#[test]
fn firmware_builds_for_riscv32imac() {
    let elf = build_image(Profile::Small, RISCV_TARGET, &work_dir("build-riscv"))
        .unwrap_or_else(|e| panic!("{e}"));
    let sizes = elf_sizes(&elf).unwrap_or_else(|e| panic!("{e}"));
    assert!(sizes.flash > 10_000 && sizes.ram > 10_000, "{sizes:?}");
    if !has_qemu_riscv() {
        eprintln!("note: {QEMU_RISCV} not installed: the RISC-V image was built, not run");
        return;
    }
    let trace = record_crossing(Profile::Small, STEPS).unwrap_or_else(|e| panic!("{e}"));
    let (host_out, _) = replay_on_host(Profile::Small, &trace).unwrap_or_else(|e| panic!("{e}"));
    let run = run_qemu_riscv(&elf, &trace, &work_dir("riscv-small"), 300)
        .unwrap_or_else(|e| panic!("{e}"));
    assert_all_steps_identical(&host_out, &run, STEPS);
    // minstret under -icount counts the 2,000,000-instruction loop (+ the CSR reads).
    let cal = run.stats.one("cal_ticks").unwrap();
    assert!((2_000_000..2_000_010).contains(&cal), "cal_ticks {cal}");
}

/// The crowd trace (seventeen robots: the recorded one hears sixteen, its table keeps the eight
/// nearest) replays byte for byte in QEMU, with the shield and the collision controller busy.
#[test]
fn small_profile_same_bytes_in_qemu_in_a_crowd() {
    use firmware_trace::world::Trace;
    const CROWD_STEPS: u32 = 200;
    let qemu = check_qemu().unwrap_or_else(|e| panic!("{e}"));
    let elf = build_image(Profile::Small, ARM_TARGET, &work_dir("build"))
        .unwrap_or_else(|e| panic!("{e}"));
    let trace =
        record_trace(Profile::Small, Trace::Crowd, CROWD_STEPS).unwrap_or_else(|e| panic!("{e}"));
    let (host_out, summary) =
        replay_on_host(Profile::Small, &trace).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(summary.steps, CROWD_STEPS);
    assert!(summary.cc_triggered >= 1, "{summary:?}");
    assert!(summary.shield_overrides >= 1, "{summary:?}");
    let run = run_qemu(&elf, &trace, &work_dir("small-crowd"), 300)
        .unwrap_or_else(|e| panic!("{qemu}: {e}"));
    assert_all_steps_identical(&host_out, &run, CROWD_STEPS);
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

/// Records robot 0 of a sim-host run (env1, four robots) through
/// `Sim::set_recorder`, with two policies sent from the "cloud" (at most 32
/// chunks a step). Returns the trace and robot 0's results as the sim saw them,
/// in the output format.
fn record_in_sim_host(steps: u32, robots: usize, hidden: usize) -> (Vec<u8>, Vec<u8>) {
    use agent_core::{AgentConfig, ExploreConfig};
    use firmware_trace::replay::write_record;
    use firmware_trace::TraceHeader;
    use std::sync::{Arc, Mutex};
    let map_path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../maps/env1.toml");
    let map =
        sim_host::map::load(&map_path).unwrap_or_else(|e| panic!("{}: {e}", map_path.display()));
    let (run_id, key) = (0x5151_0001u64, shared::AuthKey::new([0x3C; 32]));
    let agent = AgentConfig {
        run_id,
        auth_key: Some(key),
        explore: ExploreConfig {
            eps0: 0.8,
            ..ExploreConfig::DEFAULT
        },
        ..AgentConfig::default()
    };
    let seed = 4;
    let mut sim = sim_host::Sim::new(&map, &sim_host::SimConfig::default(), &agent, robots, seed)
        .unwrap_or_else(|e| panic!("Sim::new: {e:?}"));
    let cfg0 = *sim.agents()[0].config();
    let header = TraceHeader {
        robot: 0,
        n_robots: robots as u16,
        run_id,
        key: *key.bytes(),
        n_steps: 0,
        seed: seed as u32,
    };
    let writer = TraceWriter::new(&header, &cfg0).unwrap_or_else(|e| panic!("{e}"));
    let state = Arc::new(Mutex::new((writer, VecOut::with_magic(), None::<String>)));
    let st = state.clone();
    sim.set_recorder(Box::new(move |r: &sim_host::StepRecord| {
        if r.robot != 0 {
            return;
        }
        let mut g = st.lock().unwrap_or_else(|p| p.into_inner());
        let (w, out, err) = &mut *g;
        if let Err(e) = w.push(&firmware_trace::replay::record_of(r.frame), r.inbox) {
            err.get_or_insert(e);
        }
        if write_record(out, r.frame.step, r.result, r.outbox).is_err() {
            err.get_or_insert("writing the recorded result".into());
        }
    }));
    let mut pending: std::collections::VecDeque<Vec<u8>> = Default::default();
    let mut seq = 1;
    for t in 0..steps {
        for (at, version, pseed) in [(3, 1, 31), (steps / 2, 2, 32)] {
            if t == at {
                let blob = random_policy_blob(hidden, pseed).unwrap_or_else(|e| panic!("{e}"));
                let frames = policy_frames(&blob, version, shared::ALL_ROBOTS, run_id, &key, seq)
                    .unwrap_or_else(|e| panic!("{e}"));
                seq += frames.len() as u64;
                pending.extend(frames);
            }
        }
        let n = pending.len().min(32);
        let cloud: Vec<Vec<u8>> = pending.drain(..n).collect();
        sim.step(&cloud);
    }
    sim.clear_recorder();
    let (w, out, err) = Arc::try_unwrap(state)
        .ok()
        .expect("recorder dropped")
        .into_inner()
        .unwrap();
    if let Some(e) = err {
        panic!("recording: {e}");
    }
    (w.finish(), out.0)
}

/// A trace recorded in sim-host (its `Agent` is the paper profile's `B`/`S`):
/// the host replay reproduces what the sim's own agent did, byte for byte, and
/// the Cortex-M4 image (paper profile) gives the same bytes again. The actors are
/// 29-64-64-5 to keep the QEMU run short.
#[test]
fn sim_host_trace_same_bytes_in_qemu() {
    let qemu = check_qemu().unwrap_or_else(|e| panic!("{e}"));
    let elf = build_image(Profile::Paper, ARM_TARGET, &work_dir("build"))
        .unwrap_or_else(|e| panic!("{e}"));
    let (trace, in_sim) = record_in_sim_host(STEPS, 4, 64);
    let (host_out, summary) =
        replay_on_host(Profile::Paper, &trace).unwrap_or_else(|e| panic!("{e}"));
    println!("sim-host trace: {summary:?}");
    assert_eq!(summary.steps, STEPS);
    assert_eq!(
        identical_steps(&in_sim, &host_out).unwrap(),
        STEPS as usize,
        "host replay departs from the sim's agent"
    );
    assert!(
        summary.cc_overrides >= 1,
        "no collision-controller step: {summary:?}"
    );
    assert!(
        summary.swaps >= 2 && summary.last_version == 2,
        "no policy swap: {summary:?}"
    );
    let run = run_qemu(&elf, &trace, &work_dir("sim-host"), 300)
        .unwrap_or_else(|e| panic!("{qemu}: {e}"));
    assert_eq!(
        identical_steps(&host_out, &run.output).unwrap(),
        STEPS as usize,
        "console:\n{}",
        run.console
    );
    assert_eq!(host_out, run.output);
}
