//! The tree's types, sections and defaults.

use serde::{Deserialize, Serialize};

/// `schedule.kernels`: the gemm micro-kernels, which `src/nn/gemm.rs` owns.
pub use crate::nn::gemm::Kernels;

// Each section's type lives beside the code that reads it, with its defaults
// and its own checks; the tree names them here.
pub use crate::agent::exptd::config::{ActorWeight, ExptdConfig, RiskConvention};
pub use crate::agent::mg::config::MgConfig;
pub use crate::agent::mvpi::config::MvpiConfig;
pub use crate::agent::rsvac::config::{DiagnosticsConfig, DualBetaConfig, ExactGrid};
pub use crate::agent::sac::config::{LogStdBound, SAC_LOG_STD_CAP, SacConfig};
pub use crate::agent::td3::config::Td3Config;
pub use crate::env::risky::{MujocoConfig, RiskyConfig, RiskySide};
pub use crate::env::stochastic2d::config::{
    ActionKind2d, Exit2d, HeadingDensity, Stochastic2dConfig,
};
pub use crate::model::config::{
    LogRatio, LogRatioEstimate, ModelConfig, NextState, ResampledProposal, Tilt,
};
pub use crate::recording::config::RecordingConfig;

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
    /// Capacity of D_env, the real transitions every off-policy agent learns
    /// from (MG's PPO keeps none). Table 1: 1e6.
    pub env_buffer: usize,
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
            env_buffer: 1_000_000,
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

impl ScheduleConfig {
    /// This section's own constraints.
    pub fn validate(&self) -> Result<(), String> {
        if self.rollout_length != 1 {
            return Err(format!(
                "schedule.rollout_length = {}: only 1-step rollouts are implemented (Table 1)",
                self.rollout_length
            ));
        }
        if self.model_every == 0 || self.rollouts == 0 || self.updates_per_step == 0 {
            return Err(
                "schedule.model_every, rollouts and updates_per_step must be at least 1".into(),
            );
        }
        Ok(())
    }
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
