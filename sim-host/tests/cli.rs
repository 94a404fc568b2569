//! The sim-host command line: bench prints one JSON object, render writes a PNG, bad maps fail clearly,
//! generate writes a world that loads and renders.
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sim-host"))
}

fn maps() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../maps")
}

#[test]
fn bench_prints_one_json_object_with_the_figures() {
    let out = bin()
        .args(["bench", "--map"])
        .arg(maps().join("env1.toml"))
        .args([
            "--agents",
            "4",
            "--tile",
            "2",
            "--steps",
            "50",
            "--full-steps",
            "3",
            "--repeat",
            "1",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in [
        "agent_steps_per_s",
        "agent_steps_per_s_full",
        "ns_per_agent_step",
        "ns_per_agent_step_full",
    ] {
        assert!(v[k].as_f64().unwrap() > 0.0, "{k}: {v}");
    }
    assert_eq!(v["agents"], 4);
    assert_eq!(v["map"], "env1x2");
}

#[test]
fn render_writes_a_png_and_bad_maps_fail_with_the_file_named() {
    let dir = std::env::temp_dir().join(format!("simhost-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("env2.png");
    let out = bin()
        .args(["render", "--map"])
        .arg(maps().join("env2.toml"))
        .args(["--agents", "3", "--steps", "5", "--out"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(&std::fs::read(&png).unwrap()[..4], b"\x89PNG");

    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[[rect]]\ncenter = [0.0, 0.0]\nsize = [1.0, 0.0]\n").unwrap();
    let out = bin()
        .args(["render", "--map"])
        .arg(&bad)
        .arg("--out")
        .arg(&png)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("rect[0].size") && err.contains("line 1"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn generate_writes_both_formats_that_render_and_refuses_bad_sizes() {
    let dir = std::env::temp_dir().join(format!("simhost-cli-gen-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let gen = |kind: &str, out: &std::path::Path, size: [&str; 2]| {
        bin()
            .args([
                "generate", "--kind", kind, "--size", size[0], size[1], "--seed", "9", "--out",
            ])
            .arg(out)
            .output()
            .unwrap()
    };
    for (kind, file) in [("mixed", "w.toml"), ("corridors", "w.yaml")] {
        let map = dir.join(file);
        let o = gen(kind, &map, ["10", "7.5"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let png = dir.join(format!("{file}.png"));
        let o = bin()
            .args(["render", "--map"])
            .arg(&map)
            .args(["--agents", "3", "--steps", "5", "--out"])
            .arg(&png)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    }
    assert!(dir.join("w.pgm").is_file());
    let text = std::fs::read_to_string(dir.join("w.toml")).unwrap();
    assert!(
        text.contains("[[start_set]]") && text.contains("[goals]"),
        "{text}"
    );
    let o = gen("rooms", &dir.join("x.toml"), ["10", "31"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--size") && e.contains("4 to 30 m"), "{e}");
    let o = gen("caves", &dir.join("x.toml"), ["10", "10"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("rooms, corridors"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn every_scenario_kind_is_written_and_renders_with_orca() {
    let dir = std::env::temp_dir().join(format!("sim-host-scenario-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for kind in ["circle", "doorway", "corridor", "hall", "warehouse"] {
        let map = dir.join(format!("{kind}.toml"));
        let png = dir.join(format!("{kind}.png"));
        let out = bin()
            .args([
                "scenario", "--kind", kind, "--agents", "8", "--seed", "2", "--out",
            ])
            .arg(&map)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let out = bin()
            .args([
                "render", "--agents", "8", "--driver", "orca", "--steps", "20", "--map",
            ])
            .arg(&map)
            .arg("--out")
            .arg(&png)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let bytes = std::fs::read(&png).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{kind}");
    }
    let out = bin()
        .args(["scenario", "--kind", "plaza", "--out"])
        .arg(dir.join("x.toml"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("circle, doorway, corridor, hall, warehouse"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
