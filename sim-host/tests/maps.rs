//! The shipped maps load and match docs/paper-facts.md; starts and goals are clear of walls.
use sim_host::geometry::v2;
use sim_host::map;

fn path(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../maps")
        .join(name)
}

/// Clearance from the wall surface to a start or goal centre (m).
const MIN_CLEARANCE: f32 = 0.3;

#[test]
fn env1_matches_reference_facts() {
    let m = map::load(path("env1.toml")).unwrap();
    assert_eq!(m.solids.len(), 12);
    assert_eq!(m.goals.len(), 18);
    assert_eq!(m.first_goals, vec![v2(0.0, 0.0)]);
    assert_eq!(m.start_set("training").unwrap().poses.len(), 2);
    assert_eq!(m.start_set("centre").unwrap().poses.len(), 2);
    // Free interior x in [-2.42, 2.28], y in [-2.37, 2.33].
    assert!((m.clearance(v2(-2.42 + 0.5, -1.5)) - 0.5).abs() < 1e-4);
    assert!((m.clearance(v2(-1.5, 2.33 - 0.4)) - 0.4).abs() < 1e-4);
    assert!(!m.is_solid(v2(2.27, -2.36)));
    assert!(m.is_solid(v2(2.30, 0.5)));
    assert!(m.is_solid(v2(1.026, 0.873)));
}

#[test]
fn env1_goals_and_centre_starts_are_clear_and_training_starts_are_0_28_m() {
    let m = map::load(path("env1.toml")).unwrap();
    for g in m.goals.iter().chain(&m.first_goals) {
        assert!(
            m.clearance(*g) >= MIN_CLEARANCE,
            "goal {g:?}: {}",
            m.clearance(*g)
        );
        assert!(!m.is_solid(*g));
    }
    for p in &m.start_set("centre").unwrap().poses {
        assert!(m.clearance(v2(p.x, p.y)) >= MIN_CLEARANCE, "{p:?}");
    }
    // docs/paper-facts.md#environment-1 puts the training starts (2.0, +-1.8) 0.28 m from the right
    // wall (x = 2.28): below 0.3 m but above the 0.18 m collision distance. Kept
    // as given (the published numbers win), see docs/maps.md.
    for p in &m.start_set("training").unwrap().poses {
        let c = m.clearance(v2(p.x, p.y));
        assert!((c - 0.28).abs() < 1e-4, "{p:?}: {c}");
        assert!(c > 0.18 + 0.05);
    }
}

#[test]
fn env2_matches_reference_facts_and_is_clear() {
    let m = map::load(path("env2.toml")).unwrap();
    assert_eq!(m.solids.len(), 7 + 6);
    assert_eq!(m.goals.len(), 16);
    assert!(m.first_goals.is_empty());
    for g in &m.goals {
        assert!(
            m.clearance(*g) >= MIN_CLEARANCE,
            "goal {g:?}: {}",
            m.clearance(*g)
        );
    }
    for p in &m.start_set("training").unwrap().poses {
        assert!(m.clearance(v2(p.x, p.y)) >= MIN_CLEARANCE, "{p:?}");
    }
    // The diagonal wall of the boundary from (1, -0.5) to (3, 1.5).
    assert!(m.is_solid(v2(2.0, 0.5)));
    assert!(!m.is_solid(v2(1.9, 0.6 + 0.2)));
}
