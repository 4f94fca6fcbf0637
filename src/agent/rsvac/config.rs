//! rsVAC's own sections: `diagnostics` and `dual_beta` (read by `super`).

use serde::{Deserialize, Serialize};

/// Switches that exist only as diagnostics, not as parts of the method: each
/// substitutes knowledge of the environment or an exact computation for a
/// learned part (`rsvac info` lists those in use; [`Config::diagnostics_in_use`]).
/// The exact E-step's draw is `model.next_state.draw = "exact"`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DiagnosticsConfig {
    /// Rollout rewards from the environment's own reward function of the
    /// model transition s → s' (where it has one: the 2D world) instead of a
    /// q_r sample, as the authors' 2D code does. It isolates what the learned
    /// reward costs the M-step. The E-step (p_r, q_r, q_d's tilt) is
    /// unchanged. Off by default: the paper learns p_θ(r|s, a).
    pub known_reward: bool,
    /// q_r in closed form from p_r, N(μ_p + σ_p²/β, σ_p²) (Lemma 4), instead
    /// of a network trained on Eq. 14 (`Models::variational_reward`).
    pub closed_form_q_r: bool,
    /// Eq. 15's tilt reads the exact optimum's V* (solved as for the exact
    /// draw; 2D world only, fixed β) instead of V_ψ, with either estimator
    /// (`model.tilt`). It separates V_ψ's error from the learned Gaussian
    /// q_d's.
    pub exact_value: bool,
    /// The grid the exact optimum is solved on for the exact draw and
    /// `exact_value` (`rsvac exact2d`'s default: 141 nodes per axis, 72
    /// headings, a 9-point noise rule per axis; about 25 s on two cores).
    pub exact_grid: ExactGrid,
}

/// The discretisation of the exact 2D solver (`crate::exact2d::Resolution`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExactGrid {
    /// Value nodes per axis of the square (at least 3).
    pub nodes: usize,
    /// Headings the greedy policy chooses from (at least 4).
    pub headings: usize,
    /// Gauss–Hermite points per axis for the move noise: 3, 5, 7 or 9.
    pub quadrature: usize,
}

impl Default for ExactGrid {
    fn default() -> Self {
        ExactGrid {
            nodes: 141,
            headings: 72,
            quadrature: 9,
        }
    }
}

/// Dual optimisation of β (App. C, Eq. 27 and Eq. 30).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DualBetaConfig {
    pub enabled: bool,
    /// KL budget ε per transition.
    pub epsilon: f64,
    /// Adam learning rate on log|β| (reference class: 3e-3).
    pub lr: f64,
}

impl Default for DualBetaConfig {
    fn default() -> Self {
        DualBetaConfig {
            enabled: false,
            epsilon: 1.0,
            lr: 3e-3,
        }
    }
}

impl DualBetaConfig {
    /// This section's own constraints.
    pub fn validate(&self) -> Result<(), String> {
        if self.enabled && self.epsilon <= 0.0 {
            return Err("dual_beta.epsilon must be > 0".into());
        }
        Ok(())
    }
}
