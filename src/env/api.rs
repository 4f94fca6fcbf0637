//! What every environment is to the run loop: the [`Env`] trait, what a
//! step gives back, and what an evaluation's visited transitions are.

use crate::pb::ExitRegion;
use crate::state::Stateful;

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

/// An environment. Its [`Stateful`] part is its state between two steps
/// (the simulator's, the episode's step count, its noise stream), for a
/// snapshot.
pub trait Env: Stateful + Send + Sync {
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
