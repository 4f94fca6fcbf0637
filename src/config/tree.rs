//! The tree's types, sections and defaults.

use serde::{Deserialize, Serialize};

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
