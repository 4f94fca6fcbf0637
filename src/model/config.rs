//! The models' section, `model`: the prior and variational models (read by
//! `super`) and how rsVAC's rollouts draw from them (`crate::agent::rsvac`).

use serde::{Deserialize, Serialize};

/// Prior (Eq. 12) and variational (Eq. 14, 15) models.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Hidden layer widths of the dynamics and reward MLPs. Table 1: [256, 256].
    pub hidden: Vec<usize>,
    /// Adam learning rate of all four models. Table 1: 3e-4 (reference: 1e-3).
    pub lr: f64,
    /// Minibatch drawn from D_env for each model step (reference: 128).
    pub batch_size: usize,
    /// Capacity of the model buffer D_model. Table 1: 128.
    pub model_buffer: usize,
    /// Bounds of the dynamics log σ. The paper is silent; the authors' code
    /// clamps log σ² to [−5, 1], i.e. log σ to [−2.5, 0.5], the default.
    pub dynamics_log_std_min: f64,
    pub dynamics_log_std_max: f64,
    /// Bounds of the reward log σ (reference, MuJoCo: log σ² in [−1, 2]).
    pub reward_log_std_min: f64,
    pub reward_log_std_max: f64,
    /// Initialise q_φ as a copy of p_θ (the reference copies after pretraining).
    pub variational_from_prior: bool,
    /// Where the rollouts' next states come from (a table tagged by `draw`;
    /// [`NextState`]): `gaussian` (the 2D world's default) draws s' from the
    /// learned Gaussian q_φ, `resampled` from Theorem 2's q* of the learned
    /// models, `exact` (a diagnostic) from the exact E-step's q*, `real`
    /// (the MuJoCo default, Table 2) takes real transitions from D_env.
    pub next_state: NextState,
    /// How Eq. 15's expectation over s' ~ q_d is differentiated ([`Tilt`]).
    /// Read only where dynamics are learned (every `next_state` but `real`).
    pub tilt: Tilt,
    /// Which of Eq. 11's log-ratio terms the rollouts' augmented reward keeps
    /// ([`LogRatio`]). `none` by default: App. E.1 removes them for the
    /// continuous experiments.
    pub log_ratio: LogRatio,
    /// How each kept log-ratio term of Eq. 11 is estimated ([`LogRatioEstimate`]):
    /// at the transition's own sample (`sample`), as its expectation in
    /// closed form (`kl`), or as one mean over the rollout batch (`batch_mean`).
    pub log_ratio_estimate: LogRatioEstimate,
    /// The reward models read the known termination indicator done(s') as a
    /// fourth input block: [s, a, s', done(s')] (`Models::reward_input`). The
    /// paper is silent on the models' inputs; the default (true) lets p_r fit
    /// the 2D world's exit rewards, a jump at the square's edge, which a
    /// Gaussian in [s, a, s'] smears (docs/results-2d.md). MuJoCo runs keep
    /// [s, a, s'] ([`Config::for_run`]).
    pub reward_sees_done: bool,
    /// Polyak rate of the copy of V_ψ that Eq. 15's tilt reads: 1 reads V_ψ
    /// itself (the paper, the reference); τ < 1 a slow copy, θ' ← τθ + (1 − τ)θ'
    /// after each of V_ψ's steps, as the target critics are to the critics.
    pub value_tau: f64,
    /// A trust region on q_d's steps ([`TrustRegion`]); off by default (the
    /// paper's E-step has none). Left out of a config's TOML while it is the
    /// default, so that the configs recorded before it existed are still
    /// this version's, to the byte.
    #[serde(skip_serializing_if = "TrustRegion::is_default")]
    pub trust_region: TrustRegion,
}

/// A KL trust region on the variational dynamics' steps
/// (`model.trust_region`), as MPO constrains its policy's fit (Abdolmaleki
/// et al. 2018, "Maximum a Posteriori Policy Optimisation", the M-step's
/// KL(π_old ‖ π) < ε with a Lagrange multiplier): Eq. 15 is maximised
/// subject to E_s KL(q̄_d(·|s, a) ‖ q_φ(·|s, a)) ≤ `kl`, where q̄_d is a
/// Polyak-averaged copy of q_φ (rate `tau`). The constraint enters the loss as
/// η·KL with η ≥ 0, and η follows the dual's gradient after each step:
/// η ← max(0, η + `dual_lr`·(KL − `kl`)). `kl = 0` turns it off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrustRegion {
    /// The bound ε on the batch mean of KL(q̄_d ‖ q_φ), in nats; 0: off.
    pub kl: f64,
    /// Polyak rate of q̄_d: q̄ ← τ q_φ + (1 − τ) q̄ after each step of q_φ.
    pub tau: f64,
    /// Step of the multiplier η per nat of excess KL.
    pub dual_lr: f64,
}

impl Default for TrustRegion {
    fn default() -> Self {
        TrustRegion {
            kl: 0.0,
            tau: 0.005,
            dual_lr: 10.0,
        }
    }
}

impl TrustRegion {
    fn is_default(&self) -> bool {
        *self == TrustRegion::default()
    }

    /// Whether the constraint is on.
    pub fn on(&self) -> bool {
        self.kl > 0.0
    }
}

/// Where rsVAC's rollouts take s' from (`model.next_state`): a TOML table
/// whose `draw` names the variant, e.g. `--set model.next_state.draw=resampled
/// --set model.next_state.candidates=32`, or in one value `--set
/// 'model.next_state={draw = "real"}'`. Each variant carries only its own
/// settings, so no two draws can be asked for at once.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "draw", rename_all = "lowercase", deny_unknown_fields)]
pub enum NextState {
    /// s' ~ q_φ(s'|s, π(s)): the learned Gaussian variational dynamics,
    /// p_θ(s'|s, a) and q_φ(s'|s, a) trained by Eq. 12 and 15. (Variants
    /// without settings are empty structs, so that a setting given to them
    /// is rejected by name.)
    Gaussian {},
    /// s' from Theorem 2's optimal variational dynamics with the learned
    /// models, q*(s'|s, a) ∝ p_θ(s'|s, a) exp((soft reward + γ (1 −
    /// done(s')) V_ψ(s'))/β), by resampling `candidates` moves
    /// (`model::resample_tilted`). The soft reward is p_r's (Lemma 4), or
    /// the environment's with `diagnostics.known_reward`; q_φ still trains
    /// (Eq. 15) and is what the recorded field shows. Any environment.
    Resampled {
        /// Candidate moves per draw (at least 2).
        #[serde(default = "resampled_candidates")]
        candidates: usize,
        /// Where the candidates come from.
        #[serde(default)]
        proposal: ResampledProposal,
    },
    /// A diagnostic that isolates the M-step: s' from Theorem 2's exact
    /// q*(s'|s, a) ∝ p(s'|s, a) exp((r + γ (1 − done) V*(s'))/β), V* solved
    /// on `diagnostics.exact_grid` at the start of the run, by resampling
    /// `candidates` moves of the true dynamics. The E-step's networks still
    /// train, but no rollout reads q_d. The 2D world only, fixed β, with
    /// `diagnostics.known_reward` (the exact E-step's reward is the
    /// environment's).
    Exact {
        /// Candidate moves per draw (at least 2).
        #[serde(default = "exact_candidates")]
        candidates: usize,
    },
    /// The real s' of a transition (s, a, s') from D_env, whose reward alone
    /// is drawn from q_φ(r|s, a, s'): no dynamics model is trained and V_ψ,
    /// which only Eq. 15 reads, is not fitted (Table 2 lists no dynamics
    /// network).
    Real {},
}

fn resampled_candidates() -> usize {
    16
}

fn exact_candidates() -> usize {
    64
}

fn score_function_samples() -> usize {
    8
}

impl NextState {
    /// Whether the dynamics models p_θ(s'|s, a), q_φ(s'|s, a) train.
    pub fn learns_dynamics(self) -> bool {
        self != NextState::Real {}
    }

    /// The candidates of the resampled E-step, if this is it.
    pub fn resampled(self) -> Option<(usize, ResampledProposal)> {
        match self {
            NextState::Resampled {
                candidates,
                proposal,
            } => Some((candidates, proposal)),
            _ => None,
        }
    }

    /// The candidates of the exact E-step, if this is it.
    pub fn exact(self) -> Option<usize> {
        match self {
            NextState::Exact { candidates } => Some(candidates),
            _ => None,
        }
    }
}

/// How q_d is moved towards Eq. 15's optimum (`model.tilt`, a table tagged
/// by `gradient`): Eq. 15's expectation over s' ~ q_d differentiated, or
/// its optimum fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "gradient", rename_all = "snake_case", deny_unknown_fields)]
pub enum Tilt {
    /// One reparameterised sample, the gradient flowing through p_r and V_ψ
    /// into s'.
    Reparameterised {},
    /// The score-function (likelihood-ratio) gradient from `samples` draws
    /// per state with a leave-one-out baseline: it needs no gradient of the
    /// reward, so with `diagnostics.known_reward` the tilt uses the
    /// environment's own reward, exit steps and all.
    ScoreFunction {
        /// Draws per state (at least 2).
        #[serde(default = "score_function_samples")]
        samples: usize,
    },
    /// Eq. 15's optimum q* (Theorem 2) fitted by weighted maximum
    /// likelihood, the forward projection min KL(q* ‖ q_φ) in place of
    /// Eq. 15's reverse one: `samples` candidate moves per state, weighed by
    /// self-normalised importance weights p_θ exp f / proposal
    /// (`model::tilted_candidates`), and q_φ's log-density at them ascended,
    /// as MPO fits its parametric policy to its non-parametric one
    /// (Abdolmaleki et al. 2018) and reweighted wake-sleep fits its
    /// inference network (Bornschein & Bengio 2015). The Gaussian that comes
    /// out matches q*'s first two moments, so it keeps the mass q* puts
    /// past an edge of the square, a jump that Eq. 15's reparameterised
    /// gradient cannot see (done(s') is a step). Where q* is Gaussian, both
    /// projections are q*.
    WeightedFit {
        /// Candidate moves per state (at least 2).
        #[serde(default = "weighted_fit_samples")]
        samples: usize,
        /// Where the candidates come from; by default half from q_φ itself
        /// (an adaptive importance sampler that follows q*).
        #[serde(default = "weighted_fit_proposal")]
        proposal: ResampledProposal,
    },
}

fn weighted_fit_samples() -> usize {
    16
}

fn weighted_fit_proposal() -> ResampledProposal {
    ResampledProposal::Mixture
}

impl Tilt {
    /// `weighted_fit` with its defaults: 16 candidates a state, half of
    /// them q_φ's.
    pub fn weighted_fit() -> Tilt {
        Tilt::WeightedFit {
            samples: weighted_fit_samples(),
            proposal: weighted_fit_proposal(),
        }
    }

    /// Draws of s' per state: in Eq. 15's estimate, or the fit's candidates.
    pub fn samples(self) -> usize {
        match self {
            Tilt::Reparameterised {} => 1,
            Tilt::ScoreFunction { samples } | Tilt::WeightedFit { samples, .. } => samples,
        }
    }
}

/// Which log-ratio terms of Eq. 11 the rollouts' augmented reward keeps
/// (`model.log_ratio`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LogRatio {
    /// r̂ = r: App. E.1's reward for the continuous experiments.
    #[default]
    None,
    /// Only the dynamics' −β log q_d/p_d. Where the reward is deterministic
    /// p_r's σ sits at e^(reward_log_std_min), and the per-sample ratio of a
    /// q_r that tracks p_r to within SGD noise is huge: this leaves it out.
    Dynamics,
    /// Every term the rollouts have: −β log q_d/p_d − β log q_r/p_r, or
    /// with `next_state.draw = real` (no dynamics model) −β log q_r/p_r.
    All,
}

impl LogRatio {
    /// Whether the dynamics' term is in the reward.
    pub fn dynamics(self) -> bool {
        self != LogRatio::None
    }

    /// Whether the reward model's term is in the reward.
    pub fn reward(self) -> bool {
        self == LogRatio::All
    }
}

/// How a kept log-ratio term of Eq. 11, −β log q(x)/p(x) at the rollout's
/// draw x (s' for the dynamics, r for the reward), enters r̂
/// (`model.log_ratio_estimate`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LogRatioEstimate {
    /// Each transition's own log q(x)/p(x) at its draw: Eq. 11 as written.
    #[default]
    Sample,
    /// Its expectation under q given (s, a), in closed form: KL(q(·|s, a) ‖
    /// p(·|s, a)) of the two Gaussians, the same mean as `sample` without the
    /// draw's noise. A resampled or exact draw has no closed form: its term is
    /// the draw's own estimate, as with `sample`.
    Kl,
    /// One mean of the per-sample terms over the step's rollout batch, the
    /// same constant for every transition (the authors' 2D code).
    BatchMean,
}

/// The resampled E-step's proposal (`model.next_state.proposal`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ResampledProposal {
    /// Every candidate a move of p_θ.
    #[default]
    Prior,
    /// Even candidates p_θ's moves, odd ones q_φ's (balance heuristic).
    Mixture,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            hidden: vec![256, 256],
            lr: 3e-4,
            batch_size: 128,
            model_buffer: 128,
            dynamics_log_std_min: -2.5,
            dynamics_log_std_max: 0.5,
            reward_log_std_min: -5.0,
            reward_log_std_max: 1.0,
            variational_from_prior: true,
            next_state: NextState::Gaussian {},
            tilt: Tilt::Reparameterised {},
            log_ratio: LogRatio::None,
            log_ratio_estimate: LogRatioEstimate::Sample,
            reward_sees_done: true,
            value_tau: 1.0,
            trust_region: TrustRegion::default(),
        }
    }
}

impl ModelConfig {
    /// This section's own constraints (`Config::validate` checks those that
    /// involve the agent, the environment and the diagnostics).
    pub fn validate(&self) -> Result<(), String> {
        if self.batch_size == 0 || self.model_buffer == 0 || self.hidden.is_empty() {
            return Err(
                "model.batch_size and model_buffer must be at least 1, model.hidden non-empty"
                    .into(),
            );
        }
        if self.dynamics_log_std_min >= self.dynamics_log_std_max
            || self.reward_log_std_min >= self.reward_log_std_max
        {
            return Err("model log-std bounds must satisfy min < max".into());
        }
        if self.lr <= 0.0 {
            return Err("model.lr must be > 0".into());
        }
        if self.tilt != (Tilt::Reparameterised {}) && self.tilt.samples() < 2 {
            return Err("model.tilt.samples must be at least 2 (draws per state)".into());
        }
        let candidates = self.next_state.resampled().map(|r| r.0);
        if let Some(k) = candidates.or(self.next_state.exact()).filter(|k| *k < 2) {
            return Err(format!(
                "model.next_state.candidates must be at least 2 (candidate moves per draw), got {k}"
            ));
        }
        if self.log_ratio_estimate != LogRatioEstimate::Sample && self.log_ratio == LogRatio::None {
            return Err(
                "model.log_ratio_estimate is how the kept log-ratio terms are estimated: set model.log_ratio = dynamics or all"
                    .into(),
            );
        }
        if !(self.value_tau > 0.0 && self.value_tau <= 1.0) {
            return Err(format!(
                "model.value_tau must lie in (0, 1], got {}",
                self.value_tau
            ));
        }
        let t = &self.trust_region;
        if !(t.kl >= 0.0 && t.kl.is_finite()) {
            return Err(format!(
                "model.trust_region.kl must be a finite KL ≥ 0 (nats; 0 turns it off), got {}",
                t.kl
            ));
        }
        if t.on() && !(t.tau > 0.0 && t.tau <= 1.0) {
            return Err(format!(
                "model.trust_region.tau must lie in (0, 1], got {}",
                t.tau
            ));
        }
        if t.on() && !(t.dual_lr > 0.0 && t.dual_lr.is_finite()) {
            return Err(format!(
                "model.trust_region.dual_lr must be > 0, got {}",
                t.dual_lr
            ));
        }
        Ok(())
    }
}
