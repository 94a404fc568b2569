//! The layout of one run, `runs/<name>/`:
//!
//! | path | what |
//! |---|---|
//! | `config.toml` | the resolved experiment config (file + CLI overrides) |
//! | `metrics.csv` | one row per goal attempt (see [`crate::metrics`]) |
//! | `progress.csv` | wall-clock progress every few seconds (kept out of `metrics.csv` so lockstep runs give identical metrics) |
//! | `summary.json` | totals and the evaluation, written atomically at the end (and at every checkpoint) |
//! | `checkpoint/` | `state.json` (trainer counters, metrics position), `learner/` (Learner::save), `map.bin`, `footprint.json`, `calibration.json` (crate::calibration) |
//! | `checkpoint-best/` | the same files, of the policy with the best validation score so far (`run.validate_every_steps`); its `state.json` holds that score |
//! | `plots/` | PNG figures |
//! | `map.yaml`, `map.pgm` | the Phase 1 map, ROS map_server format |
//! | `auth.key` | the run's 32-byte key (hex, mode 0600) under which every frame is authenticated (`docs/wire.md`), so a resumed trainer signs frames the robots accept |
//!
//! A checkpoint is written into `checkpoint.tmp/` (`checkpoint-best.tmp/`) and swapped in by
//! renames, so a crash leaves either the old or the new checkpoint, never a mix.

use anyhow::Context;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The last checkpoint's directory (what `--resume` continues from).
pub const CHECKPOINT: &str = "checkpoint";
/// The best-validated checkpoint's directory.
pub const BEST_CHECKPOINT: &str = "checkpoint-best";

/// Writes `bytes` to `path` via a temporary file in the same directory and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    write_atomic_mode(path, bytes, 0o666)
}

/// [`write_atomic`] with the file created under Unix `mode` (less the umask) from the
/// start, so a secret is never readable by others, not even before the rename.
fn write_atomic_mode(path: &Path, bytes: &[u8], mode: u32) -> anyhow::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(mode)
            .open(&tmp)
            .with_context(|| format!("creating {}", tmp.display()))?;
        f.write_all(bytes)
            .with_context(|| format!("writing {}", tmp.display()))?;
        f.sync_all().ok();
    }
    std::fs::rename(&tmp, path).with_context(|| format!("renaming into {}", path.display()))?;
    Ok(())
}

/// Trainer counters saved with every checkpoint (`checkpoint/state.json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrainerState {
    /// Environment steps seen (one per group of all robots' transitions).
    pub env_step: u64,
    /// Trainer iterations of Algorithm 2 (the loop counter that drives the 20 / 200 schedule).
    pub trainer_step: u64,
    /// Gradient updates done.
    pub updates: u64,
    /// Last policy version broadcast.
    pub policy_version: u32,
    /// Rows in metrics.csv (without the header) when the checkpoint was taken.
    pub metrics_rows: u64,
    /// Byte length of metrics.csv when the checkpoint was taken.
    pub metrics_bytes: u64,
    /// Wall-clock seconds of training before this checkpoint (summed over resumes).
    pub wall_s: f64,
    /// Transitions dropped because they failed to decode or validate.
    pub dropped_frames: u64,
    /// Environment step of the last validation (0: none yet).
    #[serde(default)]
    pub validation_step: u64,
    /// Score of the last validation (`None`: none yet, or no validation attempt finished).
    #[serde(default)]
    pub validation_score: Option<f64>,
    /// Best validation score so far and its environment step (in `checkpoint-best/`).
    #[serde(default)]
    pub best_validation_score: Option<f64>,
    #[serde(default)]
    pub best_validation_step: u64,
    /// Validations done and their wall-clock seconds (summed over resumes).
    #[serde(default)]
    pub validations: u64,
    #[serde(default)]
    pub validation_wall_s: f64,
}

/// Paths of one run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    /// `base/<name>`, created if missing.
    pub fn create(base: &Path, name: &str) -> anyhow::Result<RunDir> {
        anyhow::ensure!(
            !name.is_empty()
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
                && name != "."
                && name != "..",
            "run name {name:?}: only letters, digits, '-', '_' and '.' are accepted"
        );
        let root = base.join(name);
        std::fs::create_dir_all(root.join("plots"))
            .with_context(|| format!("creating {}", root.display()))?;
        Ok(RunDir { root })
    }

    pub fn open(root: &Path) -> RunDir {
        RunDir {
            root: root.to_path_buf(),
        }
    }

    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }
    pub fn metrics(&self) -> PathBuf {
        self.root.join("metrics.csv")
    }
    pub fn progress(&self) -> PathBuf {
        self.root.join("progress.csv")
    }
    pub fn summary(&self) -> PathBuf {
        self.root.join("summary.json")
    }
    pub fn plots(&self) -> PathBuf {
        self.root.join("plots")
    }
    pub fn auth_key(&self) -> PathBuf {
        self.root.join("auth.key")
    }
    pub fn checkpoint(&self) -> PathBuf {
        self.root.join(CHECKPOINT)
    }
    pub fn best_checkpoint(&self) -> PathBuf {
        self.root.join(BEST_CHECKPOINT)
    }

    /// Whether the run's training ended: `Some(true)` when `summary.json` names a stop reason,
    /// `Some(false)` when it has none (the trainer writes it without one at every checkpoint, so
    /// the training is still going or was stopped before its end), `None` without a readable
    /// `summary.json` (a checkpoint directory copied on its own, a run that wrote none yet).
    pub fn finished(&self) -> Option<bool> {
        let bytes = std::fs::read(self.summary()).ok()?;
        let v: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
        Some(!v.get("stop_reason")?.is_null())
    }

    /// Whether a complete checkpoint exists.
    pub fn has_checkpoint(&self) -> bool {
        self.checkpoint().join("state.json").is_file()
            || self
                .root
                .join("checkpoint.old")
                .join("state.json")
                .is_file()
    }

    /// Writes a checkpoint: `fill` writes its files into the given (temporary) directory, then
    /// the directory replaces `checkpoint/`.
    pub fn write_checkpoint(
        &self,
        state: &TrainerState,
        fill: impl FnOnce(&Path) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        self.write_checkpoint_named(CHECKPOINT, state, fill)
    }

    /// [`RunDir::write_checkpoint`] into `name/` (`checkpoint` or `checkpoint-best`).
    pub fn write_checkpoint_named(
        &self,
        name: &str,
        state: &TrainerState,
        fill: impl FnOnce(&Path) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        let tmp = self.root.join(format!("{name}.tmp"));
        let old = self.root.join(format!("{name}.old"));
        let cur = self.root.join(name);
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp)?;
        }
        std::fs::create_dir_all(&tmp)?;
        fill(&tmp)?;
        write_atomic(
            &tmp.join("state.json"),
            serde_json::to_string_pretty(state)?.as_bytes(),
        )?;
        if old.exists() {
            std::fs::remove_dir_all(&old)?;
        }
        if cur.exists() {
            std::fs::rename(&cur, &old)?;
        }
        std::fs::rename(&tmp, &cur)?;
        if old.exists() {
            std::fs::remove_dir_all(&old)?;
        }
        Ok(())
    }

    /// The checkpoint directory to resume from (the current one, or the previous one if a crash
    /// happened between the two renames) and its state.
    pub fn read_checkpoint(&self) -> anyhow::Result<(PathBuf, TrainerState)> {
        self.read_checkpoint_named(CHECKPOINT)
    }

    /// The best-validated checkpoint, if the run has one.
    pub fn read_best_checkpoint(&self) -> Option<anyhow::Result<(PathBuf, TrainerState)>> {
        let any = [BEST_CHECKPOINT, "checkpoint-best.old"]
            .iter()
            .any(|d| self.root.join(d).join("state.json").is_file());
        any.then(|| self.read_checkpoint_named(BEST_CHECKPOINT))
    }

    fn read_checkpoint_named(&self, name: &str) -> anyhow::Result<(PathBuf, TrainerState)> {
        for dir in [self.root.join(name), self.root.join(format!("{name}.old"))] {
            let p = dir.join("state.json");
            if p.is_file() {
                let s = std::fs::read_to_string(&p)
                    .with_context(|| format!("reading {}", p.display()))?;
                let st: TrainerState = serde_json::from_str(&s)
                    .with_context(|| format!("{}: not a trainer state", p.display()))?;
                return Ok((dir, st));
            }
        }
        anyhow::bail!("{}: no checkpoint to resume from", self.root.display())
    }

    /// The run's key (every frame's MAC, `docs/wire.md`): read from `auth.key`, or created
    /// from the OS's random source, as a file only its owner can read or write (mode 0600).
    pub fn auth_key_or_create(&self) -> anyhow::Result<shared::AuthKey> {
        let p = self.auth_key();
        if let Ok(s) = std::fs::read_to_string(&p) {
            return parse_key(s.trim())
                .with_context(|| format!("{}: expected 64 hex digits", p.display()));
        }
        let mut key = [0u8; 32];
        use std::io::Read;
        std::fs::File::open("/dev/urandom")
            .and_then(|mut f| f.read_exact(&mut key))
            .context("reading /dev/urandom for the run's key")?;
        let hex: String = key.iter().map(|b| format!("{b:02x}")).collect();
        write_atomic_mode(&p, format!("{hex}\n").as_bytes(), 0o600)?;
        Ok(shared::AuthKey::new(key))
    }
}

/// Parses 64 hex digits into a key.
pub fn parse_key(s: &str) -> anyhow::Result<shared::AuthKey> {
    anyhow::ensure!(s.len() == 64 && s.is_ascii(), "key must be 64 hex digits");
    let mut key = [0u8; 32];
    for (i, b) in key.iter_mut().enumerate() {
        *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16)?;
    }
    Ok(shared::AuthKey::new(key))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_is_finished_when_its_summary_names_a_stop_reason() {
        let base = tempfile::tempdir().unwrap();
        let run = RunDir::create(base.path(), "r1").unwrap();
        assert_eq!(run.finished(), None, "no summary.json yet");
        // What the trainer writes at a checkpoint, and at the end.
        write_atomic(&run.summary(), br#"{"stop_reason": null, "env_steps": 10}"#).unwrap();
        assert_eq!(run.finished(), Some(false));
        write_atomic(&run.summary(), br#"{"stop_reason": "budget"}"#).unwrap();
        assert_eq!(run.finished(), Some(true));
        write_atomic(&run.summary(), b"{\"stop_reason\": ").unwrap();
        assert_eq!(
            run.finished(),
            None,
            "a summary that does not parse says nothing"
        );
    }

    #[test]
    fn checkpoint_swaps_whole_directories() {
        let base = tempfile::tempdir().unwrap();
        let run = RunDir::create(base.path(), "r1").unwrap();
        assert!(!run.has_checkpoint());
        let mut st = TrainerState {
            env_step: 10,
            ..Default::default()
        };
        run.write_checkpoint(&st, |d| write_atomic(&d.join("a"), b"1"))
            .unwrap();
        st.env_step = 20;
        run.write_checkpoint(&st, |d| write_atomic(&d.join("b"), b"2"))
            .unwrap();
        let (dir, got) = run.read_checkpoint().unwrap();
        assert_eq!(got.env_step, 20);
        assert!(dir.join("b").exists() && !dir.join("a").exists());
        // A failing fill leaves the previous checkpoint in place.
        assert!(run
            .write_checkpoint(&st, |_| anyhow::bail!("disk full"))
            .is_err());
        assert_eq!(run.read_checkpoint().unwrap().1.env_step, 20);
        // The best checkpoint is a directory of its own.
        assert!(run.read_best_checkpoint().is_none());
        st.env_step = 15;
        run.write_checkpoint_named(BEST_CHECKPOINT, &st, |d| write_atomic(&d.join("c"), b"3"))
            .unwrap();
        let (best, got) = run.read_best_checkpoint().unwrap().unwrap();
        assert_eq!((got.env_step, best.join("c").exists()), (15, true));
        assert_eq!(run.read_checkpoint().unwrap().1.env_step, 20);
    }

    #[test]
    fn key_is_created_once_and_reread() {
        let base = tempfile::tempdir().unwrap();
        let run = RunDir::create(base.path(), "k").unwrap();
        let a = run.auth_key_or_create().unwrap();
        let b = run.auth_key_or_create().unwrap();
        assert_eq!(a, b);
        assert!(parse_key("zz").is_err());
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(run.auth_key())
            .unwrap()
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600, "only the owner reads the run key");
    }

    #[test]
    fn bad_run_names_are_refused() {
        let base = tempfile::tempdir().unwrap();
        assert!(RunDir::create(base.path(), "../x").is_err());
        assert!(RunDir::create(base.path(), "").is_err());
    }
}
