//! A finite MDP with discrete reward distributions and a finite horizon.

/// States and actions are indices. `p[s][a]` and `r[s][a]` are sparse
/// distributions: (next state, probability) and (reward, probability).
#[derive(Debug, Clone, PartialEq)]
pub struct Mdp {
    pub n_states: usize,
    pub n_actions: usize,
    pub p: Vec<Vec<Vec<(usize, f64)>>>,
    pub r: Vec<Vec<Vec<(f64, f64)>>>,
    pub start: usize,
    /// Absorbing states: an episode that enters one ends there.
    pub terminal: Vec<bool>,
    /// Steps per episode, T.
    pub horizon: usize,
    pub action_names: Vec<String>,
}

/// A time-indexed table, `[t][s][a]` or `[t][s]`, flattened.
pub type Table = Vec<f64>;

impl Mdp {
    /// Checks that every distribution sums to one and indexes valid states.
    pub fn validate(&self) -> Result<(), String> {
        for s in 0..self.n_states {
            for a in 0..self.n_actions {
                let tp: f64 = self.p[s][a].iter().map(|&(_, q)| q).sum();
                let tr: f64 = self.r[s][a].iter().map(|&(_, q)| q).sum();
                if (tp - 1.0).abs() > 1e-9 || (tr - 1.0).abs() > 1e-9 {
                    return Err(format!(
                        "(s {s}, a {a}): probabilities sum to {tp} and {tr}"
                    ));
                }
                if self.p[s][a]
                    .iter()
                    .any(|&(s2, q)| s2 >= self.n_states || q < 0.0)
                {
                    return Err(format!("(s {s}, a {a}): bad transition"));
                }
            }
        }
        Ok(())
    }

    pub fn sa(&self, s: usize, a: usize) -> usize {
        s * self.n_actions + a
    }

    /// Index of (t, s, a) in a `[t][s][a]` table.
    pub fn tsa(&self, t: usize, s: usize, a: usize) -> usize {
        (t * self.n_states + s) * self.n_actions + a
    }

    pub fn mean_reward(&self, s: usize, a: usize) -> f64 {
        self.r[s][a].iter().map(|&(r, q)| r * q).sum()
    }

    /// Samples (reward, next state) of (s, a).
    pub fn sample(&self, s: usize, a: usize, rng: &mut impl rand::Rng) -> (f64, usize) {
        (pick(&self.r[s][a], rng), pick(&self.p[s][a], rng))
    }

    /// Expected return Σ_t E[r_t] of a time-indexed stochastic policy
    /// `pi[t][s][a]` under the true model, from the start state.
    pub fn expected_return(&self, pi: &[f64]) -> f64 {
        let (ns, na) = (self.n_states, self.n_actions);
        let mut g = vec![0.0; ns];
        for t in (0..self.horizon).rev() {
            let mut g2 = vec![0.0; ns];
            for s in 0..ns {
                if self.terminal[s] {
                    continue;
                }
                for a in 0..na {
                    let w = pi[self.tsa(t, s, a)];
                    if w == 0.0 {
                        continue;
                    }
                    let next: f64 = self.p[s][a].iter().map(|&(s2, q)| q * g[s2]).sum();
                    g2[s] += w * (self.mean_reward(s, a) + next);
                }
            }
            g = g2;
        }
        g[self.start]
    }
}

fn pick<T: Copy>(dist: &[(T, f64)], rng: &mut impl rand::Rng) -> T {
    let u: f64 = rng.random();
    let mut acc = 0.0;
    for &(x, q) in dist {
        acc += q;
        if u < acc {
            return x;
        }
    }
    dist.last().expect("a distribution has support").0
}

/// Samples an action from row `probs`.
pub fn sample_action(probs: &[f64], rng: &mut impl rand::Rng) -> usize {
    let u: f64 = rng.random::<f64>() * probs.iter().sum::<f64>();
    let mut acc = 0.0;
    for (a, &q) in probs.iter().enumerate() {
        acc += q;
        if u < acc {
            return a;
        }
    }
    probs.len() - 1
}

/// log Σ_i w_i exp(x_i) for weights w_i ≥ 0, computed stably.
pub fn log_sum_exp_weighted(items: impl Iterator<Item = (f64, f64)> + Clone) -> f64 {
    let m = items
        .clone()
        .filter(|&(_, w)| w > 0.0)
        .map(|(x, _)| x)
        .fold(f64::NEG_INFINITY, f64::max);
    if !m.is_finite() {
        return m;
    }
    let s: f64 = items
        .filter(|&(_, w)| w > 0.0)
        .map(|(x, w)| w * (x - m).exp())
        .sum();
    m + s.ln()
}
