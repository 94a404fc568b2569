//! Per-goal-attempt metrics (`metrics.csv`), the footprint of visited positions and collisions
//! (for the heat maps of the paper's Fig. 9/10) and the last paths to a goal.
//!
//! A goal attempt runs from the moment a robot gets a goal until it reaches it (`success`),
//! collides (`collision`) or its episode hits the 500-step limit (`timeout`, paper Sec. IV-A).
//! Reaching a goal assigns a new one and continues the episode, so one episode may hold several
//! attempts.
//!
//! `metrics.csv` columns: `attempt,env_step,robot,episode,outcome,steps,reward,path_m`.
//! `env_step` is the trainer's count of environment steps when the attempt ended. Rows depend only
//! on what the robots sent, so in lockstep the file is identical for the same config and seed;
//! wall-clock time goes to `progress.csv` instead. Rows are appended and flushed one by one.

use serde::{Deserialize, Serialize};
use shared::{flags, Transition};
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;

pub const HEADER: &str = "attempt,env_step,robot,episode,outcome,steps,reward,path_m";

/// How a goal attempt ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    Success,
    Collision,
    Timeout,
}

impl Outcome {
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Collision => "collision",
            Outcome::Timeout => "timeout",
        }
    }
    pub fn parse(s: &str) -> Option<Outcome> {
        match s {
            "success" => Some(Outcome::Success),
            "collision" => Some(Outcome::Collision),
            "timeout" => Some(Outcome::Timeout),
            _ => None,
        }
    }
}

/// One row of `metrics.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attempt {
    pub attempt: u64,
    pub env_step: u64,
    pub robot: u16,
    pub episode: u32,
    pub outcome: Outcome,
    pub steps: u32,
    pub reward: f32,
    pub path_m: f32,
}

impl Attempt {
    pub fn csv(&self) -> String {
        format!(
            "{},{},{},{},{},{},{:.3},{:.3}\n",
            self.attempt,
            self.env_step,
            self.robot,
            self.episode,
            self.outcome.as_str(),
            self.steps,
            self.reward,
            self.path_m
        )
    }

    pub fn parse(line: &str) -> Option<Attempt> {
        let f: Vec<&str> = line.trim_end().split(',').collect();
        if f.len() != 8 {
            return None;
        }
        Some(Attempt {
            attempt: f[0].parse().ok()?,
            env_step: f[1].parse().ok()?,
            robot: f[2].parse().ok()?,
            episode: f[3].parse().ok()?,
            outcome: Outcome::parse(f[4])?,
            steps: f[5].parse().ok()?,
            reward: f[6].parse().ok()?,
            path_m: f[7].parse().ok()?,
        })
    }
}

/// The attempt a robot is in the middle of.
#[derive(Debug, Clone, Default)]
struct Open {
    steps: u32,
    reward: f32,
    path_m: f32,
    last: Option<(f32, f32)>,
    path: Vec<(f32, f32)>,
}

/// Cuts each robot's stream of transitions into goal attempts and keeps the footprint.
pub struct AttemptTracker {
    open: Vec<Open>,
    next_attempt: u64,
    pub footprint: Footprint,
    /// Keep the positions of the current attempt (for trajectory plots).
    keep_paths: bool,
}

/// Visited positions (counts per square bin) and collision points.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Footprint {
    /// Bin side in metres.
    pub bin_m: f32,
    /// Visits per bin, keyed "ix,iy" (JSON object keys must be strings).
    pub visits: BTreeMap<String, u64>,
    /// (robot, x, y) where a collision happened.
    pub collisions: Vec<(u16, f32, f32)>,
    /// The last successful path of each robot: robot -> points.
    pub last_success_path: BTreeMap<u16, Vec<(f32, f32)>>,
}

impl Footprint {
    pub fn new(bin_m: f32) -> Footprint {
        Footprint {
            bin_m,
            ..Default::default()
        }
    }
    fn visit(&mut self, x: f32, y: f32) {
        let k = format!(
            "{},{}",
            (x / self.bin_m).floor() as i64,
            (y / self.bin_m).floor() as i64
        );
        *self.visits.entry(k).or_insert(0) += 1;
    }
    /// Bins as (ix, iy, count).
    pub fn bins(&self) -> Vec<(i64, i64, u64)> {
        self.visits
            .iter()
            .filter_map(|(k, &n)| {
                let (a, b) = k.split_once(',')?;
                Some((a.parse().ok()?, b.parse().ok()?, n))
            })
            .collect()
    }
}

/// Cap on collision points kept for the heat map (the plot needs a sample, not all of them).
const MAX_COLLISION_POINTS: usize = 20_000;

impl AttemptTracker {
    pub fn new(n_robots: usize, next_attempt: u64, footprint: Footprint) -> AttemptTracker {
        AttemptTracker {
            open: vec![Open::default(); n_robots],
            next_attempt,
            footprint,
            keep_paths: true,
        }
    }

    pub fn next_attempt(&self) -> u64 {
        self.next_attempt
    }

    /// Feeds one validated transition; returns the finished attempt, if this step ended one.
    pub fn observe(&mut self, t: &Transition, env_step: u64) -> Option<Attempt> {
        let r = t.robot as usize;
        if r >= self.open.len() {
            self.open.resize(r + 1, Open::default());
        }
        let (x, y) = (t.pose.x, t.pose.y);
        self.footprint.visit(x, y);
        let o = &mut self.open[r];
        if let Some((px, py)) = o.last {
            let d = ((x - px).powi(2) + (y - py).powi(2)).sqrt();
            // A jump of more than a metre in one 0.25 s step is a reset, not driving.
            if d < 1.0 {
                o.path_m += d;
            }
        }
        if t.flags & flags::DONE != 0 {
            o.last = None;
        } else {
            o.last = Some((x, y));
        }
        o.steps += 1;
        if t.reward.is_finite() {
            o.reward += t.reward;
        }
        if self.keep_paths && o.path.len() < 4000 {
            o.path.push((x, y));
        }
        let outcome = if t.flags & flags::GOAL != 0 {
            Outcome::Success
        } else if t.flags & flags::COLLISION != 0 {
            Outcome::Collision
        } else if t.flags & (flags::TIMEOUT | flags::DONE) != 0 {
            Outcome::Timeout
        } else {
            return None;
        };
        if outcome == Outcome::Collision && self.footprint.collisions.len() < MAX_COLLISION_POINTS {
            self.footprint.collisions.push((t.robot, x, y));
        }
        let done = std::mem::take(o);
        if outcome == Outcome::Success {
            self.footprint.last_success_path.insert(t.robot, done.path);
            // The next attempt starts where this one ended.
            self.open[r].last = Some((x, y));
        }
        let a = Attempt {
            attempt: self.next_attempt,
            env_step,
            robot: t.robot,
            episode: t.episode,
            outcome,
            steps: done.steps,
            reward: done.reward,
            path_m: done.path_m,
        };
        self.next_attempt += 1;
        Some(a)
    }
}

/// Appends rows to `metrics.csv` and flushes each.
pub struct MetricsWriter {
    file: File,
    rows: u64,
    bytes: u64,
}

impl MetricsWriter {
    /// Creates a new file with the header.
    pub fn create(path: &Path) -> anyhow::Result<MetricsWriter> {
        let mut file = File::create(path)?;
        let h = format!("{HEADER}\n");
        file.write_all(h.as_bytes())?;
        file.flush()?;
        Ok(MetricsWriter {
            file,
            rows: 0,
            bytes: h.len() as u64,
        })
    }

    /// Opens an existing file for appending after cutting it to `keep_bytes` (the checkpoint's
    /// position: rows after it belong to steps that will be run again) or, with `None`, after
    /// dropping only a partly written last line. Returns the writer and the rows kept.
    pub fn resume(
        path: &Path,
        keep_bytes: Option<u64>,
    ) -> anyhow::Result<(MetricsWriter, Vec<Attempt>)> {
        let data = std::fs::read(path)?;
        let mut end = keep_bytes
            .map(|b| b.min(data.len() as u64) as usize)
            .unwrap_or(data.len());
        // Drop a partial line.
        while end > 0 && data[end - 1] != b'\n' {
            end -= 1;
        }
        let text = std::str::from_utf8(&data[..end])?;
        anyhow::ensure!(
            text.starts_with(HEADER),
            "{}: not a metrics file (expected the header {HEADER:?})",
            path.display()
        );
        let rows: Vec<Attempt> = text.lines().skip(1).filter_map(Attempt::parse).collect();
        let file = OpenOptions::new().write(true).open(path)?;
        file.set_len(end as u64)?;
        let mut file = OpenOptions::new().append(true).open(path)?;
        file.flush()?;
        Ok((
            MetricsWriter {
                file,
                rows: rows.len() as u64,
                bytes: end as u64,
            },
            rows,
        ))
    }

    pub fn append(&mut self, a: &Attempt) -> anyhow::Result<()> {
        let line = a.csv();
        self.file.write_all(line.as_bytes())?;
        self.file.flush()?;
        self.rows += 1;
        self.bytes += line.len() as u64;
        Ok(())
    }

    pub fn rows(&self) -> u64 {
        self.rows
    }
    pub fn bytes(&self) -> u64 {
        self.bytes
    }
}

/// Reads all rows of a metrics file.
pub fn read_metrics(path: &Path) -> anyhow::Result<Vec<Attempt>> {
    let f = BufReader::new(File::open(path)?);
    let mut out = Vec::new();
    for line in f.lines().skip(1) {
        if let Some(a) = Attempt::parse(&line?) {
            out.push(a);
        }
    }
    Ok(out)
}

/// Success counts of a set of attempts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Tally {
    pub attempts: u64,
    pub successes: u64,
    pub collisions: u64,
    pub timeouts: u64,
}

impl Tally {
    pub fn add(&mut self, o: Outcome) {
        self.attempts += 1;
        match o {
            Outcome::Success => self.successes += 1,
            Outcome::Collision => self.collisions += 1,
            Outcome::Timeout => self.timeouts += 1,
        }
    }
    /// Successes / attempts (0 without attempts): the paper's success ratio (Fig. 7/8).
    pub fn success_rate(&self) -> f64 {
        if self.attempts == 0 {
            0.0
        } else {
            self.successes as f64 / self.attempts as f64
        }
    }
}

/// Per-robot and team tallies.
pub fn tally(rows: &[Attempt], n_robots: usize) -> (Vec<Tally>, Tally) {
    let mut per = vec![Tally::default(); n_robots];
    let mut team = Tally::default();
    for a in rows {
        if let Some(t) = per.get_mut(a.robot as usize) {
            t.add(a.outcome);
        }
        team.add(a.outcome);
    }
    (per, team)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::{Pose2, N_BEAMS, OBS_DIM};

    fn tr(robot: u16, x: f32, fl: u8, reward: f32) -> Transition {
        Transition {
            robot,
            step: 0,
            episode: 3,
            obs: [0.0; OBS_DIM],
            next_obs: [0.0; OBS_DIM],
            action: 2,
            policy_action: 2,
            advised_action: 2,
            reward,
            flags: fl,
            pose: Pose2 {
                x,
                y: 0.0,
                yaw: 0.0,
            },
            ranges_mm: [3500; N_BEAMS],
            policy_version: 0,
        }
    }

    #[test]
    fn attempts_end_on_goal_collision_and_timeout() {
        let mut t = AttemptTracker::new(2, 0, Footprint::new(0.1));
        assert!(t.observe(&tr(0, 0.0, 0, 1.0), 1).is_none());
        assert!(t.observe(&tr(0, 0.1, 0, 1.0), 2).is_none());
        let a = t.observe(&tr(0, 0.2, flags::GOAL, 10.0), 3).unwrap();
        assert_eq!(
            (a.outcome, a.steps, a.reward, a.attempt, a.env_step),
            (Outcome::Success, 3, 12.0, 0, 3)
        );
        assert!((a.path_m - 0.2).abs() < 1e-5);
        let b = t
            .observe(&tr(1, 1.0, flags::COLLISION | flags::DONE, -5.0), 3)
            .unwrap();
        assert_eq!(
            (b.outcome, b.robot, b.steps, b.attempt),
            (Outcome::Collision, 1, 1, 1)
        );
        assert!(t.observe(&tr(0, 0.3, 0, 0.0), 4).is_none());
        let c = t
            .observe(&tr(0, 0.4, flags::TIMEOUT | flags::DONE, 0.0), 5)
            .unwrap();
        assert_eq!((c.outcome, c.steps), (Outcome::Timeout, 2));
        assert!(
            (c.path_m - 0.2).abs() < 1e-5,
            "the path continues from the goal: {}",
            c.path_m
        );
        assert_eq!(t.footprint.collisions, vec![(1, 1.0, 0.0)]);
        assert_eq!(t.footprint.last_success_path[&0].len(), 3);
        assert_eq!(t.footprint.bins().iter().map(|b| b.2).sum::<u64>(), 6);
    }

    #[test]
    fn csv_round_trip_and_resume_drops_partial_lines() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("metrics.csv");
        let mut w = MetricsWriter::create(&p).unwrap();
        let mut a = Attempt {
            attempt: 0,
            env_step: 7,
            robot: 1,
            episode: 0,
            outcome: Outcome::Timeout,
            steps: 500,
            reward: -12.5,
            path_m: 3.25,
        };
        w.append(&a).unwrap();
        let after_one = w.bytes();
        a.attempt = 1;
        w.append(&a).unwrap();
        assert_eq!(std::fs::metadata(&p).unwrap().len(), w.bytes());
        drop(w);
        // A torn write: half a row at the end.
        let mut f = OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"2,9,0,1,succ").unwrap();
        drop(f);
        let (mut w, rows) = MetricsWriter::resume(&p, None).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(
            rows[0],
            Attempt {
                attempt: 0,
                ..a.clone()
            }
        );
        a.attempt = 2;
        w.append(&a).unwrap();
        assert_eq!(read_metrics(&p).unwrap().len(), 3);
        // Cutting back to a checkpoint position.
        let (w, rows) = MetricsWriter::resume(&p, Some(after_one)).unwrap();
        assert_eq!((rows.len(), w.rows(), w.bytes()), (1, 1, after_one));
        assert_eq!(read_metrics(&p).unwrap().len(), 1);
        std::fs::write(&p, "nope\n").unwrap();
        assert!(MetricsWriter::resume(&p, None).is_err());
    }

    #[test]
    fn tally_counts_outcomes() {
        let mk = |robot, outcome| Attempt {
            attempt: 0,
            env_step: 0,
            robot,
            episode: 0,
            outcome,
            steps: 1,
            reward: 0.0,
            path_m: 0.0,
        };
        let rows = vec![
            mk(0, Outcome::Success),
            mk(0, Outcome::Collision),
            mk(1, Outcome::Success),
        ];
        let (per, team) = tally(&rows, 2);
        assert_eq!(per[0].success_rate(), 0.5);
        assert_eq!(per[1].success_rate(), 1.0);
        assert_eq!((team.attempts, team.successes, team.collisions), (3, 2, 1));
    }
}
