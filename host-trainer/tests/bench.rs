//! The throughput bench runs and reports every learner. The measurement itself is
//! `host-trainer bench --json` or, here, the ignored test:
//! `cargo test --release -p host-trainer --test bench -- --ignored --nocapture`.

use host_trainer::bench::measure;
use host_trainer::learner::LearnerConfig;
use std::time::Duration;

#[test]
fn bench_reports_every_learner() {
    let cfg = LearnerConfig {
        hidden: vec![32, 32],
        batch: 16,
        ..Default::default()
    };
    let v = measure(&cfg, Duration::from_millis(20), 2).unwrap();
    for name in host_trainer::learners::names() {
        let r = &v["learners"][name];
        let ups = r["updates_per_s"].as_f64().unwrap_or(0.0);
        assert!(ups.is_finite() && ups > 0.0, "{name}: {r}");
        assert!(r["updates"].as_u64().unwrap_or(0) >= 3, "{name}: {r}");
    }
    assert_eq!(v["batch"], 16);
    // Any robot count: STAPP keeps one actor per robot.
    let v = measure(&cfg, Duration::from_millis(20), 5).unwrap();
    assert_eq!(v["robots"], 5);
    assert!(
        v["learners"]["stapp"]["updates"].as_u64().unwrap_or(0) >= 3,
        "{v}"
    );
}

#[test]
#[ignore = "measurement (seconds per learner); run with --release -- --ignored --nocapture"]
fn bench_default_config() {
    host_trainer::bench::run_bench(true, &[2]).unwrap();
}
