//! The risk-neutral baseline: tabular Q-learning on sampled transitions of
//! the true MDP, with a time-indexed table to match the finite horizon:
//! Q_t(s,a) ← Q_t(s,a) + α (r + max_a' Q_{t+1}(s',a') − Q_t(s,a)), Q_T = 0,
//! and ε-greedy exploration.

use super::mdp::{Mdp, Table};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QLearning {
    pub episodes: usize,
    pub lr: f64,
    pub epsilon: f64,
}

/// Learns Q and returns it with its greedy policy `[t][s][a]`. `on_episode`
/// sees the episode index and the current greedy policy every `every` episodes.
pub fn learn(
    mdp: &Mdp,
    cfg: QLearning,
    rng: &mut impl rand::Rng,
    every: usize,
    mut on_episode: impl FnMut(usize, &Table),
) -> (Table, Table) {
    let (ns, na, tt) = (mdp.n_states, mdp.n_actions, mdp.horizon);
    let mut q = vec![0.0; (tt + 1) * ns * na];
    for ep in 0..cfg.episodes {
        let mut s = mdp.start;
        for t in 0..tt {
            if mdp.terminal[s] {
                break;
            }
            let i = mdp.tsa(t, s, 0);
            let a = if rng.random::<f64>() < cfg.epsilon {
                rng.random_range(0..na)
            } else {
                super::exact::argmax(&q[i..i + na])
            };
            let (r, s2) = mdp.sample(s, a, rng);
            let target = r + greedy_value(mdp, &q, t + 1, s2);
            q[i + a] += cfg.lr * (target - q[i + a]);
            s = s2;
        }
        if every > 0 && (ep + 1) % every == 0 {
            on_episode(ep + 1, &greedy(mdp, &q));
        }
    }
    let pi = greedy(mdp, &q);
    (q, pi)
}

/// max_a Q_t(s, a) of a `[t][s][a]` table; 0 past the horizon and in
/// terminal states.
pub fn greedy_value(mdp: &Mdp, q: &[f64], t: usize, s: usize) -> f64 {
    if t >= mdp.horizon || mdp.terminal[s] {
        return 0.0;
    }
    let i = mdp.tsa(t, s, 0);
    q[i..i + mdp.n_actions]
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max)
}

/// The greedy policy of a `[t][s][a]` table (first best action on ties).
pub fn greedy(mdp: &Mdp, q: &[f64]) -> Table {
    let (ns, na, tt) = (mdp.n_states, mdp.n_actions, mdp.horizon);
    let mut pi = vec![0.0; tt * ns * na];
    for t in 0..tt {
        for s in 0..ns {
            let i = mdp.tsa(t, s, 0);
            pi[i + super::exact::argmax(&q[i..i + na])] = 1.0;
        }
    }
    pi
}
