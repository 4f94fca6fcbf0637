//! The defaults per environment and agent (Table 1, Table 2), and what a
//! config says of itself (its diagnostics, its risk parameter).

use super::tree::*;
use crate::beta::Beta;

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
            // One snapshot is 3.0–8.2 MB, a 10⁵-step recording 22–108 MB:
            // one every 2·10⁵ steps keeps a 10⁶-step run's within 10 % of
            // its recording (docs/architecture.md, "Snapshots").
            c.recording.snapshot_every = 200_000;
        }
        c
    }

    /// The defaults that depend on what a run is, beyond its environment and
    /// agent ([`Config::for_run`]): with `run` resolved over `self` (the
    /// defaults of its environment and agent), `self` with the defaults that
    /// `run`'s β and E-step call for. In the 2D world a risk-averse rsVAC
    /// whose q_d is learned bounds q_d's steps by a trust region
    /// (`model.trust_region.kl` = [`RISK_AVERSE_TRUST_KL`]): at β < 0 the
    /// E-step minimises what the M-step maximises, and without a bound on one
    /// side's step the two alternate into whole-policy flips
    /// (docs/results-2d.md, "Fig. 5's cells with the trust region"). There, too, q_d is
    /// fitted to Theorem 2's q* by weighted maximum likelihood
    /// (`model.tilt` = [`Tilt::weighted_fit`], its own defaults) rather than climbing Eq. 15: on
    /// a policy that keeps away from the walls, Eq. 15's reparameterised
    /// gradient relaxes q_d to within 0.01–0.5 nats of p_d and the policy
    /// drifts towards risk neutrality; the forward projection keeps q*'s
    /// push (docs/results-2d.md, "Fitting q_d to q*"). At β > 0 both steps
    /// raise one bound, and the defaults leave q_d free and on Eq. 15. A
    /// setting the user gives wins over these, as over every default.
    pub fn with_run_defaults(mut self, run: &Config) -> Config {
        if run.env.name == "stochastic2d"
            && run.agent.risk_sensitive()
            && run.beta < 0.0
            && run.model.next_state.learns_dynamics()
        {
            self.model.trust_region.kl = RISK_AVERSE_TRUST_KL;
            self.model.tilt = Tilt::weighted_fit();
        }
        self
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
}

/// The bound on E_s KL(q̄_d ‖ q_φ) per E-step, in nats, that a risk-averse
/// rsVAC run in the 2D world takes by default ([`Config::with_run_defaults`]).
pub const RISK_AVERSE_TRUST_KL: f64 = 1e-3;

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
