//! The benchmark runs end to end (small sizes; the real figures come from the
//! release build, see docs/transport.md).
use transport_bench::{run_bench_with, run_zenoh_settings, BenchSizes};

#[test]
fn bench_reports_every_figure_and_loses_nothing() {
    let v = run_bench_with(
        BenchSizes {
            round_trips: 300,
            throughput_samples: 20_000,
        },
        true,
    )
    .unwrap();
    for key in [
        "p50_ns",
        "p99_ns",
        "samples_per_s",
        "p50_ns_uds",
        "p50_ns_raw",
        "p50_ns_raw_copy_out",
        "p50_ns_transport_only",
        "p50_ns_uds_transport_only",
        "samples_per_cpu_s_sim",
        "samples_per_cpu_s_trainer",
        "p50_ns_zenoh",
        "p99_ns_zenoh",
        "samples_per_s_zenoh",
        "p50_ns_tcp",
    ] {
        assert!(
            v[key].as_u64().unwrap_or(0) > 0,
            "{key} missing or zero in {v}"
        );
    }
    assert!(v["p99_ns"].as_u64() >= v["p50_ns"].as_u64());
    assert_eq!(v["throughput_lost"].as_u64(), Some(0), "{v}");
    assert_eq!(v["throughput_bad_frames"].as_u64(), Some(0), "{v}");
    assert_eq!(v["throughput_lost_zenoh"].as_u64(), Some(0), "{v}");
    assert_eq!(v["throughput_bad_frames_zenoh"].as_u64(), Some(0), "{v}");
    assert!(v["p99_ns_zenoh"].as_u64() >= v["p50_ns_zenoh"].as_u64());
    assert!(v["frame_bytes"].as_u64().unwrap() >= 250, "{v}");
    // The floor is raw iceoryx2 plus a real encode and decode, so above raw.
    assert!(
        v["p50_floor_ns"].as_f64().unwrap() > v["p50_ns_raw"].as_f64().unwrap(),
        "{v}"
    );
    assert!(v["encode_ns_in_process"].as_f64().unwrap() > 0.0, "{v}");
    // The machine's load is in the figures, as /proc/loadavg reads.
    for key in ["loadavg_start", "loadavg_after_latency", "loadavg_end"] {
        let line = v[key].as_str().unwrap_or("");
        assert_eq!(line.split_whitespace().count(), 5, "{key}: {line:?}");
    }
}

#[test]
fn zenoh_settings_report_every_setting_and_the_tcp_floor() {
    let v = run_zenoh_settings(200, true).unwrap();
    for key in [
        "p50_ns_zenoh_universal",
        "p50_ns_zenoh_lowlatency",
        "p50_ns_zenoh_universal_poll50us",
        "p50_ns_zenoh_lowlatency_poll50us",
        "p50_ns_tcp",
    ] {
        assert!(
            v[key].as_u64().unwrap_or(0) > 0,
            "{key} missing or zero in {v}"
        );
    }
    let default = v["zenoh_default"].as_str().unwrap_or("");
    assert!(
        v[format!("p50_ns_zenoh_{default}")].as_u64().is_some(),
        "the default {default:?} is one of the settings compared: {v}"
    );
}
