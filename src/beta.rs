//! The risk parameter β and its dual optimisation (App. C).
//!
//! β follows the paper: β > 0 risk-seeking, β < 0 risk-averse, |β| → ∞
//! risk-neutral; β = 0 is not a valid value (Eq. 1 divides by it).

/// A risk parameter that is finite and non-zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Beta(f64);

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BetaError {
    #[error(
        "beta must be non-zero and finite (got {0}): beta > 0 is risk-seeking, beta < 0 risk-averse, large |beta| risk-neutral"
    )]
    Invalid(f64),
}

impl Beta {
    pub fn new(value: f64) -> Result<Beta, BetaError> {
        if value == 0.0 || !value.is_finite() {
            Err(BetaError::Invalid(value))
        } else {
            Ok(Beta(value))
        }
    }

    pub fn get(self) -> f64 {
        self.0
    }
}

/// Dual gradient descent on β with a per-transition KL budget ε (App. C).
///
/// For β > 0 the loss is J(β) = β (ε − KL) (Eq. 27); for β < 0 it is
/// J(λ) = λ (ε − KL) with λ = −β (Eq. 30). Both are the same update of the
/// magnitude |β|, which we parameterise as exp(log|β|) so the sign is kept and
/// |β| stays positive. The step is Adam on the loss log|β| (ε − KL), the
/// authors' form (their `adaptive_beta`, and SAC's for its temperature):
/// its gradient ε − KL has Eq. 27/30's sign and the same fixed point, KL = ε,
/// without their factor |β|. When KL > ε the gradient is negative and |β|
/// grows: the tilt by 1/β weakens, pulling q back towards p.
///
/// Eq. 27's literal gradient in log|β|, |β| (ε − KL), grows as fast as |β|
/// does, and Adam's normalisation, which averages squared gradients over
/// about a thousand steps, then lags it: steps of three to four times the
/// rate, |β| compounding. Measured with it on the 2D world (β = −3 at the
/// start, ε = 1, the trust region holding KL above ε while q_d follows the
/// prior's first fit): β from −9.5 to −2.4·10¹² between 5,500 and 8,000 steps,
/// a risk-neutral run thereafter (docs/results-2d.md).
#[derive(Debug, Clone)]
pub struct DualBeta {
    sign: f64,
    log_abs: f64,
    epsilon: f64,
    lr: f64,
    m: f64,
    v: f64,
    t: i32,
}

/// β's magnitude and its Adam state (ε and the step size are the config's).
impl crate::state::Stateful for DualBeta {
    fn save(&self, w: &mut crate::state::Writer<'_>) -> anyhow::Result<()> {
        w.f64("beta", &[self.sign, self.log_abs, self.m, self.v]);
        w.count("t", self.t as u64);
        Ok(())
    }

    fn restore(&mut self, r: &crate::state::Reader<'_>) -> anyhow::Result<()> {
        let b = r.f64("beta", 4)?;
        if b[0] != self.sign {
            anyhow::bail!("the snapshot's dual β has the other sign");
        }
        (self.log_abs, self.m, self.v) = (b[1], b[2], b[3]);
        self.t = i32::try_from(r.count("t")?)
            .map_err(|_| anyhow::anyhow!("snapshot: the dual step count is out of range"))?;
        Ok(())
    }
}

impl DualBeta {
    pub fn new(init: Beta, epsilon: f64, lr: f64) -> DualBeta {
        DualBeta {
            sign: init.get().signum(),
            log_abs: init.get().abs().ln(),
            epsilon,
            lr,
            m: 0.0,
            v: 0.0,
            t: 0,
        }
    }

    pub fn beta(&self) -> Beta {
        Beta(self.sign * self.log_abs.exp())
    }

    /// One Adam step (β₁ = 0.9, β₂ = 0.999, ε = 1e-8) on log|β| given the
    /// measured per-transition KL(q(s', r | s, a) ‖ p(s', r | s, a)).
    pub fn step(&mut self, kl: f64) -> Beta {
        let grad = self.epsilon - kl;
        self.t += 1;
        self.m = 0.9 * self.m + 0.1 * grad;
        self.v = 0.999 * self.v + 0.001 * grad * grad;
        let m_hat = self.m / (1.0 - 0.9f64.powi(self.t));
        let v_hat = self.v / (1.0 - 0.999f64.powi(self.t));
        self.log_abs -= self.lr * m_hat / (v_hat.sqrt() + 1e-8);
        self.beta()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_and_non_finite_beta_are_rejected() {
        assert!(Beta::new(0.0).is_err());
        assert!(Beta::new(f64::NAN).is_err());
        assert!(Beta::new(f64::INFINITY).is_err());
        assert!(Beta::new(-0.5).is_ok());
    }

    #[test]
    fn dual_step_grows_beta_magnitude_when_kl_exceeds_budget() {
        for init in [2.0, -2.0] {
            let mut d = DualBeta::new(Beta::new(init).unwrap(), 0.1, 0.01);
            let b = d.step(5.0).get();
            assert!(
                b.abs() > 2.0 && b.signum() == init.signum(),
                "{init} -> {b}"
            );
            let mut d = DualBeta::new(Beta::new(init).unwrap(), 10.0, 0.01);
            let b = d.step(0.0).get();
            assert!(
                b.abs() < 2.0 && b.signum() == init.signum(),
                "{init} -> {b}"
            );
        }
    }

    /// While the KL stays over its budget (as it does while a slow q follows
    /// a moving prior), |β| grows by at most the rate a step in log|β|, as
    /// Adam's step does on a gradient of constant sign: it does not compound.
    #[test]
    fn a_kl_held_over_budget_moves_log_beta_by_at_most_the_rate_a_step() {
        for init in [3.0, -3.0] {
            let (lr, n) = (3e-3, 2_500);
            let mut d = DualBeta::new(Beta::new(init).unwrap(), 1.0, lr);
            for _ in 0..n {
                d.step(3.0);
            }
            let moved = d.beta().get().abs().ln() - 3f64.ln();
            assert!(moved > 0.9 * lr * n as f64, "{init}: {moved}");
            assert!(moved <= 1.001 * lr * n as f64, "{init}: {moved}");
            assert_eq!(d.beta().get().signum(), init.signum());
        }
    }

    /// With a KL that falls as |β| grows (KL = c/|β|², as for a Gaussian tilt),
    /// dual descent settles where the constraint binds: KL = ε.
    #[test]
    fn dual_descent_converges_to_the_constraint() {
        for init in [0.5, 20.0, -0.5, -20.0] {
            let mut d = DualBeta::new(Beta::new(init).unwrap(), 0.5, 0.01);
            for _ in 0..20_000 {
                let b = d.beta().get();
                d.step(8.0 / (b * b));
            }
            let b = d.beta().get();
            assert!((b.abs() - 4.0).abs() < 0.05, "{init} -> {b}");
            assert_eq!(b.signum(), init.signum());
        }
    }
}
