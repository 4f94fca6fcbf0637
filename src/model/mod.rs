//! The E-step's learned models (§4.1): prior p_θ and variational q_φ Gaussian
//! networks for the dynamics and the reward.
//!
//! - Dynamics p_θ(s'|s, a), q_φ(s'|s, a): input [s, a], output the mean of
//!   Δs = s' − s and its log σ (the reference predicts deltas too).
//! - Reward p_θ(r|s, a, s'), q_φ(r|s, a, s'): input [s, a, s']. The paper writes
//!   p(r|s, a); conditioning on s' as well (as the authors' MuJoCo code does)
//!   matters in the 2D world, whose exit bonus is a function of where the agent
//!   leaves: given s' the reward is nearly deterministic, given (s, a) alone it
//!   is a mixture no Gaussian fits. With r depending on s', the optimal
//!   variational dynamics of Theorem 2 tilt p_d by the reward's soft value
//!   too: q_d*(s') ∝ p_d(s') · E_{p_r}[exp(r/β) | s, a, s'] · exp(V(s')).

pub mod config;

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp1, Device, Layout, Result, Shape, Tensor};

use crate::agent::common::Batch;
use crate::nn::{Adam, Mlp, cat, gaussian};
use crate::rng::Stream;
use crate::state::{Reader, Stateful, Writer};
pub use config::{
    LogRatio, LogRatioEstimate, ModelConfig, NextState, ResampledProposal, Tilt, TrustRegion,
};

/// A diagonal Gaussian network with a bounded log σ.
pub struct GaussianNet {
    pub net: Mlp,
    pub out_dim: usize,
    pub log_std_min: f64,
    pub log_std_max: f64,
}

impl GaussianNet {
    /// `d_in` → `d_out` Gaussian outputs, log σ within (lo, hi).
    fn new(
        name: &str,
        (d_in, d_out): (usize, usize),
        hidden: &[usize],
        (lo, hi): (f64, f64),
        init: &mut Stream,
        dev: &Device,
    ) -> Result<Self> {
        let mut dims = vec![d_in];
        dims.extend_from_slice(hidden);
        dims.push(2 * d_out);
        Ok(GaussianNet {
            net: Mlp::new(name, &dims, init, dev)?,
            out_dim: d_out,
            log_std_min: lo,
            log_std_max: hi,
        })
    }

    /// A network `name` with this one's parameters and bounds (no draws).
    fn copied(&self, name: &str) -> Result<Self> {
        Ok(GaussianNet {
            net: self.net.copied(name)?,
            out_dim: self.out_dim,
            log_std_min: self.log_std_min,
            log_std_max: self.log_std_max,
        })
    }

    /// (mean, log σ), with gradients to the parameters.
    pub fn dist(&self, input: &Tensor) -> Result<(Tensor, Tensor)> {
        let h = self.net.forward(input)?;
        gaussian::mean_log_std(&h, self.out_dim, self.log_std_min, self.log_std_max)
    }

    /// (mean, log σ) of the frozen network: gradients reach `input` only.
    pub fn dist_frozen(&self, input: &Tensor) -> Result<(Tensor, Tensor)> {
        let h = self.net.forward_frozen(input)?;
        gaussian::mean_log_std(&h, self.out_dim, self.log_std_min, self.log_std_max)
    }
}

/// Losses and KLs of one E-step: the priors' step (Eq. 12) and the
/// variational models' (Eq. 14, 15).
#[derive(Debug, Clone, Copy, Default)]
pub struct ModelStats {
    pub prior_dynamics_nll: f32,
    pub prior_reward_nll: f32,
    pub variational_dynamics_loss: f32,
    pub variational_reward_loss: f32,
    pub kl_dynamics: f32,
    pub kl_reward: f32,
    /// `model.trust_region`: KL(q̄_d ‖ q_φ) and η ([`Models::trust_dual`]).
    pub trust_kl: f32,
    pub trust_eta: f32,
}

impl ModelStats {
    /// Writes these into a training step's metrics.
    pub fn fill(&self, m: &mut crate::pb::Metrics) {
        m.prior_dynamics_nll = self.prior_dynamics_nll;
        m.prior_reward_nll = self.prior_reward_nll;
        m.variational_dynamics_loss = self.variational_dynamics_loss;
        m.variational_reward_loss = self.variational_reward_loss;
        m.kl_dynamics = self.kl_dynamics;
        m.kl_reward = self.kl_reward;
        m.trust_kl = self.trust_kl;
        m.trust_eta = self.trust_eta;
    }
}

/// The four models and their optimisers.
pub struct Models {
    pub p_d: GaussianNet,
    pub p_r: GaussianNet,
    pub q_d: GaussianNet,
    pub q_r: GaussianNet,
    /// Behind locks so that the E-step can run on its own thread while the
    /// main thread reads the models (the rollouts); the trainer orders the two.
    opt_p: Mutex<Adam>,
    opt_q: Mutex<Adam>,
    /// `model.reward_sees_done`: the reward models also read done(s').
    reward_sees_done: bool,
    /// `diagnostics.closed_form_q_r`: q_r is Lemma 4's optimum given p_r,
    /// not a trained network.
    closed_form_q_r: bool,
    /// `model.tilt`: how Eq. 15 is differentiated.
    tilt: crate::config::Tilt,
    /// Whether the dynamics models train (every `model.next_state.draw` but
    /// `real`); with `real` only the reward models do.
    learn_dynamics: bool,
    /// `model.trust_region`: q_d's slow copy q̄_d and the multiplier η.
    trust: Option<Trust>,
}

/// The state of `model.trust_region` ([`TrustRegion`]).
struct Trust {
    cfg: TrustRegion,
    /// q̄_d, the Polyak-averaged copy of q_d that the constraint measures from.
    slow: GaussianNet,
    /// The Lagrange multiplier η ≥ 0 and the last step's KL(q̄_d ‖ q_φ).
    dual: Mutex<(f64, f64)>,
}

/// The two optimisers (the networks are the agent's `nets()`), and the
/// trust region's q̄_d and η.
impl Stateful for Models {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.part("opt_p", &*lock_opt(&self.opt_p)?)?;
        w.part("opt_q", &*lock_opt(&self.opt_q)?)?;
        if let Some(t) = &self.trust {
            let mut w = w.scope("trust");
            t.slow.net.save_params(&mut w.scope("slow"))?;
            let (eta, kl) = *lock_dual(&t.dual)?;
            w.f64("dual", &[eta, kl]);
        }
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        r.part("opt_p", &mut *lock_opt(&self.opt_p)?)?;
        r.part("opt_q", &mut *lock_opt(&self.opt_q)?)?;
        if let Some(t) = &self.trust {
            let r = r.scope("trust");
            t.slow.net.restore_params(&r.scope("slow"))?;
            let d = r.f64("dual", 2)?;
            *lock_dual(&t.dual)? = (d[0], d[1]);
        }
        Ok(())
    }
}

fn lock_dual(m: &Mutex<(f64, f64)>) -> anyhow::Result<std::sync::MutexGuard<'_, (f64, f64)>> {
    m.lock()
        .map_err(|_| anyhow::anyhow!("the trust region's multiplier poisoned by a panic"))
}

fn lock_opt(m: &Mutex<Adam>) -> anyhow::Result<std::sync::MutexGuard<'_, Adam>> {
    m.lock()
        .map_err(|_| anyhow::anyhow!("a model's optimiser poisoned by a panic"))
}

/// What the variational dynamics' objective (Eq. 15) needs from the M-step:
/// the value critic V_ψ, the discount, the known termination function and
/// the environment's clip for model states.
pub struct ValueTarget<'a> {
    pub value: &'a Mlp,
    pub gamma: f64,
    /// Whether the model transition s → s' ends the episode ([`crate::env::Env::ends`]).
    pub ends: &'a dyn Fn(&[f32], &[f32]) -> bool,
    pub clip: Option<f32>,
    /// The environment's reward of s → s' (`diagnostics.known_reward`): with
    /// `model.tilt` the score function the tilt uses it in place of p_r's.
    pub known_reward: Option<&'a KnownReward<'a>>,
    /// A known value in place of V_ψ (`diagnostics.exact_value`: the exact
    /// optimum's V*), with its gradient for the reparameterised tilt.
    pub exact_value: Option<&'a Arc<dyn ValueOracle>>,
}

/// A value function known in closed form or solved exactly, with its
/// gradient: what the tilt of Eq. 15 may read in place of V_ψ as a
/// diagnostic (the 2D world's V*, [`crate::exact2d::Solution`]).
pub trait ValueOracle: Send + Sync {
    /// V(s) at one model state.
    fn value(&self, s: &[f32]) -> f64;
    /// ∇_s V(s), one entry per state coordinate.
    fn gradient(&self, s: &[f32]) -> Vec<f64>;
}

impl ValueTarget<'_> {
    /// The value the tilt reads at the model states `next` [n, ds]: V_ψ
    /// (frozen), or V* interpolated on the exact solution's grid.
    pub fn value_at(&self, next: &Tensor) -> Result<Tensor> {
        match self.exact_value {
            Some(sol) => next.apply_op1_arc(Arc::new(Box::new(ExactValue(sol.clone())))),
            None => self.value.forward_frozen(next),
        }
    }
}

/// V(s') [n, 1] of a [`ValueOracle`] at states [n, d], as a candle op whose
/// backward is the oracle's gradient.
struct ExactValue(Arc<dyn ValueOracle>);

impl CustomOp1 for ExactValue {
    fn name(&self) -> &'static str {
        "rsvac-exact-value"
    }

    fn cpu_fwd(&self, st: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (n, d) = l.shape().dims2()?;
        let data = match (st, l.contiguous_offsets()) {
            (CpuStorage::F32(v), Some((a, b))) if d > 0 => &v[a..b],
            _ => candle_core::bail!("exact V: contiguous f32 states [n, d] only"),
        };
        let v = data
            .chunks_exact(d)
            .map(|s| self.0.value(s) as f32)
            .collect();
        Ok((CpuStorage::F32(v), Shape::from((n, 1))))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let (n, d) = arg.dims2()?;
        let host = arg.detach().flatten_all()?.to_vec1::<f32>()?;
        let dv: Vec<f32> = host
            .chunks_exact(d)
            .flat_map(|s| self.0.gradient(s).into_iter().map(|g| g as f32))
            .collect();
        let dv = Tensor::from_vec(dv, (n, d), arg.device())?;
        Ok(Some(dv.broadcast_mul(grad)?))
    }
}

/// The environment's reward of a transition s → s', if it has one.
pub type KnownReward<'a> = dyn Fn(&[f32], &[f32]) -> Option<f32> + 'a;

fn lock<T>(m: &Mutex<T>) -> Result<std::sync::MutexGuard<'_, T>> {
    m.lock()
        .map_err(|_| candle_core::Error::Msg("a model's lock poisoned by a panic".into()))
}

/// Clips model states to [−c, c] per coordinate (gradient 0 where clipped).
pub fn clip_state(s: Tensor, clip: Option<f32>) -> Result<Tensor> {
    match clip {
        Some(c) => s.clamp(-c, c),
        None => Ok(s),
    }
}

impl Models {
    pub fn new(
        ds: usize,
        da: usize,
        cfg: &ModelConfig,
        init: &mut Stream,
        dev: &Device,
    ) -> Result<Models> {
        let h = &cfg.hidden;
        let (dlo, dhi) = (cfg.dynamics_log_std_min, cfg.dynamics_log_std_max);
        let (rlo, rhi) = (cfg.reward_log_std_min, cfg.reward_log_std_max);
        let p_d = GaussianNet::new("p_d", (ds + da, ds), h, (dlo, dhi), init, dev)?;
        let r_in = 2 * ds + da + usize::from(cfg.reward_sees_done);
        let p_r = GaussianNet::new("p_r", (r_in, 1), h, (rlo, rhi), init, dev)?;
        let q_d = GaussianNet::new("q_d", (ds + da, ds), h, (dlo, dhi), init, dev)?;
        let q_r = GaussianNet::new("q_r", (r_in, 1), h, (rlo, rhi), init, dev)?;
        if cfg.variational_from_prior {
            q_d.net.copy_from(&p_d.net)?;
            q_r.net.copy_from(&p_r.net)?;
        }
        let trust = match cfg.trust_region.on() && cfg.next_state.learns_dynamics() {
            true => Some(Trust {
                cfg: cfg.trust_region,
                slow: q_d.copied("q_d_slow")?,
                dual: Mutex::new((0.0, 0.0)),
            }),
            false => None,
        };
        Ok(Models {
            opt_p: Mutex::new(Adam::for_nets(&[&p_d.net, &p_r.net], cfg.lr).named("prior model")),
            opt_q: Mutex::new(
                Adam::for_nets(&[&q_d.net, &q_r.net], cfg.lr).named("variational model"),
            ),
            p_d,
            p_r,
            q_d,
            q_r,
            reward_sees_done: cfg.reward_sees_done,
            closed_form_q_r: false,
            tilt: cfg.tilt,
            learn_dynamics: cfg.next_state.learns_dynamics(),
            trust,
        })
    }

    /// With `on` (`diagnostics.closed_form_q_r`), q_r is Lemma 4's optimum
    /// given the current p_r, N(μ_p + σ_p²/β, σ_p²), instead of its network.
    pub fn with_closed_form_q_r(mut self, on: bool) -> Self {
        self.closed_form_q_r = on;
        self
    }

    /// q_r's (mean, log σ) at the reward input `sas`, without gradients to
    /// the models: the trained network's, or with `diagnostics.closed_form_q_r` the
    /// maximiser of Eq. 14 for the Gaussian prior (Lemma 4, Eq. 20),
    /// N(μ_p + σ_p²/β, σ_p²), which is exact and never lags p_r.
    pub fn variational_reward(&self, sas: &Tensor, beta: f64) -> Result<(Tensor, Tensor)> {
        if self.closed_form_q_r {
            let (mu_p, ls_p) = self.p_r.dist_frozen(sas)?;
            let shift = ((&ls_p * 2.0)?.exp()? / beta)?;
            Ok(((mu_p + shift)?, ls_p))
        } else {
            self.q_r.dist_frozen(sas)
        }
    }

    /// The reward models' input: [s, a, s'], or [s, a, s', done(s')] with
    /// `model.reward_sees_done` (`done` is [n, 1], 1 at a terminal s'; callers
    /// build it only when [`Models::reward_sees_done`] says it is read). The
    /// known termination indicator is a function of s', so p(r|s, a, s') is
    /// the same distribution either way; as an input it lets the network
    /// switch between the per-step reward and the exit rewards at the edge of
    /// the square, a step in s' that an MLP on (s, a, s') alone blurs.
    pub fn reward_input(
        &self,
        obs: &Tensor,
        action: &Tensor,
        next: &Tensor,
        done: Option<&Tensor>,
    ) -> Result<Tensor> {
        match (self.reward_sees_done, done) {
            (true, Some(done)) => cat(&[obs, action, next, done]),
            (true, None) => candle_core::bail!("model.reward_sees_done: no done(s') given"),
            (false, _) => cat(&[obs, action, next]),
        }
    }

    /// [`Models::reward_input`] of a real batch's transitions.
    pub fn batch_reward_input(&self, b: &Batch) -> Result<Tensor> {
        self.reward_input(&b.obs, &b.action, &b.next_obs, Some(&b.done))
    }

    /// Whether the reward models read done(s') (`model.reward_sees_done`).
    pub fn reward_sees_done(&self) -> bool {
        self.reward_sees_done
    }

    /// With `model.trust_region`, the multiplier η after the last E-step
    /// and the KL(q̄_d ‖ q_φ) that step saw.
    pub fn trust_dual(&self) -> Result<Option<(f64, f64)>> {
        match &self.trust {
            Some(t) => Ok(Some(*lock(&t.dual)?)),
            None => Ok(None),
        }
    }

    /// Whether the dynamics models train (every `model.next_state.draw` but `real`).
    pub fn learns_dynamics(&self) -> bool {
        self.learn_dynamics
    }

    pub fn nets(&self) -> [&Mlp; 4] {
        [&self.p_d.net, &self.p_r.net, &self.q_d.net, &self.q_r.net]
    }

    /// One step of Eq. 12 on both priors:
    /// J_d(θ) = −E[log p_θ(s'|s, a)], J_r(θ) = −E[log p_θ(r|s, a, s')].
    pub fn prior_step(&self, b: &Batch) -> Result<(f32, f32)> {
        if !self.learn_dynamics {
            let sas = self.batch_reward_input(b)?;
            let (mu_r, ls_r) = self.p_r.dist(&sas)?;
            let nll_r = gaussian::log_prob(&b.reward, &mu_r, &ls_r)?
                .mean_all()?
                .neg()?;
            lock(&self.opt_p)?.backward_step(&nll_r)?;
            return Ok((0.0, nll_r.to_scalar()?));
        }
        let sa = cat(&[&b.obs, &b.action])?;
        let (mu_d, ls_d) = self.p_d.dist(&sa)?;
        let delta = (&b.next_obs - &b.obs)?;
        let nll_d = gaussian::log_prob(&delta, &mu_d, &ls_d)?
            .mean_all()?
            .neg()?;
        let sas = self.batch_reward_input(b)?;
        let (mu_r, ls_r) = self.p_r.dist(&sas)?;
        let nll_r = gaussian::log_prob(&b.reward, &mu_r, &ls_r)?
            .mean_all()?
            .neg()?;
        lock(&self.opt_p)?.backward_step(&(&nll_d + &nll_r)?)?;
        Ok((nll_d.to_scalar()?, nll_r.to_scalar()?))
    }

    /// One step on both variational models, Eq. 14 and Eq. 15, with the priors frozen.
    ///
    /// `eps_d` [n, ds] and `eps_r` [n, 1] are standard normal noise for the
    /// reparameterised samples. Returns (loss_d, loss_r, KL_d, KL_r) as batch means.
    pub fn variational_step(
        &self,
        b: &Batch,
        beta: f64,
        target: &ValueTarget<'_>,
        eps_d: &Tensor,
        eps_r: &Tensor,
    ) -> Result<[f32; 4]> {
        let sas = self.batch_reward_input(b)?;
        let (loss_r, kl_r) = if self.closed_form_q_r {
            // Nothing to train: Eq. 14's optimum, its value log E_p[exp(r/β)]
            // = μ_p/β + σ_p²/(2β²) and its KL σ_p²/(2β²), for the metrics.
            let (mu_p, ls_p) = self.p_r.dist_frozen(&sas)?;
            let kl = ((ls_p * 2.0)?.exp()? / (2.0 * beta * beta))?;
            let value = ((mu_p / beta)? + &kl)?;
            (value.mean_all()?.neg()?.detach(), kl.mean_all()?.detach())
        } else {
            variational_reward_loss(&self.q_r, &self.p_r, &sas, beta, eps_r)?
        };
        if !self.learn_dynamics {
            if !self.closed_form_q_r {
                lock(&self.opt_q)?.backward_step(&loss_r)?;
            }
            return Ok([0.0, loss_r.to_scalar()?, 0.0, kl_r.to_scalar()?]);
        }
        let (loss_d, kl_d, q) = match self.tilt {
            Tilt::Reparameterised {} => variational_dynamics_loss(self, b, beta, target, eps_d)?,
            Tilt::ScoreFunction { .. } => {
                variational_dynamics_loss_score(self, b, beta, target, eps_d)?
            }
            Tilt::WeightedFit { proposal, .. } => {
                variational_dynamics_fit(self, b, beta, target, eps_d, proposal)?
            }
        };
        // `model.trust_region`: the Lagrangian's term η·E_s KL(q̄_d ‖ q_φ),
        // on the q_φ(·|s, a) that Eq. 15's loss evaluated.
        let trust = match &self.trust {
            Some(t) => {
                let kl = trust_kl(&t.slow, &q, b)?;
                let eta = lock(&t.dual)?.0;
                Some((t, (&kl * eta)?, kl))
            }
            None => None,
        };
        let step = match &trust {
            Some((_, penalty, _)) => (&loss_d + penalty)?,
            None => loss_d.clone(),
        };
        if self.closed_form_q_r {
            lock(&self.opt_q)?.backward_step(&step)?;
        } else {
            lock(&self.opt_q)?.backward_step(&(&step + &loss_r)?)?;
        }
        if let Some((t, _, kl)) = trust {
            // The dual's step on η, from the KL before this step (as the
            // penalty saw it), then q̄_d's Polyak step towards the new q_φ.
            let kl = f64::from(kl.to_scalar::<f32>()?);
            let mut dual = lock(&t.dual)?;
            *dual = ((dual.0 + t.cfg.dual_lr * (kl - t.cfg.kl)).max(0.0), kl);
            t.slow.net.polyak_from(&self.q_d.net, t.cfg.tau)?;
        }
        Ok([
            loss_d.to_scalar()?,
            loss_r.to_scalar()?,
            kl_d.to_scalar()?,
            kl_r.to_scalar()?,
        ])
    }
}

/// The trust region's constraint: the batch mean of KL(q̄_d(·|s, a) ‖
/// q_φ(·|s, a)), q̄_d frozen, with gradients to q_φ through `q`, its
/// (μ, log σ) at the batch's (s, a).
fn trust_kl(slow: &GaussianNet, q: &(Tensor, Tensor), b: &Batch) -> Result<Tensor> {
    let sa = cat(&[&b.obs, &b.action])?;
    let (mu_s, ls_s) = slow.dist_frozen(&sa)?;
    gaussian::kl(&mu_s.detach(), &ls_s.detach(), &q.0, &q.1)?.mean_all()
}

/// Eq. 14, negated for descent: −E[f_φ(ε; s, a)/β − log q_φ/p_θ], with the
/// log-ratio's expectation under q taken in closed form (the Gaussian KL),
/// which has the same expectation as the single-sample estimate and less
/// variance. Its maximiser is q_r = N(μ_p + σ_p²/β, σ_p²) (Lemma 4).
/// Returns (loss, mean KL(q_r ‖ p_r)).
/// `sas` is the reward models' input ([`Models::reward_input`]).
pub fn variational_reward_loss(
    q_r: &GaussianNet,
    p_r: &GaussianNet,
    sas: &Tensor,
    beta: f64,
    eps: &Tensor,
) -> Result<(Tensor, Tensor)> {
    let (mu_q, ls_q) = q_r.dist(sas)?;
    let (mu_p, ls_p) = p_r.dist_frozen(sas)?;
    let (mu_p, ls_p) = (mu_p.detach(), ls_p.detach());
    let r = (&mu_q + (ls_q.exp()? * eps)?)?;
    let kl = gaussian::kl(&mu_q, &ls_q, &mu_p, &ls_p)?;
    let objective = ((r / beta)? - &kl)?;
    Ok((objective.mean_all()?.neg()?, kl.mean_all()?))
}

/// Eq. 15, negated for descent, for a reward that depends on s':
/// −E[ (μ_r(s̃')/β + σ_r(s̃')²/(2β²)) + γ (1 − done(s̃')) V_ψ(s̃')/β − KL(q_d ‖ p_d) ],
/// with s̃' = s + μ_q + σ_q ε reparameterised (g_φ(ε; s, a)) and clipped to the
/// environment's model box (`ValueTarget::clip`), as the reference does. The first bracket
/// is log E_{p_r}[exp(r/β)] for the Gaussian prior reward, the reward's soft
/// value; V_ψ is in reward units, so it enters as V_ψ/β (Eq. 2's units). The
/// log-ratio's expectation is the closed-form KL, as in Eq. 14.
/// Gradients flow through p_r and V_ψ into s̃' but only q_d is stepped.
/// Returns (loss, mean KL(q_d ‖ p_d), q_d's (μ, log σ) at the batch).
pub fn variational_dynamics_loss(
    m: &Models,
    b: &Batch,
    beta: f64,
    target: &ValueTarget<'_>,
    eps: &Tensor,
) -> Result<(Tensor, Tensor, (Tensor, Tensor))> {
    let sa = cat(&[&b.obs, &b.action])?;
    let (mu_q, ls_q) = m.q_d.dist(&sa)?;
    let (mu_p, ls_p) = m.p_d.dist_frozen(&sa)?;
    let (mu_p, ls_p) = (mu_p.detach(), ls_p.detach());
    let next = clip_state(((&b.obs + &mu_q)? + (ls_q.exp()? * eps)?)?, target.clip)?;
    let alive = alive_mask(&b.obs, &next, target.ends)?;
    let dead = dead_flags(m, &alive)?;
    let sas = m.reward_input(&b.obs, &b.action, &next, dead.as_ref())?;
    let (mu_r, ls_r) = m.p_r.dist_frozen(&sas)?;
    let soft_reward = ((&mu_r / beta)? + ((ls_r * 2.0)?.exp()? / (2.0 * beta * beta))?)?;
    let v = target.value_at(&next)?;
    let future = ((v * alive)? * (target.gamma / beta))?;
    let kl = gaussian::kl(&mu_q, &ls_q, &mu_p, &ls_p)?;
    let objective = ((soft_reward + future)? - &kl)?;
    Ok((objective.mean_all()?.neg()?, kl.mean_all()?, (mu_q, ls_q)))
}

/// Eq. 15 as [`variational_dynamics_loss`], differentiated by the score
/// function instead of the reparameterisation:
/// ∇_φ E_q[f(s')] = E_q[(f(s') − b) ∇_φ log q_φ(s'|s, a)], with
/// f(s') = soft reward + γ (1 − done(s')) V_ψ(s'), in units of β, from K
/// samples per state (`eps` is [K·n, ds], sample j of row i at j·n + i) and
/// the leave-one-out baseline b = mean of the other K − 1 samples' f. f needs
/// no gradient, so with [`ValueTarget::known_reward`] the reward is the
/// environment's, r(s, s')/β, discontinuous at the edges as it is; otherwise
/// p_r's soft reward μ_r/β + σ_r²/(2β²). The KL stays in closed form. The
/// returned loss has the value −(mean f − mean KL) and the surrogate's
/// gradient; the KL and q_d's (μ, log σ) as [`variational_dynamics_loss`]'s.
pub fn variational_dynamics_loss_score(
    m: &Models,
    b: &Batch,
    beta: f64,
    target: &ValueTarget<'_>,
    eps: &Tensor,
) -> Result<(Tensor, Tensor, (Tensor, Tensor))> {
    let (n, _) = b.obs.dims2()?;
    let k = eps.dim(0)? / n;
    if k < 2 || k * n != eps.dim(0)? {
        candle_core::bail!(
            "score-function tilt: {} noise rows for {n} states",
            eps.dim(0)?
        );
    }
    let sa = cat(&[&b.obs, &b.action])?;
    let (mu_q, ls_q) = m.q_d.dist(&sa)?;
    let (mu_p, ls_p) = m.p_d.dist_frozen(&sa)?;
    let (mu_p, ls_p) = (mu_p.detach(), ls_p.detach());
    let (mu_k, ls_k) = (mu_q.repeat((k, 1))?, ls_q.repeat((k, 1))?);
    let obs_k = b.obs.repeat((k, 1))?;
    let delta = (mu_k.detach() + (ls_k.detach().exp()? * eps)?)?;
    let next = clip_state((&obs_k + &delta)?, target.clip)?.detach();
    let act_k = b.action.repeat((k, 1))?;
    let f = log_tilt(m, &obs_k, &act_k, &next, beta, target)?;
    let sum = f
        .reshape((k, n))?
        .sum_keepdim(0)?
        .repeat((k, 1))?
        .reshape((k * n, 1))?;
    let baseline = ((sum - &f)? / (k as f64 - 1.0))?;
    let advantage = (&f - baseline)?.detach();
    let log_q = gaussian::log_prob(&delta, &mu_k, &ls_k)?;
    let surrogate = (advantage * log_q)?.mean_all()?;
    let kl = gaussian::kl(&mu_q, &ls_q, &mu_p, &ls_p)?;
    let objective = ((f.mean_all()? + (&surrogate - surrogate.detach())?)? - kl.mean_all()?)?;
    Ok((objective.neg()?, kl.mean_all()?, (mu_q, ls_q)))
}

/// `model.tilt.gradient = weighted_fit`: q_φ fitted to Eq. 15's optimum
/// q*(s'|s, a) ∝ p_θ(s'|s, a) exp f(s') (Theorem 2; f of [`log_tilt`]) by
/// weighted maximum likelihood, the forward projection
/// argmin_φ KL(q* ‖ q_φ) = argmax_φ E_{q*}[log q_φ(s'|s, a)]:
/// the loss −(1/n) Σ_i Σ_j w̄_ij log q_φ(Δ_ij | s_i, a_i), with K candidate
/// moves Δ_ij per state ([`tilted_candidates`]; `eps` is [K·n, ds]) and
/// w̄_ij their importance weights normalised over j. With `proposal` =
/// mixture the odd candidates are drawn from q_φ itself (held fixed in the
/// weights), so that the fit can follow a q* that lies in p_θ's tail. Where
/// q* is Gaussian (a value linear in s', no edge) this and Eq. 15's reverse
/// projection have the same optimum, q* itself; where an edge cuts q*, this
/// one keeps q*'s mean and spread. Returns the loss (the weighted negative
/// log-likelihood, not Eq. 15's value), the mean KL(q_d ‖ p_d) and q_d's
/// (μ, log σ) as [`variational_dynamics_loss`]'s.
pub fn variational_dynamics_fit(
    m: &Models,
    b: &Batch,
    beta: f64,
    target: &ValueTarget<'_>,
    eps: &Tensor,
    proposal: ResampledProposal,
) -> Result<(Tensor, Tensor, (Tensor, Tensor))> {
    let (n, _) = b.obs.dims2()?;
    let k = eps.dim(0)? / n;
    if k < 2 || k * n != eps.dim(0)? {
        candle_core::bail!("weighted fit: {} noise rows for {n} states", eps.dim(0)?);
    }
    let sa = cat(&[&b.obs, &b.action])?;
    let (mu_q, ls_q) = m.q_d.dist(&sa)?;
    let (mu_p, ls_p) = m.p_d.dist_frozen(&sa)?;
    let (mu_p, ls_p) = (mu_p.detach(), ls_p.detach());
    let held = (mu_q.detach(), ls_q.detach());
    let from_q_d = match proposal {
        ResampledProposal::Prior => None,
        ResampledProposal::Mixture => Some((&held.0, &held.1)),
    };
    let c = tilted_candidates(m, &b.obs, &b.action, beta, target, eps, from_q_d)?;
    let mut w = vec![0f32; k * n];
    for i in 0..n {
        let (_, mass, total) = snis_mass(|j| c.log_w[j * n + i], k);
        for (j, mj) in mass.iter().enumerate() {
            w[j * n + i] = (mj / total) as f32;
        }
    }
    let w = Tensor::from_vec(w, (k * n, 1), b.obs.device())?;
    let (mu_k, ls_k) = (mu_q.repeat((k, 1))?, ls_q.repeat((k, 1))?);
    let log_q = gaussian::log_prob(&c.delta, &mu_k, &ls_k)?;
    let loss = ((w * log_q)?.sum_all()? / -(n as f64))?;
    let kl = gaussian::kl(&mu_q, &ls_q, &mu_p, &ls_p)?;
    Ok((loss, kl.mean_all()?, (mu_q, ls_q)))
}

/// The tilt's exponent of Theorem 2 at model transitions s → s' (rows of
/// `obs`, `action`, `next`), in units of β: f(s') = soft reward + γ (1 −
/// done(s')) V(s') / β, so that q*(s'|s, a) ∝ p(s'|s, a) exp f(s'). The soft
/// reward is the environment's r(s, s')/β with [`ValueTarget::known_reward`],
/// else p_r's log E[exp(r/β)] = μ_r/β + σ_r²/(2β²) (Lemma 4). Constant [n, 1].
fn log_tilt(
    m: &Models,
    obs: &Tensor,
    action: &Tensor,
    next: &Tensor,
    beta: f64,
    target: &ValueTarget<'_>,
) -> Result<Tensor> {
    let (n, ds) = obs.dims2()?;
    let alive = alive_mask(obs, next, target.ends)?;
    let reward = match target.known_reward {
        Some(r) => {
            let s = obs.flatten_all()?.to_vec1::<f32>()?;
            let s2 = next.flatten_all()?.to_vec1::<f32>()?;
            let mut v = Vec::with_capacity(n);
            for i in 0..n {
                let at = i * ds..(i + 1) * ds;
                let r = r(&s[at.clone()], &s2[at]).ok_or_else(|| {
                    candle_core::Error::Msg("diagnostics.known_reward: no known reward".into())
                })?;
                v.push((r as f64 / beta) as f32);
            }
            Tensor::from_vec(v, (n, 1), obs.device())?
        }
        None => {
            let dead = dead_flags(m, &alive)?;
            let sas = m.reward_input(obs, action, next, dead.as_ref())?;
            let (mu_r, ls_r) = m.p_r.dist_frozen(&sas)?;
            ((&mu_r / beta)? + ((ls_r * 2.0)?.exp()? / (2.0 * beta * beta))?)?
        }
    };
    let v = target.value_at(next)?;
    Ok((reward + ((v * alive)? * (target.gamma / beta))?)?.detach())
}

/// The random inputs of [`resample_tilted`] for n states.
pub struct Resampling {
    /// Standard normals [K·n, ds]: candidate j of row i at j·n + i.
    pub eps: Tensor,
    /// One uniform per row: which candidate it takes.
    pub picks: Vec<f64>,
}

/// Draws s' from Theorem 2's optimal variational dynamics with the learned
/// models in place of the true ones (`model.next_state.draw = resampled`):
/// q*(s'|s, a) ∝ p_θ(s'|s, a) exp f(s') with f of [`log_tilt`], by
/// self-normalised importance resampling of K candidate moves (`draws`;
/// [`tilted_candidates`], with `from_q_d` for `model.next_state.proposal =
/// mixture`). Unlike the Gaussian q_φ, q* can
/// take any shape, e.g. the truncation of p_θ where a wall cuts its mass off
/// (App. D.1). Returns the drawn states [n, ds] and log q*(s')/p_θ(s') =
/// f(s') − log Z, with log Z estimated by log (1/K) Σ_j w_j, for Eq. 11's
/// log-ratio.
pub fn resample_tilted(
    m: &Models,
    obs: &Tensor,
    action: &Tensor,
    beta: f64,
    target: &ValueTarget<'_>,
    draws: &Resampling,
    from_q_d: Option<(&Tensor, &Tensor)>,
) -> Result<(Vec<f32>, Vec<f32>)> {
    let Resampling { eps, picks } = draws;
    let (n, ds) = obs.dims2()?;
    let k = eps.dim(0)? / n;
    if k < 2 || k * n != eps.dim(0)? || picks.len() != n {
        candle_core::bail!(
            "resampled q_d: {} noise rows and {} picks for {n} states",
            eps.dim(0)?,
            picks.len()
        );
    }
    let Candidates { next, f, log_w, .. } =
        tilted_candidates(m, obs, action, beta, target, eps, from_q_d)?;
    let cand = next.flatten_all()?.to_vec1::<f32>()?;
    let (mut drawn, mut ratio) = (Vec::with_capacity(n * ds), Vec::with_capacity(n));
    for (i, &u) in picks.iter().enumerate() {
        let (pick, top, total) = snis_pick(|j| log_w[j * n + i], k, u);
        let row = pick * n + i;
        drawn.extend_from_slice(&cand[row * ds..(row + 1) * ds]);
        ratio.push((f[row] - top - (total / k as f64).ln()) as f32);
    }
    Ok((drawn, ratio))
}

/// K candidate moves of each of n states (rows of `obs`, `action`; `eps` is
/// [K·n, ds], candidate j of row i at j·n + i) with the log-weights of
/// self-normalised importance sampling from Theorem 2's q*(s'|s, a) ∝
/// p_θ(s'|s, a) exp f(s'), f of [`log_tilt`]. The candidates are p_θ's
/// moves, or with `from_q_d` = q_φ's (μ, log σ) the odd ones are q_φ's,
/// weighed by the deterministic mixture's balance heuristic (Veach & Guibas
/// 1995): w = p_θ exp f / ((K_p p_θ + K_q q_φ)/K).
/// Shared by [`resample_tilted`] and [`variational_dynamics_fit`].
fn tilted_candidates(
    m: &Models,
    obs: &Tensor,
    action: &Tensor,
    beta: f64,
    target: &ValueTarget<'_>,
    eps: &Tensor,
    from_q_d: Option<(&Tensor, &Tensor)>,
) -> Result<Candidates> {
    let k = eps.dim(0)? / obs.dim(0)?;
    let sa = cat(&[obs, action])?;
    let (mu_p, ls_p) = m.p_d.dist_frozen(&sa)?;
    let (mu_pk, ls_pk) = (mu_p.repeat((k, 1))?, ls_p.repeat((k, 1))?);
    let (mu_k, ls_k) = match from_q_d {
        None => (mu_pk.clone(), ls_pk.clone()),
        Some((mu_q, ls_q)) => {
            // Candidate j's block of rows: p_θ's for even j, q_φ's for odd.
            let alternate = |p: &Tensor, q: &Tensor| {
                let blocks: Vec<&Tensor> = (0..k).map(|j| if j % 2 == 0 { p } else { q }).collect();
                Tensor::cat(&blocks, 0)
            };
            (alternate(&mu_p, mu_q)?, alternate(&ls_p, ls_q)?)
        }
    };
    let obs_k = obs.repeat((k, 1))?;
    let act_k = action.repeat((k, 1))?;
    let delta = (mu_k + (ls_k.exp()? * eps)?)?.detach();
    let next = clip_state((&obs_k + &delta)?, target.clip)?.detach();
    let host = |t: &Tensor| t.flatten_all()?.to_vec1::<f32>();
    let f: Vec<f64> = host(&log_tilt(m, &obs_k, &act_k, &next, beta, target)?)?
        .into_iter()
        .map(f64::from)
        .collect();
    // log w = f + log p_θ − log of the proposal's density (0 for p_θ's own).
    let mut log_w = f.clone();
    if let Some((mu_q, ls_q)) = from_q_d {
        let lp = host(&gaussian::log_prob(&delta, &mu_pk, &ls_pk)?)?;
        let (mu_qk, ls_qk) = (mu_q.repeat((k, 1))?, ls_q.repeat((k, 1))?);
        let lq = host(&gaussian::log_prob(&delta, &mu_qk, &ls_qk)?)?;
        let share_q = (k / 2) as f64 / k as f64;
        for ((w, &lp), &lq) in log_w.iter_mut().zip(&lp).zip(&lq) {
            let (lp, lq) = (lp as f64, lq as f64);
            let top = lp.max(lq);
            let mix = top + ((1.0 - share_q) * (lp - top).exp() + share_q * (lq - top).exp()).ln();
            *w += lp - mix;
        }
    }
    Ok(Candidates {
        delta,
        next,
        f,
        log_w,
    })
}

/// [`tilted_candidates`]' result: the moves s' − s [K·n, ds] and the states
/// s' they reach, clipped to the model box [K·n, ds] (constants), f(s') and
/// log w per candidate.
struct Candidates {
    delta: Tensor,
    next: Tensor,
    f: Vec<f64>,
    log_w: Vec<f64>,
}

/// Self-normalised importance resampling's draw: the index j < k with
/// probability w_j / Σ w, w_j = exp(log_w(j)), for the uniform `u`, and the
/// weights' scale: (max log w, Σ exp(log w − max)), so that log (1/k) Σ w =
/// max + ln(Σ/k).
pub(crate) fn snis_pick(log_w: impl Fn(usize) -> f64, k: usize, u: f64) -> (usize, f64, f64) {
    let (top, mass, total) = snis_mass(log_w, k);
    let (mut pick, mut acc) = (k - 1, 0.0);
    for (j, mj) in mass.iter().enumerate() {
        acc += mj;
        if u * total < acc {
            pick = j;
            break;
        }
    }
    (pick, top, total)
}

/// The k weights w_j = exp(log_w(j)) scaled by their largest: (max log w,
/// each w_j / max w, their sum), so that w_j / Σ w = mass_j / sum.
fn snis_mass(log_w: impl Fn(usize) -> f64, k: usize) -> (f64, Vec<f64>, f64) {
    let top = (0..k).map(&log_w).fold(f64::NEG_INFINITY, f64::max);
    let mass: Vec<f64> = (0..k).map(|j| (log_w(j) - top).exp()).collect();
    let total: f64 = mass.iter().sum();
    (top, mass, total)
}

/// done(s') = 1 − alive, where the reward models read it.
fn dead_flags(m: &Models, alive: &Tensor) -> Result<Option<Tensor>> {
    m.reward_sees_done()
        .then(|| alive.affine(-1.0, 1.0))
        .transpose()
}

/// 1 − done(s → s') per row, as an [n, 1] constant.
pub fn alive_mask(
    obs: &Tensor,
    next: &Tensor,
    ends: &dyn Fn(&[f32], &[f32]) -> bool,
) -> Result<Tensor> {
    let (n, d) = next.dims2()?;
    let host = next.detach().flatten_all()?.to_vec1::<f32>()?;
    let from = obs.detach().flatten_all()?.to_vec1::<f32>()?;
    let alive: Vec<f32> = host
        .chunks_exact(d)
        .zip(from.chunks_exact(obs.dim(1)?))
        .map(|(s2, s)| if ends(s, s2) { 0.0 } else { 1.0 })
        .collect();
    Tensor::from_vec(alive, (n, 1), next.device())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::StreamName;

    fn tensor(v: Vec<f32>, n: usize) -> Tensor {
        let d = v.len() / n;
        Tensor::from_vec(v, (n, d), &Device::Cpu).unwrap()
    }

    /// A linear value V(s) = c·s, known with its gradient.
    struct Linear([f64; 2]);

    impl ValueOracle for Linear {
        fn value(&self, s: &[f32]) -> f64 {
            self.0[0] * s[0] as f64 + self.0[1] * s[1] as f64
        }
        fn gradient(&self, _s: &[f32]) -> Vec<f64> {
            self.0.to_vec()
        }
    }

    /// The resampler on n copies of one (s, a) with p_θ as initialised and a
    /// value linear in y, V(s') = c·y', c set so
    /// that Theorem 2's q* is p_θ shifted by `shift`·σ_y in y. With
    /// `q_shift` = Some(t) the odd candidates come from q_φ = p_θ shifted by
    /// t·σ_y in y. Returns (σ_y, the draws' mean shift in y over σ_y, their
    /// x mean's error over σ_y, the mean log q*/p_θ, q*'s KL from p_θ).
    fn tilted_draws(beta: f64, shift: f64, k: usize, q_shift: Option<f64>) -> [f64; 5] {
        let dev = Device::Cpu;
        let cfg = ModelConfig {
            hidden: vec![16],
            ..ModelConfig::default()
        };
        let m = Models::new(2, 2, &cfg, &mut Stream::new(3, StreamName::Init), &dev).unwrap();
        let (n, gamma) = (4000, 0.9);
        let (s, a) = ([0.5f32, -0.5], [0.6f32, 0.8]);
        let obs = tensor(s.repeat(n), n);
        let action = tensor(a.repeat(n), n);
        let (mu_p, ls_p) = m.p_d.dist_frozen(&cat(&[&obs, &action]).unwrap()).unwrap();
        let mu0 = mu_p.to_vec2::<f32>().unwrap()[0].clone();
        let sd_y = ls_p.to_vec2::<f32>().unwrap()[0][1].exp() as f64;
        let never = |_: &[f32], _: &[f32]| false;
        let zero = |_: &[f32], _: &[f32]| Some(0.0f32);
        let mut rng = Stream::new(3, StreamName::Model);
        // q* shifts p_θ by σ_y² γ c/β: this c makes it `shift`·σ_y.
        let c = shift * beta / (gamma * sd_y);
        let sol: Arc<dyn ValueOracle> = Arc::new(Linear([0.0, c]));
        let net = Mlp::new("v", &[2, 4, 1], &mut Stream::new(1, StreamName::Init), &dev).unwrap();
        let target = ValueTarget {
            value: &net,
            gamma,
            ends: &never,
            clip: None,
            known_reward: Some(&zero),
            exact_value: Some(&sol),
        };
        let eps = Tensor::from_vec(rng.normals(n * k * 2), (n * k, 2), &dev).unwrap();
        let picks: Vec<f64> = (0..n).map(|_| rng.uniform_f64(0.0, 1.0)).collect();
        let mu_q = q_shift.map(|t| {
            let up = Tensor::from_vec(vec![0.0f32, (t * sd_y) as f32], (1, 2), &dev).unwrap();
            mu_p.broadcast_add(&up).unwrap()
        });
        let from_q_d = mu_q.as_ref().map(|mu_q| (mu_q, &ls_p));
        let draws = super::Resampling { eps, picks };
        let (drawn, ratio) =
            resample_tilted(&m, &obs, &action, beta, &target, &draws, from_q_d).unwrap();
        let mean = |d: usize| {
            let sum: f64 = drawn.iter().skip(d).step_by(2).map(|&x| x as f64).sum();
            sum / n as f64 - s[d] as f64 - mu0[d] as f64
        };
        let lr = ratio.iter().map(|&x| x as f64).sum::<f64>() / n as f64;
        [
            sd_y,
            mean(1) / sd_y,
            mean(0) / sd_y,
            lr,
            shift * shift / 2.0,
        ]
    }

    /// [`tilted_draws`]' result: the draws' mean is `shift`·σ_y out in y and
    /// on p_θ's in x to within `tol_mean`·σ_y, the mean log-ratio q*'s KL to
    /// within `tol_kl` nats.
    fn assert_reaches(what: &str, draws: [f64; 5], shift: f64, tol_mean: f64, tol_kl: f64) {
        let [sd_y, my, ex, lr, kl] = draws;
        assert!(
            (my - shift).abs() < tol_mean && ex.abs() < tol_mean,
            "{what}: mean shift {my}σ_y (x off by {ex}σ_y), want {shift} (σ_y {sd_y})"
        );
        assert!(
            (lr - kl).abs() < tol_kl,
            "{what}: mean log q*/p {lr}, KL {kl}"
        );
    }

    /// `model.next_state.draw = resampled`: for a value linear in y, Theorem 2's q* of a
    /// Gaussian p_θ is p_θ shifted by σ_y² γ c/β in y, and the mean of log
    /// q*/p_θ is their KL, σ_y² (γ c/β)²/2; the resampler's draws and ratios
    /// match both, for both signs of β (one σ_y, up for β > 0 and down for
    /// β < 0: SNIS with K = 64 resolves it well).
    #[test]
    fn resampling_draws_theorem_2s_tilt_of_the_prior() {
        for (beta, shift) in [(2.0f64, 1.0), (-2.0, -1.0)] {
            let draws = tilted_draws(beta, shift, 64, None);
            assert_reaches(&format!("β {beta}"), draws, shift, 0.1, 0.05);
        }
    }

    /// `model.next_state.proposal = mixture`: where q* lies in p_θ's tail (3σ_y
    /// out, KL 4.5 nats), K = 64 moves of p_θ alone fall short of it (they
    /// measured 2.0σ_y and 2.3 nats), but with half the candidates from a q_φ
    /// near q* (at 2.4σ_y) both the draws' mean and the log-ratio's
    /// normaliser come right; with a q_φ on the wrong side of a one-σ_y
    /// tilt, the weights still correct it (the prior's half keeps the tail).
    #[test]
    fn the_mixture_proposal_reaches_a_tilt_in_the_priors_tail() {
        let k = 64;
        for (beta, shift) in [(2.0f64, 3.0), (-2.0, -3.0)] {
            let [_, my, _, lr, kl] = tilted_draws(beta, shift, k, None);
            assert!(
                (my - shift).abs() > 0.5 && kl - lr > 1.0,
                "β {beta}: the prior alone: mean shift {my}σ_y, log-ratio {lr}, KL {kl}"
            );
            let draws = tilted_draws(beta, shift, k, Some(shift * 0.8));
            assert_reaches(&format!("β {beta}, mixture"), draws, shift, 0.05, 0.15);
            let one = 1.0f64.copysign(shift);
            let [_, my, _, _, _] = tilted_draws(beta, one, k, Some(-shift));
            assert!(
                (my - one).abs() < 0.1,
                "β {beta}: q_φ on the wrong side: mean shift {my}σ_y, want {one}"
            );
        }
    }

    /// Optimising Eq. 14 alone drives q_r to the closed form of Lemma 4 for a
    /// Gaussian prior: N(μ + σ²/β, σ²), for both signs of β.
    #[test]
    fn variational_reward_converges_to_the_tilted_gaussian() {
        for beta in [2.0f64, -2.0] {
            let dev = Device::Cpu;
            let mut init = Stream::new(11, StreamName::Init);
            let mut noise = Stream::new(11, StreamName::Model);
            let cfg = ModelConfig {
                hidden: vec![16],
                lr: 3e-3,
                reward_log_std_min: -3.0,
                reward_log_std_max: 2.0,
                ..Default::default()
            };
            let m = Models::new(1, 1, &cfg, &mut init, &dev).unwrap();
            let n = 64;
            let b = |s: &mut Stream| reward_batch(s, n);
            for _ in 0..3000 {
                let batch = b(&mut noise);
                m.prior_step(&batch).unwrap();
                let eps = Tensor::from_vec(noise.normals(n), (n, 1), &dev).unwrap();
                let sas = m.batch_reward_input(&batch).unwrap();
                let (loss, _) = variational_reward_loss(&m.q_r, &m.p_r, &sas, beta, &eps).unwrap();
                m.opt_q.lock().unwrap().backward_step(&loss).unwrap();
            }
            assert_q_r_tilted(&m, &b(&mut noise), beta, &format!("beta {beta}"));
        }
    }

    /// With `model.next_state.draw = real` (no dynamics to learn), the E-step's
    /// two steps train the reward models alone: q_r reaches Lemma 4's
    /// N(μ_p + σ_p²/β, σ_p²) for both signs of β, and p_d, q_d never move.
    #[test]
    fn the_reward_only_e_step_tilts_q_r_and_leaves_the_dynamics_alone() {
        for beta in [2.0f64, -2.0] {
            let dev = Device::Cpu;
            let mut init = Stream::new(12, StreamName::Init);
            let mut noise = Stream::new(12, StreamName::Model);
            let cfg = ModelConfig {
                hidden: vec![16],
                lr: 3e-3,
                reward_log_std_min: -3.0,
                reward_log_std_max: 2.0,
                next_state: crate::config::NextState::Real {},
                ..Default::default()
            };
            let m = Models::new(1, 1, &cfg, &mut init, &dev).unwrap();
            assert!(!m.learns_dynamics());
            let params = |net: &Mlp| -> Vec<f32> {
                net.vars()
                    .iter()
                    .flat_map(|v| v.flatten_all().unwrap().to_vec1::<f32>().unwrap())
                    .collect()
            };
            let (p_d0, q_d0) = (params(&m.p_d.net), params(&m.q_d.net));
            let value = Mlp::new("value", &[1, 4, 1], &mut init, &dev).unwrap();
            let never = |_: &[f32], _: &[f32]| false;
            let target = ValueTarget {
                value: &value,
                gamma: 0.99,
                ends: &never,
                clip: None,
                known_reward: None,
                exact_value: None,
            };
            let n = 64;
            let b = |s: &mut Stream| reward_batch(s, n);
            let no_eps_d = Tensor::zeros((0, 1), candle_core::DType::F32, &dev).unwrap();
            for _ in 0..3000 {
                let batch = b(&mut noise);
                let (nll_d, _) = m.prior_step(&batch).unwrap();
                assert_eq!(nll_d, 0.0);
                let eps = Tensor::from_vec(noise.normals(n), (n, 1), &dev).unwrap();
                let [loss_d, _, kl_d, _] = m
                    .variational_step(&batch, beta, &target, &no_eps_d, &eps)
                    .unwrap();
                assert_eq!((loss_d, kl_d), (0.0, 0.0));
            }
            assert_eq!(params(&m.p_d.net), p_d0, "p_d stood still");
            assert_eq!(params(&m.q_d.net), q_d0, "q_d stood still");
            assert_q_r_tilted(
                &m,
                &b(&mut noise),
                beta,
                &format!("reward only, beta {beta}"),
            );
        }
    }

    /// n transitions of 1-D states and actions uniform in [−1, 1], rewards
    /// N(1, 0.5²) independent of them.
    fn reward_batch(s: &mut Stream, n: usize) -> Batch {
        Batch {
            obs: tensor((0..n).map(|_| s.uniform(-1.0, 1.0)).collect(), n),
            action: tensor((0..n).map(|_| s.uniform(-1.0, 1.0)).collect(), n),
            next_obs: tensor((0..n).map(|_| s.uniform(-1.0, 1.0)).collect(), n),
            reward: tensor((0..n).map(|_| 1.0 + 0.5 * s.normal()).collect(), n),
            done: tensor(vec![0.0; n], n),
        }
    }

    /// p_r fits the batches' rewards N(1, 0.5²) and q_r is Lemma 4's tilt of
    /// it, N(μ_p + σ_p²/β, σ_p²), on average over `batch`.
    fn assert_q_r_tilted(m: &Models, batch: &Batch, beta: f64, what: &str) {
        let sas = m.batch_reward_input(batch).unwrap();
        let (mp, lp) = m.p_r.dist(&sas).unwrap();
        let (mq, lq) = m.q_r.dist(&sas).unwrap();
        let mean = |t: Tensor| t.mean_all().unwrap().to_scalar::<f32>().unwrap() as f64;
        let fit = [
            mean(mp),
            mean(lp.exp().unwrap()),
            mean(mq),
            mean(lq.exp().unwrap()),
        ];
        assert_tilted_gaussian(what, fit, (1.0, 0.5, 0.1), 1.0 / beta, 0.05);
    }

    /// A fitted prior N(μ_p, σ_p²) and variational model N(μ_q, σ_q²), as
    /// `[μ_p, σ_p, μ_q, σ_q]`: the prior is `want_prior` = (mean, std) to
    /// within its third field, and q is the tilted Gaussian of Lemma 4 /
    /// Theorem 2, N(μ_p + `shift_per_var`·σ_p², σ_p²), to within `tol`.
    fn assert_tilted_gaussian(
        what: &str,
        [mp, sp, mq, sq]: [f64; 4],
        want_prior: (f64, f64, f64),
        shift_per_var: f64,
        tol: f64,
    ) {
        let (m0, s0, prior_tol) = want_prior;
        assert!(
            (mp - m0).abs() < prior_tol && (sp - s0).abs() < prior_tol,
            "{what}: prior {mp} {sp}"
        );
        let want = mp + shift_per_var * sp * sp;
        assert!((mq - want).abs() < tol, "{what}: q mean {mq}, want {want}");
        assert!((sq - sp).abs() < tol, "{what}: q std {sq}, prior std {sp}");
    }

    /// V(s') = 2 s': one linear layer.
    fn two_s(init: &mut Stream, dev: &Device) -> Mlp {
        let value = Mlp::new("v", &[1, 1], init, dev).unwrap();
        for (name, var) in value.named_vars() {
            let v = if name.ends_with("weight") {
                2.0f32
            } else {
                0.0
            };
            var.set(&Tensor::from_vec(vec![v], var.shape(), dev).unwrap())
                .unwrap();
        }
        value
    }

    fn never_ends(_: &[f32], _: &[f32]) -> bool {
        false
    }

    /// Eq. 15's target with `value`, γ = 0.5 and no episode ends.
    fn half_discounted(value: &Mlp) -> ValueTarget<'_> {
        ValueTarget {
            value,
            gamma: 0.5,
            ends: &never_ends,
            clip: None,
            known_reward: None,
            exact_value: None,
        }
    }

    /// `n` one-dimensional moves s' = s + 0.5 + 0.3 ε, s and a uniform in
    /// [−1, 1], no reward, none ending.
    fn shifted_batch(s: &mut Stream, n: usize) -> Batch {
        let obs: Vec<f32> = (0..n).map(|_| s.uniform(-1.0, 1.0)).collect();
        let next: Vec<f32> = obs.iter().map(|o| o + 0.5 + 0.3 * s.normal()).collect();
        Batch {
            obs: tensor(obs, n),
            action: tensor((0..n).map(|_| s.uniform(-1.0, 1.0)).collect(), n),
            next_obs: tensor(next, n),
            reward: tensor(vec![0.0; n], n),
            done: tensor(vec![0.0; n], n),
        }
    }

    /// Optimising Eq. 15 with a linear value V(s') = c·s' (and a reward that
    /// does not depend on s') drives q_d to the closed-form tilt of
    /// Theorem 2: p_d = N(μ, σ²) gives q_d* ∝ p_d·exp(γ c s'/β) = N(μ + γ c σ²/β, σ²),
    /// here μ ± 0.09 for β = ±1, by the reparameterised gradient, by the
    /// score function (`model.tilt.gradient = score_function`, 8 samples) and
    /// by the weighted fit to q* (`weighted_fit`, 16 candidates, from p_θ
    /// alone and half from q_φ) alike: where q* is Gaussian the forward and
    /// the reverse projections agree.
    #[test]
    fn variational_dynamics_converge_to_the_value_tilted_gaussian() {
        let dev = Device::Cpu;
        let reparameterised = Tilt::Reparameterised {};
        let score = Tilt::ScoreFunction { samples: 8 };
        let fit = |proposal| Tilt::WeightedFit {
            samples: 16,
            proposal,
        };
        let (prior, mixture) = (ResampledProposal::Prior, ResampledProposal::Mixture);
        for (tilt, beta) in [
            (reparameterised, 1.0f64),
            (reparameterised, -1.0),
            (score, 1.0),
            (score, -1.0),
            (fit(prior), -1.0),
            (fit(mixture), 1.0),
            (fit(mixture), -1.0),
        ] {
            let k = tilt.samples();
            let mut init = Stream::new(12, StreamName::Init);
            let mut noise = Stream::new(12, StreamName::Model);
            let cfg = ModelConfig {
                hidden: vec![16],
                lr: 3e-3,
                ..Default::default()
            };
            let m = Models::new(1, 1, &cfg, &mut init, &dev).unwrap();
            let value = two_s(&mut init, &dev);
            let target = half_discounted(&value);
            let n = 64;
            let batch = |s: &mut Stream| shifted_batch(s, n);
            // The fixed point, averaged over the last 500 of 3000 steps (the
            // iterates jitter around it, the score function's more).
            let (steps, tail) = (3000, 500);
            let mut avg = [0.0f64; 4];
            for it in 0..steps {
                let b = batch(&mut noise);
                m.prior_step(&b).unwrap();
                let rows = n * k;
                let eps = Tensor::from_vec(noise.normals(rows), (rows, 1), &dev).unwrap();
                let (loss, _, _) = match tilt {
                    Tilt::Reparameterised {} => {
                        variational_dynamics_loss(&m, &b, beta, &target, &eps).unwrap()
                    }
                    Tilt::ScoreFunction { .. } => {
                        variational_dynamics_loss_score(&m, &b, beta, &target, &eps).unwrap()
                    }
                    Tilt::WeightedFit { proposal, .. } => {
                        variational_dynamics_fit(&m, &b, beta, &target, &eps, proposal).unwrap()
                    }
                };
                m.opt_q.lock().unwrap().backward_step(&loss).unwrap();
                if it >= steps - tail {
                    let sa = cat(&[&b.obs, &b.action]).unwrap();
                    let mean = |t: Tensor| t.mean_all().unwrap().to_scalar::<f32>().unwrap() as f64;
                    let (mp, lp) = m.p_d.dist_frozen(&sa).unwrap();
                    let (mq, lq) = m.q_d.dist_frozen(&sa).unwrap();
                    for (a, v) in avg.iter_mut().zip([
                        mean(mp),
                        mean(lp.exp().unwrap()),
                        mean(mq),
                        mean(lq.exp().unwrap()),
                    ]) {
                        *a += v / tail as f64;
                    }
                }
            }
            // γ c/β per unit of σ_p²: γ = 0.5, c = 2.
            let what = format!("{tilt:?}, beta {beta}");
            assert_tilted_gaussian(&what, avg, (0.5, 0.3, 0.05), 0.5 * 2.0 / beta, 0.01);
        }
    }

    /// `model.trust_region`: with a bound ε on KL(q̄_d ‖ q_φ), q_φ's path to
    /// Eq. 15's optimum (the tilted Gaussian of the test above) keeps its
    /// slow copy's KL at ε on average over the run (a Lagrangian holds its
    /// constraint in expectation; single minibatches exceed it), where the
    /// unconstrained steps run six times as far ahead, and the path ends at
    /// the same optimum: the trust region slows q_d, it does not move its
    /// target.
    #[test]
    fn the_trust_region_bounds_q_ds_steps_and_keeps_its_optimum() {
        let dev = Device::Cpu;
        let run = |kl: f64, beta: f64| -> ([f64; 4], f64, f64, f64) {
            let mut init = Stream::new(14, StreamName::Init);
            let mut noise = Stream::new(14, StreamName::Model);
            let cfg = ModelConfig {
                hidden: vec![16],
                lr: 3e-3,
                trust_region: TrustRegion {
                    kl,
                    ..Default::default()
                },
                ..Default::default()
            };
            let m = Models::new(1, 1, &cfg, &mut init, &dev).unwrap();
            assert_eq!(m.trust.is_some(), kl > 0.0);
            let value = two_s(&mut init, &dev);
            let target = half_discounted(&value);
            let n = 64;
            let mut batch = || {
                let b = shifted_batch(&mut noise, n);
                let eps_d = Tensor::from_vec(noise.normals(n), (n, 1), &dev).unwrap();
                let eps_r = Tensor::from_vec(noise.normals(n), (n, 1), &dev).unwrap();
                (b, eps_d, eps_r)
            };
            // The prior first, then q_d (and q̄_d) from it, as the E-step
            // starts after the warm-up.
            for _ in 0..2000 {
                m.prior_step(&batch().0).unwrap();
            }
            m.q_d.net.copy_from(&m.p_d.net).unwrap();
            if let Some(t) = &m.trust {
                t.slow.net.copy_from(&m.p_d.net).unwrap();
            }
            let shadow = m.q_d.copied("shadow").unwrap();
            let (steps, tail) = (4000, 500);
            let mut avg = [0.0f64; 4];
            let (mut worst, mut mean_kl) = (0.0f64, 0.0f64);
            for it in 0..steps {
                let (b, eps_d, eps_r) = batch();
                m.prior_step(&b).unwrap();
                m.variational_step(&b, beta, &target, &eps_d, &eps_r)
                    .unwrap();
                // KL(q̄_d ‖ q_φ) after the step, from a slow copy kept here as
                // the trust region keeps its own (the same numbers when on).
                shadow.net.polyak_from(&m.q_d.net, 0.005).unwrap();
                let sa = cat(&[&b.obs, &b.action]).unwrap();
                let (mq, lq) = m.q_d.dist_frozen(&sa).unwrap();
                let (ms, ls) = shadow.dist_frozen(&sa).unwrap();
                let k = gaussian::kl(&ms, &ls, &mq, &lq).unwrap();
                let k = k.mean_all().unwrap().to_scalar::<f32>().unwrap() as f64;
                mean_kl += k / steps as f64;
                if it >= 1000 {
                    worst = worst.max(k);
                }
                if it >= steps - tail {
                    let mean = |t: Tensor| t.mean_all().unwrap().to_scalar::<f32>().unwrap() as f64;
                    let (mp, lp) = m.p_d.dist_frozen(&sa).unwrap();
                    for (a, v) in avg.iter_mut().zip([
                        mean(mp),
                        mean(lp.exp().unwrap()),
                        mean(mq.clone()),
                        mean(lq.exp().unwrap()),
                    ]) {
                        *a += v / tail as f64;
                    }
                }
            }
            let eta = m.trust.as_ref().map_or(0.0, |t| t.dual.lock().unwrap().0);
            (avg, worst, mean_kl, eta)
        };
        let eps = 1e-3;
        for beta in [1.0, -1.0] {
            let (free, ahead, free_mean, _) = run(0.0, beta);
            let (held, worst, held_mean, eta) = run(eps, beta);
            let what = format!("beta {beta}");
            eprintln!(
                "{what}: KL(q̄ ‖ q) at most {ahead} (mean {free_mean}) free, {worst} (mean {held_mean}) held, η {eta}"
            );
            assert_tilted_gaussian(&what, free, (0.5, 0.3, 0.05), 1.0 / beta, 0.01);
            assert_tilted_gaussian(
                &(what.clone() + ", trust region"),
                held,
                (0.5, 0.3, 0.05),
                1.0 / beta,
                0.01,
            );
            assert!(held_mean < 1.3 * eps, "{what}: mean KL(q̄ ‖ q) {held_mean}");
            assert!(
                free_mean > 4.0 * eps,
                "{what}: unconstrained mean KL(q̄ ‖ q) only {free_mean}"
            );
            assert!(worst < ahead, "{what}: held {worst}, free {ahead}");
            assert!(eta > 0.0, "{what}: η {eta}");
        }
    }

    /// `diagnostics.closed_form_q_r`: q_r is N(μ_p + σ_p²/β, σ_p²) of the current
    /// p_r at every input, for both signs of β, and the E-step leaves q_r's
    /// network untouched.
    #[test]
    fn closed_form_q_r_is_lemma_4_of_the_current_prior() {
        let dev = Device::Cpu;
        let mut init = Stream::new(5, StreamName::Init);
        let mut noise = Stream::new(5, StreamName::Model);
        let cfg = ModelConfig {
            hidden: vec![16],
            ..Default::default()
        };
        let m = Models::new(1, 1, &cfg, &mut init, &dev)
            .unwrap()
            .with_closed_form_q_r(true);
        let never = |_: &[f32], _: &[f32]| false;
        let value = Mlp::new("v", &[1, 8, 1], &mut init, &dev).unwrap();
        let target = ValueTarget {
            value: &value,
            gamma: 0.5,
            ends: &never,
            clip: None,
            known_reward: None,
            exact_value: None,
        };
        let n = 32;
        let q_r_before = m.q_r.net.vars()[0]
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for beta in [4.0f64, -2.0] {
            let b = Batch {
                obs: tensor((0..n).map(|_| noise.uniform(-1.0, 1.0)).collect(), n),
                action: tensor((0..n).map(|_| noise.uniform(-1.0, 1.0)).collect(), n),
                next_obs: tensor((0..n).map(|_| noise.uniform(-1.0, 1.0)).collect(), n),
                reward: tensor((0..n).map(|_| noise.normal()).collect(), n),
                done: tensor(vec![0.0; n], n),
            };
            m.prior_step(&b).unwrap();
            let eps_d = Tensor::from_vec(noise.normals(n), (n, 1), &dev).unwrap();
            let eps_r = Tensor::from_vec(noise.normals(n), (n, 1), &dev).unwrap();
            let [_, _, _, kl_r] = m
                .variational_step(&b, beta, &target, &eps_d, &eps_r)
                .unwrap();
            let sas = m.batch_reward_input(&b).unwrap();
            let (mq, lq) = m.variational_reward(&sas, beta).unwrap();
            let (mp, lp) = m.p_r.dist(&sas).unwrap();
            let v = |t: Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let (mq, lq, mp, lp) = (v(mq), v(lq), v(mp), v(lp));
            let mut kl = 0.0;
            for i in 0..n {
                let var = (2.0 * lp[i] as f64).exp();
                assert!((mq[i] as f64 - (mp[i] as f64 + var / beta)).abs() < 1e-5);
                assert_eq!(lq[i], lp[i]);
                kl += gaussian::kl_scalar(mq[i] as f64, var.sqrt(), mp[i] as f64, var.sqrt())
                    / n as f64;
            }
            assert!(
                (kl_r as f64 - kl).abs() < 1e-4,
                "reported KL {kl_r}, closed form {kl}"
            );
        }
        let q_r_after = m.q_r.net.vars()[0]
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_eq!(q_r_before, q_r_after, "q_r's network is not trained");
    }

    /// Where an edge cuts q*, the two projections part. One-dimensional
    /// moves s' = s + 0.5 + 0.3 ε from s uniform in [−1, 1], an episode
    /// that ends at s' > 1.2 with reward −10 (0 before), V = 0, β = −1:
    /// q* ∝ p·exp(r/β) puts nearly all of its mass past the edge wherever
    /// p's tail reaches it. Fitted to q* (`weighted_fit`), q_d's mean moves
    /// towards the edge on the states near it; climbing Eq. 15 by the
    /// reparameterised gradient, which sees the reward model's smooth
    /// dependence on s' but not the jump that done(s') switches, it moves
    /// less than a tenth as far (measured: 0.46 against −0.005).
    #[test]
    fn the_weighted_fit_follows_q_star_past_an_edge_the_gradient_cannot_see() {
        let shift = |tilt: Tilt| -> f64 {
            let dev = Device::Cpu;
            let mut init = Stream::new(5, StreamName::Init);
            let mut noise = Stream::new(5, StreamName::Model);
            let cfg = ModelConfig {
                hidden: vec![32, 32],
                lr: 3e-3,
                ..Default::default()
            };
            let m = Models::new(1, 1, &cfg, &mut init, &dev).unwrap();
            let value = Mlp::new("v", &[1, 1], &mut init, &dev).unwrap();
            for (_, var) in value.named_vars() {
                var.set(&var.zeros_like().unwrap()).unwrap();
            }
            let ends = |_: &[f32], s2: &[f32]| s2[0] > 1.2;
            let target = ValueTarget {
                value: &value,
                gamma: 0.5,
                ends: &ends,
                clip: None,
                known_reward: None,
                exact_value: None,
            };
            let n = 64;
            let batch = |s: &mut Stream| {
                let obs: Vec<f32> = (0..n).map(|_| s.uniform(-1.0, 1.0)).collect();
                let next: Vec<f32> = obs.iter().map(|o| o + 0.5 + 0.3 * s.normal()).collect();
                let done: Vec<f32> = next.iter().map(|&x| f32::from(u8::from(x > 1.2))).collect();
                Batch {
                    obs: tensor(obs, n),
                    action: tensor(vec![0.0; n], n),
                    reward: tensor(done.iter().map(|d| -10.0 * d).collect(), n),
                    next_obs: tensor(next, n),
                    done: tensor(done, n),
                }
            };
            // The priors first (the edge's reward learned), then both.
            for _ in 0..1500 {
                m.prior_step(&batch(&mut noise)).unwrap();
            }
            let k = tilt.samples();
            for _ in 0..1500 {
                let b = batch(&mut noise);
                m.prior_step(&b).unwrap();
                let eps = Tensor::from_vec(noise.normals(n * k), (n * k, 1), &dev).unwrap();
                let (loss, _, _) = match tilt {
                    Tilt::WeightedFit { proposal, .. } => {
                        variational_dynamics_fit(&m, &b, -1.0, &target, &eps, proposal).unwrap()
                    }
                    _ => variational_dynamics_loss(&m, &b, -1.0, &target, &eps).unwrap(),
                };
                m.opt_q.lock().unwrap().backward_step(&loss).unwrap();
            }
            // q_d's mean shift from p_d's on states from 0.2 to 0.8, where
            // p's move reaches the edge with probability 0.05–0.75.
            let near: Vec<f32> = (0..n).map(|i| 0.2 + 0.6 * i as f32 / n as f32).collect();
            let sa = cat(&[&tensor(near, n), &tensor(vec![0.0; n], n)]).unwrap();
            let (mp, _) = m.p_d.dist_frozen(&sa).unwrap();
            let (mq, _) = m.q_d.dist_frozen(&sa).unwrap();
            let d = (mq - mp).unwrap().mean_all().unwrap();
            d.to_scalar::<f32>().unwrap() as f64
        };
        let fitted = shift(Tilt::weighted_fit());
        let climbed = shift(Tilt::Reparameterised {});
        assert!(
            fitted > 0.3 && climbed.abs() < fitted / 10.0,
            "q_d's mean shift towards the edge: fitted {fitted}, Eq. 15's gradient {climbed}"
        );
    }

    /// `model.reward_sees_done`: a reward that is a step at the edge of the
    /// region (−0.1 inside |s'| < 1, 10|s'| outside, as the 2D world's exits)
    /// is fitted far better when the network also reads done(s').
    #[test]
    fn the_done_input_sharpens_the_reward_fit_at_the_edge() {
        let fit = |sees_done: bool| -> f64 {
            let dev = Device::Cpu;
            let mut init = Stream::new(8, StreamName::Init);
            let mut noise = Stream::new(8, StreamName::Model);
            let cfg = ModelConfig {
                hidden: vec![32, 32],
                lr: 3e-3,
                reward_sees_done: sees_done,
                ..Default::default()
            };
            let m = Models::new(1, 1, &cfg, &mut init, &dev).unwrap();
            let n = 64;
            let batch = |s: &mut Stream| {
                let next: Vec<f32> = (0..n).map(|_| s.uniform(-1.5, 1.5)).collect();
                let done: Vec<f32> = next
                    .iter()
                    .map(|x| f32::from(u8::from(x.abs() >= 1.0)))
                    .collect();
                let reward: Vec<f32> = next
                    .iter()
                    .map(|x| if x.abs() >= 1.0 { 10.0 * x.abs() } else { -0.1 })
                    .collect();
                Batch {
                    obs: tensor(vec![0.0; n], n),
                    action: tensor(vec![0.0; n], n),
                    next_obs: tensor(next, n),
                    reward: tensor(reward, n),
                    done: tensor(done, n),
                }
            };
            for _ in 0..1500 {
                m.prior_step(&batch(&mut noise)).unwrap();
            }
            let b = batch(&mut noise);
            let sas = m.batch_reward_input(&b).unwrap();
            let (mu, _) = m.p_r.dist(&sas).unwrap();
            let err = (mu - &b.reward).unwrap().abs().unwrap().mean_all().unwrap();
            err.to_scalar::<f32>().unwrap() as f64
        };
        let (with, without) = (fit(true), fit(false));
        assert!(
            with < 0.5 * without,
            "mean |μ − r|: {with} with done(s'), {without} without"
        );
    }
}
