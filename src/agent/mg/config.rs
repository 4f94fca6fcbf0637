//! MG's section, `mg` (read by `super`).

use serde::{Deserialize, Serialize};

/// MG (Luo, Liu, Poupart and Pan 2023, `crate::agent::mg`): PPO on the
/// mean–Gini objective E[G] − λ·D[G] of the episode return G, on-policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MgConfig {
    /// λ, the Gini deviation's weight; 0 is PPO. Up to 1 the objective is
    /// monotone in first-order stochastic dominance (docs/baselines.md).
    pub lambda: f64,
    /// Whole episodes per update (§6.3: 10); at least 2 for a deviation.
    pub episodes_per_update: usize,
    /// Passes over each batch of episodes.
    pub epochs: usize,
    /// Transitions per PPO minibatch.
    pub minibatch: usize,
    /// PPO's ratio clip ε.
    pub clip: f64,
    /// Adam learning rate of the policy and the value network. Table 2: 3e-4.
    pub lr: f64,
    /// Discount γ of the advantages (the Gini term reads undiscounted returns).
    pub gamma: f64,
    /// GAE's λ.
    pub gae_lambda: f64,
    /// Hidden layer widths of the policy and the value network. Table 2: [256, 256].
    pub hidden: Vec<usize>,
    /// Bounds of the policy's log σ.
    pub log_std_min: f64,
    pub log_std_max: f64,
}

impl Default for MgConfig {
    fn default() -> Self {
        MgConfig {
            lambda: 1.0,
            episodes_per_update: 10,
            epochs: 10,
            minibatch: 64,
            clip: 0.2,
            lr: 3e-4,
            gamma: 0.99,
            gae_lambda: 0.95,
            hidden: vec![256, 256],
            log_std_min: -5.0,
            log_std_max: 2.0,
        }
    }
}

impl MgConfig {
    /// This section's own constraints (`Config::validate` adds that MG
    /// starts learning at once: `schedule.start_steps = 0`).
    pub fn validate(&self) -> Result<(), String> {
        if self.lambda < 0.0 {
            return Err(format!(
                "mg.lambda must be ≥ 0 (0 is PPO), not {}",
                self.lambda
            ));
        }
        if self.episodes_per_update < 2
            || self.epochs == 0
            || self.minibatch == 0
            || self.hidden.is_empty()
        {
            return Err(
                "mg.episodes_per_update must be at least 2 (a deviation needs two returns), mg.epochs and mg.minibatch at least 1, mg.hidden non-empty"
                    .into(),
            );
        }
        if self.clip <= 0.0
            || self.lr <= 0.0
            || !(0.0..=1.0).contains(&self.gamma)
            || !(0.0..=1.0).contains(&self.gae_lambda)
            || self.log_std_min > self.log_std_max
        {
            return Err(
                "mg.clip and mg.lr must be > 0, mg.gamma and mg.gae_lambda in [0, 1], mg.log_std_min ≤ mg.log_std_max"
                    .into(),
            );
        }
        Ok(())
    }
}
