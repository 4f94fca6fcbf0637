//! The risky MuJoCo environments' section, `env.mujoco`: where each task's
//! region lies and its reward noise (read by `super::mujoco`, and by the
//! views and figures, which draw the regions without MuJoCo).

use serde::{Deserialize, Serialize};

/// The risky MuJoCo environments (§6.3, after Luo et al. 2024): Gymnasium v5
/// environments plus N(0, σ²) reward noise wherever x is in a risky region.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MujocoConfig {
    /// Directory of Gymnasium's MuJoCo XML files; empty = the Gymnasium that
    /// `scripts/setup` installs (.tools/mujoco/assets).
    pub assets: String,
    pub inverted_pendulum: RiskyConfig,
    pub half_cheetah: RiskyConfig,
    pub swimmer: RiskyConfig,
    pub ant: RiskyConfig,
}

impl Default for MujocoConfig {
    fn default() -> Self {
        let region = |threshold, side| RiskyConfig {
            threshold,
            side,
            noise_std: 10.0,
        };
        let above = |threshold| region(threshold, RiskySide::Above);
        MujocoConfig {
            assets: String::new(),
            inverted_pendulum: above(0.01),
            // x < −3, as the authors' evaluation code tests it: the paper's
            // text says x > −3, which puts the start inside the region
            // (`side = "above"`; docs/mujoco.md, "The risky variant").
            half_cheetah: region(-3.0, RiskySide::Below),
            swimmer: above(0.5),
            ant: above(0.5),
        }
    }
}

impl MujocoConfig {
    /// This section's own constraints.
    pub fn validate(&self) -> Result<(), String> {
        for (name, r) in [
            ("inverted_pendulum", &self.inverted_pendulum),
            ("half_cheetah", &self.half_cheetah),
            ("swimmer", &self.swimmer),
            ("ant", &self.ant),
        ] {
            if !(r.threshold.is_finite() && r.noise_std >= 0.0 && r.noise_std.is_finite()) {
                return Err(format!(
                    "env.mujoco.{name}: threshold must be finite and noise_std ≥ 0"
                ));
            }
        }
        Ok(())
    }

    /// The risky region of environment `name` (one of
    /// [`crate::config::MUJOCO_ENVS`]).
    pub fn risky(&self, name: &str) -> Option<&RiskyConfig> {
        match name {
            "inverted-pendulum" => Some(&self.inverted_pendulum),
            "half-cheetah" => Some(&self.half_cheetah),
            "swimmer" => Some(&self.swimmer),
            "ant" => Some(&self.ant),
            _ => None,
        }
    }
}

/// Which side of `threshold` on the x axis is risky.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RiskySide {
    /// x > threshold
    Above,
    /// x < threshold
    Below,
}

/// A risky region on the x axis and the reward noise inside it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RiskyConfig {
    /// The region's bound on the post-step x-position.
    pub threshold: f64,
    /// "above" (x > threshold) or "below" (x < threshold).
    pub side: RiskySide,
    /// σ of the extra reward N(0, σ²) on every step in the region (paper: 10;
    /// 0 = the plain Gymnasium environment).
    pub noise_std: f64,
}

impl RiskyConfig {
    /// Whether `x` lies in the risky region (strict inequalities, as the
    /// authors' evaluation code tests them).
    pub fn contains(&self, x: f64) -> bool {
        match self.side {
            RiskySide::Above => x > self.threshold,
            RiskySide::Below => x < self.threshold,
        }
    }
}
