//! The three-arms MDP of Fig. 1: one state, one step. 'left' pays 4 w.p. 0.5
//! (else 0), 'down' pays 1, 'right' pays 10 w.p. 0.1 (else 0). Its soft
//! Q-values (Eq. 3–4 with V = 0 after the step) are Q_a = log E[exp(r/β)];
//! on the return scale, β·Q_a = β log E[exp(r/β)], the certainty equivalent
//! that Fig. 1 plots against β.

use super::exact::{e_step, uniform};
use super::mdp::Mdp;

pub const ACTIONS: [&str; 3] = ["left", "down", "right"];

pub fn mdp() -> Mdp {
    Mdp {
        n_states: 2,
        n_actions: 3,
        p: vec![vec![vec![(1, 1.0)]; 3], vec![vec![(1, 1.0)]; 3]],
        r: vec![
            vec![
                vec![(4.0, 0.5), (0.0, 0.5)],
                vec![(1.0, 1.0)],
                vec![(10.0, 0.1), (0.0, 0.9)],
            ],
            vec![vec![(0.0, 1.0)]; 3],
        ],
        start: 0,
        terminal: vec![false, true],
        horizon: 1,
        action_names: ACTIONS.map(String::from).to_vec(),
    }
}

/// β·Q_a(β) for each action, from the exact E-step (Eq. 8 with Eq. 20–21).
pub fn soft_q(beta: f64) -> [f64; 3] {
    let m = mdp();
    let e = e_step(&m, &uniform(&m), beta);
    [0, 1, 2].map(|a| beta * e.q[m.tsa(0, 0, a)])
}

/// The optimal action at β: the largest β·Q_a (the arg max of Q_a for β > 0
/// and, β·Q being the certainty equivalent, also the right choice for β < 0).
pub fn best(beta: f64) -> usize {
    let q = soft_q(beta);
    (0..3).fold(0, |b, a| if q[a] > q[b] { a } else { b })
}

/// Where the optimal action changes, with the two actions and the common
/// certainty equivalent.
#[derive(Debug, Clone, PartialEq)]
pub struct Switch {
    pub beta: f64,
    pub from: usize,
    pub to: usize,
    pub q: f64,
}

/// Scans `grid` (sorted β values of one sign) for changes of the optimal
/// action and refines each by bisection on β·Q_from − β·Q_to to 1e-13.
pub fn switch_points(grid: &[f64]) -> Vec<Switch> {
    let mut out = Vec::new();
    for w in grid.windows(2) {
        let (lo, hi) = (w[0], w[1]);
        let (a, b) = (best(lo), best(hi));
        if a == b {
            continue;
        }
        let gap = |beta: f64| {
            let q = soft_q(beta);
            q[a] - q[b]
        };
        let (mut l, mut h) = (lo, hi);
        let gl = gap(l);
        for _ in 0..200 {
            let m = 0.5 * (l + h);
            if (gap(m) > 0.0) == (gl > 0.0) {
                l = m;
            } else {
                h = m;
            }
            if (h - l).abs() < 1e-13 * h.abs().max(1.0) {
                break;
            }
        }
        let beta = 0.5 * (l + h);
        out.push(Switch {
            beta,
            from: a,
            to: b,
            q: soft_q(beta)[a],
        });
    }
    out
}

/// A log-spaced grid of `n` values from `lo` to `hi` (both > 0), times `sign`.
pub fn beta_grid(lo: f64, hi: f64, n: usize, sign: f64) -> Vec<f64> {
    let mut g: Vec<f64> = (0..n)
        .map(|i| sign * (lo.ln() + (hi.ln() - lo.ln()) * i as f64 / (n - 1) as f64).exp())
        .collect();
    g.sort_by(|a, b| a.partial_cmp(b).unwrap());
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    fn closed_form(beta: f64) -> [f64; 3] {
        [
            beta * (0.5 * (4.0 / beta).exp() + 0.5).ln(),
            1.0,
            beta * (0.1 * (10.0 / beta).exp() + 0.9).ln(),
        ]
    }

    #[test]
    fn soft_q_is_beta_log_e_exp_r_over_beta() {
        for beta in beta_grid(0.05, 500.0, 60, 1.0)
            .into_iter()
            .chain(beta_grid(0.05, 500.0, 60, -1.0))
        {
            let (q, c) = (soft_q(beta), closed_form(beta));
            for a in 0..3 {
                assert!(
                    (q[a] - c[a]).abs() < 1e-9 * c[a].abs().max(1.0),
                    "β {beta} {}: {} vs {}",
                    ACTIONS[a],
                    q[a],
                    c[a]
                );
            }
        }
    }

    #[test]
    fn risk_seeking_picks_right_averse_picks_down_large_beta_is_neutral() {
        assert_eq!(ACTIONS[best(0.5)], "right");
        assert_eq!(ACTIONS[best(-0.5)], "down");
        for big in [200.0, 1e4, -200.0, -1e4] {
            assert_eq!(ACTIONS[best(big)], "left", "β = {big}");
        }
        // And the certainty equivalents tend to the means 2, 1, 1.
        let q = soft_q(1e6);
        for (x, m) in q.iter().zip([2.0, 1.0, 1.0]) {
            assert!((x - m).abs() < 1e-4);
        }
    }

    #[test]
    fn switch_points_equalise_the_two_actions() {
        let pos = switch_points(&beta_grid(0.05, 1000.0, 400, 1.0));
        let neg = switch_points(&beta_grid(0.05, 1000.0, 400, -1.0));
        assert_eq!(pos.len(), 1, "{pos:?}");
        assert_eq!(
            (ACTIONS[pos[0].from], ACTIONS[pos[0].to]),
            ("right", "left")
        );
        assert_eq!(neg.len(), 1, "{neg:?}");
        assert_eq!((ACTIONS[neg[0].from], ACTIONS[neg[0].to]), ("left", "down"));
        for s in pos.iter().chain(&neg) {
            let q = soft_q(s.beta);
            assert!((q[s.from] - q[s.to]).abs() < 1e-6, "{s:?}: {q:?}");
        }
    }
}
