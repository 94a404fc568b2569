//! Neighbours heard over the radio (their `PoseForecast`s): a fixed-size table, newest forecast per
//! robot, forgotten after `timeout` steps of silence.
//!
//! In a crowd more robots are heard than the table holds; it keeps the nearest ones (by current
//! position), because only a near neighbour can reach the robot within the prediction horizon
//! (the collision controller's and the shield's concern). A table that kept the first ones heard
//! would keep the same low robot ids every step and miss a robot next to it.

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

/// Where a forecast goes ([`Neighbours::place`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Placement {
    /// Our own robot, or older than the entry of its robot: [`Heard::Ignored`].
    Ignored,
    /// Its robot's entry, at this index.
    Update(usize),
    /// A new robot into a free slot.
    Push,
    /// A new robot in place of the farthest entry, at this index.
    Replace(usize),
    /// A new robot, the table full of nearer ones: [`Heard::Full`].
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

    /// Inserts a validated forecast heard at our step `now`, the robot being at `here`. When the
    /// table is full the forecast replaces the entry farthest from `here` if it is nearer (a
    /// position that is not finite counts as farthest; ties keep the entry).
    pub fn hear(&mut self, f: &PoseForecast, me: u16, now: u32, here: (f32, f32)) -> Heard {
        let p = self.place(f, me, here);
        self.put(p, f, now)
    }

    /// Where [`Neighbours::hear`] would put `f` in the table as it is now (nothing changes).
    /// [`Placement::Full`] is the only outcome that does not depend on `f.step` or
    /// `f.priority`: a new robot, a full table, and `f` not nearer than its farthest entry.
    pub(crate) fn place(&self, f: &PoseForecast, me: u16, here: (f32, f32)) -> Placement {
        if f.robot == me {
            return Placement::Ignored;
        }
        if let Some((i, s)) = self
            .slots
            .iter()
            .enumerate()
            .find(|(_, s)| s.robot == f.robot)
        {
            return if f.step < s.their_step {
                Placement::Ignored
            } else {
                Placement::Update(i)
            };
        }
        if !self.slots.is_full() {
            return Placement::Push;
        }
        // Squared distances: only their order matters (no square root per entry).
        let far = |p: (f32, f32)| {
            let (dx, dy) = (p.0 - here.0, p.1 - here.1);
            let d2 = dx * dx + dy * dy;
            if d2.is_nan() {
                f32::INFINITY
            } else {
                d2
            }
        };
        let mut idx = 0;
        let mut worst = f32::NEG_INFINITY;
        for (i, s) in self.slots.iter().enumerate() {
            let d = far(s.pos);
            if d > worst {
                (idx, worst) = (i, d);
            }
        }
        if far((f.x, f.y)) < worst {
            Placement::Replace(idx)
        } else {
            Placement::Full
        }
    }

    /// [`Neighbours::hear`]'s change for the placement `p` that [`Neighbours::place`] gave for
    /// the same `f`, with the table unchanged in between.
    pub(crate) fn put(&mut self, p: Placement, f: &PoseForecast, now: u32) -> Heard {
        let n = Neighbour {
            robot: f.robot,
            pos: (f.x, f.y),
            pred: (f.pred_x, f.pred_y),
            priority: f.priority,
            their_step: f.step,
            heard_at: now,
        };
        match p {
            Placement::Ignored => Heard::Ignored,
            Placement::Full => Heard::Full,
            Placement::Update(i) => match self.slots.get_mut(i) {
                Some(s) => {
                    let flipped_off = s.priority && !f.priority;
                    *s = n;
                    Heard::Updated { flipped_off }
                }
                None => Heard::Full,
            },
            Placement::Push => match self.slots.push(n) {
                Ok(()) => Heard::Updated { flipped_off: false },
                Err(_) => Heard::Full,
            },
            Placement::Replace(i) => match self.slots.get_mut(i) {
                Some(s) => {
                    *s = n;
                    Heard::Updated { flipped_off: false }
                }
                None => Heard::Full,
            },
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
            n.hear(&f(1, 5, true), 0, 10, (0.0, 0.0)),
            Heard::Updated { flipped_off: false }
        );
        assert_eq!(n.hear(&f(1, 4, false), 0, 11, (0.0, 0.0)), Heard::Ignored);
        assert_eq!(
            n.hear(&f(1, 6, false), 0, 11, (0.0, 0.0)),
            Heard::Updated { flipped_off: true }
        );
        assert_eq!(n.hear(&f(0, 6, false), 0, 11, (0.0, 0.0)), Heard::Ignored);
        assert_eq!(n.len(), 1);
        n.expire(20, 4);
        assert!(n.is_empty());
    }

    #[test]
    fn table_is_bounded_and_keeps_the_nearest() {
        // Robot r at (r, 0); we are at (20, 0): the nearest are robots 12..=19.
        let mut n = Neighbours::new();
        for r in 1..=19u16 {
            n.hear(&f(r, 1, true), 0, 1, (20.0, 0.0));
        }
        assert_eq!(n.len(), MAX_NEIGHBOURS);
        let mut kept: heapless::Vec<u16, MAX_NEIGHBOURS> = n.iter().map(|s| s.robot).collect();
        kept.sort_unstable();
        assert_eq!(&kept[..], &[12, 13, 14, 15, 16, 17, 18, 19]);
        assert_eq!(n.nearest_pred((20.0, 0.0)), Some((19.0, 0.1)));
        // A far robot heard later does not push a near one out; a nearer one pushes the farthest.
        assert_eq!(n.hear(&f(1, 2, true), 0, 2, (20.0, 0.0)), Heard::Full);
        let near = PoseForecast {
            x: 20.5,
            ..f(30, 2, true)
        };
        assert_eq!(
            n.hear(&near, 0, 2, (20.0, 0.0)),
            Heard::Updated { flipped_off: false }
        );
        assert!(n.iter().any(|s| s.robot == 30));
        assert!(!n.iter().any(|s| s.robot == 12));
        // A position that is not finite never displaces a finite one; a garbage `here` never panics.
        let nan = PoseForecast {
            x: f32::NAN,
            ..f(31, 2, true)
        };
        assert_eq!(n.hear(&nan, 0, 2, (20.0, 0.0)), Heard::Full);
        let _ = n.hear(&f(32, 2, true), 0, 2, (f32::NAN, f32::INFINITY));
        assert_eq!(n.len(), MAX_NEIGHBOURS);
    }
}
