//! TD3's section, `td3` (read by `super`, and by MVPI and expTD, which are TD3
//! with other targets).

use serde::{Deserialize, Serialize};

/// TD3 (Fujimoto et al. 2018, App. E.3's settings): twin critics, delayed
/// policy updates, target-policy smoothing (`crate::agent::td3`). Its replay
/// buffer is D_env, of `env_buffer` transitions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Td3Config {
    /// Hidden layer widths of the actor and both critics. Table 2: [256, 256].
    pub hidden: Vec<usize>,
    /// Adam learning rate of the actor and the critics. Table 2: 3e-4.
    pub lr: f64,
    /// Discount γ. Table 2: 0.99.
    pub gamma: f64,
    /// Polyak factor τ of the target networks. Table 2: 0.005.
    pub tau: f64,
    /// Minibatch from D_env per update (Fujimoto et al.: 256).
    pub batch_size: usize,
    /// The actor and the target networks step every this many critic updates.
    pub policy_delay: u32,
    /// σ of the Gaussian exploration noise on the normalised action.
    pub exploration_noise: f64,
    /// σ of the target-policy smoothing noise on the normalised action...
    pub target_noise: f64,
    /// ...which is clipped to ±this.
    pub noise_clip: f64,
}

impl Default for Td3Config {
    fn default() -> Self {
        Td3Config {
            hidden: vec![256, 256],
            lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            policy_delay: 2,
            exploration_noise: 0.1,
            target_noise: 0.2,
            noise_clip: 0.5,
        }
    }
}

impl Td3Config {
    /// This section's own constraints (`Config::validate` checks those
    /// between sections).
    pub fn validate(&self) -> Result<(), String> {
        if self.batch_size == 0 || self.hidden.is_empty() || self.policy_delay == 0 {
            return Err(
                "td3.batch_size and td3.policy_delay must be at least 1, td3.hidden non-empty"
                    .into(),
            );
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.tau) || self.lr <= 0.0
        {
            return Err("td3.gamma and td3.tau must lie in [0, 1], td3.lr > 0".into());
        }
        if ![self.exploration_noise, self.target_noise, self.noise_clip]
            .iter()
            .all(|x| *x >= 0.0)
        {
            return Err(
                "td3.exploration_noise, td3.target_noise and td3.noise_clip must be ≥ 0".into(),
            );
        }
        Ok(())
    }
}
