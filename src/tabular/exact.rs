//! Exact rsVAC on a finite MDP: the E-step by the operator T_π with the
//! optimal variational distributions of Theorem 2, and the M-step of Eq. 11.
//!
//! Values are in the paper's units: V and Q are log-expectations of
//! exp(Σr/β) (Eq. 2); β·V is on the scale of returns.

use super::mdp::{Mdp, Table, log_sum_exp_weighted};

/// The E-step's result for a fixed policy (Theorem 1 and 2).
#[derive(Debug, Clone)]
pub struct EStep {
    /// V_t(s), `[t][s]`, t = 0..=T (V_T = 0).
    pub v: Table,
    /// Q_t(s, a) = log E_p[exp(r/β)] + log E_p[exp(V_{t+1}(s'))], `[t][s][a]`.
    pub q: Table,
    /// q_d*_t(s'|s,a) ∝ p(s'|s,a) exp(V_{t+1}(s')) (Eq. 10), per (t, s, a)
    /// aligned with `mdp.p[s][a]`.
    pub q_d: Vec<Vec<f64>>,
    /// q_r*(r|s,a) ∝ p(r|s,a) exp(r/β) (Eq. 10), per (s, a) aligned with `mdp.r[s][a]`.
    pub q_r: Vec<Vec<f64>>,
    /// KL(q_d*‖p) + KL(q_r*‖p) per (t, s, a).
    pub kl: Table,
}

/// log E_{p(r|s,a)}[exp(r/β)] (Eq. 20) and the tilted q_r* of Eq. 10/22.
pub fn reward_tilt(mdp: &Mdp, s: usize, a: usize, beta: f64) -> (f64, Vec<f64>) {
    let d = &mdp.r[s][a];
    let lse = log_sum_exp_weighted(d.iter().map(|&(r, p)| (r / beta, p)));
    let q = d.iter().map(|&(r, p)| p * (r / beta - lse).exp()).collect();
    (lse, q)
}

/// log E_{p(s'|s,a)}[exp(V(s'))] (Eq. 21) and the tilted q_d* of Eq. 10/23.
pub fn dynamics_tilt(mdp: &Mdp, s: usize, a: usize, v_next: &[f64]) -> (f64, Vec<f64>) {
    let d = &mdp.p[s][a];
    let lse = log_sum_exp_weighted(d.iter().map(|&(s2, p)| (v_next[s2], p)));
    let q = d
        .iter()
        .map(|&(s2, p)| p * (v_next[s2] - lse).exp())
        .collect();
    (lse, q)
}

fn kl(q: &[f64], p: impl Iterator<Item = f64>) -> f64 {
    q.iter()
        .zip(p)
        .filter(|&(&qi, _)| qi > 0.0)
        .map(|(&qi, pi)| qi * (qi / pi).ln())
        .sum()
}

/// The E-step: V_t = T_π[V_{t+1}] backwards from V_T = 0, each application
/// being Eq. 8 with the inner maxima in closed form (Lemma 4, Eq. 20–21):
/// T_π[V](s) = E_{a∼π}[log E_p exp(r/β) + log E_p exp(V(s'))].
/// By Theorem 1 the result is the optimum of J_β(q, π) over q (Eq. 9);
/// terminal states keep value 0. `pi` is `[t][s][a]`.
pub fn e_step(mdp: &Mdp, pi: &[f64], beta: f64) -> EStep {
    let (ns, na, tt) = (mdp.n_states, mdp.n_actions, mdp.horizon);
    let mut v = vec![0.0; (tt + 1) * ns];
    let mut q = vec![0.0; tt * ns * na];
    let mut q_d = vec![Vec::new(); tt * ns * na];
    let mut kls = vec![0.0; tt * ns * na];
    let tilts: Vec<(f64, Vec<f64>)> = (0..ns * na)
        .map(|i| reward_tilt(mdp, i / na, i % na, beta))
        .collect();
    for t in (0..tt).rev() {
        let (now, next) = v.split_at_mut((t + 1) * ns);
        let v_next = &next[..ns];
        for s in 0..ns {
            if mdp.terminal[s] {
                continue;
            }
            let mut vs = 0.0;
            for a in 0..na {
                let i = mdp.tsa(t, s, a);
                let (lr, qr) = &tilts[mdp.sa(s, a)];
                let (ld, qd) = dynamics_tilt(mdp, s, a, v_next);
                q[i] = lr + ld;
                kls[i] = kl(qd.as_slice(), mdp.p[s][a].iter().map(|&(_, p)| p))
                    + kl(qr.as_slice(), mdp.r[s][a].iter().map(|&(_, p)| p));
                q_d[i] = qd;
                vs += pi[i] * q[i];
            }
            now[t * ns + s] = vs;
        }
    }
    EStep {
        v,
        q,
        q_d,
        q_r: tilts.into_iter().map(|(_, q)| q).collect(),
        kl: kls,
    }
}

/// The M-step of Eq. 11 for fixed q = (q_d*, q_r*): the optimal policy of the
/// MDP with dynamics q_d, rewards q_r and augmented reward
/// r̂ = r − β log(q_d/p) − β log(q_r/p), by backward induction. For β > 0 this
/// maximises J_β; for β < 0 it minimises it (App. B), the same arg max.
/// Returns the greedy time-indexed policy `[t][s][a]` and its values W_t(s)
/// (return scale, `[t][s]`).
pub fn m_step(mdp: &Mdp, e: &EStep, beta: f64) -> (Table, Table) {
    let (ns, na, tt) = (mdp.n_states, mdp.n_actions, mdp.horizon);
    let mut w = vec![0.0; (tt + 1) * ns];
    let mut pi = vec![0.0; tt * ns * na];
    // E_{q_r}[r − β log(q_r/p)] per (s, a): time-independent.
    let reward_part: Vec<f64> = (0..ns * na)
        .map(|i| {
            let (s, a) = (i / na, i % na);
            mdp.r[s][a]
                .iter()
                .zip(&e.q_r[i])
                .filter(|&(_, &q)| q > 0.0)
                .map(|(&(r, p), &q)| q * (r - beta * (q / p).ln()))
                .sum()
        })
        .collect();
    for t in (0..tt).rev() {
        for s in 0..ns {
            if mdp.terminal[s] {
                continue;
            }
            let mut best = (f64::NEG_INFINITY, 0);
            for a in 0..na {
                let i = mdp.tsa(t, s, a);
                let dyn_part: f64 = mdp.p[s][a]
                    .iter()
                    .zip(&e.q_d[i])
                    .filter(|&(_, &q)| q > 0.0)
                    .map(|(&(s2, p), &q)| q * (-beta * (q / p).ln() + w[(t + 1) * ns + s2]))
                    .sum();
                let u = reward_part[mdp.sa(s, a)] + dyn_part;
                if u > best.0 + 1e-12 {
                    best = (u, a);
                }
            }
            pi[mdp.tsa(t, s, best.1)] = 1.0;
            w[t * ns + s] = best.0;
        }
    }
    (pi, w)
}

/// The uniform policy, `[t][s][a]`.
pub fn uniform(mdp: &Mdp) -> Table {
    vec![1.0 / mdp.n_actions as f64; mdp.horizon * mdp.n_states * mdp.n_actions]
}

/// One EM iteration's summary.
#[derive(Debug, Clone)]
pub struct Iterate {
    pub iteration: usize,
    /// β·V_0(start): the bound J_β on the return scale.
    pub bound: f64,
    /// The expected return of the policy under the true model.
    pub expected_return: f64,
    /// Largest change of any π entry.
    pub policy_change: f64,
    /// KL(q‖p) at (t = 0, start, greedy action).
    pub kl_start: f64,
}

/// Exact rsVAC: alternate the E-step and the M-step from the uniform policy.
/// The policy moves by `damping` toward each M-step's greedy policy (1 = plain
/// best response); for β < 0 the problem is a saddle point (App. B) and
/// damping, as in the MnM reference, keeps the alternation from cycling.
/// Stops when no π entry moves by more than `tol`, or after `max_iters`.
pub fn solve(
    mdp: &Mdp,
    beta: f64,
    damping: f64,
    max_iters: usize,
    tol: f64,
    mut on_iter: impl FnMut(&Iterate, &Table, &EStep),
) -> (Table, EStep) {
    let mut pi = uniform(mdp);
    let mut e = e_step(mdp, &pi, beta);
    for iteration in 0..max_iters {
        let (greedy, _) = m_step(mdp, &e, beta);
        let mut change: f64 = 0.0;
        for (p, g) in pi.iter_mut().zip(&greedy) {
            let new = (1.0 - damping) * *p + damping * g;
            change = change.max((new - *p).abs());
            *p = new;
        }
        e = e_step(mdp, &pi, beta);
        let start = mdp.start;
        let a0 = argmax(&pi[mdp.tsa(0, start, 0)..mdp.tsa(0, start, 0) + mdp.n_actions]);
        let it = Iterate {
            iteration,
            bound: beta * e.v[start],
            expected_return: mdp.expected_return(&pi),
            policy_change: change,
            kl_start: e.kl[mdp.tsa(0, start, a0)],
        };
        on_iter(&it, &pi, &e);
        if change < tol {
            break;
        }
    }
    (pi, e)
}

/// The mean per-transition KL(q(s', r|s, a) ‖ p(s', r|s, a)) along the
/// variational trajectory distribution q_π from the start state: the
/// quantity App. C constrains by ε.
pub fn mean_transition_kl(mdp: &Mdp, pi: &[f64], e: &EStep) -> f64 {
    let ns = mdp.n_states;
    let mut d = vec![0.0; ns];
    d[mdp.start] = 1.0;
    let (mut total, mut mass) = (0.0, 0.0);
    for t in 0..mdp.horizon {
        let mut d2 = vec![0.0; ns];
        for s in 0..ns {
            if d[s] == 0.0 || mdp.terminal[s] {
                continue;
            }
            for a in 0..mdp.n_actions {
                let i = mdp.tsa(t, s, a);
                let w = d[s] * pi[i];
                if w == 0.0 {
                    continue;
                }
                total += w * e.kl[i];
                mass += w;
                for (&(s2, _), &q) in mdp.p[s][a].iter().zip(&e.q_d[i]) {
                    d2[s2] += w * q;
                }
            }
        }
        d = d2;
    }
    if mass > 0.0 { total / mass } else { 0.0 }
}

/// Exact rsVAC with dual optimisation of β (App. C, Eq. 27 for β > 0 and
/// Eq. 30 for β < 0): after each EM iteration, one Adam step on log|β| with
/// the mean per-transition KL. `on_iter` sees the iteration, β and the KL.
pub fn solve_dual(
    mdp: &Mdp,
    dual: &mut crate::beta::DualBeta,
    damping: f64,
    iters: usize,
    mut on_iter: impl FnMut(usize, f64, f64, &Table),
) -> Table {
    let mut pi = uniform(mdp);
    for iteration in 0..iters {
        let beta = dual.beta().get();
        let e = e_step(mdp, &pi, beta);
        let (greedy, _) = m_step(mdp, &e, beta);
        for (p, g) in pi.iter_mut().zip(&greedy) {
            *p = (1.0 - damping) * *p + damping * g;
        }
        let e = e_step(mdp, &pi, beta);
        let kl = mean_transition_kl(mdp, &pi, &e);
        dual.step(kl);
        on_iter(iteration, beta, kl, &pi);
    }
    pi
}

pub fn argmax(xs: &[f64]) -> usize {
    let mut best = 0;
    for (i, &x) in xs.iter().enumerate() {
        if x > xs[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng as _, SeedableRng as _};

    /// A random MDP: 4 states (one terminal), 2 actions, 2-point rewards, T = 3.
    fn random_mdp(seed: u64) -> Mdp {
        let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(seed);
        let (ns, na) = (4, 2);
        let mut p = vec![vec![Vec::new(); na]; ns];
        let mut r = vec![vec![Vec::new(); na]; ns];
        for s in 0..ns {
            for a in 0..na {
                let w: Vec<f64> = (0..ns).map(|_| rng.random::<f64>() + 0.05).collect();
                let z: f64 = w.iter().sum();
                p[s][a] = w.iter().enumerate().map(|(i, x)| (i, x / z)).collect();
                let u = rng.random::<f64>() * 0.8 + 0.1;
                r[s][a] = vec![
                    (rng.random::<f64>() * 4.0 - 2.0, u),
                    (rng.random::<f64>() * 4.0 - 2.0, 1.0 - u),
                ];
            }
        }
        let mut terminal = vec![false; ns];
        terminal[3] = true;
        Mdp {
            n_states: ns,
            n_actions: na,
            p,
            r,
            start: 0,
            terminal,
            horizon: 3,
            action_names: vec!["a".into(), "b".into()],
        }
    }

    /// log E[exp(Σr/β)] over every trajectory of a deterministic policy,
    /// by enumeration.
    /// From step t in state s, with the return `acc` so far and the path's
    /// probability `prob`.
    fn brute_force(
        mdp: &Mdp,
        pi: &[f64],
        beta: f64,
        (t, s): (usize, usize),
        (acc, prob): (f64, f64),
        out: &mut Vec<(f64, f64)>,
    ) {
        if t == mdp.horizon || mdp.terminal[s] {
            out.push((acc / beta, prob));
            return;
        }
        for a in 0..mdp.n_actions {
            let w = pi[mdp.tsa(t, s, a)];
            if w == 0.0 {
                continue;
            }
            for &(r, pr) in &mdp.r[s][a] {
                for &(s2, ps) in &mdp.p[s][a] {
                    brute_force(
                        mdp,
                        pi,
                        beta,
                        (t + 1, s2),
                        (acc + r, prob * w * pr * ps),
                        out,
                    );
                }
            }
        }
    }

    #[test]
    fn theorem_1_t_pi_equals_the_entropic_value_by_enumeration() {
        for seed in 0..4 {
            let mdp = random_mdp(seed);
            mdp.validate().unwrap();
            let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(100 + seed);
            // A deterministic, time-dependent policy.
            let mut pi = vec![0.0; mdp.horizon * mdp.n_states * mdp.n_actions];
            for t in 0..mdp.horizon {
                for s in 0..mdp.n_states {
                    pi[mdp.tsa(t, s, rng.random_range(0..2))] = 1.0;
                }
            }
            for beta in [-3.0, -0.7, 0.5, 2.0, 25.0] {
                let e = e_step(&mdp, &pi, beta);
                let mut paths = Vec::new();
                brute_force(&mdp, &pi, beta, (0, 0), (0.0, 1.0), &mut paths);
                let total: f64 = paths.iter().map(|p| p.1).sum();
                assert!((total - 1.0).abs() < 1e-12);
                let exact = log_sum_exp_weighted(paths.iter().copied());
                assert!(
                    (e.v[0] - exact).abs() < 1e-10,
                    "seed {seed} β {beta}: T_π gives {}, enumeration {exact}",
                    e.v[0]
                );
            }
        }
    }

    #[test]
    fn a_stochastic_policy_gets_a_lower_bound_eq_5() {
        let mdp = random_mdp(7);
        let pi = uniform(&mdp);
        for beta in [-1.0, 1.0, 4.0] {
            let e = e_step(&mdp, &pi, beta);
            let mut paths = Vec::new();
            brute_force(&mdp, &pi, beta, (0, 0), (0.0, 1.0), &mut paths);
            let exact = log_sum_exp_weighted(paths.iter().copied());
            assert!(e.v[0] <= exact + 1e-12, "β {beta}: {} > {exact}", e.v[0]);
            assert!(
                e.v[0] < exact - 1e-6,
                "the bound is strict for a stochastic π"
            );
        }
    }

    #[test]
    fn theorem_2_optimal_q_are_the_normalised_tilts() {
        let mdp = random_mdp(3);
        let pi = uniform(&mdp);
        let beta = -1.5;
        let e = e_step(&mdp, &pi, beta);
        let ns = mdp.n_states;
        for t in 0..mdp.horizon {
            for s in 0..ns {
                if mdp.terminal[s] {
                    continue;
                }
                for a in 0..mdp.n_actions {
                    let qd = &e.q_d[mdp.tsa(t, s, a)];
                    let tilt: Vec<f64> = mdp.p[s][a]
                        .iter()
                        .map(|&(s2, p)| p * e.v[(t + 1) * ns + s2].exp())
                        .collect();
                    let z: f64 = tilt.iter().sum();
                    for (x, y) in qd.iter().zip(&tilt) {
                        assert!((x - y / z).abs() < 1e-12);
                    }
                    let qr = &e.q_r[mdp.sa(s, a)];
                    let tilt: Vec<f64> = mdp.r[s][a]
                        .iter()
                        .map(|&(r, p)| p * (r / beta).exp())
                        .collect();
                    let z: f64 = tilt.iter().sum();
                    for (x, y) in qr.iter().zip(&tilt) {
                        assert!((x - y / z).abs() < 1e-12);
                    }
                    // The tilts attain the bound: E_q[r/β − log q/p] = log E_p exp(r/β).
                    let attained: f64 = mdp.r[s][a]
                        .iter()
                        .zip(qr)
                        .map(|(&(r, p), &q)| q * (r / beta - (q / p).ln()))
                        .sum();
                    let (lse, _) = reward_tilt(&mdp, s, a, beta);
                    assert!((attained - lse).abs() < 1e-12);
                }
            }
        }
    }

    #[test]
    fn em_for_positive_beta_reaches_the_optimal_soft_values_of_eq_4() {
        for seed in 0..3 {
            let mdp = random_mdp(seed);
            for beta in [0.5, 3.0] {
                let (pi, e) = solve(&mdp, beta, 1.0, 50, 1e-12, |_, _, _| {});
                // Eq. 4 by backward induction: V*_t = max_a Q*_t.
                let ns = mdp.n_states;
                let mut v = vec![0.0; ns];
                for _t in (0..mdp.horizon).rev() {
                    let mut v2 = vec![0.0; ns];
                    for s in 0..ns {
                        if mdp.terminal[s] {
                            continue;
                        }
                        v2[s] = (0..mdp.n_actions)
                            .map(|a| {
                                reward_tilt(&mdp, s, a, beta).0 + dynamics_tilt(&mdp, s, a, &v).0
                            })
                            .fold(f64::NEG_INFINITY, f64::max);
                    }
                    v = v2;
                }
                assert!(
                    (e.v[0] - v[0]).abs() < 1e-9,
                    "seed {seed} β {beta}: {} vs {}",
                    e.v[0],
                    v[0]
                );
                assert!(pi.iter().all(|&x| x == 0.0 || x == 1.0));
            }
        }
    }
}
