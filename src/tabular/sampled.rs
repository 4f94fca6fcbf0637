//! Sample-based tabular learners in the shape of the continuous agent: act in
//! the real MDP, learn the prior model p̂ from the transitions (counts, the
//! tabular Eq. 12), tilt it into the variational q_d ∝ p̂·exp(W/β) (Eq. 10 with
//! the greedy value W = β·V on the return scale), branch one-step rollouts
//! from the visited (s, a) into q_d, and update a time-indexed Q by TD on the
//! augmented reward r̂ = r − β·KL(q_d‖p̂) (Eq. 11, the log-ratio taken in
//! expectation).
//!
//! VMBPO (Chow et al. 2021, in the tabular form of the MnM reference) is the
//! same loop with the true model p instead of p̂ and the tilt exp(W) with no
//! temperature, i.e. β = 1 and risk-seeking only.

use super::exact::argmax;
use super::mdp::{Mdp, Table, log_sum_exp_weighted};

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Learner {
    /// rsVAC on a learned model, at this β (either sign).
    Rsvac { beta: f64 },
    /// VMBPO: the true model, β = 1.
    Vmbpo,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampledConfig {
    pub episodes: usize,
    pub lr: f64,
    pub epsilon: f64,
    /// Branched rollouts per visited (s, a).
    pub rollouts: usize,
}

/// Learns and returns the greedy policy `[t][s][a]`; `on_eval(episode, pi)`
/// every `every` episodes.
pub fn learn(
    mdp: &Mdp,
    learner: Learner,
    cfg: SampledConfig,
    rng: &mut impl rand::Rng,
    every: usize,
    mut on_eval: impl FnMut(usize, &Table),
) -> Table {
    let (ns, na, tt) = (mdp.n_states, mdp.n_actions, mdp.horizon);
    let beta = match learner {
        Learner::Rsvac { beta } => beta,
        Learner::Vmbpo => 1.0,
    };
    let mut q = vec![0.0; (tt + 1) * ns * na];
    // Transition counts N(s, a, s') and reward sums for the learned model.
    let mut counts: Vec<Vec<(usize, f64)>> = vec![Vec::new(); ns * na];
    let mut reward_sum = vec![0.0; ns * na];
    let mut visits = vec![0.0; ns * na];
    let w = |q: &Table, t: usize, s: usize| super::qlearning::greedy_value(mdp, q, t, s);
    let mut seen: Vec<(usize, usize, usize)> = Vec::new();
    for ep in 0..cfg.episodes {
        // Act in the real MDP.
        seen.clear();
        let mut s = mdp.start;
        for t in 0..tt {
            if mdp.terminal[s] {
                break;
            }
            let i = mdp.tsa(t, s, 0);
            let a = if rng.random::<f64>() < cfg.epsilon {
                rng.random_range(0..na)
            } else {
                argmax(&q[i..i + na])
            };
            let (r, s2) = mdp.sample(s, a, rng);
            let k = mdp.sa(s, a);
            match counts[k].iter_mut().find(|(x, _)| *x == s2) {
                Some(c) => c.1 += 1.0,
                None => counts[k].push((s2, 1.0)),
            }
            reward_sum[k] += r;
            visits[k] += 1.0;
            seen.push((t, s, a));
            s = s2;
        }
        // Branched one-step rollouts from each visited (s, a) into q_d, at
        // every time index: the model is time-independent, the values are not.
        for &(_, s, a) in &seen {
            let k = mdp.sa(s, a);
            let p: Vec<(usize, f64)> = match learner {
                Learner::Rsvac { .. } => {
                    counts[k].iter().map(|&(x, c)| (x, c / visits[k])).collect()
                }
                Learner::Vmbpo => mdp.p[s][a].clone(),
            };
            let r_mean = match learner {
                Learner::Rsvac { .. } => reward_sum[k] / visits[k],
                Learner::Vmbpo => mdp.mean_reward(s, a),
            };
            for t in 0..tt {
                let lse =
                    log_sum_exp_weighted(p.iter().map(|&(x, pp)| (w(&q, t + 1, x) / beta, pp)));
                let qd: Vec<f64> = p
                    .iter()
                    .map(|&(x, pp)| pp * (w(&q, t + 1, x) / beta - lse).exp())
                    .collect();
                let kl: f64 = qd
                    .iter()
                    .zip(&p)
                    .filter(|&(&qq, _)| qq > 0.0)
                    .map(|(&qq, &(_, pp))| qq * (qq / pp).ln())
                    .sum();
                let i = mdp.tsa(t, s, a);
                for _ in 0..cfg.rollouts.max(1) {
                    let u: f64 = rng.random();
                    let mut acc = 0.0;
                    let mut s2 = p[p.len() - 1].0;
                    for (&(x, _), &qq) in p.iter().zip(&qd) {
                        acc += qq;
                        if u < acc {
                            s2 = x;
                            break;
                        }
                    }
                    let target = r_mean - beta * kl + w(&q, t + 1, s2);
                    q[i] += cfg.lr * (target - q[i]);
                }
            }
        }
        if every > 0 && (ep + 1) % every == 0 {
            on_eval(ep + 1, &super::qlearning::greedy(mdp, &q));
        }
    }
    super::qlearning::greedy(mdp, &q)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tabular::gridworld::{Grid, GridConfig};
    use rand::SeedableRng as _;

    /// Learning from transitions reproduces the exact solver's risk
    /// preferences (Fig. 2c, d) and comes close to its expected return.
    #[test]
    fn sampled_rsvac_is_risk_seeking_for_positive_and_averse_for_negative_beta() {
        let g = Grid::new(&GridConfig::default()).unwrap();
        let cfg = SampledConfig {
            episodes: 10_000,
            lr: 0.1,
            epsilon: 0.1,
            rollouts: 1,
        };
        let run = |beta: f64| {
            let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(0);
            let pi = learn(&g.mdp, Learner::Rsvac { beta }, cfg, &mut rng, 0, |_, _| {});
            (g.mdp.expected_return(&pi), g.visits(&pi, 1000, &mut rng))
        };
        let (ret_seek, seek) = run(1.0);
        let (_, avert) = run(-0.5);
        assert!(
            seek.cliff_falls > 10 * avert.cliff_falls.max(1),
            "falls {} vs {}",
            seek.cliff_falls,
            avert.cliff_falls
        );
        assert!(
            seek.mean_steps_to_goal + 2.0 < avert.mean_steps_to_goal,
            "{seek:?} {avert:?}"
        );
        let (exact_pi, _) = crate::tabular::exact::solve(&g.mdp, 1.0, 0.5, 300, 1e-9, |_, _, _| {});
        let exact = g.mdp.expected_return(&exact_pi);
        assert!(
            ret_seek > exact - 0.3,
            "sampled {ret_seek:.3} vs exact {exact:.3}"
        );
        // VMBPO on the true model: risk-seeking too.
        let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(0);
        let pi = learn(&g.mdp, Learner::Vmbpo, cfg, &mut rng, 0, |_, _| {});
        let v = g.visits(&pi, 1000, &mut rng);
        assert!(
            v.cliff_falls > 10 * avert.cliff_falls.max(1) && v.reached_goal > 900,
            "{v:?}"
        );
    }
}
