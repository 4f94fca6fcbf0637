//! The configuration tree: every tunable of a run, with the paper's settings as
//! defaults (App. E.2, Table 1 for the 2D world).
//!
//! The same tree is read from TOML (`--config FILE.toml`), patched by flags
//! (`--beta`, `--seed`, `--steps`, and `--set section.key=value` for any field),
//! validated once, and written into the run header, from which `rsvac replay`
//! rebuilds the run. Unknown keys are rejected so a typo never passes silently.

use serde::{Deserialize, Serialize};

use crate::beta::Beta;
/// `schedule.kernels`: the gemm micro-kernels, which `src/nn/gemm.rs` owns.
pub use crate::nn::gemm::Kernels;

/// Errors of reading, patching and validating a configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot parse config: {0}")]
    Parse(String),
    #[error("bad override {0:?}: expected KEY=VALUE, e.g. sac.lr=0.001")]
    OverrideSyntax(String),
    #[error("bad override {key:?}: {reason}")]
    Override { key: String, reason: String },
    #[error("invalid config: {0}")]
    Invalid(String),
}

/// The environments rsvac knows, by their command-line names.
pub const ENVS: &[&str] = &[
    "stochastic2d",
    "inverted-pendulum",
    "half-cheetah",
    "swimmer",
    "ant",
];
/// The risky MuJoCo environments of §6.3 (the `mujoco` cargo feature).
pub const MUJOCO_ENVS: &[&str] = &["inverted-pendulum", "half-cheetah", "swimmer", "ant"];
/// The agent a run trains, by its command-line name (`--agent`, `agent`;
/// `crate::agent::make` builds it). A name that is none of these does not
/// parse.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
pub enum AgentKind {
    /// rsVAC with SAC as its actor-critic (§4.2, App. E).
    #[default]
    #[serde(rename = "rsvac-sac")]
    #[value(name = "rsvac-sac")]
    RsvacSac,
    /// rsVAC with TD3 as its actor-critic (§6.3, Table 2): the `td3` section.
    #[serde(rename = "rsvac-td3")]
    #[value(name = "rsvac-td3")]
    RsvacTd3,
    /// TD3 (Fujimoto et al. 2018), risk-neutral: the `td3` section.
    #[serde(rename = "td3")]
    #[value(name = "td3")]
    Td3,
    /// SAC on the real transitions, risk-neutral: the `sac` section.
    #[serde(rename = "sac")]
    #[value(name = "sac")]
    SacNets,
    /// MVPI on TD3 (Zhang et al. 2021), mean-variance: the `mvpi` and `td3`
    /// sections.
    #[serde(rename = "mvpi-td3")]
    #[value(name = "mvpi-td3")]
    MvpiTd3,
    /// Exponential TD on TD3 (Noorani et al. 2023), entropic: the `exptd`
    /// and `td3` sections.
    #[serde(rename = "exptd-td3")]
    #[value(name = "exptd-td3")]
    ExptdTd3,
    /// Mean–Gini deviation on PPO (Luo et al. 2023), on-policy: the `mg`
    /// section.
    #[serde(rename = "mg")]
    #[value(name = "mg")]
    Mg,
}

impl AgentKind {
    pub const ALL: [AgentKind; 7] = [
        AgentKind::RsvacSac,
        AgentKind::RsvacTd3,
        AgentKind::Td3,
        AgentKind::SacNets,
        AgentKind::MvpiTd3,
        AgentKind::ExptdTd3,
        AgentKind::Mg,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            AgentKind::RsvacSac => "rsvac-sac",
            AgentKind::RsvacTd3 => "rsvac-td3",
            AgentKind::Td3 => "td3",
            AgentKind::SacNets => "sac",
            AgentKind::MvpiTd3 => "mvpi-td3",
            AgentKind::ExptdTd3 => "exptd-td3",
            AgentKind::Mg => "mg",
        }
    }

    /// Whether the agent optimises the entropic risk (reads β).
    pub fn risk_sensitive(self) -> bool {
        matches!(self, AgentKind::RsvacSac | AgentKind::RsvacTd3)
    }

    /// Whether it learns models and fills the metrics' model, β, KL, rollout
    /// and V_ψ fields.
    pub fn learns_model(self) -> bool {
        self.risk_sensitive()
    }

    /// Whether it is one of §6.3's risk-sensitive baselines, with a risk
    /// parameter of its own (`Config::risk`) in place of rsVAC's β.
    pub fn baseline(self) -> bool {
        matches!(
            self,
            AgentKind::MvpiTd3 | AgentKind::ExptdTd3 | AgentKind::Mg
        )
    }

    /// The symbol of the risk parameter it reads: β (rsVAC's Eq. 1, and
    /// expTD's in exp(βG)), λ (MVPI's variance weight); none for TD3 and SAC.
    pub fn risk_symbol(self) -> Option<&'static str> {
        match self {
            AgentKind::RsvacSac | AgentKind::RsvacTd3 | AgentKind::ExptdTd3 => Some("β"),
            AgentKind::MvpiTd3 | AgentKind::Mg => Some("λ"),
            AgentKind::Td3 | AgentKind::SacNets => None,
        }
    }

    /// Whether its policy is stochastic, with an entropy temperature α (SAC).
    pub fn has_entropy(self) -> bool {
        matches!(self, AgentKind::RsvacSac | AgentKind::SacNets)
    }

    /// The agent a recording's header names.
    pub fn from_name(name: &str) -> Option<AgentKind> {
        AgentKind::ALL.into_iter().find(|a| a.as_str() == name)
    }
}

impl std::fmt::Display for AgentKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Run seed; every random stream is derived from it (src/rng.rs).
    pub seed: u64,
    /// Total real environment steps, warm-up included. Reference code: 61,000.
    pub steps: u64,
    /// The agent to train.
    pub agent: AgentKind,
    /// Risk parameter β of Eq. 1: > 0 risk-seeking, < 0 risk-averse, never 0.
    /// With `dual_beta.enabled` this is the initial value.
    pub beta: f64,
    pub env: EnvConfig,
    pub schedule: ScheduleConfig,
    pub model: ModelConfig,
    /// Diagnostic switches, apart from the method's own settings.
    pub diagnostics: DiagnosticsConfig,
    pub sac: SacConfig,
    pub td3: Td3Config,
    pub mvpi: MvpiConfig,
    pub exptd: ExptdConfig,
    pub mg: MgConfig,
    pub dual_beta: DualBetaConfig,
    pub eval: EvalConfig,
    pub recording: RecordingConfig,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            seed: 0,
            steps: 60_000,
            agent: AgentKind::RsvacSac,
            beta: -3.0,
            env: EnvConfig::default(),
            schedule: ScheduleConfig::default(),
            model: ModelConfig::default(),
            diagnostics: DiagnosticsConfig::default(),
            sac: SacConfig::default(),
            td3: Td3Config::default(),
            mvpi: MvpiConfig::default(),
            exptd: ExptdConfig::default(),
            mg: MgConfig::default(),
            dual_beta: DualBetaConfig::default(),
            eval: EvalConfig::default(),
            recording: RecordingConfig::default(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvConfig {
    /// Environment name, one of [`ENVS`].
    pub name: String,
    /// Episode cap in steps (truncation). The paper is silent; the reference uses 1000.
    /// Gymnasium's TimeLimit for the MuJoCo environments is also 1000 (the
    /// authors' MuJoCo runs reset at 500).
    pub max_episode_steps: u32,
    pub stochastic2d: Stochastic2dConfig,
    pub mujoco: MujocoConfig,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            name: "stochastic2d".into(),
            max_episode_steps: 1000,
            stochastic2d: Stochastic2dConfig::default(),
            mujoco: MujocoConfig::default(),
        }
    }
}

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
    /// The risky region of environment `name` (one of [`MUJOCO_ENVS`]).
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

/// The stochastic continuous 2D world of §6.2.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Stochastic2dConfig {
    /// Half side of the square |x|, |y| ≤ half_width. Paper: 7.
    pub half_width: f64,
    /// Standard deviation of the per-axis move noise. Paper: 0.5.
    pub noise_std: f64,
    /// Reward of every step. Paper: −0.1.
    pub step_reward: f64,
    /// Bonus per unit |x| when leaving through the bottom edge. Paper: 100/7.
    pub bottom_reward_per_x: f64,
    /// Bonus for leaving through the left or right side. Paper: −100.
    pub side_reward: f64,
    /// Bonus for leaving through the top; the paper is silent, the reference uses −100.
    pub top_reward: f64,
    /// Std of Gaussian noise on the start state. The paper starts the agent
    /// "in the middle"; the default 0.1 (the authors' code) is the middle to
    /// within a fifth of one step's noise, and 0 is exactly the centre.
    pub start_noise_std: f64,
    /// Model next states are clipped to |x|, |y| ≤ this (the reference: 8), so
    /// the variational dynamics cannot send the learned reward model and
    /// value critic far outside the data they were fitted on.
    pub model_clip: f64,
    /// What an action is: `direction` (§6.2: a unit vector, ‖a‖ = 1; the
    /// actor's heading angle) or `box` (the authors' 2D code: a ∈ [−1, 1]²
    /// clipped per coordinate, steps up to √2 long, a tanh-squashed Gaussian actor).
    pub action: ActionKind2d,
    /// When an exit ends the episode and pays (`Exit2d`): `crossing`, the
    /// move that leaves the square; `next_step` (the authors' 2D code), the
    /// step after it, whose start state lies outside.
    pub exit: Exit2d,
}

/// When the 2D world's exits end the episode (`env.stochastic2d.exit`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Exit2d {
    /// The move that leaves the square ends the episode and pays the edge's
    /// bonus at the crossing point: reward and termination are functions of
    /// the move s → s'.
    #[default]
    Crossing,
    /// The move that leaves is an ordinary step; the next one, from the state
    /// outside, ends the episode and pays that state's bonus (a side if
    /// |x| > 7, else the top if y > 7, else the bottom's 100|x|/7): reward and
    /// termination are functions of the start state alone, as in the
    /// authors' 2D code, so that a learned reward model need only learn r(s)
    /// and the exits' value is V_ψ's at the states outside, where real
    /// transitions start.
    NextStep,
}

/// The 2D world's action (`env.stochastic2d.action`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ActionKind2d {
    /// A unit direction (§6.2).
    #[default]
    Direction,
    /// A vector in [−1, 1]², clipped per coordinate.
    Box,
}

impl Default for Stochastic2dConfig {
    fn default() -> Self {
        Stochastic2dConfig {
            half_width: 7.0,
            noise_std: 0.5,
            step_reward: -0.1,
            bottom_reward_per_x: 100.0 / 7.0,
            side_reward: -100.0,
            top_reward: -100.0,
            start_noise_std: 0.1,
            model_clip: 8.0,
            action: ActionKind2d::Direction,
            exit: Exit2d::Crossing,
        }
    }
}

/// Table 1, "Schedule details".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScheduleConfig {
    /// Environment steps with uniformly random actions before training. Table 1: 5000.
    pub start_steps: u64,
    /// Model optimisation every this many env steps. Table 1: 1.
    pub model_every: u64,
    /// Branched rollouts generated per model optimisation. Table 1: 128.
    pub rollouts: usize,
    /// Rollout length. Table 1: 1 (longer rollouts are not implemented; must be 1).
    pub rollout_length: u32,
    /// Actor-critic updates per env step (K in Algorithm 1).
    pub updates_per_step: u32,
    /// Run the E-step on a second thread while the critic and actor update,
    /// and TD3's second critic beside its first.
    /// An execution detail: results are bit-identical either way.
    pub parallel: bool,
    /// The gemm micro-kernels of the dense layers (`crate::nn::gemm`):
    /// `native` (default) runs the widest this CPU has, AVX-512 where present,
    /// and its recordings replay bit for bit where the same kernels run;
    /// `portable` runs gemm's AVX2+FMA kernels on every x86-64 CPU that has
    /// them, so that its recordings replay bit for bit on any such CPU (on an
    /// AVX2 CPU the two are the same bits).
    pub kernels: Kernels,
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        ScheduleConfig {
            start_steps: 5000,
            model_every: 1,
            rollouts: 128,
            rollout_length: 1,
            updates_per_step: 1,
            parallel: true,
            kernels: Kernels::Native,
        }
    }
}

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
    /// Capacity of the real experience buffer D_env. Table 1: 1e6.
    pub env_buffer: usize,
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

/// How Eq. 15's expectation over s' ~ q_d is differentiated (`model.tilt`, a
/// table tagged by `gradient`).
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
}

impl Tilt {
    /// Draws of s' per state in Eq. 15's estimate.
    pub fn samples(self) -> usize {
        match self {
            Tilt::Reparameterised {} => 1,
            Tilt::ScoreFunction { samples } => samples,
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
            env_buffer: 1_000_000,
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
        }
    }
}

/// The SAC actor-critic of the M-step (Eq. 16, 17) and the separate value
/// critic V_ψ of App. E.1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Hidden layer widths of actor, critics and V. Table 1: [256, 256].
    pub hidden: Vec<usize>,
    /// Adam learning rate. Table 1: 3e-4.
    pub lr: f64,
    /// Discount γ. Table 1: 0.9.
    pub gamma: f64,
    /// Polyak factor τ of the target critics. Table 1: 0.005.
    pub tau: f64,
    /// Minibatch from D_model (reference: 128, i.e. the whole model buffer).
    pub batch_size: usize,
    /// Entropy temperature α (reference: 0.2, fixed).
    pub alpha: f64,
    /// Tune α towards `target_entropy` (SAC v2) instead of keeping it fixed.
    pub alpha_auto: bool,
    /// Target entropy for `alpha_auto`; the usual −|A| of the Gaussian.
    pub target_entropy: f64,
    /// Bounds of the actor's log σ (SAC: [−20, 2]; the heading policy of the 2D
    /// world is an angle, so its σ is kept below ~1.6 rad).
    pub log_std_min: f64,
    pub log_std_max: f64,
    /// How the actor's raw output is held in [log_std_min, log_std_max]:
    /// `clamp` (pranz24's SAC, the reference) cuts it, so an output past a
    /// bound gets no gradient and stays there; `tanh` (CleanRL, Spinning Up)
    /// maps it smoothly, lo + (hi − lo)(tanh(raw) + 1)/2, so it always has one.
    pub log_std_bound: LogStdBound,
    /// The density log π of the 2D world's heading policy (`crate::agent::actor`):
    /// `wrapped`, the density of the heading on the circle (the wrapped normal),
    /// whose entropy is bounded by log 2π; or `line`, the Gaussian density of
    /// the unwrapped angle, whose entropy grows with log σ without bound.
    pub heading_density: HeadingDensity,
    /// Combine the twin critics by their minimum (clipped double Q, as SAC
    /// does) in the critic's target, the actor's objective and V_ψ's target;
    /// false takes their mean instead, which removes the minimum's downward bias.
    pub twin_min: bool,
    /// Polyak rate of the copy of V_ψ that Eq. 15's tilt reads: 1 reads V_ψ
    /// itself (the paper, the reference); τ < 1 a slow copy, θ' ← τθ + (1 − τ)θ'
    /// after each of V_ψ's steps, as the target critics are to the critics.
    pub value_tau: f64,
    /// Clip the critic's target y (Eq. 16) to [−c, c]; 0 clips nothing. The
    /// paper is silent; the default 100 is the authors' 2D code's clip
    /// (docs/results-2d.md, "Fig. 5 at the authors' β = ±1"). MuJoCo runs
    /// clip nothing ([`Config::for_run`]).
    pub target_clip: f64,
    /// Step the actor before the critic in each update, so that Eq. 17 reads
    /// the critic before its step (the authors' code, the default); false
    /// steps the critic first (pranz24's SAC, Haarnoja et al.; MuJoCo runs,
    /// [`Config::for_run`]).
    pub actor_first: bool,
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            hidden: vec![256, 256],
            lr: 3e-4,
            gamma: 0.9,
            tau: 0.005,
            batch_size: 128,
            alpha: 0.2,
            alpha_auto: false,
            target_entropy: -1.0,
            log_std_min: -5.0,
            log_std_max: 0.5,
            log_std_bound: LogStdBound::Tanh,
            heading_density: HeadingDensity::Wrapped,
            twin_min: true,
            value_tau: 1.0,
            target_clip: 100.0,
            actor_first: true,
        }
    }
}

/// TD3 (Fujimoto et al. 2018, App. E.3's settings): twin critics, delayed
/// policy updates, target-policy smoothing (`crate::agent::td3`). Its replay
/// buffer is D_env, of `model.env_buffer` transitions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Td3Config {
    /// Hidden layer widths of the actor and both critics. Table 2: [256, 256].
    pub hidden: Vec<usize>,
    /// Adam learning rate of the actor and the critics. Table 2: 3e-4.
    pub lr: f64,
    /// Discount γ. Table 2: 0.99.
    pub gamma: f64,
    /// Polyak factor τ of the target networks. Table 2: 0.005.
    pub tau: f64,
    /// Minibatch from D_env per update (Fujimoto et al.: 256).
    pub batch_size: usize,
    /// The actor and the target networks step every this many critic updates.
    pub policy_delay: u32,
    /// σ of the Gaussian exploration noise on the normalised action.
    pub exploration_noise: f64,
    /// σ of the target-policy smoothing noise on the normalised action...
    pub target_noise: f64,
    /// ...which is clipped to ±this.
    pub noise_clip: f64,
}

impl Default for Td3Config {
    fn default() -> Self {
        Td3Config {
            hidden: vec![256, 256],
            lr: 3e-4,
            gamma: 0.99,
            tau: 0.005,
            batch_size: 256,
            policy_delay: 2,
            exploration_noise: 0.1,
            target_noise: 0.2,
            noise_clip: 0.5,
        }
    }
}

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
    /// β of exp(βG), whichever convention `risk` is written in.
    pub fn beta(&self) -> f64 {
        match self.convention {
            RiskConvention::Inverse => 1.0 / self.risk,
            RiskConvention::Direct => self.risk,
        }
    }
}

/// MG (Luo, Liu, Poupart and Pan 2023, `crate::agent::mg`): PPO on the
/// mean–Gini objective E[G] − λ·D[G] of the episode return G, on-policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MgConfig {
    /// λ, the Gini deviation's weight; 0 is PPO. Up to 1 the objective is
    /// monotone in first-order stochastic dominance (docs/baselines.md).
    pub lambda: f64,
    /// Whole episodes per update (§6.3: 10); at least 2 for a deviation.
    pub episodes_per_update: usize,
    /// Passes over each batch of episodes.
    pub epochs: usize,
    /// Transitions per PPO minibatch.
    pub minibatch: usize,
    /// PPO's ratio clip ε.
    pub clip: f64,
    /// Adam learning rate of the policy and the value network. Table 2: 3e-4.
    pub lr: f64,
    /// Discount γ of the advantages (the Gini term reads undiscounted returns).
    pub gamma: f64,
    /// GAE's λ.
    pub gae_lambda: f64,
    /// Hidden layer widths of the policy and the value network. Table 2: [256, 256].
    pub hidden: Vec<usize>,
    /// Bounds of the policy's log σ.
    pub log_std_min: f64,
    pub log_std_max: f64,
}

impl Default for MgConfig {
    fn default() -> Self {
        MgConfig {
            lambda: 1.0,
            episodes_per_update: 10,
            epochs: 10,
            minibatch: 64,
            clip: 0.2,
            lr: 3e-4,
            gamma: 0.99,
            gae_lambda: 0.95,
            hidden: vec![256, 256],
            log_std_min: -5.0,
            log_std_max: 2.0,
        }
    }
}

/// The largest `sac.log_std_max` a config may set (σ = e^5 ≈ 148).
pub const SAC_LOG_STD_CAP: f64 = 5.0;

/// Fields added since recording format v1 whose default changed the
/// arithmetic, with the value the code before them ran: (section, key, value).
/// The value is a TOML literal (`"clamp"`, `0.0`, `false`).
pub const RECORDED_BEFORE: &[(&str, &str, &str)] = &[
    ("sac", "log_std_bound", "\"clamp\""),
    ("sac", "heading_density", "\"line\""),
    ("sac", "target_clip", "0.0"),
    ("sac", "actor_first", "false"),
    ("model", "reward_sees_done", "false"),
];

/// A [`RECORDED_BEFORE`] value as TOML.
fn recorded_literal(literal: &str) -> toml::Value {
    let mut t: toml::Table =
        toml::from_str(&format!("v = {literal}")).expect("RECORDED_BEFORE holds TOML literals");
    t.remove("v").expect("the literal was parsed under `v`")
}

/// Fields that recordings may hold but this version no longer has, because
/// nothing ever read them (they changed no arithmetic): dropped when a
/// recorded config is read, so that those recordings still replay.
/// `schedule.epoch_steps` was Table 1's epoch; its evaluations and fields are
/// `eval.every` and `recording.field_every`.
pub const RECORDED_REMOVED: &[(&str, &str)] = &[("schedule", "epoch_steps")];

/// How the actor's log σ is bounded (`sac.log_std_bound`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogStdBound {
    /// min(max(raw, lo), hi): no gradient past either bound.
    Clamp,
    /// lo + (hi − lo)(tanh(raw) + 1)/2: a gradient everywhere.
    Tanh,
}

/// The density of the heading policy's actions (`sac.heading_density`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HeadingDensity {
    /// The wrapped normal: the density of the heading on the circle.
    Wrapped,
    /// The Gaussian density of the unwrapped angle on the line.
    Line,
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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// Evaluate every this many env steps (0 = never). Paper: once per epoch.
    pub every: u64,
    /// Episodes per evaluation. Paper: 20.
    pub episodes: u32,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            every: 1000,
            episodes: 20,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordingConfig {
    /// Record one rollout batch every this many training steps (1 = every rollout).
    pub rollout_every: u64,
    /// Record the dynamics field every this many env steps (0 = never).
    pub field_every: u64,
    /// Grid points per axis of the dynamics field (Fig. 7).
    pub field_grid: usize,
    /// Bins of x of the reward field recorded with every evaluation, for
    /// agents that learn a reward model (0 = none; `pb::RewardField`).
    pub reward_field_bins: usize,
    /// Checkpoint (parameter hashes) every this many env steps, and at the end.
    pub checkpoint_every: u64,
    /// Attach the weights (safetensors) to every checkpoint, not only the last.
    pub weights_every_checkpoint: bool,
    /// Close the current MCAP chunk at the first episode end after this many
    /// steps since the last flush...
    pub flush_min_steps: u64,
    /// ...and in any case after this many steps: a crash loses at most this much.
    pub flush_max_steps: u64,
    /// Record the visited states of this many evaluation episodes (Fig. 4;
    /// environments with a 2D state only).
    pub eval_paths: u32,
    /// Record the observations of this many evaluation episodes on the other
    /// environments (MuJoCo: the body drawn in Rerun from their qpos).
    pub eval_paths_mujoco: u32,
}

impl Default for RecordingConfig {
    fn default() -> Self {
        RecordingConfig {
            rollout_every: 1,
            field_every: 1000,
            field_grid: 11,
            reward_field_bins: 0,
            checkpoint_every: 10_000,
            weights_every_checkpoint: false,
            flush_min_steps: 100,
            flush_max_steps: 1000,
            eval_paths: 10,
            eval_paths_mujoco: 0,
        }
    }
}

impl Config {
    /// The defaults on environment `name`: Table 1's in the 2D world (the
    /// [`Default`]), Table 2's on the risky MuJoCo tasks, where they differ:
    /// γ = 0.99, 256 rollouts into a D_model of 256, SAC's batch of 256 and
    /// its usual log σ bounds [−20, 2] with the target entropy −|A|,
    /// evaluations every 10⁴ steps (§6.3), no dynamics field (the field is
    /// drawn on the 2D world's plane) but a reward field over x with each
    /// evaluation, and one rollout batch in ten recorded.
    pub fn for_env(name: &str) -> Config {
        Config::for_run(name, AgentKind::default())
    }

    /// [`Config::for_env`] for `agent`; rsVAC on MuJoCo also as Table 2 and
    /// the authors' MuJoCo code run it: the critics train on real next states
    /// (`model.next_state = real`), β starts at −1, and −8 for rsVAC-TD3 on
    /// InvertedPendulum.
    pub fn for_run(name: &str, agent: AgentKind) -> Config {
        let mut c = Config::default();
        c.env.name = name.to_string();
        c.agent = agent;
        // PPO acts with its own policy from the first step: no warm-up.
        if agent == AgentKind::Mg {
            c.schedule.start_steps = 0;
        }
        if MUJOCO_ENVS.contains(&name) {
            c.model.next_state = NextState::Real {};
            c.beta = match (name, agent) {
                ("inverted-pendulum", AgentKind::RsvacTd3) => -8.0,
                _ => -1.0,
            };
            c.sac.gamma = 0.99;
            c.sac.batch_size = 256;
            c.sac.log_std_min = -20.0;
            c.sac.log_std_max = 2.0;
            c.sac.target_entropy = -(mujoco_action_dim(name) as f64);
            // The 2D world's defaults from the authors' 2D code and the
            // done-aware reward (docs/results-2d.md) were measured there
            // only; Fig. 6's runs (docs/results-mujoco.md) use the paper's SAC and a
            // reward model on [s, a, s'].
            c.sac.target_clip = 0.0;
            c.sac.actor_first = false;
            c.model.reward_sees_done = false;
            c.schedule.rollouts = 256;
            c.model.model_buffer = 256;
            c.eval.every = 10_000;
            c.recording.field_every = 0;
            c.recording.reward_field_bins = 24;
            c.recording.eval_paths_mujoco = 1;
            // rsVAC's rollout batches (256 rows a step, each s, a, s' and
            // the rewards) are most of a recording: every batch is 6.4 MB
            // per 1,000 steps on InvertedPendulum (4 observation values),
            // 35 MB on HalfCheetah (18), against 0.15–0.4 MB for the
            // transitions and metrics (docs/mujoco.md). One batch in this
            // many keeps a 10⁶-step run near 1 GB.
            c.recording.rollout_every = match name {
                "inverted-pendulum" => 10,
                "ant" => 250,
                _ => 50,
            };
        }
        c
    }

    /// The switches in use that exist only as diagnostics, not as parts of
    /// the method: what knowledge of the environment or exact computation a
    /// run substitutes for a learned part (`rsvac info` lists them).
    pub fn diagnostics_in_use(&self) -> Vec<String> {
        let d = &self.diagnostics;
        let mut out = Vec::new();
        if d.known_reward {
            out.push(
                "diagnostics.known_reward (the environment's reward in rollouts: an oracle)".into(),
            );
        }
        if d.closed_form_q_r {
            out.push(
                "diagnostics.closed_form_q_r (q_r is Lemma 4's optimum from p_r, not trained)"
                    .into(),
            );
        }
        if let Some(k) = self.model.next_state.exact() {
            out.push(format!(
                "model.next_state.draw = exact, {k} candidates (rollouts from the exact E-step's q*, not q_φ)"
            ));
        }
        if d.exact_value {
            out.push("diagnostics.exact_value (Eq. 15's tilt on the exact V*, not V_ψ)".into());
        }
        out
    }

    /// A user's config: the TOML `text` (any subset of fields) over the
    /// defaults of the environment and agent that it or the `overrides` name
    /// ([`Config::for_run`]), then the overrides.
    pub fn from_user(text: Option<&str>, overrides: &[String]) -> Result<Config, ConfigError> {
        let named = match text {
            Some(t) => Config::from_toml(t)?,
            None => Config::default(),
        }
        .with_overrides(overrides)?;
        let base = Config::for_run(&named.env.name, named.agent);
        let mut tree: toml::Table =
            toml::from_str(&base.to_toml()).expect("a serialised config parses back into a table");
        if let Some(t) = text {
            let given: toml::Table =
                toml::from_str(t).map_err(|e| ConfigError::Parse(e.message().to_string()))?;
            merge(&mut tree, given);
        }
        let text = toml::to_string(&tree).expect("a toml table serialises");
        Config::from_toml(&text)?.with_overrides(overrides)
    }

    /// Parses a TOML document (missing fields take their defaults).
    pub fn from_toml(text: &str) -> Result<Config, ConfigError> {
        let tree: toml::Table =
            toml::from_str(text).map_err(|e| ConfigError::Parse(e.message().to_string()))?;
        if let Some(hint) = replaced_key(&tree) {
            return Err(ConfigError::Parse(hint));
        }
        tree.try_into()
            .map_err(|e| ConfigError::Parse(e.message().to_string()))
    }

    /// Parses the config a recording's header holds. A recording stores the
    /// whole tree, so a field missing from it was added after the recording was
    /// made: it takes the value that reproduces the code that made it
    /// ([`RECORDED_BEFORE`]), not today's default.
    pub fn from_recorded_toml(text: &str) -> Result<Config, ConfigError> {
        let mut tree: toml::Table =
            toml::from_str(text).map_err(|e| ConfigError::Parse(e.message().to_string()))?;
        for (section, key, value) in RECORDED_BEFORE {
            if let Some(toml::Value::Table(t)) = tree.get_mut(*section) {
                t.entry(key.to_string())
                    .or_insert_with(|| recorded_literal(value));
            }
        }
        for (section, key) in RECORDED_REMOVED {
            if let Some(toml::Value::Table(t)) = tree.get_mut(*section) {
                t.remove(*key);
            }
        }
        upgrade_model_switches(&mut tree);
        let text = toml::to_string(&tree).expect("a toml table serialises");
        Config::from_toml(&text)
    }

    /// The full tree as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("the config tree is plain data and always serialises")
    }

    /// Applies `key=value` overrides, where `key` is a dotted path into the tree
    /// and `value` is a TOML value (`sac.lr=1e-3`, `model.hidden=[64,64]`,
    /// `env.name="stochastic2d"`; a bare word is taken as a string).
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Config, ConfigError> {
        if overrides.is_empty() {
            return Ok(self.clone());
        }
        let mut tree: toml::Table =
            toml::from_str(&self.to_toml()).expect("a serialised config parses back into a table");
        for item in overrides {
            let (key, raw) = item
                .split_once('=')
                .ok_or_else(|| ConfigError::OverrideSyntax(item.clone()))?;
            let key = key.trim();
            let raw = raw.trim();
            let replaced = key.strip_prefix("model.").and_then(|k| k.split('.').next());
            if let Some(hint) = replaced.and_then(replaced_hint) {
                return Err(ConfigError::Override {
                    key: item.clone(),
                    reason: hint,
                });
            }
            let value = parse_toml_value(raw);
            set_path(&mut tree, key, value)?;
        }
        let text = toml::to_string(&tree).expect("a toml table serialises");
        toml::from_str(&text).map_err(|e| ConfigError::Override {
            key: overrides.join(" "),
            reason: e.message().to_string(),
        })
    }

    /// β as a validated newtype.
    /// The risk parameter the agent acts with (`AgentKind::risk_symbol`):
    /// β for rsVAC, λ for MVPI, expTD's β of exp(βG); none for TD3 and SAC.
    pub fn risk(&self) -> Option<f64> {
        match self.agent {
            AgentKind::RsvacSac | AgentKind::RsvacTd3 => Some(self.beta),
            AgentKind::MvpiTd3 => Some(self.mvpi.lambda),
            AgentKind::ExptdTd3 => Some(self.exptd.beta()),
            AgentKind::Mg => Some(self.mg.lambda),
            AgentKind::Td3 | AgentKind::SacNets => None,
        }
    }

    /// The risk parameter as `rsvac info` and file names show it: `β -3`,
    /// `λ 0.2`, `β -0.1 (exptd.risk -10, exp(G/risk))`; none for TD3 and SAC.
    pub fn risk_label(&self) -> Option<String> {
        let (sym, v) = (self.agent.risk_symbol()?, self.risk()?);
        Some(match self.agent {
            AgentKind::ExptdTd3 => format!(
                "{sym} {v} (exptd.risk {}, {})",
                self.exptd.risk,
                match self.exptd.convention {
                    RiskConvention::Inverse => "exp(G/risk)",
                    RiskConvention::Direct => "exp(risk·G)",
                }
            ),
            _ => format!("{sym} {v}"),
        })
    }

    pub fn beta(&self) -> Result<Beta, ConfigError> {
        Beta::new(self.beta).map_err(|e| ConfigError::Invalid(e.to_string()))
    }

    /// Checks every constraint a run relies on, before any work starts.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        if let Some(key) = self.non_finite_field() {
            return bad(format!("{key} must be a finite number"));
        }
        self.beta()?;
        if !ENVS.contains(&self.env.name.as_str()) {
            return bad(format!(
                "unknown environment {:?}; valid: {}",
                self.env.name,
                ENVS.join(", ")
            ));
        }
        if self.diagnostics.known_reward && self.env.name != "stochastic2d" {
            return bad(format!(
                "diagnostics.known_reward: environment {:?} has no known reward function (only stochastic2d has)",
                self.env.name
            ));
        }
        if MUJOCO_ENVS.contains(&self.env.name.as_str()) && !cfg!(feature = "mujoco") {
            return bad(format!(
                "environment {:?} needs MuJoCo, which this binary was built without: run \
                 scripts/setup, then use `cargo run --release --features mujoco -- ...`",
                self.env.name
            ));
        }
        if self.steps == 0 {
            return bad("steps must be at least 1".into());
        }
        let s = &self.schedule;
        if s.rollout_length != 1 {
            return bad(format!(
                "schedule.rollout_length = {}: only 1-step rollouts are implemented (Table 1)",
                s.rollout_length
            ));
        }
        if s.model_every == 0 || s.rollouts == 0 || s.updates_per_step == 0 {
            return bad(
                "schedule.model_every, rollouts and updates_per_step must be at least 1".into(),
            );
        }
        let m = &self.model;
        if m.batch_size == 0 || m.env_buffer == 0 || m.model_buffer == 0 || m.hidden.is_empty() {
            return bad("model.batch_size, env_buffer, model_buffer and hidden must be non-empty / at least 1".into());
        }
        if m.dynamics_log_std_min >= m.dynamics_log_std_max
            || m.reward_log_std_min >= m.reward_log_std_max
        {
            return bad("model log-std bounds must satisfy min < max".into());
        }
        let d = &self.diagnostics;
        if matches!(m.tilt, Tilt::ScoreFunction { samples } if samples < 2) {
            return bad("model.tilt.samples must be at least 2 (score function)".into());
        }
        let candidates = m.next_state.resampled().map(|r| r.0);
        if let Some(k) = candidates.or(m.next_state.exact()).filter(|k| *k < 2) {
            return bad(format!(
                "model.next_state.candidates must be at least 2 (candidate moves per draw), got {k}"
            ));
        }
        let exact = m.next_state.exact().is_some();
        if exact && !d.known_reward {
            return bad("model.next_state.draw = exact needs diagnostics.known_reward=true: the exact E-step's reward is the environment's".into());
        }
        for (on, key) in [
            (exact, "model.next_state.draw = exact"),
            (d.exact_value, "diagnostics.exact_value"),
        ] {
            if on && self.env.name != "stochastic2d" {
                return bad(format!(
                    "{key}: the exact optimum is solved for the 2D world only, not {:?}",
                    self.env.name
                ));
            }
            if on && self.dual_beta.enabled {
                return bad(format!(
                    "{key} needs a fixed β: the exact optimum is solved once, for β, at the start (turn dual_beta off)"
                ));
            }
            if on && self.env.stochastic2d.exit != Exit2d::Crossing {
                return bad(format!(
                    "{key}: the exact optimum is solved for exits that end on the crossing move (env.stochastic2d.exit = crossing)"
                ));
            }
        }
        if !self.agent.risk_sensitive() {
            for (on, key) in [
                (self.dual_beta.enabled, "dual_beta.enabled"),
                (d.known_reward, "diagnostics.known_reward"),
                (d.closed_form_q_r, "diagnostics.closed_form_q_r"),
                (d.exact_value, "diagnostics.exact_value"),
                (
                    m.next_state.resampled().is_some() || exact,
                    "model.next_state.draw = resampled or exact",
                ),
            ] {
                if on {
                    return bad(format!(
                        "{key} is an option of rsVAC's models; agent {} learns no model",
                        self.agent
                    ));
                }
            }
        }
        if !m.next_state.learns_dynamics() {
            for (on, key) in [
                (d.known_reward, "diagnostics.known_reward"),
                (d.exact_value, "diagnostics.exact_value"),
                (matches!(m.tilt, Tilt::ScoreFunction { .. }), "model.tilt"),
                (
                    m.log_ratio == LogRatio::Dynamics,
                    "model.log_ratio = dynamics",
                ),
            ] {
                if on {
                    return bad(format!(
                        "{key} acts on the learned dynamics, which model.next_state.draw = real does not train"
                    ));
                }
            }
        }
        let t = &self.td3;
        if t.batch_size == 0 || t.hidden.is_empty() || t.policy_delay == 0 {
            return bad(
                "td3.batch_size and td3.policy_delay must be at least 1, td3.hidden non-empty"
                    .into(),
            );
        }
        if !(0.0..=1.0).contains(&t.gamma) || !(0.0..=1.0).contains(&t.tau) || t.lr <= 0.0 {
            return bad("td3.gamma and td3.tau must lie in [0, 1], td3.lr > 0".into());
        }
        if ![t.exploration_noise, t.target_noise, t.noise_clip]
            .iter()
            .all(|x| *x >= 0.0)
        {
            return bad(
                "td3.exploration_noise, td3.target_noise and td3.noise_clip must be ≥ 0".into(),
            );
        }
        if self.mvpi.lambda < 0.0 {
            return bad(format!(
                "mvpi.lambda must be ≥ 0 (0 is TD3), not {}",
                self.mvpi.lambda
            ));
        }
        if self.mvpi.window == 0 {
            return bad("mvpi.window must be at least 1".into());
        }
        if self.exptd.risk == 0.0 {
            return bad(
                "exptd.risk must not be 0 (< 0 risk-averse, > 0 risk-seeking; TD3 is the risk-neutral agent)"
                    .into(),
            );
        }
        if self.exptd.max_exponent <= 0.0 || self.exptd.max_exponent > 80.0 {
            return bad("exptd.max_exponent must lie in (0, 80] (e^88 overflows f32)".into());
        }
        let mg = &self.mg;
        if mg.lambda < 0.0 {
            return bad(format!(
                "mg.lambda must be ≥ 0 (0 is PPO), not {}",
                mg.lambda
            ));
        }
        if mg.episodes_per_update < 2 || mg.epochs == 0 || mg.minibatch == 0 || mg.hidden.is_empty()
        {
            return bad(
                "mg.episodes_per_update must be at least 2 (a deviation needs two returns), mg.epochs and mg.minibatch at least 1, mg.hidden non-empty"
                    .into(),
            );
        }
        if mg.clip <= 0.0
            || mg.lr <= 0.0
            || !(0.0..=1.0).contains(&mg.gamma)
            || !(0.0..=1.0).contains(&mg.gae_lambda)
            || mg.log_std_min > mg.log_std_max
        {
            return bad(
                "mg.clip and mg.lr must be > 0, mg.gamma and mg.gae_lambda in [0, 1], mg.log_std_min ≤ mg.log_std_max"
                    .into(),
            );
        }
        if self.agent == AgentKind::Mg && self.schedule.start_steps > 0 {
            return bad(format!(
                "agent mg learns on-policy from its first step: schedule.start_steps must be 0, not {}",
                self.schedule.start_steps
            ));
        }
        let sac = &self.sac;
        if sac.batch_size == 0 || sac.hidden.is_empty() {
            return bad("sac.batch_size and sac.hidden must be at least 1 / non-empty".into());
        }
        // The wrapped normal sums about 1.2σ terms each side (actor.rs,
        // `wrapped_terms`): an unbounded σ would be an unbounded table. Past
        // σ = e^5 ≈ 148 the heading is uniform on the circle and tanh(u) is ±1.
        if !(sac.log_std_min.is_finite()
            && sac.log_std_min < sac.log_std_max
            && sac.log_std_max <= SAC_LOG_STD_CAP)
        {
            return bad(format!(
                "sac.log_std_min and sac.log_std_max must be finite with min < max ≤ {SAC_LOG_STD_CAP}, got {} and {}",
                sac.log_std_min, sac.log_std_max
            ));
        }
        if !(0.0..=1.0).contains(&sac.gamma) || !(0.0..=1.0).contains(&sac.tau) {
            return bad("sac.gamma and sac.tau must lie in [0, 1]".into());
        }
        if !(sac.value_tau > 0.0 && sac.value_tau <= 1.0) {
            return bad(format!(
                "sac.value_tau must lie in (0, 1], got {}",
                sac.value_tau
            ));
        }
        if sac.target_clip < 0.0 {
            return bad(format!(
                "sac.target_clip must be ≥ 0 (0 clips nothing), got {}",
                sac.target_clip
            ));
        }
        if m.log_ratio_estimate != LogRatioEstimate::Sample && m.log_ratio == LogRatio::None {
            return bad(
                "model.log_ratio_estimate is how the kept log-ratio terms are estimated: set model.log_ratio = dynamics or all"
                    .into(),
            );
        }
        if sac.alpha < 0.0 || sac.lr <= 0.0 || m.lr <= 0.0 {
            return bad("learning rates must be > 0 and sac.alpha ≥ 0".into());
        }
        if self.dual_beta.enabled && self.dual_beta.epsilon <= 0.0 {
            return bad("dual_beta.epsilon must be > 0".into());
        }
        if self.env.max_episode_steps == 0 {
            return bad("env.max_episode_steps must be at least 1".into());
        }
        let e = &self.env.stochastic2d;
        if e.half_width <= 0.0 || e.noise_std < 0.0 || e.start_noise_std < 0.0 {
            return bad("env.stochastic2d: half_width > 0 and noise std ≥ 0 required".into());
        }
        for name in MUJOCO_ENVS {
            let r = self
                .env
                .mujoco
                .risky(name)
                .expect("every MuJoCo env has a region");
            if !(r.threshold.is_finite() && r.noise_std >= 0.0 && r.noise_std.is_finite()) {
                return bad(format!(
                    "env.mujoco.{}: threshold must be finite and noise_std ≥ 0",
                    name.replace('-', "_")
                ));
            }
        }
        let r = &self.recording;
        if r.rollout_every == 0 || r.flush_max_steps == 0 || r.field_grid < 2 {
            return bad("recording.rollout_every and flush_max_steps ≥ 1, field_grid ≥ 2".into());
        }
        if r.reward_field_bins > 1000 {
            return bad(format!(
                "recording.reward_field_bins = {}: at most 1000",
                r.reward_field_bins
            ));
        }
        Ok(())
    }
}

impl Config {
    /// The dotted key of the first float field that is NaN or infinite.
    fn non_finite_field(&self) -> Option<String> {
        fn walk(prefix: &str, v: &toml::Value) -> Option<String> {
            match v {
                toml::Value::Float(x) if !x.is_finite() => Some(prefix.to_string()),
                toml::Value::Table(t) => t.iter().find_map(|(k, v)| {
                    let key = match prefix.is_empty() {
                        true => k.clone(),
                        false => format!("{prefix}.{k}"),
                    };
                    walk(&key, v)
                }),
                toml::Value::Array(a) => a.iter().find_map(|v| walk(prefix, v)),
                _ => None,
            }
        }
        let tree = toml::Value::try_from(self).ok()?;
        walk("", &tree)
    }
}

/// Action widths of the MuJoCo tasks (Gymnasium v5), for their target entropy.
fn mujoco_action_dim(name: &str) -> usize {
    match name {
        "inverted-pendulum" => 1,
        "half-cheetah" => 6,
        "swimmer" => 2,
        "ant" => 8,
        _ => 1,
    }
}

/// Writes every value of `top` into `base`, section by section.
/// The model switches that earlier versions had, each with what replaced it
/// (`model.next_state` and `model.tilt` became tagged tables, the diagnostics
/// a section of their own). Recordings that hold them are translated
/// ([`upgrade_model_switches`]); a user's config or override that names one
/// is told the new spelling.
const REPLACED: &[(&str, &str)] = &[
    (
        "resampled_q_d",
        "model.next_state.draw = \"resampled\" with model.next_state.candidates = K",
    ),
    (
        "resampled_proposal",
        "model.next_state.proposal (with model.next_state.draw = \"resampled\")",
    ),
    (
        "exact_q_d",
        "model.next_state.draw = \"exact\" with model.next_state.candidates = K",
    ),
    (
        "tilt_samples",
        "model.tilt.gradient = \"score_function\" with model.tilt.samples = K",
    ),
    (
        "log_ratio_in_reward",
        "model.log_ratio = \"all\" (or \"dynamics\", or \"none\")",
    ),
    (
        "log_ratio_reward_term",
        "model.log_ratio = \"dynamics\" (only the dynamics' term) or \"all\"",
    ),
    ("known_reward", "diagnostics.known_reward"),
    ("closed_form_q_r", "diagnostics.closed_form_q_r"),
    ("exact_value", "diagnostics.exact_value"),
    ("exact_grid", "diagnostics.exact_grid"),
];

/// One line naming a replaced model switch in `tree` and its new spelling.
fn replaced_key(tree: &toml::Table) -> Option<String> {
    let model = tree.get("model")?.as_table()?;
    if let Some(toml::Value::String(v)) = model.get("next_state") {
        return Some(format!(
            "model.next_state = {v:?} is now a table: model.next_state.draw = \"gaussian\" (was \"variational\"), \"resampled\", \"exact\" or \"real\""
        ));
    }
    model.keys().find_map(|k| replaced_hint(k))
}

/// What replaced the model switch `key` (a key of the `model` section), if
/// it is one that earlier versions had.
fn replaced_hint(key: &str) -> Option<String> {
    REPLACED
        .iter()
        .find(|(old, _)| *old == key)
        .map(|(old, now)| format!("model.{old} was replaced by {now} (docs/rsvac.md)"))
}

/// Translates a recorded config's model switches from the flat spelling of
/// earlier versions (a `next_state` string, `resampled_q_d`, `exact_q_d`,
/// `tilt_samples`, the log-ratio pair, the diagnostics among them) into the
/// tagged tables and the `diagnostics` section: the same arithmetic, so those
/// recordings replay. A recording already in today's spelling is untouched.
fn upgrade_model_switches(tree: &mut toml::Table) {
    let Some(toml::Value::Table(m)) = tree.get_mut("model") else {
        return;
    };
    let int = |m: &mut toml::Table, k: &str| m.remove(k).and_then(|v| v.as_integer());
    let flag = |m: &mut toml::Table, k: &str| m.remove(k).and_then(|v| v.as_bool());
    let table = |pairs: &[(&str, toml::Value)]| {
        toml::Value::Table(
            pairs
                .iter()
                .map(|(k, v)| (k.to_string(), v.clone()))
                .collect(),
        )
    };
    let old = match m.get("next_state") {
        Some(toml::Value::String(s)) => Some(s.clone()),
        None => Some("variational".to_string()),
        Some(_) => None,
    };
    if let Some(old) = old {
        let resampled = int(m, "resampled_q_d").unwrap_or(0);
        let proposal = m.remove("resampled_proposal");
        let exact = int(m, "exact_q_d").unwrap_or(0);
        let draw = |d: &str| ("draw", toml::Value::String(d.into()));
        let next = if old == "real" {
            table(&[draw("real")])
        } else if exact >= 2 {
            table(&[draw("exact"), ("candidates", toml::Value::Integer(exact))])
        } else if resampled >= 2 {
            let mut t = vec![
                draw("resampled"),
                ("candidates", toml::Value::Integer(resampled)),
            ];
            if let Some(p) = proposal {
                t.push(("proposal", p));
            }
            table(&t)
        } else {
            table(&[draw("gaussian")])
        };
        m.insert("next_state".into(), next);
    }
    if let Some(k) = int(m, "tilt_samples") {
        let gradient = |g: &str| ("gradient", toml::Value::String(g.into()));
        let tilt = match k >= 2 {
            true => table(&[
                gradient("score_function"),
                ("samples", toml::Value::Integer(k)),
            ]),
            false => table(&[gradient("reparameterised")]),
        };
        m.insert("tilt".into(), tilt);
    }
    let in_reward = flag(m, "log_ratio_in_reward");
    let reward_term = flag(m, "log_ratio_reward_term").unwrap_or(true);
    if let Some(in_reward) = in_reward {
        let real = m
            .get("next_state")
            .and_then(|v| v.get("draw"))
            .and_then(|v| v.as_str())
            == Some("real");
        // With real next states only the reward's term ever existed.
        let terms = match (in_reward, reward_term) {
            (false, _) => "none",
            (true, true) => "all",
            (true, false) if real => "none",
            (true, false) => "dynamics",
        };
        m.insert("log_ratio".into(), toml::Value::String(terms.into()));
    }
    let mut moved = toml::Table::new();
    for key in [
        "known_reward",
        "closed_form_q_r",
        "exact_value",
        "exact_grid",
    ] {
        if let Some(v) = m.remove(key) {
            moved.insert(key.into(), v);
        }
    }
    if !moved.is_empty() {
        tree.insert("diagnostics".into(), toml::Value::Table(moved));
    }
}

fn merge(base: &mut toml::Table, top: toml::Table) {
    for (k, v) in top {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => merge(b, t),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

fn parse_toml_value(raw: &str) -> toml::Value {
    let doc = format!("v = {raw}");
    match toml::from_str::<toml::Table>(&doc) {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(raw.into())),
        Err(_) => toml::Value::String(raw.to_string()),
    }
}

/// The tables that are one tagged choice ([`NextState`], [`Tilt`]), with
/// their tag: an override may set the whole table, change the tag (which
/// drops the old variant's settings: they belong to it alone), or add a
/// setting of the variant (which the variant then accepts or rejects by name).
const TAGGED: &[(&str, &str)] = &[("model.next_state", "draw"), ("model.tilt", "gradient")];

fn set_path(tree: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), ConfigError> {
    if let Some((path, tag)) = TAGGED.iter().find(|(p, _)| key == *p) {
        let value = match value {
            toml::Value::Table(t) => t,
            toml::Value::String(v) => [(tag.to_string(), toml::Value::String(v))]
                .into_iter()
                .collect(),
            _ => {
                return Err(ConfigError::Override {
                    key: key.into(),
                    reason: format!(
                        "{path} is a choice: give its {tag} (e.g. {path}.{tag}=...) or a table"
                    ),
                });
            }
        };
        let (section, last) = path
            .split_once('.')
            .expect("a tagged table is in a section");
        return match tree.get_mut(section) {
            Some(toml::Value::Table(t)) => {
                t.insert(last.to_string(), toml::Value::Table(value));
                Ok(())
            }
            _ => Err(ConfigError::Override {
                key: key.into(),
                reason: format!("{section:?} is not a config section"),
            }),
        };
    }
    if let Some((path, tag)) = TAGGED
        .iter()
        .find(|(p, _)| key.strip_prefix(*p).is_some_and(|r| r.starts_with('.')))
    {
        let field = &key[path.len() + 1..];
        let (section, last) = path
            .split_once('.')
            .expect("a tagged table is in a section");
        let Some(toml::Value::Table(choice)) = tree
            .get_mut(section)
            .and_then(|t| t.as_table_mut())
            .and_then(|t| t.get_mut(last))
        else {
            return Err(ConfigError::Override {
                key: key.into(),
                reason: format!("{path} is not in this config"),
            });
        };
        if field == *tag && choice.get(*tag) != Some(&value) {
            choice.clear();
        }
        choice.insert(field.to_string(), value);
        return Ok(());
    }
    let parts: Vec<&str> = key.split('.').collect();
    let (last, parents) = parts.split_last().expect("split yields at least one part");
    let mut table = tree;
    for p in parents {
        table = match table.get_mut(*p) {
            Some(toml::Value::Table(t)) => t,
            _ => {
                return Err(ConfigError::Override {
                    key: key.into(),
                    reason: format!("{p:?} is not a config section"),
                });
            }
        };
    }
    match table.get(*last) {
        None => Err(ConfigError::Override {
            key: key.into(),
            reason: "no such config field (see `rsvac record --print-config`)".into(),
        }),
        Some(toml::Value::Table(_)) => Err(ConfigError::Override {
            key: key.into(),
            reason: "is a section, not a field".into(),
        }),
        Some(old) => {
            // Let an integer stand where a float is expected (`sac.lr=1`).
            let value = match (old, value) {
                (toml::Value::Float(_), toml::Value::Integer(i)) => toml::Value::Float(i as f64),
                (_, v) => v,
            };
            table.insert((*last).to_string(), value);
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The diagnostics `rsvac info` lists: none by default, each one set.
    #[test]
    fn diagnostic_switches_are_listed_only_when_set() {
        let mut c = Config::default();
        assert!(c.diagnostics_in_use().is_empty());
        c.diagnostics.known_reward = true;
        c.model.next_state = NextState::Exact { candidates: 16 };
        let d = c.diagnostics_in_use();
        assert_eq!(d.len(), 2, "{d:?}");
        assert!(
            d[0].starts_with("diagnostics.known_reward")
                && d[1].starts_with("model.next_state.draw = exact, 16 candidates"),
            "{d:?}"
        );
        c.validate().unwrap();
    }

    /// Each rollout draw is one tagged table that carries its own settings,
    /// with defaults for the ones not given; a draw given settings it does not
    /// have is rejected by name.
    #[test]
    fn the_rollout_draw_and_the_tilt_are_tagged_tables() {
        let c = Config::default();
        assert!(
            c.to_toml()
                .contains("[model.next_state]\ndraw = \"gaussian\"")
        );
        let set = |o: &[&str]| {
            Config::default().with_overrides(&o.iter().map(|s| s.to_string()).collect::<Vec<_>>())
        };
        let r = set(&["model.next_state.draw=resampled"]).unwrap();
        assert_eq!(
            r.model.next_state,
            NextState::Resampled {
                candidates: 16,
                proposal: ResampledProposal::Prior
            }
        );
        let r = set(&[
            "model.next_state.draw=resampled",
            "model.next_state.candidates=32",
            "model.next_state.proposal=mixture",
        ])
        .unwrap();
        assert_eq!(
            r.model.next_state.resampled(),
            Some((32, ResampledProposal::Mixture))
        );
        assert_eq!(Config::from_toml(&r.to_toml()).unwrap(), r);
        let r = set(&["model.next_state={draw = \"exact\"}"]).unwrap();
        assert_eq!(r.model.next_state.exact(), Some(64));
        // The Gaussian draw has no candidates, the exact one no proposal.
        let e = set(&["model.next_state.candidates=8"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("candidates"), "{e}");
        let e = set(&[
            "model.next_state.draw=exact",
            "model.next_state.proposal=mixture",
        ])
        .unwrap_err()
        .to_string();
        assert!(e.contains("proposal"), "{e}");
        assert!(set(&["model.next_state.draw=variational"]).is_err());
        let t = set(&["model.tilt.gradient=score_function"]).unwrap();
        assert_eq!(t.model.tilt, Tilt::ScoreFunction { samples: 8 });
        assert!(set(&["model.tilt.samples=8"]).is_err());
        let one = set(&["model.tilt.gradient=score_function", "model.tilt.samples=1"]).unwrap();
        assert!(
            one.validate()
                .unwrap_err()
                .to_string()
                .contains("model.tilt.samples")
        );
        let one = set(&[
            "model.next_state.draw=resampled",
            "model.next_state.candidates=1",
        ])
        .unwrap();
        assert!(
            one.validate()
                .unwrap_err()
                .to_string()
                .contains("candidates")
        );
    }

    /// A user's config or override that spells a model switch the way
    /// earlier versions did is told, in one line, what replaced it.
    #[test]
    fn replaced_switches_name_their_new_spelling() {
        for (set, now) in [
            ("model.resampled_q_d=16", "model.next_state.draw"),
            ("model.exact_q_d=64", "model.next_state.draw"),
            ("model.tilt_samples=8", "model.tilt.gradient"),
            ("model.known_reward=true", "diagnostics.known_reward"),
            ("model.log_ratio_in_reward=true", "model.log_ratio"),
            ("model.next_state=\"variational\"", "gaussian"),
        ] {
            let e = Config::default()
                .with_overrides(&[set.into()])
                .unwrap_err()
                .to_string();
            assert!(e.contains(now) && !e.contains('\n'), "{set}: {e}");
        }
        let e = Config::from_toml("[model]\nclosed_form_q_r = true\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("diagnostics.closed_form_q_r"), "{e}");
    }

    /// A recording made before the switches were reshaped spells them flat:
    /// each old combination reads as the draw, tilt, log-ratio terms and
    /// diagnostics that compute the same thing.
    #[test]
    fn recorded_flat_switches_read_as_the_same_choices() {
        let old = |model: &str, extra: &str| {
            let base = Config::default().to_toml();
            let start = base.find("[model]\n").unwrap() + "[model]\n".len();
            // Today's spelling out of the tree: the model's tagged tables
            // and the diagnostics section.
            let mut text: String = base[..start].to_string();
            text.push_str(model);
            let rest = &base[start..];
            let mut skip = false;
            for line in rest.lines() {
                if line.starts_with('[') {
                    skip = line.starts_with("[model.next_state]")
                        || line.starts_with("[model.tilt]")
                        || line.starts_with("[diagnostics");
                }
                if !skip && !line.starts_with("log_ratio") {
                    text.push_str(line);
                    text.push('\n');
                }
            }
            text.push_str(extra);
            Config::from_recorded_toml(&text).unwrap()
        };
        let c = old(
            "next_state = \"variational\"\ntilt_samples = 0\nlog_ratio_in_reward = false\nlog_ratio_reward_term = true\nknown_reward = false\nclosed_form_q_r = false\nexact_q_d = 0\nexact_value = false\nresampled_q_d = 0\nresampled_proposal = \"prior\"\n",
            "",
        );
        assert_eq!(c, Config::default());
        let c = old(
            "next_state = \"variational\"\nresampled_q_d = 16\nresampled_proposal = \"mixture\"\nexact_q_d = 0\nlog_ratio_in_reward = true\nknown_reward = true\n",
            "",
        );
        assert_eq!(
            c.model.next_state.resampled(),
            Some((16, ResampledProposal::Mixture))
        );
        assert_eq!(
            (c.model.log_ratio, c.diagnostics.known_reward),
            (LogRatio::All, true)
        );
        let c = old(
            "next_state = \"variational\"\nexact_q_d = 64\nknown_reward = true\nexact_value = true\ntilt_samples = 8\nlog_ratio_in_reward = true\nlog_ratio_reward_term = false\n",
            "[model.exact_grid]\nnodes = 41\nheadings = 24\nquadrature = 5\n",
        );
        assert_eq!(c.model.next_state, NextState::Exact { candidates: 64 });
        assert_eq!(c.model.tilt, Tilt::ScoreFunction { samples: 8 });
        assert_eq!(c.model.log_ratio, LogRatio::Dynamics);
        assert!(c.diagnostics.exact_value && c.diagnostics.known_reward);
        assert_eq!(c.diagnostics.exact_grid.nodes, 41);
        c.validate().unwrap();
        // With real next states the dynamics' term never existed.
        let c = old(
            "next_state = \"real\"\nlog_ratio_in_reward = true\nlog_ratio_reward_term = false\n",
            "",
        );
        assert_eq!(
            (c.model.next_state, c.model.log_ratio),
            (NextState::Real {}, LogRatio::None)
        );
        let c = old("next_state = \"real\"\nlog_ratio_in_reward = true\n", "");
        assert_eq!(c.model.log_ratio, LogRatio::All);
        // Older still: no next_state at all was the learned dynamics.
        assert_eq!(old("", "").model.next_state, NextState::Gaussian {});
        // Today's spelling reads back unchanged.
        let mut c = Config::default();
        c.model.next_state = NextState::Resampled {
            candidates: 8,
            proposal: ResampledProposal::Mixture,
        };
        c.model.log_ratio = LogRatio::Dynamics;
        c.diagnostics.known_reward = true;
        assert_eq!(Config::from_recorded_toml(&c.to_toml()).unwrap(), c);
    }

    #[test]
    fn defaults_round_trip_through_toml() {
        let c = Config::default();
        assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c);
        c.validate().unwrap();
    }

    /// A recorded config without a field added later reads as the code that
    /// wrote it ran; one that has the field keeps its value.
    #[test]
    fn recorded_configs_fill_later_fields_with_their_old_behaviour() {
        let mut c = Config::default();
        c.sac.log_std_bound = LogStdBound::Tanh;
        c.sac.heading_density = HeadingDensity::Wrapped;
        assert_eq!(Config::from_recorded_toml(&c.to_toml()).unwrap(), c);
        let old: String = c
            .to_toml()
            .lines()
            .filter(|l| {
                !RECORDED_BEFORE
                    .iter()
                    .any(|(_, key, _)| l.starts_with(&format!("{key} =")))
            })
            .map(|l| format!("{l}\n"))
            .collect();
        let r = Config::from_recorded_toml(&old).unwrap();
        assert_eq!(r.sac.log_std_bound, LogStdBound::Clamp);
        // Fields whose default changed since: the code before them clipped
        // no critic target, stepped the critic first and fed the reward
        // models [s, a, s'].
        assert_ne!(c.sac.target_clip, 0.0);
        assert!(c.sac.actor_first && c.model.reward_sees_done);
        assert_eq!(r.sac.target_clip, 0.0);
        assert!(!r.sac.actor_first && !r.model.reward_sees_done);
        // A field that was removed (read by nothing) is dropped from a
        // recording's config, and rejected in a user's.
        let with_epoch = c
            .to_toml()
            .replace("[schedule]\n", "[schedule]\nepoch_steps = 1000\n");
        assert!(with_epoch.contains("epoch_steps"));
        assert_eq!(Config::from_recorded_toml(&with_epoch).unwrap(), c);
        assert!(Config::from_toml(&with_epoch).is_err());
        assert_eq!(r.sac.heading_density, HeadingDensity::Line);
        assert_eq!(r.sac.lr, c.sac.lr);
    }

    #[test]
    fn overrides_patch_nested_fields() {
        let c = Config::default()
            .with_overrides(&[
                "sac.lr=1".into(),
                "model.hidden=[64, 64]".into(),
                "env.name=stochastic2d".into(),
                "beta=2.5".into(),
            ])
            .unwrap();
        assert_eq!(c.sac.lr, 1.0);
        assert_eq!(c.model.hidden, vec![64, 64]);
        assert_eq!(c.beta, 2.5);
    }

    #[test]
    fn unknown_fields_and_bad_values_are_rejected() {
        assert!(
            Config::default()
                .with_overrides(&["sac.lrr=1".into()])
                .is_err()
        );
        assert!(Config::default().with_overrides(&["sac=1".into()]).is_err());
        assert!(Config::default().with_overrides(&["nokey".into()]).is_err());
        assert!(
            Config::default()
                .with_overrides(&["steps=\"x\"".into()])
                .is_err()
        );
        assert!(Config::from_toml("[sac]\nlrr = 1.0\n").is_err());
        let mut c = Config {
            beta: 0.0,
            ..Default::default()
        };
        assert!(c.validate().is_err());
        c.beta = 1.0;
        c.env.name = "ant".into();
        match cfg!(feature = "mujoco") {
            true => c.validate().unwrap(),
            false => {
                let e = c.validate().unwrap_err().to_string();
                assert!(e.contains("--features mujoco"), "{e}");
            }
        }
        c.env.mujoco.ant.noise_std = -1.0;
        assert!(c.validate().is_err());
        c.env.mujoco.ant.noise_std = 10.0;
        c.env.name = "nope".into();
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("stochastic2d"), "{e}");
    }

    /// A MuJoCo task starts from Table 2's settings, the 2D world from
    /// Table 1's; what a file or an override sets wins either way.
    #[test]
    fn each_environment_starts_from_its_tables_defaults() {
        let c = Config::from_user(None, &["env.name=half-cheetah".into()]).unwrap();
        assert_eq!(
            (c.sac.gamma, c.sac.batch_size, c.schedule.rollouts),
            (0.99, 256, 256)
        );
        assert_eq!(
            (c.model.model_buffer, c.eval.every, c.sac.target_entropy),
            (256, 10_000, -6.0)
        );
        assert_eq!((c.model.next_state, c.beta), (NextState::Real {}, -1.0));
        let c = Config::from_user(
            None,
            &[
                "env.name=inverted-pendulum".into(),
                "agent=rsvac-td3".into(),
            ],
        )
        .unwrap();
        assert_eq!((c.model.next_state, c.beta), (NextState::Real {}, -8.0));
        let c = Config::from_user(None, &[]).unwrap();
        assert_eq!(c, Config::default());
        assert_eq!(c.model.next_state, NextState::Gaussian {});
        let file = "[env]\nname = \"inverted-pendulum\"\n[sac]\ngamma = 0.95\n";
        let c = Config::from_user(Some(file), &["eval.every=500".into()]).unwrap();
        assert_eq!(
            (c.sac.gamma, c.sac.batch_size, c.eval.every),
            (0.95, 256, 500)
        );
        assert_eq!(c.sac.target_entropy, -1.0);
        // An override naming the 2D world over a file naming a MuJoCo task.
        let c = Config::from_user(Some(file), &["env.name=stochastic2d".into()]).unwrap();
        assert_eq!((c.sac.gamma, c.sac.batch_size), (0.95, 128));
        assert!(Config::from_user(Some("[sac]\nlrr = 1\n"), &[]).is_err());
    }

    /// A NaN or infinite value anywhere in the tree is named and rejected.
    #[test]
    fn non_finite_values_are_rejected_by_their_key() {
        for (set, key) in [
            ("sac.lr=nan", "sac.lr"),
            ("td3.target_noise=inf", "td3.target_noise"),
            (
                "env.stochastic2d.noise_std=-inf",
                "env.stochastic2d.noise_std",
            ),
            ("beta=nan", "beta"),
        ] {
            let c = Config::default().with_overrides(&[set.into()]).unwrap();
            let e = c.validate().unwrap_err().to_string();
            assert!(
                e.contains(&format!("{key} must be a finite number")),
                "{set}: {e}"
            );
        }
    }

    /// The model-free agents take no option of rsVAC's models.
    #[test]
    fn model_free_agents_reject_the_models_options() {
        for agent in [AgentKind::Td3, AgentKind::SacNets] {
            let mut c = Config {
                agent,
                ..Default::default()
            };
            c.validate().unwrap();
            c.dual_beta.enabled = true;
            let e = c.validate().unwrap_err().to_string();
            assert!(
                e.contains("dual_beta.enabled") && e.contains(agent.as_str()),
                "{e}"
            );
            c.dual_beta.enabled = false;
            c.diagnostics.known_reward = true;
            assert!(
                c.validate()
                    .unwrap_err()
                    .to_string()
                    .contains("diagnostics.known_reward")
            );
            c.diagnostics.known_reward = false;
            c.model.next_state = NextState::Resampled {
                candidates: 4,
                proposal: ResampledProposal::Prior,
            };
            assert!(c.validate().unwrap_err().to_string().contains("resampled"));
        }
        let c = Config::from_toml("agent = \"dqn\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            c.contains("rsvac-sac") && c.contains("td3") && c.contains("sac"),
            "{c}"
        );
    }

    /// The actor's log σ bounds: an unbounded σ would size the wrapped
    /// normal's term table without bound (log σ = 20: ~6×10⁸ terms).
    #[test]
    fn the_actors_log_std_bounds_are_validated() {
        for (min, max) in [
            (-5.0, 20.0),
            (-5.0, SAC_LOG_STD_CAP + 0.01),
            (0.5, 0.5),
            (1.0, -1.0),
            (f64::NEG_INFINITY, 0.5),
            (-5.0, f64::NAN),
        ] {
            let mut c = Config::default();
            (c.sac.log_std_min, c.sac.log_std_max) = (min, max);
            let e = c.validate().unwrap_err().to_string();
            match min.is_finite() && max.is_finite() {
                true => assert!(e.contains("sac.log_std_min and sac.log_std_max"), "{e}"),
                false => assert!(e.contains("sac.log_std_m") && e.contains("finite"), "{e}"),
            }
        }
        let mut c = Config::default();
        (c.sac.log_std_min, c.sac.log_std_max) = (-20.0, SAC_LOG_STD_CAP);
        c.validate().unwrap();
    }
}
