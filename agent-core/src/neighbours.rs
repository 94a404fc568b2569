//! Neighbours heard over the radio (their `PoseForecast`s): a fixed-size table, newest forecast per
//! robot, forgotten after `timeout` steps of silence.

use shared::PoseForecast;

/// Most neighbours tracked at once.
pub const MAX_NEIGHBOURS: usize = 8;

/// One neighbour's last forecast.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    pub robot: u16,
    /// Current position (world frame).
    pub pos: (f32, f32),
    /// Predicted position after t_a (paper Eq. 11-23).
    pub pred: (f32, f32),
    /// Its Phase 3 priority tag.
    pub priority: bool,
    /// The sender's step of the forecast (newer replaces older).
    pub their_step: u32,
    /// Our step when it was heard.
    pub heard_at: u32,
}

/// The table.
#[derive(Debug, Clone, Default)]
pub struct Neighbours {
    slots: heapless::Vec<Neighbour, MAX_NEIGHBOURS>,
}

/// Result of inserting a forecast.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heard {
    /// New or updated; `flipped_off` is true when its priority tag went from true to false (it reached
    /// a goal).
    Updated { flipped_off: bool },
    /// Older than what we have, or our own forecast echoed back.
    Ignored,
    /// Table full of fresher neighbours.
    Full,
}

impl Neighbours {
    pub const fn new() -> Self {
        Neighbours {
            slots: heapless::Vec::new(),
        }
    }

    pub fn iter(&self) -> impl Iterator<Item = &Neighbour> {
        self.slots.iter()
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    pub fn clear(&mut self) {
        self.slots.clear();
    }

    /// Inserts a validated forecast heard at our step `now`.
    pub fn hear(&mut self, f: &PoseForecast, me: u16, now: u32) -> Heard {
        if f.robot == me {
            return Heard::Ignored;
        }
        let n = Neighbour {
            robot: f.robot,
            pos: (f.x, f.y),
            pred: (f.pred_x, f.pred_y),
            priority: f.priority,
            their_step: f.step,
            heard_at: now,
        };
        if let Some(s) = self.slots.iter_mut().find(|s| s.robot == f.robot) {
            if f.step < s.their_step {
                return Heard::Ignored;
            }
            let flipped_off = s.priority && !f.priority;
            *s = n;
            return Heard::Updated { flipped_off };
        }
        match self.slots.push(n) {
            Ok(()) => Heard::Updated { flipped_off: false },
            Err(_) => {
                // Replace the stalest entry if it is older than this one.
                let mut idx = 0;
                for (i, s) in self.slots.iter().enumerate() {
                    if s.heard_at < self.slots[idx].heard_at {
                        idx = i;
                    }
                }
                if self.slots[idx].heard_at < now {
                    self.slots[idx] = n;
                    Heard::Updated { flipped_off: false }
                } else {
                    Heard::Full
                }
            }
        }
    }

    /// Forgets neighbours not heard for more than `timeout` steps.
    pub fn expire(&mut self, now: u32, timeout: u32) {
        self.slots
            .retain(|s| now.saturating_sub(s.heard_at) <= timeout);
    }

    /// Predicted position of the neighbour nearest to `p` (by predicted position).
    pub fn nearest_pred(&self, p: (f32, f32)) -> Option<(f32, f32)> {
        let mut best: Option<((f32, f32), f32)> = None;
        for s in &self.slots {
            // f32 hypot: libm's `hypotf` goes through f64 (soft-float on a Cortex-M4).
            let d = crate::observation::hypot(s.pred.0 - p.0, s.pred.1 - p.1);
            if d.is_finite() && best.is_none_or(|(_, bd)| d < bd) {
                best = Some((s.pred, d));
            }
        }
        best.map(|(q, _)| q)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(robot: u16, step: u32, priority: bool) -> PoseForecast {
        PoseForecast {
            robot,
            step,
            x: robot as f32,
            y: 0.0,
            pred_x: robot as f32,
            pred_y: 0.1,
            priority,
        }
    }

    #[test]
    fn newest_forecast_wins_and_flip_is_seen() {
        let mut n = Neighbours::new();
        assert_eq!(
            n.hear(&f(1, 5, true), 0, 10),
            Heard::Updated { flipped_off: false }
        );
        assert_eq!(n.hear(&f(1, 4, false), 0, 11), Heard::Ignored);
        assert_eq!(
            n.hear(&f(1, 6, false), 0, 11),
            Heard::Updated { flipped_off: true }
        );
        assert_eq!(n.hear(&f(0, 6, false), 0, 11), Heard::Ignored);
        assert_eq!(n.len(), 1);
        n.expire(20, 4);
        assert!(n.is_empty());
    }

    #[test]
    fn table_is_bounded() {
        let mut n = Neighbours::new();
        for r in 1..=20u16 {
            n.hear(&f(r, 1, true), 0, r as u32);
        }
        assert_eq!(n.len(), MAX_NEIGHBOURS);
        assert_eq!(n.nearest_pred((20.0, 0.0)), Some((20.0, 0.1)));
    }
}
