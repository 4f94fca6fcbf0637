//! The run loop (Algorithm 1's outer loop, App. F), one code path for every
//! agent, for live training and for replay: it pulls real transitions from a
//! [`Source`] and pushes [`Event`]s to a [`Sink`] (docs/architecture.md,
//! "Data flow").
//!
//! Per environment step: the agent proposes an action (uniformly random for
//! the first `schedule.start_steps` steps), the source applies it, the
//! transition is recorded and given to the agent, and after the warm-up the
//! agent runs one training step (`crate::agent`). Every `eval.every` steps
//! the deterministic policy is evaluated on an environment of its own
//! (`crate::evaluation`) — with, for agents that learn a reward model and
//! `recording.reward_field_bins > 0`, the reward field over the states the
//! evaluation visited —, every `recording.field_every` steps the agent's
//! learned dynamics field is recorded (if it has one), and every
//! `recording.checkpoint_every` steps, and at the end, a checkpoint hashes
//! every network.
//!
//! Every random draw comes from a named stream (src/rng.rs) in a fixed order;
//! the actions' from the policy stream, which this loop owns. Evaluation uses
//! its own environment and stream and a deterministic policy, so it never
//! perturbs training, and replay re-runs it like any other part.

use std::sync::Arc;

use anyhow::Context as _;
use candle_core::Tensor;

use crate::agent::{self, Agent, StepTimes};
use crate::config::Config;
use crate::env;
use crate::event::Event;
use crate::pb;
use crate::recording::FORMAT_VERSION;
use crate::rng::{Stream, StreamName};
use crate::sink::{Outbox, Sink};
use crate::source::Source;

/// What a finished run did.
#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    pub steps: u64,
    pub episodes: u64,
    pub updates: u64,
    pub checkpoints: u64,
    pub last_eval: Option<pb::Evaluation>,
}

pub struct Trainer {
    cfg: Config,
    agent: Box<dyn Agent>,
    eval_env: Option<Box<dyn env::Env>>,
    /// Every action the agent takes in the real environment draws from it.
    rng_policy: Stream,
    ds: usize,
    da: usize,
    /// Stop after this many steps (a prefix replay, `rsvac replay --until`).
    stop_after: Option<u64>,
}

impl Trainer {
    /// Builds the agent `cfg.agent` names, its networks from the `init`
    /// stream. `evaluate` gives the trainer its own evaluation environment.
    pub fn new(cfg: &Config, evaluate: bool) -> anyhow::Result<Trainer> {
        cfg.validate()?;
        crate::nn::gemm::select(cfg.schedule.kernels);
        let seed = cfg.seed;
        // The agent's copy of the environment is never stepped: it supplies
        // the termination function and the field grid, so its stream is
        // irrelevant.
        let probe = env::make(cfg, Stream::new(seed, StreamName::EvalEnv))?;
        let (ds, da) = (probe.obs_dim(), probe.action_dim());
        let agent = agent::make(cfg, probe)?;
        let eval_env = match evaluate {
            true => Some(env::make(cfg, Stream::new(seed, StreamName::EvalEnv))?),
            false => None,
        };
        Ok(Trainer {
            cfg: cfg.clone(),
            agent,
            eval_env,
            rng_policy: Stream::new(seed, StreamName::Policy),
            ds,
            da,
            stop_after: None,
        })
    }

    /// The run header: everything replay needs to rebuild this run.
    pub fn header(&self, source: Option<pb::Provenance>) -> pb::RunHeader {
        pb::RunHeader {
            format_version: FORMAT_VERSION,
            crate_version: env!("CARGO_PKG_VERSION").into(),
            git_commit: env!("RSVAC_GIT_COMMIT").into(),
            env: self.cfg.env.name.clone(),
            agent: self.cfg.agent.as_str().into(),
            seed: self.cfg.seed,
            beta: self.cfg.beta,
            total_steps: self.cfg.steps,
            config_toml: self.cfg.to_toml(),
            rollout_every: self.cfg.recording.rollout_every,
            source,
            obs_dim: self.ds as u32,
            action_dim: self.da as u32,
        }
    }

    /// Ends [`Trainer::run`] after the first `steps` steps (if fewer than the
    /// config's), with everything those steps emit and no end-of-run message:
    /// the prefix a verifying replay checks (`rsvac replay --until`).
    pub fn stop_after(&mut self, steps: u64) {
        self.stop_after = Some(steps);
    }

    /// Where the training steps' time went so far, for agents that keep it.
    pub fn times(&self) -> Option<&StepTimes> {
        self.agent.times()
    }

    /// Runs `cfg.steps` environment steps, emitting events (the header first).
    pub fn run(
        &mut self,
        source: &mut dyn Source,
        sink: &mut dyn Sink,
        header: pb::RunHeader,
    ) -> anyhow::Result<RunSummary> {
        let mut out = Outbox::new(sink);
        out.emit(Event::Header(header))?;
        let mut summary = RunSummary::default();
        let mut obs = source.reset()?;
        let (mut episode, mut t, mut ep_return) = (0u64, 0u32, 0.0f64);
        let cfg = self.cfg.clone();
        let end = self.stop_after.map_or(cfg.steps, |n| n.min(cfg.steps));
        for step in 0..end {
            let obs32: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
            let proposed = if step < cfg.schedule.start_steps {
                self.agent.random_action(&mut self.rng_policy)
            } else {
                self.agent.explore(&obs32, &mut self.rng_policy)?
            };
            let (r, action) = source.step(step, &proposed)?;
            let next32: Vec<f32> = r.next_obs.iter().map(|&x| x as f32).collect();
            ep_return += r.reward;
            out.emit(Event::Transition(pb::Transition {
                step,
                episode,
                t,
                obs: obs.clone(),
                action: action.clone(),
                reward: r.reward,
                next_obs: r.next_obs.clone(),
                terminated: r.terminated,
                truncated: r.truncated,
                info: Some(pb::Info {
                    x_position: r.info.x_position,
                    in_risky_region: r.info.in_risky_region,
                    exit_region: r.info.exit_region as i32,
                }),
            }))?;
            // Truncation is not termination: a timed-out s' is bootstrapped.
            self.agent
                .observe(&obs32, &action, r.reward as f32, &next32, r.terminated);
            t += 1;

            if step >= cfg.schedule.start_steps {
                self.agent.train_step(step, &mut out)?;
            }

            if r.terminated || r.truncated {
                out.emit(Event::Episode(pb::Episode {
                    step,
                    episode,
                    length: t,
                    episode_return: ep_return,
                    exit_region: r.info.exit_region as i32,
                    truncated: r.truncated,
                }))?;
                if step >= cfg.schedule.start_steps {
                    self.agent.end_episode(step, r.truncated, &mut out)?;
                }
                episode += 1;
                t = 0;
                ep_return = 0.0;
                if step + 1 < cfg.steps {
                    obs = source.reset()?;
                }
            } else {
                obs = r.next_obs;
            }

            let done = step + 1;
            let every = |n: u64| n > 0 && done.is_multiple_of(n);
            if let Some(env) = self.eval_env.as_mut()
                && every(cfg.eval.every)
            {
                let bins = cfg.recording.reward_field_bins;
                let keep = bins > 0 && cfg.agent.learns_model();
                let (e, visited) =
                    crate::evaluation::evaluate(&mut **env, &*self.agent, &cfg, step, keep)?;
                out.emit(Event::Eval(e.clone()))?;
                summary.last_eval = Some(e);
                if keep && let Some(f) = self.agent.reward_field(step, &visited, bins)? {
                    out.emit(Event::RewardField(f))?;
                }
            }
            if every(cfg.recording.field_every)
                && let Some(f) = self.agent.field(step)?
            {
                out.emit(Event::Field(f))?;
            }
            let last = done == cfg.steps;
            if every(cfg.recording.checkpoint_every) || last {
                let weights = last || cfg.recording.weights_every_checkpoint;
                // The checkpoint hashes every network: what the agent left
                // running (rsVAC's V_ψ step) must be done.
                self.agent.settle(&mut out)?;
                let (c, w) = self.checkpoint(step, weights)?;
                out.emit(Event::Checkpoint(c, w))?;
                summary.checkpoints += 1;
            }
        }
        summary.steps = end;
        summary.episodes = episode;
        summary.updates = self.agent.updates();
        self.agent.settle(&mut out)?;
        if end < cfg.steps {
            return Ok(summary);
        }
        out.emit(Event::End(pb::RunEnd {
            steps: summary.steps,
            episodes: summary.episodes,
            updates: summary.updates,
        }))?;
        Ok(summary)
    }

    /// Parameter hashes of every network; with `weights`, also the safetensors bytes.
    pub fn checkpoint(
        &self,
        step: u64,
        weights: bool,
    ) -> anyhow::Result<(pb::Checkpoint, Option<Arc<Vec<u8>>>)> {
        let mut networks = Vec::new();
        for net in self.agent.nets() {
            networks.push(pb::NetworkHash {
                name: net.name().into(),
                sha256: net.hash()?,
                parameters: net.parameter_count() as u64,
            });
        }
        let (attachment, bytes) = if weights {
            let tensors: Vec<(String, Tensor)> =
                self.agent.nets().iter().flat_map(|n| n.tensors()).collect();
            let bytes =
                safetensors::serialize(tensors, None).context("cannot serialise the weights")?;
            (
                format!("weights-{step:09}.safetensors"),
                Some(Arc::new(bytes)),
            )
        } else {
            (String::new(), None)
        };
        Ok((
            pb::Checkpoint {
                step,
                networks,
                attachment,
            },
            bytes,
        ))
    }
}
