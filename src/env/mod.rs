//! Gymnasium-shaped environments (docs/architecture.md, "Data flow").
//!
//! `reset()` gives an observation; `step(action)` gives the next observation,
//! reward, `terminated`, `truncated` and an [`Info`] record. Every environment
//! owns its seeded random stream.

#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod stochastic2d;

use crate::config::Config;
use crate::pb::ExitRegion;
use crate::rng::Stream;

/// Facts recorded with every transition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Info {
    pub x_position: f64,
    pub in_risky_region: bool,
    pub exit_region: ExitRegion,
}

/// The result of one `step`.
#[derive(Debug, Clone, PartialEq)]
pub struct StepResult {
    pub next_obs: Vec<f64>,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    pub info: Info,
}

/// A grid of states and probe actions on which the dynamics field is drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldProbe {
    /// Row-major states, `obs_dim` values each.
    pub states: Vec<f32>,
    /// Row-major actions, `action_dim` values each.
    pub actions: Vec<f32>,
    pub action_names: Vec<String>,
}

/// The transitions an evaluation's episodes visited, row-major, with each
/// post-step x-position and whether it lay in the risky region: what the
/// reward field is computed on (`Agent::reward_field`, src/agent/common/mod.rs).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Visited {
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub x: Vec<f64>,
    pub risky: Vec<bool>,
}

impl Visited {
    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}

pub trait Env: Send + Sync {
    fn obs_dim(&self) -> usize;
    fn action_dim(&self) -> usize;
    fn reset(&mut self) -> Vec<f64>;
    fn step(&mut self, action: &[f32]) -> StepResult;
    /// The known termination function, used to end model rollouts (as MBPO
    /// does): true when `next_obs` is a terminal state.
    fn is_terminal(&self, next_obs: &[f32]) -> bool;
    /// Whether the model transition `obs → next_obs` ends the episode: by
    /// default where it lands ([`Env::is_terminal`]); an environment whose
    /// episodes end on the step after leaving (the 2D world's `exit =
    /// next_step`) says so from `obs`.
    fn ends(&self, _obs: &[f32], next_obs: &[f32]) -> bool {
        self.is_terminal(next_obs)
    }
    /// Model next states are clipped to [−c, c] per coordinate, if set.
    fn model_clip(&self) -> Option<f32> {
        None
    }
    /// The environment's reward for a model transition `obs → next_obs`, if
    /// it is a function of the two states (`diagnostics.known_reward`).
    fn known_reward(&self, _obs: &[f32], _next_obs: &[f32]) -> Option<f32> {
        None
    }
    /// Where to draw the dynamics field (Fig. 7), if the environment has one.
    fn field_probe(&self, grid: usize) -> Option<FieldProbe>;
}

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
