//! Diagonal Gaussians on tensors: heads, log-densities and KL divergences.

use candle_core::{D, Result, Tensor};

/// ½ log 2π.
pub const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// Splits a head of width 2d into (mean, log σ) with log σ clamped to [lo, hi].
pub fn mean_log_std(head: &Tensor, d: usize, lo: f64, hi: f64) -> Result<(Tensor, Tensor)> {
    let mean = head.narrow(1, 0, d)?;
    let log_std = head.narrow(1, d, d)?.clamp(lo as f32, hi as f32)?;
    Ok((mean, log_std))
}

/// log N(x; μ, diag σ²), summed over the last axis, keeping it: [n, d] → [n, 1].
pub fn log_prob(x: &Tensor, mean: &Tensor, log_std: &Tensor) -> Result<Tensor> {
    let z = ((x - mean)? / log_std.exp()?)?;
    let per_dim = ((z.sqr()? * -0.5)? - log_std)?.affine(1.0, -HALF_LN_2PI)?;
    per_dim.sum_keepdim(D::Minus1)
}

/// KL(N(μq, σq²) ‖ N(μp, σp²)) for diagonal Gaussians, summed over the last
/// axis, keeping it: log(σp/σq) + (σq² + (μq − μp)²) / (2σp²) − ½.
pub fn kl(
    mean_q: &Tensor,
    log_std_q: &Tensor,
    mean_p: &Tensor,
    log_std_p: &Tensor,
) -> Result<Tensor> {
    let var_ratio = ((log_std_q - log_std_p)? * 2.0)?.exp()?;
    let dm = ((mean_q - mean_p)? / log_std_p.exp()?)?.sqr()?;
    let per_dim = (((log_std_p - log_std_q)? + ((var_ratio + dm)? * 0.5)?)? - 0.5)?;
    per_dim.sum_keepdim(D::Minus1)
}

/// The Gaussian KL in closed form, for scalars (tests and host-side checks).
pub fn kl_scalar(mean_q: f64, std_q: f64, mean_p: f64, std_p: f64) -> f64 {
    (std_p / std_q).ln() + (std_q * std_q + (mean_q - mean_p).powi(2)) / (2.0 * std_p * std_p) - 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v, (v.len(), 1), &Device::Cpu).unwrap()
    }

    #[test]
    fn log_prob_matches_the_closed_form() {
        let lp = log_prob(&t(&[1.5]), &t(&[0.5]), &t(&[(2.0f32).ln()])).unwrap();
        let got = lp.flatten_all().unwrap().to_vec1::<f32>().unwrap()[0] as f64;
        let want = -0.5 * 0.25 - 2.0f64.ln() - HALF_LN_2PI;
        assert!((got - want).abs() < 1e-6, "{got} {want}");
    }

    #[test]
    fn kl_matches_the_closed_form_and_vanishes_at_equality() {
        let k = kl(
            &t(&[1.0]),
            &t(&[(0.5f32).ln()]),
            &t(&[-1.0]),
            &t(&[(2.0f32).ln()]),
        )
        .unwrap();
        let got = k.flatten_all().unwrap().to_vec1::<f32>().unwrap()[0] as f64;
        assert!((got - kl_scalar(1.0, 0.5, -1.0, 2.0)).abs() < 1e-6);
        let z = kl(&t(&[0.3]), &t(&[0.1]), &t(&[0.3]), &t(&[0.1])).unwrap();
        assert!(z.flatten_all().unwrap().to_vec1::<f32>().unwrap()[0].abs() < 1e-7);
    }
}
