//! The reward r_t of the transition s_t -> s_{t+1}, computed by the robot from its own frames
//! (docs/paper-facts.md#reward). Constants are in [`crate::config::RewardConfig`].

use crate::config::RewardConfig;

/// What the reward needs about one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardInput {
    /// Distance to the (old) goal at s_t and at s_{t+1}.
    pub d_prev: f32,
    pub d: f32,
    /// Distance when this goal was set.
    pub d0: f32,
    /// Heading error to the goal at s_{t+1}, rad.
    pub heading_error: f32,
    /// Minimum beam at s_{t+1}, m.
    pub min_beam: f32,
    pub collided: bool,
    pub goal_reached: bool,
    /// Steps since the episode started (for the goal time bonus).
    pub episode_step: u32,
    pub episode_steps: u32,
    /// Executed and advised actions of step t (advice bonus).
    pub action: u8,
    pub advised: u8,
}

/// r_t. Always finite: non-finite terms count as 0.
pub fn reward(c: &RewardConfig, i: &RewardInput) -> f32 {
    if i.collided {
        return c.collision_reward;
    }
    let fin = |v: f32| if v.is_finite() { v } else { 0.0 };
    // Progress: (e^{-d_prev} - e^{-d}) / (e^{-(d0 - 0.3)} - 1) * 300; the denominator is kept
    // below -1e-3 so a goal set within the goal radius cannot divide by zero.
    let denom = (libm::expf(-(i.d0 - 0.3)) - 1.0).min(-1e-3);
    let progress = fin((libm::expf(-i.d_prev) - libm::expf(-i.d)) / denom * c.progress_scale);
    // Heading: 1 when facing the goal, -1 when facing away, linear in |error|.
    let heading =
        fin((1.0 - 2.0 * libm::fabsf(i.heading_error) / core::f32::consts::PI) * c.heading_scale);
    let near = if i.min_beam < c.near_obstacle_range {
        c.near_obstacle_penalty
    } else {
        0.0
    };
    let mut r = progress + heading + near;
    if i.goal_reached {
        let frac =
            1.0 - (i.episode_step.min(i.episode_steps) as f32 / i.episode_steps.max(1) as f32);
        r += c.goal_reward + c.goal_time_bonus * frac;
    }
    if c.advice_bonus {
        r += if i.action == i.advised {
            if i.advised == 2 {
                c.advice_bonus_straight
            } else {
                c.advice_bonus_turn
            }
        } else {
            c.advice_penalty
        };
    }
    fin(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> RewardInput {
        RewardInput {
            d_prev: 2.0,
            d: 1.9,
            d0: 2.5,
            heading_error: 0.0,
            min_beam: 1.0,
            collided: false,
            goal_reached: false,
            episode_step: 10,
            episode_steps: 500,
            action: 2,
            advised: 2,
        }
    }

    #[test]
    fn progress_toward_goal_is_positive() {
        let c = RewardConfig::default();
        let r = reward(&c, &base());
        let expect = ((-2.0f32).exp() - (-1.9f32).exp()) / ((-2.2f32).exp() - 1.0) * 300.0 + 15.0;
        assert!((r - expect).abs() < 1e-3, "{r} vs {expect}");
        let away = reward(
            &c,
            &RewardInput {
                d: 2.1,
                heading_error: 3.1,
                ..base()
            },
        );
        assert!(away < 0.0);
    }

    #[test]
    fn terminal_rewards() {
        let c = RewardConfig::default();
        assert_eq!(
            reward(
                &c,
                &RewardInput {
                    collided: true,
                    ..base()
                }
            ),
            -1000.0
        );
        let g = reward(
            &c,
            &RewardInput {
                goal_reached: true,
                episode_step: 0,
                ..base()
            },
        );
        assert!(g > 1099.0 && g < 1200.0);
        let late = reward(
            &c,
            &RewardInput {
                goal_reached: true,
                episode_step: 500,
                ..base()
            },
        );
        assert!(late < g - 99.0);
    }

    #[test]
    fn near_obstacle_and_advice_bonus() {
        let mut c = RewardConfig::default();
        let r0 = reward(&c, &base());
        assert!(
            (reward(
                &c,
                &RewardInput {
                    min_beam: 0.2,
                    ..base()
                }
            ) - (r0 - 5.0))
                .abs()
                < 1e-3
        );
        c.advice_bonus = true;
        assert!((reward(&c, &base()) - (r0 + 40.0)).abs() < 1e-3);
        assert!(
            (reward(
                &c,
                &RewardInput {
                    action: 1,
                    ..base()
                }
            ) - (reward(
                &RewardConfig::default(),
                &RewardInput {
                    action: 1,
                    ..base()
                }
            ) - 10.0))
                .abs()
                < 1e-3
        );
    }

    #[test]
    fn non_finite_is_finite() {
        let c = RewardConfig::default();
        assert!(reward(
            &c,
            &RewardInput {
                d: f32::NAN,
                d0: f32::NAN,
                heading_error: f32::INFINITY,
                ..base()
            }
        )
        .is_finite());
    }
}
