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
        self.schedule.validate().map_err(ConfigError::Invalid)?;
        if self.env_buffer == 0 {
            return bad("env_buffer must be at least 1".into());
        }
        if self.env.max_episode_steps == 0 {
            return bad("env.max_episode_steps must be at least 1".into());
        }
        for check in [
            self.model.validate(),
            self.td3.validate(),
            self.mvpi.validate(),
            self.exptd.validate(),
            self.mg.validate(),
            self.sac.validate(),
            self.dual_beta.validate(),
            self.env.stochastic2d.validate(),
            self.env.mujoco.validate(),
            self.recording.validate(),
        ] {
            check.map_err(ConfigError::Invalid)?;
        }
        self.between_sections()
    }

    /// The constraints that join sections: what the model options need of
    /// the agent, the environment and the diagnostics.
    fn between_sections(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError::Invalid(m));
        let m = &self.model;
        let d = &self.diagnostics;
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
                (m.trust_region.on(), "model.trust_region"),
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
                (m.tilt != (Tilt::Reparameterised {}), "model.tilt"),
                (
                    m.log_ratio == LogRatio::Dynamics,
                    "model.log_ratio = dynamics",
                ),
                (m.trust_region.on(), "model.trust_region"),
            ] {
                if on {
                    return bad(format!(
                        "{key} acts on the learned dynamics, which model.next_state.draw = real does not train"
                    ));
                }
            }
        }
        if self.agent == AgentKind::Mg && self.schedule.start_steps > 0 {
            return bad(format!(
                "agent mg learns on-policy from its first step: schedule.start_steps must be 0, not {}",
                self.schedule.start_steps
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
