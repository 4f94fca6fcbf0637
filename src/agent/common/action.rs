//! The one map from an actor's output to the environment's action, shared
//! by every agent. Box actions lie in [−1, 1]^d. A heading (the 2D world's
//! `env.stochastic2d.action = direction`) is the unit vector (cos θ, sin θ) of
//! one angle θ in radians: SAC's Gaussian is over θ itself; TD3's and MG's
//! deterministic or Gaussian heads give θ/π, which they scale by π before
//! the map, so that their exploration noise is in units of π.

use candle_core::{Result, Tensor};

use crate::config::{ActionKind2d, Config, HeadingDensity};
use crate::rng::Stream;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Squash {
    /// A heading angle, with the density log π is taken in.
    Heading(HeadingDensity),
    Tanh,
}

impl Squash {
    /// Width of the Gaussian for an environment action of width `action_dim`.
    pub fn gaussian_dim(self, action_dim: usize) -> usize {
        match self {
            Squash::Heading(_) => 1,
            Squash::Tanh => action_dim,
        }
    }
}

/// The heading (cos θ, sin θ) [n, 2] of the angles θ [n, 1], in radians.
pub fn heading(th: &Tensor) -> Result<Tensor> {
    Tensor::cat(&[th.cos()?, th.sin()?], 1)
}

/// The heading (cos θ, sin θ) of one angle θ in radians.
pub fn heading_row(th: f32) -> Vec<f32> {
    vec![th.cos(), th.sin()]
}

/// A uniformly random action of width `action_dim`: a uniform heading, or
/// uniform in the box [−1, 1]^d (every agent's warm-up).
pub fn random_action(squash: Squash, action_dim: usize, rng: &mut Stream) -> Vec<f32> {
    match squash {
        Squash::Heading(_) => {
            let th = rng.uniform(-std::f32::consts::PI, std::f32::consts::PI);
            heading_row(th)
        }
        Squash::Tanh => (0..action_dim).map(|_| rng.uniform(-1.0, 1.0)).collect(),
    }
}

/// How actions are drawn on `cfg`'s environment: unit headings in the 2D
/// world, boxes in [−1, 1]^d elsewhere (`Squash`).
pub fn squash(cfg: &Config) -> Squash {
    match cfg.env.name.as_str() {
        "stochastic2d" if cfg.env.stochastic2d.action == ActionKind2d::Direction => {
            Squash::Heading(cfg.env.stochastic2d.heading_density)
        }
        _ => Squash::Tanh,
    }
}
