//! Checkpoints (save, load into a fresh learner: identical outputs and identical next update,
//! Adam state included) and determinism (same seed and inputs: identical losses).

mod common;
use common::*;
use host_trainer::learner::{make_learner, Algorithm, Learner, LearnerConfig, Losses};

fn all() -> [Algorithm; 3] {
    ["cma-sa-cc", "madpg-tdec", "stapp"].map(named)
}

fn fed(alg: Algorithm, seed: u64, steps: usize) -> Box<dyn Learner> {
    let mut l = make_learner(&small(alg), 2, seed).unwrap();
    let mut walk = Walk::new(2, 4);
    for _ in 0..steps {
        l.observe(&walk.step());
    }
    l
}

fn losses(l: &mut dyn Learner, n: usize) -> Vec<Losses> {
    (0..n).filter_map(|_| l.train_step().unwrap()).collect()
}

#[test]
fn same_seed_same_losses_other_seed_other_losses() {
    for alg in all() {
        let a = losses(fed(alg, 7, 300).as_mut(), 300);
        let b = losses(fed(alg, 7, 300).as_mut(), 300);
        let c = losses(fed(alg, 8, 300).as_mut(), 300);
        assert_eq!(a.len(), 300);
        assert_eq!(a, b, "{alg:?}: same seed, different losses");
        assert_ne!(a, c, "{alg:?}: seed has no effect");
    }
}

#[test]
fn save_load_gives_identical_outputs_and_next_updates() {
    for alg in all() {
        let dir = std::env::temp_dir().join(format!("ht-ckpt-{}-{alg:?}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut a = fed(alg, 3, 200);
        losses(a.as_mut(), 50);
        a.save(&dir).unwrap();
        // Saving again over an existing checkpoint works and leaves no temporary behind.
        a.save(&dir).unwrap();
        let siblings: Vec<_> = std::fs::read_dir(std::env::temp_dir())
            .unwrap()
            .flatten()
            .filter(|e| {
                e.file_name()
                    .to_string_lossy()
                    .contains(&format!("ht-ckpt-{}-{alg:?}.", std::process::id()))
            })
            .collect();
        assert!(siblings.is_empty(), "{alg:?}: leftovers {siblings:?}");

        // A fresh learner of another seed and an empty memory: the checkpoint restores the memory.
        let mut b = fed(alg, 99, 0);
        assert_ne!(a.actor_layers(1), b.actor_layers(1));
        b.load(&dir).unwrap();
        assert_eq!(a.actor_layers(0), b.actor_layers(0), "{alg:?}");
        assert_eq!(a.actor_layers(1), b.actor_layers(1), "{alg:?}");
        assert_eq!(a.stats(), b.stats(), "{alg:?}");
        let (la, lb) = (losses(a.as_mut(), 20), losses(b.as_mut(), 20));
        assert_eq!(la.len(), 20);
        assert_eq!(la, lb, "{alg:?}: next updates differ after load");
        assert_eq!(a.actor_layers(1), b.actor_layers(1), "{alg:?}");
        assert!(dir.join("replay.bin").exists());

        // A checkpoint of another learner or robot count is refused, and changes nothing.
        let other = if alg == named("stapp") {
            named("cma-sa-cc")
        } else {
            named("stapp")
        };
        let mut c = fed(other, 1, 10);
        let before = c.actor_layers(0);
        let e = c.load(&dir).unwrap_err().to_string();
        assert!(e.contains("checkpoint of learner"), "{e}");
        assert_eq!(before, c.actor_layers(0));
        let mut d = make_learner(&small(alg), 3, 1).unwrap();
        assert!(d.load(&dir).is_err());
        // A truncated tensor file or replay file is refused, and changes nothing.
        for file in ["tensors.safetensors", "replay.bin"] {
            let bad =
                std::env::temp_dir().join(format!("ht-ckpt-bad-{}-{alg:?}", std::process::id()));
            let _ = std::fs::remove_dir_all(&bad);
            std::fs::create_dir(&bad).unwrap();
            for f in ["tensors.safetensors", "replay.bin", "learner.json"] {
                std::fs::copy(dir.join(f), bad.join(f)).unwrap();
            }
            let bytes = std::fs::read(bad.join(file)).unwrap();
            std::fs::write(bad.join(file), &bytes[..bytes.len() / 2]).unwrap();
            let mut e = fed(alg, 5, 10);
            let (before, stats) = (e.actor_layers(0), e.stats());
            let err = e.load(&bad).unwrap_err();
            assert!(format!("{err:#}").contains(file), "{file}: {err:#}");
            assert_eq!(before, e.actor_layers(0));
            assert_eq!(stats, e.stats());
            std::fs::remove_dir_all(&bad).unwrap();
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn actor_layers_have_the_quantiser_shape() {
    for alg in all() {
        let l = make_learner(
            &host_trainer::learner::LearnerConfig {
                algorithm: alg,
                ..Default::default()
            },
            2,
            1,
        )
        .unwrap();
        let layers = l.actor_layers(1);
        let shapes: Vec<_> = layers.iter().map(|x| (x.inputs, x.outputs)).collect();
        assert_eq!(shapes, vec![(29, 512), (512, 512), (512, 5)], "{alg:?}");
        for x in &layers {
            assert_eq!(x.weights.len(), x.inputs * x.outputs);
            assert_eq!(x.bias.len(), x.outputs);
        }
        // Row-major [out][in]: the float actor recomputed from the layers picks the same actions.
        let obs: Vec<_> = (0..LEN).map(obs).collect();
        let mine: Vec<u8> = obs
            .iter()
            .map(|o| {
                let mut h: Vec<f32> = o.to_vec();
                for (k, x) in layers.iter().enumerate() {
                    let mut out = x.bias.clone();
                    for (j, v) in out.iter_mut().enumerate() {
                        *v += (0..x.inputs)
                            .map(|i| x.weights[j * x.inputs + i] * h[i])
                            .sum::<f32>();
                        if k + 1 < layers.len() {
                            *v = v.max(0.0);
                        }
                    }
                    h = out;
                }
                (0..5).max_by(|&a, &b| h[a].total_cmp(&h[b])).unwrap() as u8
            })
            .collect();
        assert_eq!(mine, l.act(1, &obs), "{alg:?}");
    }
}

#[test]
fn without_the_memory_a_refed_learner_still_continues_identically() {
    for alg in all() {
        let dir =
            std::env::temp_dir().join(format!("ht-ckpt-norpl-{}-{alg:?}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = LearnerConfig {
            checkpoint_replay: false,
            ..small(alg)
        };
        let feed = |seed: u64| {
            let mut l = make_learner(&cfg, 2, seed).unwrap();
            let mut walk = Walk::new(2, 4);
            for _ in 0..200 {
                l.observe(&walk.step());
            }
            l
        };
        let mut a = feed(3);
        losses(a.as_mut(), 30);
        a.save(&dir).unwrap();
        assert!(!dir.join("replay.bin").exists());
        let mut b = feed(42);
        b.load(&dir).unwrap();
        assert_eq!(losses(a.as_mut(), 10), losses(b.as_mut(), 10), "{alg:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

/// With `twin_critics` the second critic and its Adam state are saved and restored too (the next
/// updates are identical), and a one-critic checkpoint is refused by a twin-critic learner.
#[test]
fn twin_critic_checkpoints_round_trip() {
    for alg in all() {
        let twin = LearnerConfig {
            twin_critics: true,
            ..small(alg)
        };
        let dir = std::env::temp_dir().join(format!("ht-twin-{}-{alg:?}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut a = make_learner(&twin, 2, 3).unwrap();
        let mut walk = Walk::new(2, 4);
        for _ in 0..200 {
            a.observe(&walk.step());
        }
        losses(a.as_mut(), 50);
        a.save(&dir).unwrap();
        let mut b = make_learner(&twin, 2, 99).unwrap();
        b.load(&dir).unwrap();
        let (la, lb) = (losses(a.as_mut(), 20), losses(b.as_mut(), 20));
        assert_eq!(la.len(), 20);
        assert_eq!(la, lb, "{alg:?}: next updates differ after load");

        let single = dir.with_extension("single");
        let _ = std::fs::remove_dir_all(&single);
        fed(alg, 3, 200).save(&single).unwrap();
        let mut c = make_learner(&twin, 2, 1).unwrap();
        let before = c.actor_layers(0);
        let e = c.load(&single).unwrap_err().to_string();
        assert!(e.contains("twin_critics"), "{e}");
        assert_eq!(before, c.actor_layers(0));
        std::fs::remove_dir_all(&dir).unwrap();
        std::fs::remove_dir_all(&single).unwrap();
    }
}
