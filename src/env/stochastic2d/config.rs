//! The 2D world's section, `env.stochastic2d` (read by `super`, and by the
//! action map of every agent on it: `crate::agent::common::action`).

use serde::{Deserialize, Serialize};

/// The stochastic continuous 2D world of §6.2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Stochastic2dConfig {
    /// Half side of the square |x|, |y| ≤ half_width. Paper: 7.
    pub half_width: f64,
    /// Standard deviation of the per-axis move noise. Paper: 0.5.
    pub noise_std: f64,
    /// Reward of every step. Paper: −0.1.
    pub step_reward: f64,
    /// Bonus per unit |x| when leaving through the bottom edge. Paper: 100/7.
    pub bottom_reward_per_x: f64,
    /// Bonus for leaving through the left or right side. Paper: −100.
    pub side_reward: f64,
    /// Bonus for leaving through the top; the paper is silent, the reference uses −100.
    pub top_reward: f64,
    /// Std of Gaussian noise on the start state. The paper starts the agent
    /// "in the middle"; the default 0.1 (the authors' code) is the middle to
    /// within a fifth of one step's noise, and 0 is exactly the centre.
    pub start_noise_std: f64,
    /// Model next states are clipped to |x|, |y| ≤ this (the reference: 8), so
    /// the variational dynamics cannot send the learned reward model and
    /// value critic far outside the data they were fitted on.
    pub model_clip: f64,
    /// What an action is: `direction` (§6.2: a unit vector, ‖a‖ = 1; the
    /// actor's heading angle) or `box` (the authors' 2D code: a ∈ [−1, 1]²
    /// clipped per coordinate, steps up to √2 long, a tanh-squashed Gaussian actor).
    pub action: ActionKind2d,
    /// When an exit ends the episode and pays (`Exit2d`): `crossing`, the
    /// move that leaves the square; `next_step` (the authors' 2D code), the
    /// step after it, whose start state lies outside.
    pub exit: Exit2d,
    /// The density log π of the heading policy (`action = direction`; the
    /// actor's, `crate::agent::actor`, whichever agent it serves): `wrapped`,
    /// the density of the heading on the circle (the wrapped normal), whose
    /// entropy is bounded by log 2π; or `line`, the Gaussian density of the
    /// unwrapped angle, whose entropy grows with log σ without bound.
    pub heading_density: HeadingDensity,
}

/// When the 2D world's exits end the episode (`env.stochastic2d.exit`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Exit2d {
    /// The move that leaves the square ends the episode and pays the edge's
    /// bonus at the crossing point: reward and termination are functions of
    /// the move s → s'.
    #[default]
    Crossing,
    /// The move that leaves is an ordinary step; the next one, from the state
    /// outside, ends the episode and pays that state's bonus (a side if
    /// |x| > 7, else the top if y > 7, else the bottom's 100|x|/7): reward and
    /// termination are functions of the start state alone, as in the
    /// authors' 2D code, so that a learned reward model need only learn r(s)
    /// and the exits' value is V_ψ's at the states outside, where real
    /// transitions start.
    NextStep,
}

/// The 2D world's action (`env.stochastic2d.action`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActionKind2d {
    /// A unit direction (§6.2).
    #[default]
    Direction,
    /// A vector in [−1, 1]², clipped per coordinate.
    Box,
}

impl Default for Stochastic2dConfig {
    fn default() -> Self {
        Stochastic2dConfig {
            half_width: 7.0,
            noise_std: 0.5,
            step_reward: -0.1,
            bottom_reward_per_x: 100.0 / 7.0,
            side_reward: -100.0,
            top_reward: -100.0,
            start_noise_std: 0.1,
            model_clip: 8.0,
            action: ActionKind2d::Direction,
            exit: Exit2d::Crossing,
            heading_density: HeadingDensity::Wrapped,
        }
    }
}

/// The density of the heading policy's actions (`env.stochastic2d.heading_density`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HeadingDensity {
    /// The wrapped normal: the density of the heading on the circle.
    Wrapped,
    /// The Gaussian density of the unwrapped angle on the line.
    Line,
}

impl Stochastic2dConfig {
    /// This section's own constraints.
    pub fn validate(&self) -> Result<(), String> {
        if self.half_width <= 0.0 || self.noise_std < 0.0 || self.start_noise_std < 0.0 {
            return Err("env.stochastic2d: half_width > 0 and noise std ≥ 0 required".into());
        }
        Ok(())
    }
}
