//! rsVAC's pictures of its models for the recording: the variational
//! dynamics field on the environment's probe grid (Fig. 7) and the reward
//! models against x over an evaluation's visited transitions.

use candle_core::{Device, Tensor};

use crate::env::{Env, Visited};
use crate::model::{GaussianNet, Models};
use crate::nn::cat;
use crate::pb;

/// Expected next state s + μ(s, a) under p_d and q_d on the environment's
/// probe grid of `grid` points per axis (Fig. 7).
pub(super) fn dynamics_field(
    models: &Models,
    env: &dyn Env,
    grid: usize,
    dev: &Device,
    step: u64,
) -> anyhow::Result<Option<pb::DynamicsField>> {
    if !models.learns_dynamics() {
        return Ok(None);
    }
    let Some(probe) = env.field_probe(grid) else {
        return Ok(None);
    };
    let (ds, da) = (env.obs_dim(), env.action_dim());
    let n_s = probe.states.len() / ds;
    let n_a = probe.actions.len() / da;
    let mut s = Vec::with_capacity(n_s * n_a * ds);
    let mut a = Vec::with_capacity(n_s * n_a * da);
    for i in 0..n_s {
        for j in 0..n_a {
            s.extend_from_slice(&probe.states[i * ds..(i + 1) * ds]);
            a.extend_from_slice(&probe.actions[j * da..(j + 1) * da]);
        }
    }
    let st = Tensor::from_slice(&s, (n_s * n_a, ds), dev)?;
    let at = Tensor::from_slice(&a, (n_s * n_a, da), dev)?;
    let sa = cat(&[&st, &at])?;
    let mean = |net: &GaussianNet| -> anyhow::Result<Vec<f32>> {
        let (mu, _) = net.dist_frozen(&sa)?;
        Ok((&st + mu)?.flatten_all()?.to_vec1::<f32>()?)
    };
    Ok(Some(pb::DynamicsField {
        step,
        n_states: n_s as u32,
        n_actions: n_a as u32,
        states: probe.states,
        actions: probe.actions,
        prior_mean: mean(&models.p_d)?,
        variational_mean: mean(&models.q_d)?,
        action_names: probe.action_names,
    }))
}

/// The reward models against x over an evaluation's visited transitions
/// (`pb::RewardField`): per transition μ_q − μ_p, σ_p²/β (where Lemma 4
/// puts q_r's mean for the Gaussian prior, Eq. 20), σ_p, σ_q and, with the
/// learned variational dynamics, the change of the first state
/// coordinate under p_d and q_d; then their means per bin of x.
pub(super) fn reward_field(
    models: &Models,
    env: &dyn Env,
    beta: f64,
    dev: &Device,
    step: u64,
    visited: &Visited,
    bins: usize,
) -> anyhow::Result<Option<pb::RewardField>> {
    let n = visited.len();
    if n == 0 || bins == 0 {
        return Ok(None);
    }
    let (ds, da) = (env.obs_dim(), env.action_dim());
    let obs = Tensor::from_slice(&visited.obs, (n, ds), dev)?;
    let action = Tensor::from_slice(&visited.actions, (n, da), dev)?;
    let next = Tensor::from_slice(&visited.next_obs, (n, ds), dev)?;
    let done = models
        .reward_sees_done()
        .then(|| {
            let flags = visited
                .obs
                .chunks_exact(ds)
                .zip(visited.next_obs.chunks_exact(ds))
                .map(|(s, s2)| f32::from(u8::from(env.ends(s, s2))))
                .collect();
            Tensor::from_vec(flags, (n, 1), dev)
        })
        .transpose()?;
    let sas = models.reward_input(&obs, &action, &next, done.as_ref())?;
    let (mu_p, ls_p) = models.p_r.dist_frozen(&sas)?;
    let (mu_q, ls_q) = models.variational_reward(&sas, beta)?;
    let col = |t: Tensor| -> anyhow::Result<Vec<f32>> { Ok(t.flatten_all()?.to_vec1()?) };
    let sigma_p = col(ls_p.exp()?)?;
    let rows = RewardRows {
        shift: col((&mu_q - &mu_p)?)?,
        closed_form: sigma_p
            .iter()
            .map(|s| (f64::from(*s).powi(2) / beta) as f32)
            .collect(),
        sigma_prior: sigma_p,
        sigma_variational: col(ls_q.exp()?)?,
        dx: match models.learns_dynamics() {
            true => {
                let sa = cat(&[&obs, &action])?;
                let first = |net: &GaussianNet| -> anyhow::Result<Vec<f32>> {
                    col(net.dist_frozen(&sa)?.0.narrow(1, 0, 1)?)
                };
                Some((first(&models.p_d)?, first(&models.q_d)?))
            }
            false => None,
        },
    };
    Ok(Some(bin_reward_field(step, beta, visited, &rows, bins)))
}

/// Per visited transition, what [`reward_field`] bins.
pub struct RewardRows {
    pub shift: Vec<f32>,
    pub closed_form: Vec<f32>,
    pub sigma_prior: Vec<f32>,
    pub sigma_variational: Vec<f32>,
    /// Predicted change of the first state coordinate under (p_d, q_d).
    pub dx: Option<(Vec<f32>, Vec<f32>)>,
}

/// Means of `rows` in `bins` equal bins of the visited post-step x, from the
/// smallest x to the largest (the last bin closed). Sums run in f64 in
/// visiting order, so the field is a deterministic function of its inputs.
pub fn bin_reward_field(
    step: u64,
    beta: f64,
    visited: &Visited,
    rows: &RewardRows,
    bins: usize,
) -> pb::RewardField {
    let (lo, hi) = visited
        .x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
            (lo.min(x), hi.max(x))
        });
    // A run that never moved still gets one bin of positive width.
    let width = if hi > lo {
        (hi - lo) / bins as f64
    } else {
        1.0
    };
    let edges: Vec<f64> = (0..=bins).map(|i| lo + width * i as f64).collect();
    let bin = |x: f64| (((x - lo) / width) as usize).min(bins - 1);
    let series = 4 + if rows.dx.is_some() { 2 } else { 0 };
    let mut sums = vec![vec![0.0f64; bins]; series + 1];
    let mut count = vec![0u32; bins];
    for (i, &x) in visited.x.iter().enumerate() {
        let b = bin(x);
        count[b] += 1;
        let mut v = vec![
            f64::from(u8::from(visited.risky[i])),
            f64::from(rows.shift[i]),
            f64::from(rows.closed_form[i]),
            f64::from(rows.sigma_prior[i]),
            f64::from(rows.sigma_variational[i]),
        ];
        if let Some((p, q)) = &rows.dx {
            v.extend([f64::from(p[i]), f64::from(q[i])]);
        }
        for (k, v) in v.into_iter().enumerate() {
            sums[k][b] += v;
        }
    }
    let mean = |k: usize| -> Vec<f32> {
        (0..bins)
            .map(|b| match count[b] {
                0 => f32::NAN,
                c => (sums[k][b] / f64::from(c)) as f32,
            })
            .collect()
    };
    let has_dx = rows.dx.is_some();
    pb::RewardField {
        step,
        edges,
        risky: mean(0),
        mean_shift: mean(1),
        closed_form_shift: mean(2),
        sigma_prior: mean(3),
        sigma_variational: mean(4),
        dx_prior: if has_dx { mean(5) } else { Vec::new() },
        dx_variational: if has_dx { mean(6) } else { Vec::new() },
        count,
        beta,
    }
}

#[cfg(test)]
mod reward_field_tests {
    use super::{RewardRows, bin_reward_field};
    use crate::env::Visited;

    /// Bins span the visited x from its smallest to its largest value (the
    /// largest in the last bin), hold the means of what fell in them, and an
    /// empty bin holds count 0 and NaN.
    #[test]
    fn the_reward_field_bins_by_x_and_averages_each_bin() {
        let x = vec![0.0, 0.1, 0.9, 1.0, 0.05];
        let visited = Visited {
            risky: x.iter().map(|&x| x > 0.5).collect(),
            x,
            ..Visited::default()
        };
        let rows = RewardRows {
            shift: vec![-1.0, -3.0, -10.0, -20.0, -2.0],
            closed_form: vec![0.5; 5],
            sigma_prior: vec![1.0, 1.0, 9.0, 11.0, 1.0],
            sigma_variational: vec![2.0; 5],
            dx: None,
        };
        let f = bin_reward_field(7, -8.0, &visited, &rows, 4);
        assert_eq!(f.step, 7);
        assert_eq!(f.beta, -8.0);
        assert_eq!(f.edges, vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        assert_eq!(f.count, vec![3, 0, 0, 2]);
        assert_eq!(f.mean_shift[0], -2.0);
        assert_eq!(f.mean_shift[3], -15.0);
        assert!(f.mean_shift[1].is_nan() && f.sigma_prior[2].is_nan());
        assert_eq!(f.sigma_prior[3], 10.0);
        assert_eq!((f.risky[0], f.risky[3]), (0.0, 1.0));
        assert!(f.risky[1].is_nan());
        assert!(f.dx_prior.is_empty() && f.dx_variational.is_empty());
        // One visited x: one bin of width 1 from it.
        let one = Visited {
            x: vec![2.0],
            risky: vec![true],
            ..Visited::default()
        };
        let rows = RewardRows {
            shift: vec![1.0],
            closed_form: vec![1.0],
            sigma_prior: vec![1.0],
            sigma_variational: vec![1.0],
            dx: Some((vec![0.25], vec![-0.5])),
        };
        let f = bin_reward_field(0, 1.0, &one, &rows, 3);
        assert_eq!(f.edges, vec![2.0, 3.0, 4.0, 5.0]);
        assert_eq!(f.count, vec![1, 0, 0]);
        assert_eq!((f.dx_prior[0], f.dx_variational[0]), (0.25, -0.5));
    }
}
