//! The Gaussian policy π_θ and its density on environment actions (the map
//! itself is [`super::common::action`]'s).
//!
//! Two squashings:
//! - [`Squash::Heading`] for the 2D world, whose actions are unit directions
//!   (‖a‖₂ = 1): the Gaussian is over one heading angle θ and a = (cos θ, sin θ).
//!   The map from θ to the circle is locally an isometry, so no Jacobian term
//!   arises, but it is not one-to-one: θ and θ + 2πk give the same action. The
//!   action's density on the circle is therefore the wrapped normal
//!   Σ_k N(θ + 2πk; μ, σ²) ([`WrappedNormal`],
//!   `env.stochastic2d.heading_density = "wrapped"`), whose entropy is bounded by log 2π.
//!   `"line"` keeps only the k = 0 term, the Gaussian density of the angle:
//!   its entropy log σ + ½ log 2πe grows without bound although the actions
//!   taken stop changing beyond σ ≈ 2 rad, so Eq. 17's entropy bonus always
//!   pays for a wider policy (at σ = e^0.5, `sac.log_std_max`, it already
//!   exceeds the circle's log 2π).
//! - [`Squash::Tanh`] for box actions in [−1, 1]^d: a = tanh(u), with the usual
//!   SAC correction −Σ log(1 − a² + 1e-6).

use candle_core::{D, Device, Result, Tensor};

use super::common::action::{self, Squash, heading};
use crate::config::{HeadingDensity, LogStdBound};
use crate::nn::{Mlp, gaussian};
use crate::rng::Stream;

/// The actor's log σ from its raw output, held in [lo, hi] (`sac.log_std_bound`):
/// cut by a clamp, whose gradient is zero past either bound, or mapped by
/// lo + (hi − lo)(tanh(raw) + 1)/2, whose gradient is never zero short of f32's
/// saturation of tanh (|raw| ≳ 9).
pub fn bound_log_std(raw: &Tensor, lo: f64, hi: f64, bound: LogStdBound) -> Result<Tensor> {
    match bound {
        LogStdBound::Clamp => raw.clamp(lo as f32, hi as f32),
        LogStdBound::Tanh => raw.tanh()?.affine(0.5 * (hi - lo), 0.5 * (hi + lo)),
    }
}

/// The smallest K for which the terms |k| > K of the wrapped normal's sum are
/// below e^−30 of the k = 0 term for every σ ≤ `std_max`, with the angle
/// folded into [−π, π] (the nearest omitted term is then 2π²K(K + 1)/σ² down).
pub fn wrapped_terms(std_max: f64) -> usize {
    let pi2 = std::f64::consts::PI * std::f64::consts::PI;
    (1..)
        .find(|&k| 2.0 * pi2 * (k * (k + 1)) as f64 / (std_max * std_max) >= 30.0)
        .unwrap()
}

/// The wrapped normal density Σ_{k=−K..K} N(μ + x + 2πk; μ, σ²) of a heading
/// μ + x on the circle, with its per-term constants built once per actor.
pub struct WrappedNormal {
    /// 2πk for k = ±1, …, ±K, [1, 2K].
    two_pi_k: Tensor,
    /// 2π²k² for the same k, [1, 2K].
    two_pi2_k2: Tensor,
}

impl WrappedNormal {
    /// The sum for every σ ≤ `std_max`, with [`wrapped_terms`] terms each side.
    pub fn new(std_max: f64, dev: &Device) -> Result<WrappedNormal> {
        let pi = std::f64::consts::PI;
        let ks: Vec<f64> = (1..=wrapped_terms(std_max) as i64)
            .flat_map(|k| [k as f64, -(k as f64)])
            .collect();
        let row = |f: &dyn Fn(f64) -> f64| {
            let v: Vec<f32> = ks.iter().map(|&k| f(k) as f32).collect();
            Tensor::from_vec(v, (1, ks.len()), dev)
        };
        Ok(WrappedNormal {
            // 2π rounded to f32 first: the f32 products of the first version,
            // which recordings made with it replay.
            two_pi_k: row(&|k| k * (2.0 * pi) as f32 as f64)?,
            two_pi2_k2: row(&|k| k * k * 2.0 * pi * pi)?,
        })
    }

    /// log π for offsets `x` [n, 1] from the mean and `log_std` [n, 1]: with
    /// d = x folded into [−π, π] (the fold is a constant shift per row, so
    /// gradients pass unchanged),
    /// log π = −d²/2σ² − log σ − ½ log 2π + log(1 + Σ_{k≠0} e^{−2πk(d + πk)/σ²}).
    /// The k = 0 term is the largest, so the correction is a log of a sum ≥ 1.
    pub fn log_prob(&self, x: &Tensor, log_std: &Tensor) -> Result<Tensor> {
        let two_pi = 2.0 * std::f64::consts::PI;
        let fold = (x.detach() / two_pi)?.round()?;
        let d = (x - (fold * two_pi)?)?;
        let inv_var = (log_std * -2.0)?.exp()?;
        // 2πk(d + πk) = 2πk·d + 2π²k², scaled by −1/σ².
        let expo = d
            .broadcast_mul(&self.two_pi_k)?
            .broadcast_add(&self.two_pi2_k2)?;
        let expo = expo.broadcast_mul(&inv_var)?.neg()?;
        let corr = (expo.exp()?.sum_keepdim(D::Minus1)? + 1.0)?.log()?;
        let main = ((d.sqr()? * inv_var)? * -0.5)?;
        (main - log_std)?.affine(1.0, -gaussian::HALF_LN_2PI)? + corr
    }
}

pub struct Actor {
    pub net: Mlp,
    pub squash: Squash,
    pub gaussian_dim: usize,
    pub action_dim: usize,
    log_std_min: f64,
    log_std_max: f64,
    log_std_bound: LogStdBound,
    /// log π of `Heading(Wrapped)`; `None` for the other densities.
    wrapped: Option<WrappedNormal>,
}

/// A reparameterised sample: the action and log π(a|s), [n, 1].
pub struct ActionSample {
    pub action: Tensor,
    pub log_pi: Tensor,
}

impl Actor {
    pub fn new(
        (obs_dim, action_dim): (usize, usize),
        squash: Squash,
        hidden: &[usize],
        log_std: (f64, f64, LogStdBound),
        init: &mut Stream,
        dev: &Device,
    ) -> Result<Actor> {
        let g = squash.gaussian_dim(action_dim);
        let mut dims = vec![obs_dim];
        dims.extend_from_slice(hidden);
        dims.push(2 * g);
        Ok(Actor {
            net: Mlp::new("actor", &dims, init, dev)?,
            squash,
            gaussian_dim: g,
            action_dim,
            log_std_min: log_std.0,
            log_std_max: log_std.1,
            log_std_bound: log_std.2,
            wrapped: match squash {
                Squash::Heading(HeadingDensity::Wrapped) => {
                    Some(WrappedNormal::new(log_std.1.exp(), dev)?)
                }
                _ => None,
            },
        })
    }

    fn head(&self, obs: &Tensor, frozen: bool) -> Result<(Tensor, Tensor)> {
        let h = if frozen {
            self.net.forward_frozen(obs)?
        } else {
            self.net.forward(obs)?
        };
        let g = self.gaussian_dim;
        let raw = h.narrow(1, g, g)?;
        let log_std = bound_log_std(&raw, self.log_std_min, self.log_std_max, self.log_std_bound)?;
        Ok((h.narrow(1, 0, g)?, log_std))
    }

    fn squash_action(&self, u: &Tensor) -> Result<Tensor> {
        match self.squash {
            Squash::Heading(_) => heading(u),
            Squash::Tanh => u.tanh(),
        }
    }

    /// a = f_θ(ε; s) with `eps` [n, gaussian_dim] standard normal, and log π(a|s).
    /// `frozen` stops gradients into the actor (targets, rollouts).
    pub fn sample(&self, obs: &Tensor, eps: &Tensor, frozen: bool) -> Result<ActionSample> {
        let (mean, log_std) = self.head(obs, frozen)?;
        let x = (log_std.exp()? * eps)?;
        let u = (&mean + &x)?;
        let mut log_pi = match &self.wrapped {
            Some(wrapped) => wrapped.log_prob(&x, &log_std)?,
            // log N(u; μ, σ) at u = μ + σε is −ε²/2 − log σ − ½ log 2π, exactly.
            None => ((eps.sqr()? * -0.5)? - &log_std)?
                .affine(1.0, -gaussian::HALF_LN_2PI)?
                .sum_keepdim(D::Minus1)?,
        };
        let action = self.squash_action(&u)?;
        if self.squash == Squash::Tanh {
            let corr = (action.sqr()?.neg()? + (1.0 + 1e-6))?
                .log()?
                .sum_keepdim(D::Minus1)?;
            log_pi = (log_pi - corr)?;
        }
        Ok(ActionSample { action, log_pi })
    }

    /// The deterministic action f_θ(0; s) used in evaluation and for V's target.
    pub fn mean_action(&self, obs: &Tensor) -> Result<Tensor> {
        let (mean, _) = self.head(obs, true)?;
        self.squash_action(&mean)
    }

    /// Host-side: one action for one observation, sampled with noise from
    /// `rng`, or the deterministic mean action when `rng` is `None`.
    pub fn act(&self, obs: &[f32], rng: Option<&mut Stream>, dev: &Device) -> Result<Vec<f32>> {
        let x = Tensor::from_slice(obs, (1, obs.len()), dev)?;
        let a = match rng {
            None => self.mean_action(&x)?,
            Some(rng) => {
                let g = self.gaussian_dim;
                let eps = Tensor::from_vec(rng.normals(g), (1, g), dev)?;
                self.sample(&x, &eps, true)?.action
            }
        };
        a.flatten_all()?.to_vec1::<f32>()
    }

    /// A uniformly random action (warm-up): a uniform heading, or uniform in the box.
    pub fn random_action(&self, rng: &mut Stream) -> Vec<f32> {
        action::random_action(self.squash, self.action_dim, rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::StreamName;
    use gaussian::HALF_LN_2PI;

    /// A small heading actor with the 2D world's log σ bounds.
    fn heading_actor(density: HeadingDensity, init: &mut Stream) -> Actor {
        let b = (-5.0, 0.5, LogStdBound::Clamp);
        Actor::new(
            (2, 2),
            Squash::Heading(density),
            &[8],
            b,
            init,
            &Device::Cpu,
        )
        .unwrap()
    }

    #[test]
    fn heading_actions_are_unit_vectors_and_tanh_actions_lie_in_the_box() {
        let dev = Device::Cpu;
        let mut init = Stream::new(1, StreamName::Init);
        let mut rng = Stream::new(1, StreamName::Policy);
        let h = heading_actor(HeadingDensity::Line, &mut init);
        let t = Actor::new(
            (2, 3),
            Squash::Tanh,
            &[8],
            (-5.0, 2.0, LogStdBound::Clamp),
            &mut init,
            &dev,
        )
        .unwrap();
        for _ in 0..20 {
            let obs = [rng.uniform(-7.0, 7.0), rng.uniform(-7.0, 7.0)];
            let a = h.act(&obs, Some(&mut rng), &dev).unwrap();
            assert!(((a[0] * a[0] + a[1] * a[1]) - 1.0).abs() < 1e-5);
            let a = t.act(&obs, Some(&mut rng), &dev).unwrap();
            assert!(a.len() == 3 && a.iter().all(|x| x.abs() <= 1.0));
        }
    }

    /// log π of the heading policy is the Gaussian density of the angle.
    #[test]
    fn heading_log_pi_is_the_angle_density() {
        let dev = Device::Cpu;
        let h = heading_actor(HeadingDensity::Line, &mut Stream::new(2, StreamName::Init));
        let obs = Tensor::from_slice(&[0.5f32, -0.5], (1, 2), &dev).unwrap();
        let eps = Tensor::from_slice(&[0.7f32], (1, 1), &dev).unwrap();
        let (mean, log_std) = h.head(&obs, true).unwrap();
        let s = h.sample(&obs, &eps, true).unwrap();
        let u = (&mean + (log_std.exp().unwrap() * &eps).unwrap()).unwrap();
        let want = gaussian::log_prob(&u, &mean, &log_std).unwrap();
        let d = (s.log_pi - want).unwrap().abs().unwrap().sum_all().unwrap();
        assert!(d.to_scalar::<f32>().unwrap() < 1e-5);
    }

    /// [`WrappedNormal::log_prob`] against its defining
    /// sum taken far (|k| ≤ 40, f64), at offsets inside and outside [−π, π].
    #[test]
    fn wrapped_log_prob_matches_the_full_sum_and_is_periodic() {
        let dev = Device::Cpu;
        let std_max = 0.5f64.exp();
        assert_eq!(wrapped_terms(std_max), 2);
        let wrapped = WrappedNormal::new(std_max, &dev).unwrap();
        for log_std in [-3.0f64, -1.0, 0.0, 0.3, 0.5] {
            let s = log_std.exp();
            let xs: Vec<f32> = (-30..=30).map(|i| i as f32 * 0.37).collect();
            let n = xs.len();
            let x = Tensor::from_slice(&xs, (n, 1), &dev).unwrap();
            let ls = Tensor::full(log_std as f32, (n, 1), &dev).unwrap();
            let got = wrapped.log_prob(&x, &ls).unwrap();
            let got = got.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            for (xv, g) in xs.iter().zip(&got) {
                // log Σ_j N(x + 2πj; 0, σ²), as a log-sum-exp (tiny σ underflows).
                let logs: Vec<f64> = (-40..=40)
                    .map(|j| {
                        let z = (*xv as f64 + 2.0 * std::f64::consts::PI * j as f64) / s;
                        -0.5 * z * z - s.ln() - HALF_LN_2PI
                    })
                    .collect();
                let m = logs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let want = m + logs.iter().map(|l| (l - m).exp()).sum::<f64>().ln();
                let tol = 1e-4 * want.abs().max(1.0);
                assert!(
                    (*g as f64 - want).abs() < tol,
                    "σ={s} x={xv}: {g} vs {want}"
                );
            }
        }
    }

    /// The wrapped density integrates to one over the circle, and its entropy
    /// stays below the uniform's log 2π where the line's Gaussian passes it.
    #[test]
    fn wrapped_density_is_normalised_and_its_entropy_bounded() {
        let dev = Device::Cpu;
        let n = 4000;
        let h = 2.0 * std::f64::consts::PI / n as f64;
        let xs: Vec<f32> = (0..n)
            .map(|i| (-std::f64::consts::PI + (i as f64 + 0.5) * h) as f32)
            .collect();
        let x = Tensor::from_slice(&xs, (n, 1), &dev).unwrap();
        for log_std in [-1.0f32, 0.0, 0.5] {
            let ls = Tensor::full(log_std, (n, 1), &dev).unwrap();
            let lp = WrappedNormal::new(0.5f64.exp(), &dev)
                .unwrap()
                .log_prob(&x, &ls)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let mass: f64 = lp.iter().map(|l| (*l as f64).exp() * h).sum();
            let entropy: f64 = lp
                .iter()
                .map(|l| -(*l as f64) * (*l as f64).exp() * h)
                .sum();
            assert!((mass - 1.0).abs() < 1e-4, "σ=e^{log_std}: mass {mass}");
            let line =
                log_std as f64 + 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln();
            let circle = (2.0 * std::f64::consts::PI).ln();
            assert!(
                entropy < circle && entropy <= line + 1e-4,
                "σ=e^{log_std}: {entropy}"
            );
            if log_std == 0.5 {
                assert!(line > circle, "the line's entropy passes log 2π at the cap");
            }
        }
    }

    /// With `heading_density = wrapped`, `sample`'s log π is the wrapped
    /// density at the sampled offset, and gradients reach the actor through it.
    #[test]
    fn wrapped_heading_sample_uses_the_circle_density() {
        let dev = Device::Cpu;
        let mut init = Stream::new(3, StreamName::Init);
        let h = heading_actor(HeadingDensity::Wrapped, &mut init);
        let obs = Tensor::from_slice(&[0.5f32, -0.5, 3.0, 1.0], (2, 2), &dev).unwrap();
        let eps = Tensor::from_slice(&[0.7f32, -2.5], (2, 1), &dev).unwrap();
        let (_, log_std) = h.head(&obs, true).unwrap();
        let s = h.sample(&obs, &eps, false).unwrap();
        let x = (log_std.exp().unwrap() * &eps).unwrap();
        let want = WrappedNormal::new(0.5f64.exp(), &dev)
            .unwrap()
            .log_prob(&x, &log_std)
            .unwrap();
        let d = (&s.log_pi - want)
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap();
        assert!(d.to_scalar::<f32>().unwrap() < 1e-6);
        s.log_pi.sum_all().unwrap().backward().unwrap();
        let grads = h.net.gradients().unwrap();
        let reached = grads.iter().filter(|(_, g)| g.is_some()).count();
        assert_eq!(reached, h.net.vars().len());
    }

    /// Both bounds keep log σ in [lo, hi]; past the cap the clamp passes no
    /// gradient (the trap of a policy pinned at its widest), the tanh map does.
    #[test]
    fn log_std_bounds_hold_and_only_the_tanh_map_passes_gradients_past_the_cap() {
        let dev = Device::Cpu;
        let raws = [-8.0f32, -1.0, 0.0, 0.4, 3.0, 8.0];
        for bound in [LogStdBound::Clamp, LogStdBound::Tanh] {
            let raw = candle_core::Var::from_slice(&raws, (raws.len(), 1), &dev).unwrap();
            let ls = bound_log_std(raw.as_tensor(), -5.0, 0.5, bound).unwrap();
            let v = ls.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert!(
                v.iter().all(|x| (-5.0..=0.5).contains(x)),
                "{bound:?}: {v:?}"
            );
            assert!(
                v.windows(2).all(|w| w[0] <= w[1]),
                "{bound:?}: monotone {v:?}"
            );
            let g = ls.sum_all().unwrap().backward().unwrap();
            let g = g.get(raw.as_tensor()).unwrap().flatten_all().unwrap();
            let g = g.to_vec1::<f32>().unwrap();
            match bound {
                LogStdBound::Clamp => assert_eq!(&g[4..], &[0.0, 0.0], "{g:?}"),
                LogStdBound::Tanh => assert!(g.iter().all(|x| *x > 0.0), "{g:?}"),
            }
        }
    }
}
