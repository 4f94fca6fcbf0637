//! MVPI's section, `mvpi` (read by `super`).

use serde::{Deserialize, Serialize};

/// MVPI (Zhang, Liu and Whiteson 2021, `crate::agent::mvpi`): TD3 on the
/// augmented reward r − λr² + 2λyr, y the mean of the last `window` rewards.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MvpiConfig {
    /// λ, the weight of the per-step reward's variance in E[R] − λ·Var(R);
    /// 0 is TD3. The reference's grid is {0.5, 1, 2}; the rsVAC authors' TD3
    /// code names λ = 0.2 in its save path (docs/baselines.md).
    pub lambda: f64,
    /// How many of the latest training rewards y averages (reference: 10⁴).
    pub window: usize,
}

impl Default for MvpiConfig {
    fn default() -> Self {
        MvpiConfig {
            lambda: 0.2,
            window: 10_000,
        }
    }
}

impl MvpiConfig {
    /// This section's own constraints.
    pub fn validate(&self) -> Result<(), String> {
        if self.lambda < 0.0 {
            return Err(format!(
                "mvpi.lambda must be ≥ 0 (0 is TD3), not {}",
                self.lambda
            ));
        }
        if self.window == 0 {
            return Err("mvpi.window must be at least 1".into());
        }
        Ok(())
    }
}
