//! expTD's section, `exptd` (read by `super`).

use serde::{Deserialize, Serialize};

/// The convention expTD's risk parameter is written in (`exptd.risk`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RiskConvention {
    /// exp(G/risk): β = 1/risk.
    Inverse,
    /// exp(risk·G): β = risk (Eq. 1's β).
    Direct,
}

/// How expTD's deterministic actor weighs its batch's states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActorWeight {
    /// Each state by Z(s) = exp(β·U(s, π(s))) over the batch's mean: the
    /// gradient of sign(β)·E[Z], the exponential objective (Noorani et al.).
    Exponential,
    /// Every state alike: the ascent of the entropic value U.
    Uniform,
}

/// Exponential TD on TD3 (Noorani, Mavridis and Baras 2023,
/// `crate::agent::exptd`): twin critics of the entropic value U = (1/β)
/// log E[exp(βG)], the log of the multiplicative Bellman equation's Z.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExptdConfig {
    /// The risk parameter, in `convention`; never 0, < 0 risk-averse. §6.3
    /// selects −10 from {−1, −10, −20, −100}, which is exp(G/β)'s
    /// (docs/baselines.md says why).
    pub risk: f64,
    pub convention: RiskConvention,
    /// |β·(y − U)| past which the critic's loss continues linearly (its
    /// gradient stays e^c − 1): exp(βδ) of a TD error δ overflows f32 past
    /// 88, and a few outliers of the reward noise would steer the critic.
    pub max_exponent: f64,
    pub actor_weight: ActorWeight,
}

impl Default for ExptdConfig {
    fn default() -> Self {
        ExptdConfig {
            risk: -10.0,
            convention: RiskConvention::Inverse,
            max_exponent: 20.0,
            actor_weight: ActorWeight::Exponential,
        }
    }
}

impl ExptdConfig {
    /// This section's own constraints.
    pub fn validate(&self) -> Result<(), String> {
        if self.risk == 0.0 {
            return Err(
                "exptd.risk must not be 0 (< 0 risk-averse, > 0 risk-seeking; TD3 is the risk-neutral agent)"
                    .into(),
            );
        }
        if self.max_exponent <= 0.0 || self.max_exponent > 80.0 {
            return Err("exptd.max_exponent must lie in (0, 80] (e^88 overflows f32)".into());
        }
        Ok(())
    }

    /// β of exp(βG), whichever convention `risk` is written in.
    pub fn beta(&self) -> f64 {
        match self.convention {
            RiskConvention::Inverse => 1.0 / self.risk,
            RiskConvention::Direct => self.risk,
        }
    }
}
