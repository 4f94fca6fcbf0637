//! Every constraint a run relies on, checked once before any work starts.

use super::tree::*;

impl Config {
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
