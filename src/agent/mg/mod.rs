//! MG: mean–Gini deviation policy optimisation (Luo, Liu, Poupart and Pan
//! 2023), the on-policy risk-averse baseline of §6.3 (Figs. 6 and 9), on PPO
//! (the `mg` config section).
//!
//! MG maximises, over the distribution of the episode return G,
//!
//!   J(π) = E[G] − λ·D[G],   D[G] = ½·E|G − G′| = ∫ F(z)(1 − F(z)) dz,
//!
//! the Gini deviation D (G′ an independent copy; F the return's CDF). Its
//! likelihood-ratio gradient is ∇D = E[∇log p(τ)·g(G(τ))] with
//! g(x) = ∫_{−∞}^{x} (2F(z) − 1) dz, up to a constant that E[∇log p] = 0
//! removes. From n sampled episodes with sorted returns G₍₁₎ ≤ … ≤ G₍ₙ₎ and
//! F̂ = j/n between G₍ⱼ₎ and G₍ⱼ₊₁₎:
//!
//!   g(G₍ᵢ₎) = Σ_{j<i} (2j/n − 1)·(G₍ⱼ₊₁₎ − G₍ⱼ₎)     (`gini_weights`)
//!   D̂ = Σᵢ ((2i − 1 − n)/n²)·G₍ᵢ₎                   (`gini_deviation`)
//!
//! and ∇log p(τ) = Σₜ ∇log π(aₜ|sₜ). So every step of episode i carries the
//! weight Aₜ − λ·(g(Gᵢ) − ḡ): GAE's advantage Aₜ for the mean (the usual
//! variance-reduced E[G] gradient) and the episode's Gini weight, centred
//! over the batch, for the deviation. PPO then ascends the clipped surrogate
//! E[min(ρₜwₜ, clip(ρₜ, 1 ± ε)wₜ)], ρₜ = π(aₜ|sₜ)/π_old(aₜ|sₜ), with the
//! weights w normalised over the batch, for `mg.epochs` passes of
//! `mg.minibatch` transitions, after every `mg.episodes_per_update` (§6.3:
//! 10) whole episodes; a value network V(s) fits the GAE returns.
//!
//! The policy is a Gaussian on the normalised action y (mean and log σ from
//! one MLP head, log σ clamped to [`mg.log_std_min`, `mg.log_std_max`]): the
//! environment gets clip(y, −1, 1) on boxes, the heading (cos πy, sin πy) in
//! the 2D world; ρ is the density ratio of the unclipped y. MG acts with its
//! own policy from the first step (no warm-up) and draws its exploration
//! from the run's policy stream, its minibatch shuffles from `buffer`.

pub mod config;

use candle_core::{Device, Tensor};

use super::common::Agent;
use super::common::action::{Squash, heading_row};
use crate::config::Config;
use crate::event::Event;
use crate::nn::gaussian::{HALF_LN_2PI, log_prob, mean_log_std};
use crate::nn::{Adam, Mlp};
use crate::pb;
use crate::rng::{Stream, StreamName};
use crate::sink::Outbox;
use crate::state::{Reader, Stateful, Writer};
pub use config::MgConfig;

/// The plug-in Gini deviation D̂ = ½·(1/n²)·Σᵢⱼ |Gᵢ − Gⱼ| of `returns`,
/// computed from the sorted returns as Σᵢ ((2i − 1 − n)/n²)·G₍ᵢ₎.
pub fn gini_deviation(returns: &[f64]) -> f64 {
    let n = returns.len() as f64;
    let mut g = returns.to_vec();
    g.sort_by(f64::total_cmp);
    g.iter()
        .enumerate()
        .map(|(i, x)| (2.0 * (i as f64 + 1.0) - 1.0 - n) / (n * n) * x)
        .sum()
}

/// g(Gᵢ) = ∫_{G₍₁₎}^{Gᵢ} (2F̂(z) − 1) dz for each return, in the order given:
/// the weight of ∇log p(τᵢ) in the Gini deviation's gradient.
pub fn gini_weights(returns: &[f64]) -> Vec<f64> {
    let n = returns.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| returns[a].total_cmp(&returns[b]));
    let mut out = vec![0.0; n];
    let mut acc = 0.0;
    for k in 1..n {
        // Between the k-th and the (k+1)-th smallest, F̂ = k/n.
        let (lo, hi) = (returns[order[k - 1]], returns[order[k]]);
        acc += (2.0 * k as f64 / n as f64 - 1.0) * (hi - lo);
        out[order[k]] = acc;
    }
    out
}

/// GAE(γ, λ) advantages of one episode's rewards and values, with
/// `bootstrap` = V(s_T) (0 when it terminated): Aₜ = δₜ + γλAₜ₊₁,
/// δₜ = rₜ + γVₜ₊₁ − Vₜ.
pub fn gae(rewards: &[f32], values: &[f32], bootstrap: f32, gamma: f64, lambda: f64) -> Vec<f32> {
    let (g, gl) = (gamma as f32, (gamma * lambda) as f32);
    let mut adv = vec![0.0f32; rewards.len()];
    let (mut next_v, mut next_a) = (bootstrap, 0.0f32);
    for t in (0..rewards.len()).rev() {
        let delta = rewards[t] + g * next_v - values[t];
        next_a = delta + gl * next_a;
        adv[t] = next_a;
        next_v = values[t];
    }
    adv
}

/// One step of an episode as it was acted.
#[derive(Clone)]
struct Step {
    obs: Vec<f32>,
    /// The unclipped normalised action drawn, and its log-density.
    y: Vec<f32>,
    logp: f32,
    reward: f32,
}

/// A finished episode: its steps, its last s' and whether it terminated.
struct Episode {
    steps: Vec<Step>,
    last_next: Vec<f32>,
    terminal: bool,
}

pub struct Mg {
    policy: Mlp,
    value: Mlp,
    opt_policy: Adam,
    opt_value: Adam,
    cfg: MgConfig,
    squash: Squash,
    heading: bool,
    ds: usize,
    da: usize,
    /// Width of y: 1 (a heading's angle) or the box's dimension.
    width: usize,
    /// The last exploring draw, which the next observed transition took.
    pending: Option<(Vec<f32>, f32)>,
    current: Vec<Step>,
    last_next: Vec<f32>,
    last_terminal: bool,
    finished: Vec<Episode>,
    rng_buffer: Stream,
    /// Minibatch steps so far.
    updates: u64,
    dev: Device,
}

/// The optimisers, the batch of episodes so far (finished and current),
/// the last exploring draw, the stream and the update count.
impl Stateful for Mg {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.part("opt_policy", &self.opt_policy)?;
        w.part("opt_value", &self.opt_value)?;
        match &self.pending {
            Some((y, logp)) => w.f32("pending", &[y.as_slice(), &[*logp]].concat()),
            None => w.f32("pending", &[]),
        }
        save_steps(&mut w.scope("current"), &self.current);
        w.f32("last_next", &self.last_next);
        w.count("last_terminal", self.last_terminal as u64);
        let mut all = Vec::new();
        let mut lens = Vec::new();
        let mut ends = Vec::new();
        let mut terminal = Vec::new();
        for e in &self.finished {
            all.extend(e.steps.iter().cloned());
            lens.push(e.steps.len() as u64);
            ends.extend_from_slice(&e.last_next);
            terminal.push(e.terminal as u64);
        }
        let mut f = w.scope("finished");
        save_steps(&mut f, &all);
        f.u64("lengths", &lens);
        f.f32("last_next", &ends);
        f.u64("terminal", &terminal);
        w.part("rng_buffer", &self.rng_buffer)?;
        w.count("updates", self.updates);
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        r.part("opt_policy", &mut self.opt_policy)?;
        r.part("opt_value", &mut self.opt_value)?;
        let w = self.width;
        self.pending = match r.f32_any("pending")? {
            [] => None,
            p if p.len() == w + 1 => Some((p[..w].to_vec(), p[w])),
            _ => anyhow::bail!("snapshot: MG's pending draw has the wrong width"),
        };
        self.current = load_steps(&r.scope("current"), self.ds, w)?;
        self.last_next = r.f32_any("last_next")?.to_vec();
        self.last_terminal = r.count("last_terminal")? != 0;
        let f = r.scope("finished");
        let mut all = load_steps(&f, self.ds, w)?.into_iter();
        let lens = f.u64_any("lengths")?;
        let terminal = f.u64("terminal", lens.len())?;
        let ends = f.f32("last_next", lens.len() * self.ds)?;
        self.finished = Vec::with_capacity(lens.len());
        for (i, (&n, &t)) in lens.iter().zip(terminal).enumerate() {
            let steps: Vec<Step> = all.by_ref().take(n as usize).collect();
            if steps.len() as u64 != n {
                anyhow::bail!("snapshot: MG's episodes hold fewer steps than their lengths");
            }
            self.finished.push(Episode {
                steps,
                last_next: ends[i * self.ds..(i + 1) * self.ds].to_vec(),
                terminal: t != 0,
            });
        }
        if all.next().is_some() {
            anyhow::bail!("snapshot: MG's episodes hold more steps than their lengths");
        }
        r.part("rng_buffer", &mut self.rng_buffer)?;
        self.updates = r.count("updates")?;
        Ok(())
    }
}

/// Steps as four flat arrays (obs, y, log π, reward).
fn save_steps(w: &mut Writer<'_>, steps: &[Step]) {
    w.f32(
        "obs",
        &steps
            .iter()
            .flat_map(|s| s.obs.iter().copied())
            .collect::<Vec<_>>(),
    );
    w.f32(
        "y",
        &steps
            .iter()
            .flat_map(|s| s.y.iter().copied())
            .collect::<Vec<_>>(),
    );
    w.f32("logp", &steps.iter().map(|s| s.logp).collect::<Vec<_>>());
    w.f32(
        "reward",
        &steps.iter().map(|s| s.reward).collect::<Vec<_>>(),
    );
}

fn load_steps(r: &Reader<'_>, ds: usize, width: usize) -> anyhow::Result<Vec<Step>> {
    let logp = r.f32_any("logp")?;
    let n = logp.len();
    let reward = r.f32("reward", n)?;
    let obs = r.f32("obs", n * ds)?;
    let y = r.f32("y", n * width)?;
    Ok((0..n)
        .map(|i| Step {
            obs: obs[i * ds..(i + 1) * ds].to_vec(),
            y: y[i * width..(i + 1) * width].to_vec(),
            logp: logp[i],
            reward: reward[i],
        })
        .collect())
}

impl Mg {
    pub fn new(cfg: &Config, ds: usize, da: usize) -> anyhow::Result<Mg> {
        let dev = Device::Cpu;
        let squash = super::common::action::squash(cfg);
        let heading = matches!(squash, Squash::Heading(_));
        let width = if heading { 1 } else { da };
        let c = cfg.mg.clone();
        let mut init = Stream::new(cfg.seed, StreamName::Init);
        let dims = |out: usize| -> Vec<usize> {
            std::iter::once(ds)
                .chain(c.hidden.iter().copied())
                .chain([out])
                .collect()
        };
        let policy = Mlp::new("policy", &dims(2 * width), &mut init, &dev)?;
        let value = Mlp::new("value", &dims(1), &mut init, &dev)?;
        Ok(Mg {
            opt_policy: Adam::for_nets(&[&policy], c.lr).named("policy"),
            opt_value: Adam::for_nets(&[&value], c.lr).named("value"),
            policy,
            value,
            cfg: c,
            squash,
            heading,
            ds,
            da,
            width,
            pending: None,
            current: Vec::new(),
            last_next: Vec::new(),
            last_terminal: false,
            finished: Vec::new(),
            rng_buffer: Stream::new(cfg.seed, StreamName::Buffer),
            updates: 0,
            dev,
        })
    }

    /// The policy's mean and log σ at `obs` [n, ds], tracking gradients or not.
    fn head(&self, obs: &Tensor, frozen: bool) -> candle_core::Result<(Tensor, Tensor)> {
        let h = match frozen {
            true => self.policy.forward_frozen(obs)?,
            false => self.policy.forward(obs)?,
        };
        let (lo, hi) = (self.cfg.log_std_min, self.cfg.log_std_max);
        mean_log_std(&h, self.width, lo, hi)
    }

    /// The environment's action for a normalised action y.
    fn env_action(&self, y: &[f32]) -> Vec<f32> {
        match self.heading {
            true => {
                // y = θ/π.
                heading_row(std::f32::consts::PI * y[0])
            }
            false => y.iter().map(|v| v.clamp(-1.0, 1.0)).collect(),
        }
    }

    fn row(&self, obs: &[f32]) -> candle_core::Result<Tensor> {
        Tensor::from_slice(obs, (1, obs.len()), &self.dev)
    }

    /// One PPO update on the finished episodes, then they are dropped.
    fn update(&mut self, step: u64, out: &mut Outbox<'_>) -> anyhow::Result<()> {
        let episodes = std::mem::take(&mut self.finished);
        let n: usize = episodes.iter().map(|e| e.steps.len()).sum();
        let (ds, w) = (self.ds, self.width);
        let flat = |f: &dyn Fn(&Step) -> &[f32], d: usize| -> candle_core::Result<Tensor> {
            let v: Vec<f32> = episodes
                .iter()
                .flat_map(|e| e.steps.iter().flat_map(|s| f(s).iter().copied()))
                .collect();
            Tensor::from_vec(v, (n, d), &self.dev)
        };
        let obs = flat(&|s| &s.obs, ds)?;
        let ys = flat(&|s| &s.y, w)?;
        let logp_old: Vec<f32> = episodes
            .iter()
            .flat_map(|e| e.steps.iter().map(|s| s.logp))
            .collect();
        let values: Vec<f32> = self.value.forward_frozen(&obs)?.flatten_all()?.to_vec1()?;
        let lasts: Vec<f32> = episodes
            .iter()
            .flat_map(|e| e.last_next.iter().copied())
            .collect();
        let boot: Vec<f32> = self
            .value
            .forward_frozen(&Tensor::from_vec(lasts, (episodes.len(), ds), &self.dev)?)?
            .flatten_all()?
            .to_vec1()?;

        // The mean's weight: GAE advantages, and the value targets A + V.
        let (mut adv, mut at) = (Vec::with_capacity(n), 0usize);
        for (e, b) in episodes.iter().zip(&boot) {
            let r: Vec<f32> = e.steps.iter().map(|s| s.reward).collect();
            let v = &values[at..at + r.len()];
            let bootstrap = if e.terminal { 0.0 } else { *b };
            adv.extend(gae(&r, v, bootstrap, self.cfg.gamma, self.cfg.gae_lambda));
            at += r.len();
        }
        let targets: Vec<f32> = adv.iter().zip(&values).map(|(a, v)| a + v).collect();
        // The deviation's weight: each episode's g(Gᵢ), centred.
        let returns: Vec<f64> = episodes
            .iter()
            .map(|e| e.steps.iter().map(|s| s.reward as f64).sum())
            .collect();
        let g = gini_weights(&returns);
        let g_mean = g.iter().sum::<f64>() / g.len() as f64;
        let lambda = self.cfg.lambda;
        let mut weight = Vec::with_capacity(n);
        let mut at = 0usize;
        for (e, gi) in episodes.iter().zip(&g) {
            for t in 0..e.steps.len() {
                weight.push(adv[at + t] as f64 - lambda * (gi - g_mean));
            }
            at += e.steps.len();
        }
        let mean = weight.iter().sum::<f64>() / n as f64;
        let std = (weight.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        let weight: Vec<f32> = weight
            .iter()
            .map(|x| ((x - mean) / (std + 1e-8)) as f32)
            .collect();

        let col = |v: &[f32]| Tensor::from_slice(v, (v.len(), 1), &self.dev);
        let (logp_old, weight, targets) = (col(&logp_old)?, col(&weight)?, col(&targets)?);
        let eps = self.cfg.clip as f32;
        let (mut policy_loss, mut value_loss, mut entropy) = (0f32, 0f32, 0f32);
        for _ in 0..self.cfg.epochs {
            // A random permutation of the batch, in minibatches.
            let mut perm: Vec<u32> = (0..n as u32).collect();
            for i in (1..n).rev() {
                perm.swap(i, self.rng_buffer.index(i + 1));
            }
            for chunk in perm.chunks(self.cfg.minibatch) {
                let idx = Tensor::from_slice(chunk, chunk.len(), &self.dev)?;
                let pick = |t: &Tensor| t.index_select(&idx, 0);
                let (mean, log_std) = self.head(&pick(&obs)?, false)?;
                let logp = log_prob(&pick(&ys)?, &mean, &log_std)?;
                let ratio = (logp - pick(&logp_old)?)?.exp()?;
                let wmb = pick(&weight)?;
                let surr =
                    (&ratio * &wmb)?.minimum(&(ratio.clamp(1.0 - eps, 1.0 + eps)? * &wmb)?)?;
                let loss = surr.mean_all()?.neg()?;
                self.opt_policy.backward_step(&loss)?;
                let v = self.value.forward(&pick(&obs)?)?;
                let vloss = (v - pick(&targets)?)?.sqr()?.mean_all()?;
                self.opt_value.backward_step(&vloss)?;
                self.updates += 1;
                policy_loss = loss.to_scalar()?;
                value_loss = vloss.to_scalar()?;
                // The Gaussian's entropy Σ (log σ + ½ log 2πe), per row.
                entropy = (log_std.sum_keepdim(1)? + (w as f64 * (HALF_LN_2PI + 0.5)))?
                    .mean_all()?
                    .to_scalar()?;
            }
        }
        let n_ep = returns.len() as f64;
        out.emit(Event::Metrics(pb::Metrics {
            step,
            update: self.updates,
            critic_loss: value_loss,
            actor_loss: policy_loss,
            entropy,
            q_mean: values.iter().sum::<f32>() / n as f32,
            risk: lambda as f32,
            mg_gini_deviation: gini_deviation(&returns) as f32,
            mg_mean_return: (returns.iter().sum::<f64>() / n_ep) as f32,
            ..Default::default()
        }))
    }
}

impl Agent for Mg {
    fn explore(&mut self, obs: &[f32], rng: &mut Stream) -> anyhow::Result<Vec<f32>> {
        let (mean, log_std) = self.head(&self.row(obs)?, true)?;
        let (mean, log_std): (Vec<f32>, Vec<f32>) = (
            mean.flatten_all()?.to_vec1()?,
            log_std.flatten_all()?.to_vec1()?,
        );
        let eps = rng.normals(self.width);
        let y: Vec<f32> = (0..self.width)
            .map(|i| mean[i] + log_std[i].exp() * eps[i])
            .collect();
        // log N(y; μ, σ²) with (y − μ)/σ = ε.
        let logp = (0..self.width)
            .map(|i| -0.5 * eps[i] * eps[i] - log_std[i] - HALF_LN_2PI as f32)
            .sum();
        let action = self.env_action(&y);
        self.pending = Some((y, logp));
        Ok(action)
    }

    /// Uniform (never used by the run loop: MG has no warm-up).
    fn random_action(&self, rng: &mut Stream) -> Vec<f32> {
        super::common::action::random_action(self.squash, self.da, rng)
    }

    fn act(&self, obs: &[f32]) -> anyhow::Result<Vec<f32>> {
        let (mean, _) = self.head(&self.row(obs)?, true)?;
        Ok(self.env_action(&mean.flatten_all()?.to_vec1()?))
    }

    fn observe(&mut self, obs: &[f32], _action: &[f32], reward: f32, next: &[f32], terminal: bool) {
        // Every observed action is the last exploring draw (validate() keeps
        // schedule.start_steps at 0 for MG).
        if let Some((y, logp)) = self.pending.take() {
            self.current.push(Step {
                obs: obs.to_vec(),
                y,
                logp,
                reward,
            });
        }
        self.last_next = next.to_vec();
        self.last_terminal = terminal;
    }

    /// PPO learns from whole episodes only ([`Agent::end_episode`]).
    fn train_step(&mut self, _step: u64, _out: &mut Outbox<'_>) -> anyhow::Result<()> {
        Ok(())
    }

    fn end_episode(
        &mut self,
        step: u64,
        _truncated: bool,
        out: &mut Outbox<'_>,
    ) -> anyhow::Result<()> {
        let steps = std::mem::take(&mut self.current);
        if !steps.is_empty() {
            self.finished.push(Episode {
                steps,
                last_next: std::mem::take(&mut self.last_next),
                terminal: self.last_terminal,
            });
        }
        if self.finished.len() >= self.cfg.episodes_per_update {
            self.update(step, out)?;
        }
        Ok(())
    }

    /// The policy and the value network.
    fn nets(&self) -> Vec<&Mlp> {
        vec![&self.policy, &self.value]
    }

    fn updates(&self) -> u64 {
        self.updates
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn normals(n: usize, seed: u64) -> Vec<f64> {
        let mut s = Stream::new(seed, StreamName::Env);
        (0..n).map(|_| s.normal_f64()).collect()
    }

    /// D̂ is ½·mean |Gᵢ − Gⱼ| over all pairs, and converges to the closed
    /// forms: σ/√π for a normal, (b − a)/6 for a uniform on [a, b].
    #[test]
    fn the_gini_deviation_matches_its_closed_forms() {
        let small = [3.0f64, -1.0, 4.0, 1.5, 9.0, 2.0];
        let n = small.len() as f64;
        let pairs: f64 = small
            .iter()
            .flat_map(|a| small.iter().map(move |b| (a - b).abs()))
            .sum();
        assert!((gini_deviation(&small) - 0.5 * pairs / (n * n)).abs() < 1e-12);

        let sigma = 2.5;
        let g: Vec<f64> = normals(200_000, 1)
            .iter()
            .map(|z| 7.0 + sigma * z)
            .collect();
        let want = sigma / std::f64::consts::PI.sqrt();
        let got = gini_deviation(&g);
        assert!((got - want).abs() < 0.01 * want, "normal: {got} vs {want}");

        let (a, b) = (-3.0, 5.0);
        let mut s = Stream::new(2, StreamName::Env);
        let u: Vec<f64> = (0..200_000).map(|_| s.uniform_f64(a, b)).collect();
        let want = (b - a) / 6.0;
        let got = gini_deviation(&u);
        assert!((got - want).abs() < 0.01 * want, "uniform: {got} vs {want}");
    }

    /// g is the integral of 2F̂ − 1 from the smallest return: 0 there, most
    /// negative at the median, G_max + G_min − 2·mean at the largest; and
    /// the same in any input order.
    #[test]
    fn the_gini_weights_integrate_two_f_minus_one() {
        let r = [4.0, 1.0, 3.0, 0.0];
        // Sorted 0, 1, 3, 4 with F̂ = 1/4, 2/4, 3/4 between them:
        // g(0) = 0; g(1) = −½·1; g(3) = −½ + 0·2; g(4) = −½ + 0 + ½·1 = 0.
        assert_eq!(gini_weights(&r), vec![0.0, -0.5, -0.5, 0.0]);
        let mean = r.iter().sum::<f64>() / 4.0;
        assert_eq!(gini_weights(&r)[0], 4.0 + 0.0 - 2.0 * mean);
    }

    /// The likelihood-ratio estimate mean ∇log p(Gᵢ)·g(Gᵢ) of ∇D against a
    /// central finite difference of D̂ on the scale family G = μ + e^θ·ε
    /// (common random numbers), and against the closed form dD/dθ = σ/√π.
    #[test]
    fn the_gini_gradient_estimator_matches_a_finite_difference() {
        let (mu, theta) = (3.0, 0.4f64);
        let sigma = theta.exp();
        let eps = normals(400_000, 3);
        let g: Vec<f64> = eps.iter().map(|e| mu + sigma * e).collect();
        // ∂/∂θ log N(G; μ, e^{2θ}) = ((G − μ)/σ)² − 1 = ε² − 1.
        let w = gini_weights(&g);
        let lr: f64 = eps
            .iter()
            .zip(&w)
            .map(|(e, wi)| (e * e - 1.0) * wi)
            .sum::<f64>()
            / eps.len() as f64;
        let h = 1e-3;
        let at = |t: f64| -> f64 {
            let g: Vec<f64> = eps.iter().map(|e| mu + t.exp() * e).collect();
            gini_deviation(&g)
        };
        let fd = (at(theta + h) - at(theta - h)) / (2.0 * h);
        let exact = sigma / std::f64::consts::PI.sqrt();
        assert!((fd - exact).abs() < 0.01 * exact, "fd {fd} vs {exact}");
        assert!(
            (lr - fd).abs() < 0.03 * exact,
            "likelihood ratio {lr} vs fd {fd}"
        );
    }

    /// GAE against a hand-worked episode: γ = 0.5, λ = 0.5, rewards 1, 2,
    /// values 0.5, 1, bootstrap 2: δ₁ = 2 + 1 − 1 = 2, δ₀ = 1 + 0.5 − 0.5 = 1,
    /// A₁ = 2, A₀ = 1 + 0.25·2 = 1.5.
    #[test]
    fn gae_matches_a_hand_worked_episode() {
        assert_eq!(gae(&[1.0, 2.0], &[0.5, 1.0], 2.0, 0.5, 0.5), vec![1.5, 2.0]);
        // Terminated: no bootstrap, and λ = 1 is the discounted return − V.
        let a = gae(&[1.0, 1.0, 1.0], &[0.0, 0.0, 0.0], 0.0, 0.9, 1.0);
        assert!((a[0] - (1.0 + 0.9 + 0.81)).abs() < 1e-6 && a[2] == 1.0);
    }
}
