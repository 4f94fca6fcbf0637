//! SAC's section, `sac` (read by `super` and by the actor, `crate::agent::actor`).

use serde::{Deserialize, Serialize};

/// The SAC actor-critic of the M-step (Eq. 16, 17) and the separate value
/// critic V_ψ of App. E.1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Hidden layer widths of actor, critics and V. Table 1: [256, 256].
    pub hidden: Vec<usize>,
    /// Adam learning rate (of the actor too unless `actor_lr` is set). Table 1: 3e-4.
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
    /// Combine the twin critics by their minimum (clipped double Q, as SAC
    /// does) in the critic's target, the actor's objective and V_ψ's target;
    /// false takes their mean instead, which removes the minimum's downward bias.
    pub twin_min: bool,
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
    /// The actor's own Adam learning rate; absent, it is `lr` (Table 1 has
    /// one rate for all networks). A smaller one puts the actor on a slower
    /// timescale than the critics it climbs, as two-timescale actor-critic
    /// analyses assume (Konda & Tsitsiklis 2000; Borkar 1997) and as
    /// gradient descent-ascent needs to settle in a min–max game (Jin,
    /// Netrapalli & Jordan 2020), which rsVAC's objective is at β < 0 (App. B).
    /// Left out of a config's TOML while absent, so that configs recorded
    /// before it existed are this version's to the byte.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actor_lr: Option<f64>,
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
            twin_min: true,
            target_clip: 100.0,
            actor_first: true,
            actor_lr: None,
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

impl SacConfig {
    /// This section's own constraints.
    pub fn validate(&self) -> Result<(), String> {
        if self.batch_size == 0 || self.hidden.is_empty() {
            return Err("sac.batch_size and sac.hidden must be at least 1 / non-empty".into());
        }
        // The wrapped normal sums about 1.2σ terms each side (actor.rs,
        // `wrapped_terms`): an unbounded σ would be an unbounded table. Past
        // σ = e^5 ≈ 148 the heading is uniform on the circle and tanh(u) is ±1.
        if !(self.log_std_min.is_finite()
            && self.log_std_min < self.log_std_max
            && self.log_std_max <= SAC_LOG_STD_CAP)
        {
            return Err(format!(
                "sac.log_std_min and sac.log_std_max must be finite with min < max ≤ {SAC_LOG_STD_CAP}, got {} and {}",
                self.log_std_min, self.log_std_max
            ));
        }
        if !(0.0..=1.0).contains(&self.gamma) || !(0.0..=1.0).contains(&self.tau) {
            return Err("sac.gamma and sac.tau must lie in [0, 1]".into());
        }
        if self.target_clip < 0.0 {
            return Err(format!(
                "sac.target_clip must be ≥ 0 (0 clips nothing), got {}",
                self.target_clip
            ));
        }
        if self.alpha < 0.0 || self.lr <= 0.0 {
            return Err("sac.lr must be > 0 and sac.alpha ≥ 0".into());
        }
        if let Some(lr) = self.actor_lr.filter(|lr| !(*lr > 0.0 && lr.is_finite())) {
            return Err(format!("sac.actor_lr must be a finite rate > 0, got {lr}"));
        }
        Ok(())
    }
}
