//! The Gaussian policy π_θ and its map to environment actions.
//!
//! Two squashings:
//! - [`Squash::Heading`] for the 2D world, whose actions are unit directions
//!   (‖a‖₂ = 1): the Gaussian is over one heading angle θ and a = (cos θ, sin θ).
//!   log π is the Gaussian log-density of θ; the map from θ to the circle is
//!   locally an isometry, so no Jacobian term arises. It ignores the
//!   wrapping of θ by 2π, which is why log σ is capped (`sac.log_std_max`)
//!   well below the scale where the wrapped density differs.
//! - [`Squash::Tanh`] for box actions in [−1, 1]^d: a = tanh(u), with the usual
//!   SAC correction −Σ log(1 − a² + 1e-6).

use candle_core::{D, Device, Result, Tensor};

use crate::nn::{Mlp, gaussian};
use crate::rng::Stream;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Squash {
    Heading,
    Tanh,
}

impl Squash {
    /// Width of the Gaussian for an environment action of width `action_dim`.
    pub fn gaussian_dim(self, action_dim: usize) -> usize {
        match self {
            Squash::Heading => 1,
            Squash::Tanh => action_dim,
        }
    }
}

pub struct Actor {
    pub net: Mlp,
    pub squash: Squash,
    pub gaussian_dim: usize,
    pub action_dim: usize,
    log_std_min: f64,
    log_std_max: f64,
}

/// A reparameterised sample: the action and log π(a|s), [n, 1].
pub struct ActionSample {
    pub action: Tensor,
    pub log_pi: Tensor,
}

impl Actor {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        obs_dim: usize,
        action_dim: usize,
        squash: Squash,
        hidden: &[usize],
        log_std: (f64, f64),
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
        })
    }

    fn head(&self, obs: &Tensor, frozen: bool) -> Result<(Tensor, Tensor)> {
        let h = if frozen {
            self.net.forward_frozen(obs)?
        } else {
            self.net.forward(obs)?
        };
        gaussian::mean_log_std(&h, self.gaussian_dim, self.log_std_min, self.log_std_max)
    }

    fn squash_action(&self, u: &Tensor) -> Result<Tensor> {
        match self.squash {
            Squash::Heading => Tensor::cat(&[u.cos()?, u.sin()?], 1),
            Squash::Tanh => u.tanh(),
        }
    }

    /// a = f_θ(ε; s) with `eps` [n, gaussian_dim] standard normal, and log π(a|s).
    /// `frozen` stops gradients into the actor (targets, rollouts).
    pub fn sample(&self, obs: &Tensor, eps: &Tensor, frozen: bool) -> Result<ActionSample> {
        let (mean, log_std) = self.head(obs, frozen)?;
        let u = (&mean + (log_std.exp()? * eps)?)?;
        // log N(u; μ, σ) at u = μ + σε is −ε²/2 − log σ − ½ log 2π, exactly.
        let mut log_pi = ((eps.sqr()? * -0.5)? - &log_std)?
            .affine(1.0, -gaussian::HALF_LN_2PI)?
            .sum_keepdim(D::Minus1)?;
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
        match self.squash {
            Squash::Heading => {
                let th = rng.uniform(-std::f32::consts::PI, std::f32::consts::PI);
                vec![th.cos(), th.sin()]
            }
            Squash::Tanh => (0..self.action_dim)
                .map(|_| rng.uniform(-1.0, 1.0))
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::StreamName;

    #[test]
    fn heading_actions_are_unit_vectors_and_tanh_actions_lie_in_the_box() {
        let dev = Device::Cpu;
        let mut init = Stream::new(1, StreamName::Init);
        let mut rng = Stream::new(1, StreamName::Policy);
        let h = Actor::new(2, 2, Squash::Heading, &[8], (-5.0, 0.5), &mut init, &dev).unwrap();
        let t = Actor::new(2, 3, Squash::Tanh, &[8], (-5.0, 2.0), &mut init, &dev).unwrap();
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
        let mut init = Stream::new(2, StreamName::Init);
        let h = Actor::new(2, 2, Squash::Heading, &[8], (-5.0, 0.5), &mut init, &dev).unwrap();
        let obs = Tensor::from_slice(&[0.5f32, -0.5], (1, 2), &dev).unwrap();
        let eps = Tensor::from_slice(&[0.7f32], (1, 1), &dev).unwrap();
        let (mean, log_std) = h.head(&obs, true).unwrap();
        let s = h.sample(&obs, &eps, true).unwrap();
        let u = (&mean + (log_std.exp().unwrap() * &eps).unwrap()).unwrap();
        let want = gaussian::log_prob(&u, &mean, &log_std).unwrap();
        let d = (s.log_pi - want).unwrap().abs().unwrap().sum_all().unwrap();
        assert!(d.to_scalar::<f32>().unwrap() < 1e-5);
    }
}
