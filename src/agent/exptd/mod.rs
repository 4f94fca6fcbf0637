//! expTD-TD3: exponential temporal differences (Noorani, Mavridis and Baras
//! 2023), the entropic baseline of §6.3 (Figs. 6 and 9), on TD3's networks
//! and schedule (the `exptd` and `td3` config sections).
//!
//! expTD learns the exponential value Z(s, a) = E[exp(β·G) | s, a] through
//! the multiplicative Bellman equation, discounting as an exponent:
//!
//!   Z(s, a) = E[ e^{βr} · Z(s', a')^γ ],   Z = 1 at a terminal state.
//!
//! Z over- and underflows at MuJoCo's returns, so the critics here hold its
//! log in the units of a return, the entropic value U = (log Z)/β: the
//! log-space Bellman target is βr + γ·log Z(s'), i.e. U's target is TD3's
//!
//!   y = r + γ(1 − d)·min(U₁', U₂')(s', ã')                      (target)
//!
//! and U(s, a) = (1/β)·log E[e^{βy} | s, a] is what the critics fit. The
//! loss whose minimiser that is, row by row with δ = y − U and z = βδ, is
//!
//!   L_β(δ) = 2(e^z − 1 − z)/β²                                  (loss)
//!
//! (its expected gradient vanishes where E[e^{β(y − U)}] = 1), whose
//! gradient in U is −2(e^z − 1)/β: the exponential TD error e^{βy}/e^{βU} − 1,
//! Z's TD error relative to Z. As β → 0 it is TD3's (y − U)². Past
//! |z| = `exptd.max_exponent` the loss continues linearly (a Huber-like
//! guard: e^z overflows f32 past 88).
//!
//! The actor is TD3's deterministic one, delayed and with target smoothing.
//! Noorani et al.'s stochastic actor ascends sign(β)·E[Z]; for a
//! deterministic policy that is the ascent of E_s[|β|·Z(s)·U(s, π(s))]'s
//! gradient, each state weighted by its Z (`exptd.actor_weight =
//! exponential`, normalised over the batch so that the step's scale is
//! TD3's); `uniform` ascends U itself, as TD3 does Q.
//!
//! The risk parameter: `exptd.risk` in `exptd.convention`, exp(G/risk)
//! (`inverse`, the default: §6.3's −10 is β = −0.1) or exp(risk·G) (`direct`,
//! Eq. 1's β); docs/baselines.md says why −10 must be the inverse one.

pub mod config;

use candle_core::Tensor;

use super::common::{AcStats, Batch};
use super::td3::{CriticTerm, Td3Nets, Td3Objective, Td3Variant};
use crate::config::Config;
use crate::pb;
use crate::rng::Stream;
use crate::state::{Reader, Stateful, Writer};
pub use config::{ActorWeight, ExptdConfig, RiskConvention};

/// The critics' loss L_β and its gradient's weight, row by row.
pub struct ExpLoss {
    /// mean L_β(δ) over the rows (linear past the clamp), per twin summed.
    pub value: Tensor,
    /// −2(e^{clamp(z)} − 1)/β, detached: the loss's gradient in U.
    pub grad: Tensor,
    /// Fraction of rows with |z| > `max_exponent`.
    pub clipped: f32,
}

/// L_β(δ) = 2(e^z − 1 − z)/β² at δ = y − u (z = βδ), continued linearly
/// past |z| = c, and its gradient in u. Computed in f64: at small z,
/// e^z − 1 − z ≈ z²/2 is lost to cancellation in f32.
pub fn exp_loss(u: &Tensor, y: &Tensor, beta: f64, c: f64) -> candle_core::Result<ExpLoss> {
    use candle_core::DType::{F32, F64};
    let z = ((y - u)?.detach().to_dtype(F64)? * beta)?;
    let zc = z.clamp(-c, c)?;
    let e1 = (zc.exp()? - 1.0)?;
    // 2(e^zc − 1 − zc + (e^zc − 1)(z − zc))/β².
    let rows = (((&e1 - &zc)? + (&e1 * (&z - &zc)?)?)? * (2.0 / (beta * beta)))?;
    let clipped = z.abs()?.gt(c)?.to_dtype(F64)?;
    Ok(ExpLoss {
        value: rows.mean_all()?.to_dtype(F32)?,
        grad: (e1 * (-2.0 / beta))?.to_dtype(F32)?,
        clipped: clipped.mean_all()?.to_scalar::<f64>()? as f32,
    })
}

/// The (log) Bellman target in Z's own terms, for checking: log of
/// e^{βr}·Z(s')^γ with Z(s') = e^{βU(s')}, i.e. β·(r + γU(s')).
pub fn log_z_target(r: f64, u_next: f64, gamma: f64, beta: f64) -> f64 {
    beta * r + gamma * (beta * u_next)
}

/// The actor's weights over the batch: n·softmax(β·U) (exponential), or 1s.
pub fn actor_weights(u: &Tensor, beta: f64, how: ActorWeight) -> candle_core::Result<Tensor> {
    match how {
        ActorWeight::Uniform => u.ones_like(),
        ActorWeight::Exponential => {
            let z = (u.detach() * beta)?;
            let e = z.broadcast_sub(&z.max_keepdim(0)?)?.exp()?;
            let n = u.dim(0)? as f64;
            e.broadcast_div(&(e.sum_keepdim(0)? / n)?)
        }
    }
}

/// expTD's part of TD3 (`Td3::with_variant`): its critic loss L_β and its
/// actor weighting; the update is otherwise TD3's ([`Td3Nets::update_with`]).
pub struct Exptd {
    beta: f64,
    cfg: ExptdConfig,
    /// The last update's fraction of clamped exponents.
    clipped: f32,
}

impl Exptd {
    pub fn new(cfg: &Config) -> Exptd {
        Exptd {
            beta: cfg.exptd.beta(),
            cfg: cfg.exptd.clone(),
            clipped: 0.0,
        }
    }
}

impl Td3Objective for Exptd {
    /// L_β at U = q against y, by its surrogate mean(grad·u), whose gradient
    /// is L_β's (grad detached); the value reported is L_β itself.
    fn critic_term(&self, u: &Tensor, y: &Tensor) -> candle_core::Result<CriticTerm> {
        let l = exp_loss(u, y, self.beta, self.cfg.max_exponent)?;
        Ok(CriticTerm {
            loss: (&l.grad * u)?.mean_all()?,
            value: l.value,
            clipped: l.clipped,
        })
    }

    fn actor_weights(&self, u: &Tensor) -> candle_core::Result<Option<Tensor>> {
        actor_weights(u, self.beta, self.cfg.actor_weight).map(Some)
    }
}

/// The last update's clamped fraction.
impl Stateful for Exptd {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.f32("clipped", &[self.clipped]);
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        self.clipped = r.f32("clipped", 1)?[0];
        Ok(())
    }
}

impl Td3Variant for Exptd {
    /// TD3's update on L_β, its noise from the actor stream.
    fn update(
        &mut self,
        nets: &mut Td3Nets,
        b: &Batch,
        rng: &mut Stream,
    ) -> anyhow::Result<AcStats> {
        let s = nets.update_drawn(b, rng, &*self)?;
        self.clipped = s.clipped;
        Ok(s.into())
    }

    fn fill_metrics(&self, m: &mut pb::Metrics) {
        m.risk = self.beta as f32;
        m.exptd_clipped = self.clipped;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn col(v: &[f64]) -> Tensor {
        let v: Vec<f32> = v.iter().map(|&x| x as f32).collect();
        Tensor::from_vec(v.clone(), (v.len(), 1), &Device::Cpu).unwrap()
    }

    fn rows(t: &Tensor) -> Vec<f64> {
        let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
        v.into_iter().map(|x| x as f64).collect()
    }

    /// The log-space target is the log of the multiplicative one where the
    /// latter is finite, and stays finite where e^{βr}·Z(s')^γ overflows.
    #[test]
    fn the_log_space_target_is_the_exponential_one_and_stays_finite() {
        let gamma = 0.99;
        for (r, u_next, beta) in [
            (1.0f64, 3.0f64, -0.1f64),
            (0.5, -2.0, 0.3),
            (-2.0, 10.0, -1.0),
        ] {
            let z_next: f64 = (beta * u_next).exp();
            let z_target = (beta * r).exp() * z_next.powf(gamma);
            let got = log_z_target(r, u_next, gamma, beta);
            assert!(
                (got - z_target.ln()).abs() < 1e-12,
                "{got} vs {}",
                z_target.ln()
            );
        }
        // A return of 1,000 at β = 1: e^{1000} is inf in f64, its log is not.
        let (r, u_next, beta) = (10.0f64, 1000.0f64, 1.0f64);
        assert!((beta * r).exp() * (beta * u_next).exp().powf(0.99) == f64::INFINITY);
        let got = log_z_target(r, u_next, 0.99, beta);
        assert!(got.is_finite() && (got - 1000.0).abs() < 1e-9, "{got}");
        // And the loss on such values: finite, its gradient bounded by the clamp.
        let l = exp_loss(&col(&[0.0, 0.0]), &col(&[1e4, -1e4]), 1.0, 20.0).unwrap();
        let v = l.value.to_scalar::<f32>().unwrap();
        assert!(v.is_finite(), "{v}");
        let g = rows(&l.grad);
        assert!(
            g.iter()
                .all(|x| x.is_finite() && x.abs() <= 2.0 * (20f64.exp() - 1.0) * 1.001)
        );
        assert_eq!(l.clipped, 1.0);
    }

    /// L_β's minimiser over a constant u is the entropic certainty
    /// equivalent (1/β)·log E[e^{βy}] of the targets, not their mean: its
    /// gradient, the batch mean of `grad`, vanishes there (both signs of β),
    /// and at β → 0 the loss is the squared error.
    #[test]
    fn the_loss_is_minimised_at_the_entropic_value_of_the_targets() {
        let ys = [-3.0, 0.0, 1.0, 2.5, 8.0];
        let mean = ys.iter().sum::<f64>() / ys.len() as f64;
        for beta in [-0.5, -0.1, 0.2, 0.7] {
            let ce =
                (ys.iter().map(|y| (beta * y).exp()).sum::<f64>() / ys.len() as f64).ln() / beta;
            let grad_at = |u: f64| -> f64 {
                let l = exp_loss(&col(&vec![u; ys.len()]), &col(&ys), beta, 20.0).unwrap();
                rows(&l.grad).iter().sum::<f64>() / ys.len() as f64
            };
            assert!(
                grad_at(ce).abs() < 1e-4,
                "β {beta}: gradient {} at {ce}",
                grad_at(ce)
            );
            // Convex: below the minimiser the gradient pushes u up, above down.
            assert!(
                grad_at(ce - 0.5) < 0.0 && grad_at(ce + 0.5) > 0.0,
                "β {beta}"
            );
            // Risk-averse below the mean, risk-seeking above.
            assert_eq!(ce < mean, beta < 0.0, "β {beta}: {ce} vs mean {mean}");
        }
        let u = col(&[0.3, -1.0]);
        let y = col(&[1.3, 2.0]);
        let l = exp_loss(&u, &y, 1e-4, 20.0).unwrap();
        let sq = (1.0 + 9.0) / 2.0;
        assert!((l.value.to_scalar::<f32>().unwrap() as f64 - sq).abs() < 1e-2);
        for (g, d) in rows(&l.grad).iter().zip([1.0, 3.0]) {
            assert!((g + 2.0 * d).abs() < 1e-2, "{g} vs {}", -2.0 * d);
        }
    }

    /// Past the clamp the loss goes on along its tangent: continuous at |z|
    /// = c with the slope it had there.
    #[test]
    fn past_the_clamp_the_loss_continues_linearly() {
        let (beta, c) = (0.5, 2.0);
        let at = |d: f64| -> f64 {
            let l = exp_loss(&col(&[0.0]), &col(&[d]), beta, c).unwrap();
            l.value.to_scalar::<f32>().unwrap() as f64
        };
        let edge = c / beta; // δ where z = c
        let exact = |d: f64| 2.0 * ((beta * d).exp() - 1.0 - beta * d) / (beta * beta);
        assert!((at(edge - 1e-3) - exact(edge - 1e-3)).abs() < 1e-3);
        let slope = 2.0 * (c.exp() - 1.0) / beta;
        for extra in [1.0, 5.0] {
            let want = exact(edge) + slope * extra;
            assert!(
                (at(edge + extra) - want).abs() < 1e-3 * want,
                "{}",
                at(edge + extra)
            );
        }
    }

    /// The exponential actor weights are n·softmax(β·U): mean 1, the largest
    /// on the lowest U when β < 0; uniform ones are 1.
    #[test]
    fn the_actor_weights_lean_on_the_worst_states_when_risk_averse() {
        let u = col(&[10.0, 0.0, -10.0, 5.0]);
        let w = rows(&actor_weights(&u, -0.1, ActorWeight::Exponential).unwrap());
        assert!((w.iter().sum::<f64>() / 4.0 - 1.0).abs() < 1e-6);
        let z: Vec<f64> = [10.0f64, 0.0, -10.0, 5.0]
            .iter()
            .map(|u| (-0.1 * u).exp())
            .collect();
        let zm = z.iter().sum::<f64>() / 4.0;
        for (a, b) in w.iter().zip(&z) {
            assert!((a - b / zm).abs() < 1e-5, "{a} vs {}", b / zm);
        }
        assert!(w[2] > w[1] && w[1] > w[3] && w[3] > w[0]);
        let w = rows(&actor_weights(&u, -0.1, ActorWeight::Uniform).unwrap());
        assert_eq!(w, vec![1.0; 4]);
    }
}
