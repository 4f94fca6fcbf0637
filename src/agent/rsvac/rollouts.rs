//! The rollouts of one training step (§4.2): transitions under the
//! variational model, from real start states, into D_model, each with the
//! augmented reward of Eq. 11,
//!
//!   r̂ = r − β log q_φ(s'|s, a)/p_θ(s'|s, a) − β log q_φ(r|s, a)/p_θ(r|s, a),
//!
//! with the terms `model.log_ratio` keeps ([`augmented`]; r̂ = r with none,
//! App. E.1). Two kinds: one-step branched rollouts under q_φ (or a q* draw)
//! where the dynamics are learned ([`branched`]), and real transitions
//! relabelled with a q_φ reward where they are not ([`relabel`]).

use candle_core::{Device, Tensor};

use super::super::common::{ActorCritic, Batch, Buffer, Rows};
use crate::config::LogRatioEstimate;
use crate::env::Env;
use crate::exact2d;
use crate::model::{Models, Resampling, ValueTarget};
use crate::nn::{cat, gaussian};
use crate::pb;

/// The random inputs of one batch of branched rollouts, drawn before the fork.
pub(super) struct RolloutInputs {
    pub starts: Vec<f32>,
    pub obs: Tensor,
    pub eps_a: Tensor,
    pub eps_d: Tensor,
    pub eps_r: Tensor,
    /// With `model.next_state.draw = exact` and K candidates: 2K standard normals per rollout (its K
    /// candidate moves) and one uniform (the resampling draw).
    pub exact: Option<(Vec<f64>, Vec<f64>)>,
    /// With `model.next_state.draw = resampled` and K candidates: K candidate moves' noise per rollout
    /// and one uniform per row.
    pub resampled: Option<Resampling>,
}

/// The inputs of one batch of `model.next_state.draw = real` rollouts.
pub(super) struct Relabel {
    pub rows: Rows,
    pub eps_r: Tensor,
}

/// Where a rollout's reward comes from and which log-ratio terms of Eq. 11
/// the augmented reward keeps.
#[derive(Debug, Clone, Copy)]
pub(super) struct RewardRule {
    /// The environment's reward of s → s' instead of a q_r sample
    /// (`diagnostics.known_reward`; then there is no reward log-ratio).
    pub known: bool,
    pub dynamics: bool,
    pub reward: bool,
    /// How the kept terms are estimated (`model.log_ratio_estimate`).
    pub estimate: LogRatioEstimate,
}

/// What the rollouts read besides their inputs: the models as the last step
/// left them, this step's β, the environment's functions of states.
pub(super) struct Rollout<'a> {
    pub step: u64,
    pub models: &'a Models,
    pub beta: f64,
    pub rule: RewardRule,
    pub probe: &'a dyn Env,
    /// The exact E-step's optimum (`model.next_state.draw = exact`).
    pub exact: Option<&'a exact2d::Solution>,
    /// The state's and the action's widths.
    pub dims: (usize, usize),
    /// With `model.next_state.draw = resampled`: whether the odd candidates come
    /// from q_φ (`model.next_state.proposal = mixture`).
    pub mixture: bool,
}

/// One-step branched rollouts (Janner et al. 2019) from real start states
/// under q_φ, into D_model, with r̂ of Eq. 11 ([`augmented`]). With `exact`
/// (`model.next_state.draw = exact`) s' is a draw of the exact E-step's q*
/// instead, and log(q_d/p_d) is q*'s against the true dynamics; with `tilt`
/// (`model.next_state.draw = resampled`) a draw of Theorem 2's q* with the
/// learned p_θ and V_ψ ([`crate::model::resample_tilted`]), log(q_d/p_d) q*'s
/// against p_θ.
pub(super) fn branched(
    c: &Rollout<'_>,
    r: RolloutInputs,
    ac: &dyn ActorCritic,
    tilt: Option<&ValueTarget<'_>>,
    d_model: &mut Buffer,
) -> anyhow::Result<pb::RolloutBatch> {
    let RolloutInputs {
        starts,
        obs,
        eps_a,
        eps_d,
        eps_r,
        exact: exact_draws,
        resampled,
    } = r;
    let (models, probe, rule) = (c.models, c.probe, c.rule);
    let (n, ds) = obs.dims2()?;
    let action = ac.rollout_action(&obs, &eps_a)?;
    let da = action.dim(1)?;
    let sa = cat(&[&obs, &action])?;
    let (mu_q, ls_q) = models.q_d.dist_frozen(&sa)?;
    // s' from a q* (exact or resampled), with its log q*/p, else from q_φ.
    let drawn = match (c.exact, exact_draws, tilt.zip(resampled)) {
        (Some(sol), Some((moves, picks)), _) => {
            let action_h = host(&action)?;
            let k = moves.len() / (2 * n);
            let (mut next_h, mut ratio) = (Vec::with_capacity(n * ds), Vec::with_capacity(n));
            for i in 0..n {
                let s = [starts[i * ds] as f64, starts[i * ds + 1] as f64];
                let a = [action_h[i * da] as f64, action_h[i * da + 1] as f64];
                let (to, lr) =
                    sol.sample_tilted(s, a, &moves[i * 2 * k..(i + 1) * 2 * k], picks[i]);
                next_h.extend([to[0] as f32, to[1] as f32]);
                ratio.push(lr as f32);
            }
            Some((next_h, ratio))
        }
        (_, _, Some((tilt, draws))) => Some(crate::model::resample_tilted(
            models,
            &obs,
            &action,
            c.beta,
            tilt,
            &draws,
            c.mixture.then_some((&mu_q, &ls_q)),
        )?),
        _ => None,
    };
    let (next, next_h, tilt_ratio) = match drawn {
        Some((next_h, ratio)) => (
            Tensor::from_slice(&next_h, (n, ds), obs.device())?,
            next_h,
            Some(Tensor::from_vec(ratio, (n, 1), obs.device())?),
        ),
        None => {
            let next = crate::model::clip_state(
                ((&obs + &mu_q)? + (ls_q.exp()? * &eps_d)?)?,
                probe.model_clip(),
            )?;
            let next_h = host(&next)?;
            (next, next_h, None)
        }
    };
    let done: Vec<bool> = starts
        .chunks_exact(ds)
        .zip(next_h.chunks_exact(ds))
        .map(|(s, s2)| probe.ends(s, s2))
        .collect();
    let done_t = models
        .reward_sees_done()
        .then(|| {
            let flags = done.iter().map(|&d| f32::from(u8::from(d))).collect();
            Tensor::from_vec(flags, (n, 1), obs.device())
        })
        .transpose()?;
    let sas = models.reward_input(&obs, &action, &next, done_t.as_ref())?;
    let (reward, q_r) = variational_reward(models, &sas, c.beta, &eps_r)?;
    // The kept log-ratio terms, summed per row.
    let terms = match rule.dynamics {
        false => None,
        true => {
            let mut ratio = match tilt_ratio {
                Some(ratio) => ratio,
                None => {
                    let (mu_p, ls_p) = models.p_d.dist_frozen(&sa)?;
                    let delta = (&next - &obs)?;
                    log_ratio(&delta, (&mu_q, &ls_q), (&mu_p, &ls_p), rule.estimate)?
                }
            };
            if rule.reward {
                ratio = (ratio + reward_log_ratio(models, &sas, &reward, &q_r, rule.estimate)?)?;
            }
            Some(ratio)
        }
    };
    let augmented = augmented(&reward, terms, c.beta, rule.estimate)?;
    let (mut reward_h, mut aug_h) = (host(&reward)?, host(&augmented)?);
    if rule.known {
        // r̂ = r_env − β log(q_d/p_d): the q_r sample's place taken by the
        // environment's reward, the dynamics' term (if kept) carried over.
        for i in 0..n {
            let r_env = probe
                .known_reward(&starts[i * ds..(i + 1) * ds], &next_h[i * ds..(i + 1) * ds])
                .ok_or_else(|| {
                    anyhow::anyhow!(
                        "diagnostics.known_reward: this environment has no known reward"
                    )
                })?;
            aug_h[i] = r_env + (aug_h[i] - reward_h[i]);
            reward_h[i] = r_env;
        }
    }
    Ok(store(
        d_model,
        c.dims,
        pb::RolloutBatch {
            step: c.step,
            n: n as u32,
            obs: starts,
            action: host(&action)?,
            next_obs: next_h,
            reward: reward_h,
            augmented_reward: aug_h,
            done,
        },
    ))
}

/// The rollouts of `model.next_state.draw = real` (Table 2's MuJoCo setting,
/// which learns no dynamics): n real transitions (s, a, s', done) from D_env,
/// each with a reward r ~ q_φ(r|s, a, s') (Eq. 14's variational reward model,
/// or its closed form), into D_model with r̂ of Eq. 11, whose only term here is
/// the reward's (with `model.log_ratio = all`; r̂ = r by default, App. E.1).
/// The critic thus trains on real next states with the variational reward.
pub(super) fn relabel(
    c: &Rollout<'_>,
    l: Relabel,
    d_model: &mut Buffer,
    dev: &Device,
) -> anyhow::Result<pb::RolloutBatch> {
    let Relabel { rows, eps_r } = l;
    let (ds, da) = c.dims;
    let Batch {
        obs,
        action,
        next_obs: next,
        done,
        ..
    } = rows.batch(ds, da, dev)?;
    let (models, estimate) = (c.models, c.rule.estimate);
    let sas = models.reward_input(&obs, &action, &next, Some(&done))?;
    let (reward, q_r) = variational_reward(models, &sas, c.beta, &eps_r)?;
    let terms = c
        .rule
        .reward
        .then(|| reward_log_ratio(models, &sas, &reward, &q_r, estimate))
        .transpose()?;
    let augmented = augmented(&reward, terms, c.beta, estimate)?;
    let done = rows.done.iter().map(|d| *d > 0.5).collect();
    Ok(store(
        d_model,
        c.dims,
        pb::RolloutBatch {
            step: c.step,
            n: rows.n as u32,
            obs: rows.obs,
            action: rows.action,
            next_obs: rows.next_obs,
            reward: host(&reward)?,
            augmented_reward: host(&augmented)?,
            done,
        },
    ))
}

/// Eq. 11: r̂ = r − β Σ log q/p, the kept terms summed per row [n, 1] and
/// charged as `estimate` says ([`per_batch`]); r̂ = r with none (App. E.1).
fn augmented(
    reward: &Tensor,
    terms: Option<Tensor>,
    beta: f64,
    estimate: LogRatioEstimate,
) -> candle_core::Result<Tensor> {
    match terms {
        None => Ok(reward.clone()),
        Some(ratio) => reward - (per_batch(ratio, estimate)? * beta)?,
    }
}

/// A reward r ~ q_φ(r|s, a, s') per row of `sas` (the reparameterised draw
/// with noise `eps_r`), and q_φ's (mean, log σ) there.
fn variational_reward(
    models: &Models,
    sas: &Tensor,
    beta: f64,
    eps_r: &Tensor,
) -> candle_core::Result<(Tensor, (Tensor, Tensor))> {
    let (mu, ls) = models.variational_reward(sas, beta)?;
    let reward = (&mu + (ls.exp()? * eps_r)?)?;
    Ok((reward, (mu, ls)))
}

/// The reward's term of Eq. 11, log q_φ(r|·)/p_θ(r|·) per row, at the draw `reward`.
fn reward_log_ratio(
    models: &Models,
    sas: &Tensor,
    reward: &Tensor,
    (mu_q, ls_q): &(Tensor, Tensor),
    estimate: LogRatioEstimate,
) -> candle_core::Result<Tensor> {
    let (mu_p, ls_p) = models.p_r.dist_frozen(sas)?;
    log_ratio(reward, (mu_q, ls_q), (&mu_p, &ls_p), estimate)
}

/// One Eq. 11 term log q(x)/p(x) per row [n, 1], for Gaussians q and p
/// given as (mean, log σ): at the rollout's draw `x`, or with
/// `LogRatioEstimate::Kl` its expectation under q in closed form, KL(q ‖ p).
fn log_ratio(
    x: &Tensor,
    (mu_q, ls_q): (&Tensor, &Tensor),
    (mu_p, ls_p): (&Tensor, &Tensor),
    estimate: LogRatioEstimate,
) -> candle_core::Result<Tensor> {
    match estimate {
        LogRatioEstimate::Kl => gaussian::kl(mu_q, ls_q, mu_p, ls_p),
        _ => gaussian::log_prob(x, mu_q, ls_q)? - gaussian::log_prob(x, mu_p, ls_p)?,
    }
}

/// The summed terms as r̂ charges them: per row, or with
/// `LogRatioEstimate::BatchMean` their mean for every row.
fn per_batch(ratio: Tensor, estimate: LogRatioEstimate) -> candle_core::Result<Tensor> {
    match estimate {
        LogRatioEstimate::BatchMean => ratio.mean_all()?.broadcast_as(ratio.shape())?.contiguous(),
        _ => Ok(ratio),
    }
}

/// A rollout batch's summaries in the step's metrics: the mean augmented
/// reward (Eq. 11) and the fraction of rollouts that ended.
pub(super) fn fill(b: &pb::RolloutBatch, m: &mut pb::Metrics) {
    m.rollout_reward_mean = b.augmented_reward.iter().sum::<f32>() / b.n as f32;
    m.rollout_done_fraction = b.done.iter().filter(|d| **d).count() as f32 / b.n as f32;
}

/// Pushes a rollout batch's transitions, with their augmented rewards, into
/// D_model, and hands the batch on for the recording.
fn store(d_model: &mut Buffer, (ds, da): (usize, usize), b: pb::RolloutBatch) -> pb::RolloutBatch {
    for i in 0..b.n as usize {
        d_model.push(
            &b.obs[i * ds..(i + 1) * ds],
            &b.action[i * da..(i + 1) * da],
            b.augmented_reward[i],
            &b.next_obs[i * ds..(i + 1) * ds],
            b.done[i],
        );
    }
    b
}

fn host(t: &Tensor) -> anyhow::Result<Vec<f32>> {
    Ok(t.detach().flatten_all()?.to_vec1::<f32>()?)
}
