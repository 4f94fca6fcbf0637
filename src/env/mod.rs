//! Gymnasium-shaped environments (docs/architecture.md, "Data flow").
//!
//! `reset()` gives an observation; `step(action)` gives the next observation,
//! reward, `terminated`, `truncated` and an [`Info`] record. Every environment
//! owns its seeded random stream.

mod api;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod risky;
pub mod stochastic2d;

pub use api::{Env, FieldProbe, Info, StepResult, Visited};

use crate::config::Config;
use crate::rng::Stream;

/// Builds the environment named in the config, seeded by `stream`.
///
/// The agent acts in [−1, 1]^d: a MuJoCo environment, whose Gymnasium action
/// box may be wider (InvertedPendulum: ±3), comes wrapped in [`Rescaled`], so
/// recordings hold the agent's actions.
pub fn make(config: &Config, stream: Stream) -> anyhow::Result<Box<dyn Env>> {
    let name = config.env.name.as_str();
    match name {
        "stochastic2d" => Ok(Box::new(stochastic2d::Stochastic2d::new(
            config.env.stochastic2d.clone(),
            config.env.max_episode_steps,
            stream,
        ))),
        #[cfg(feature = "mujoco")]
        _ if crate::config::MUJOCO_ENVS.contains(&name) => {
            let env = mujoco::MujocoEnv::from_config(config, stream)?;
            let high = env.action_high();
            Ok(Box::new(Rescaled {
                inner: Box::new(env),
                high,
            }))
        }
        other => anyhow::bail!(
            "unknown environment {other:?}; valid: {}",
            crate::config::ENVS.join(", ")
        ),
    }
}

/// Gymnasium's `RescaleAction` for symmetric boxes: the agent's a ∈ [−1, 1]^d
/// becomes a·high in the wrapped environment.
pub struct Rescaled {
    pub inner: Box<dyn Env>,
    pub high: Vec<f32>,
}

impl crate::state::Stateful for Rescaled {
    fn save(&self, w: &mut crate::state::Writer<'_>) -> anyhow::Result<()> {
        self.inner.save(w)
    }
    fn restore(&mut self, r: &crate::state::Reader<'_>) -> anyhow::Result<()> {
        self.inner.restore(r)
    }
}

impl Env for Rescaled {
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
    fn reset(&mut self) -> Vec<f64> {
        self.inner.reset()
    }
    fn step(&mut self, action: &[f32]) -> StepResult {
        let scaled: Vec<f32> = action.iter().zip(&self.high).map(|(a, h)| a * h).collect();
        self.inner.step(&scaled)
    }
    fn is_terminal(&self, next_obs: &[f32]) -> bool {
        self.inner.is_terminal(next_obs)
    }
    fn ends(&self, obs: &[f32], next_obs: &[f32]) -> bool {
        self.inner.ends(obs, next_obs)
    }
    fn model_clip(&self) -> Option<f32> {
        self.inner.model_clip()
    }
    fn known_reward(&self, obs: &[f32], next_obs: &[f32]) -> Option<f32> {
        self.inner.known_reward(obs, next_obs)
    }
    fn field_probe(&self, grid: usize) -> Option<FieldProbe> {
        self.inner.field_probe(grid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::StreamName;

    /// The wrapper changes the actions alone: every function of the states
    /// (termination, clip, known reward, field) is the wrapped environment's.
    #[test]
    fn rescaled_forwards_every_function_of_the_states() {
        let cfg = Config::default();
        let inner = || make(&cfg, Stream::new(3, StreamName::Env)).unwrap();
        let wrapped = Rescaled {
            inner: inner(),
            high: vec![1.0; 2],
        };
        let plain = inner();
        let (s, s2) = ([1.0f32, 2.0], [1.5f32, -7.2]);
        assert!(plain.known_reward(&s, &s2).is_some());
        assert_eq!(wrapped.known_reward(&s, &s2), plain.known_reward(&s, &s2));
        assert_eq!(wrapped.is_terminal(&s2), plain.is_terminal(&s2));
        assert_eq!(wrapped.model_clip(), plain.model_clip());
        assert_eq!(wrapped.field_probe(3), plain.field_probe(3));
    }
}
