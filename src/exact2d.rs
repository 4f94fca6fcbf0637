//! The exact optimum of rsVAC's objective on the stochastic 2D world, by value
//! iteration on a grid: the reference that learned policies are measured
//! against, and the oracles it offers the trainer's diagnostics: V* in place
//! of V_ψ (`diagnostics.exact_value`, through [`crate::model::ValueOracle`]) and
//! draws of the exact q* (`model.next_state.draw = exact`, [`Solution::sample_tilted`]).
//! It builds on the environment's rules and the model's resampler; neither
//! depends on it.
//!
//! rsVAC's E-step and M-step share one fixed point (Theorem 2 with Eq. 20):
//! with the optimal variational dynamics and reward, the soft value of Eq. 3–4,
//! in reward units and with Table 1's discount as the M-step's critic uses it, is
//!
//!   V(s) = max_a β log E_{s' ~ p(·|s, a)} exp((r(s, a, s') + γ (1 − done(s')) V(s')) / β),
//!
//! the certainty equivalent of one step under the entropic risk of Eq. 1. As
//! |β| → ∞ it becomes the risk-neutral V(s) = max_a E[r + γ (1 − done) V(s')].
//! There is no entropy term: this is the optimum a maximum-entropy learner
//! approaches as α → 0, evaluated with the deterministic policy, as
//! evaluations are.
//!
//! Discretisation: V on a `nodes` × `nodes` grid of the square, bilinear between
//! nodes; headings θ_k = 2πk/K, a = (cos θ_k, sin θ_k); the Gaussian move noise
//! by an m-point Gauss–Hermite rule per axis (m² outcomes per action). The
//! reward and the exit of every outcome come from the environment's own rule
//! ([`crate::env::stochastic2d::exit`]), so the solver and the environment cannot
//! disagree on what a step pays.

use crate::config::Stochastic2dConfig;
use crate::pb::ExitRegion;
use crate::rng::{Stream, StreamName};

use crate::env::stochastic2d::{Stochastic2d, exit, exit_reward};
use crate::env::{Env, StepResult};

/// How finely the solver discretises the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resolution {
    /// Grid nodes per axis, including both edges (141: a spacing of 0.1 on ±7).
    pub nodes: usize,
    /// Headings the policy chooses among.
    pub headings: usize,
    /// Gauss–Hermite points per noise axis: 3, 5, 7 or 9.
    pub quadrature: usize,
}

impl Default for Resolution {
    fn default() -> Self {
        Resolution {
            nodes: 141,
            headings: 72,
            quadrature: 9,
        }
    }
}

/// Gauss–Hermite nodes and weights for a standard normal (the physicists'
/// nodes scaled by √2, weights by 1/√π), for `m` ∈ {3, 5, 7, 9}.
/// The largest rule [`gauss_hermite`] offers: [`Solution::q`]'s outcome
/// buffer holds `MAX_RULE²` returns.
pub const MAX_RULE: usize = 9;

pub fn gauss_hermite(m: usize) -> Option<Vec<(f64, f64)>> {
    let (x, w): (&[f64], &[f64]) = match m {
        3 => (
            &[0.0, 1.224_744_871_391_589],
            &[1.181_635_900_603_677_4, 0.295_408_975_150_919_3],
        ),
        5 => (
            &[0.0, 0.958_572_464_613_818_5, 2.020_182_870_456_085_6],
            &[
                0.945_308_720_482_941_9,
                0.393_619_323_152_241_2,
                0.019_953_242_059_045_9,
            ],
        ),
        7 => (
            &[
                0.0,
                0.816_287_882_858_964_7,
                1.673_551_628_767_471_4,
                2.651_961_356_835_233_4,
            ],
            &[
                0.810_264_617_556_807_3,
                0.425_607_252_610_127_8,
                0.054_515_582_819_127,
                0.000_971_781_245_099_5,
            ],
        ),
        9 => (
            &[
                0.0,
                0.723_551_018_752_837_6,
                1.468_553_289_216_668,
                2.266_580_584_531_843,
                3.190_993_201_781_528,
            ],
            &[
                0.720_235_215_606_051,
                0.432_651_559_002_555_8,
                0.088_474_527_394_376_57,
                0.004_943_624_275_536_947,
                0.000_039_606_977_263_264_38,
            ],
        ),
        _ => return None,
    };
    let (sx, sw) = (
        std::f64::consts::SQRT_2,
        std::f64::consts::PI.sqrt().recip(),
    );
    let mut rule = vec![(0.0, w[0] * sw)];
    for (xi, wi) in x.iter().zip(w).skip(1) {
        rule.push((xi * sx, wi * sw));
        rule.push((-xi * sx, wi * sw));
    }
    Some(rule)
}

/// The solved value function and the greedy policy it defines.
pub struct Solution {
    pub env: Stochastic2dConfig,
    pub gamma: f64,
    /// β of Eq. 1; infinite for the risk-neutral objective.
    pub beta: f64,
    pub resolution: Resolution,
    /// V at the grid nodes, row-major from (−h, −h), x fastest.
    pub v: Vec<f64>,
    /// Sweeps until the largest change fell below the tolerance.
    pub sweeps: usize,
    /// The largest change of the last sweep.
    pub residual: f64,
    /// 2D noise outcomes: (offset, weight).
    outcomes: Vec<([f64; 2], f64)>,
}

/// Why the solver refused its input.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SolveError {
    #[error("β must be non-zero (infinite for the risk-neutral objective)")]
    ZeroBeta,
    #[error("γ must lie in [0, 1) for value iteration to converge (got {0})")]
    Gamma(f64),
    #[error("the grid needs at least 3 nodes per axis and 4 headings (got {0} and {1})")]
    Coarse(usize, usize),
    #[error("the noise rule has 3, 5, 7 or 9 points per axis (got {0})")]
    Quadrature(usize),
}

/// Value iteration to a largest change below `tol`, at most `max_sweeps`
/// sweeps, on `threads` threads (rows are split between them; the result
/// does not depend on the split).
pub fn solve(
    env: &Stochastic2dConfig,
    gamma: f64,
    beta: f64,
    resolution: Resolution,
    tol: f64,
    max_sweeps: usize,
    threads: usize,
) -> Result<Solution, SolveError> {
    if beta == 0.0 || beta.is_nan() {
        return Err(SolveError::ZeroBeta);
    }
    if !(0.0..1.0).contains(&gamma) {
        return Err(SolveError::Gamma(gamma));
    }
    if resolution.nodes < 3 || resolution.headings < 4 {
        return Err(SolveError::Coarse(resolution.nodes, resolution.headings));
    }
    let rule = gauss_hermite(resolution.quadrature)
        .ok_or(SolveError::Quadrature(resolution.quadrature))?;
    let sd = env.noise_std;
    assert!(
        rule.len() <= MAX_RULE,
        "gauss_hermite offers at most {MAX_RULE} points"
    );
    let mut outcomes = Vec::with_capacity(rule.len() * rule.len());
    for &(zy, wy) in &rule {
        for &(zx, wx) in &rule {
            outcomes.push(([sd * zx, sd * zy], wx * wy));
        }
    }
    let n = resolution.nodes;
    let mut sol = Solution {
        env: env.clone(),
        gamma,
        beta,
        resolution,
        v: vec![0.0; n * n],
        sweeps: 0,
        residual: f64::INFINITY,
        outcomes,
    };
    iterate_values(&mut sol, tol, max_sweeps, threads, |sol, s, _| {
        (0..sol.resolution.headings)
            .map(|k| sol.q(s, k))
            .fold(f64::NEG_INFINITY, f64::max)
    });
    Ok(sol)
}

/// The same objective's value of a fixed deterministic `policy` (a unit
/// action per state): V^π(s) = Q^π(s, π(s)), iterated to a largest change
/// below `tol` as [`solve`] iterates the optimum. The returned solution's
/// `v` is V^π at the grid nodes, where the policy is read once each; its
/// `value` interpolates V^π (its greedy heading is one step of policy
/// improvement on it, not π). What the learned policy is worth under the
/// objective it was trained for, to set beside its critic's V_ψ.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_fixed(
    env: &Stochastic2dConfig,
    gamma: f64,
    beta: f64,
    resolution: Resolution,
    policy: impl FnMut([f64; 2]) -> [f64; 2],
    tol: f64,
    max_sweeps: usize,
    threads: usize,
) -> Result<Solution, SolveError> {
    let mut sol = solve(env, gamma, beta, resolution, tol, 0, threads)?;
    let actions = sol.at_nodes(policy);
    iterate_values(&mut sol, tol, max_sweeps, threads, |sol, s, idx| {
        sol.q_action(s, actions[idx])
    });
    Ok(sol)
}

/// A Gaussian variational dynamics of one step, §4's family for q_φ on the
/// solver's grid: the true move noise N(0, σ²I) with its mean shifted by
/// `shift` and its σ scaled per axis by exp(`log_scale`), so that
/// q(s'|s, a) = N(s + a + shift, diag(σ² e^(2 log_scale))). The zero tilt is p.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GaussianTilt {
    pub shift: [f64; 2],
    pub log_scale: [f64; 2],
}

/// Bounds of a [`GaussianTilt`]'s log-scale: q's σ lies within a factor e of
/// p's (0.18–1.36 for the default σ = 0.5, inside the learner's bounds
/// `model.dynamics_log_std_*`, 0.08–1.65), so that the noise rule, moved and
/// scaled with q, still resolves what it integrates.
const GAUSSIAN_LOG_SCALE: f64 = 1.0;
/// The pattern search's step, in units of σ for the shift and of log σ for the
/// scale: where each fit starts, and below what it stops.
const GAUSSIAN_STEP: (f64, f64) = (0.5, 1e-4);

impl GaussianTilt {
    /// KL(q ‖ p) in nats, with p = N(0, σ²I): Σ over the axes of
    /// −ρ + (e^(2ρ) + δ²/σ²)/2 − 1/2.
    pub fn kl(&self, sd: f64) -> f64 {
        (0..2)
            .map(|i| {
                let (d, r) = (self.shift[i] / sd, self.log_scale[i]);
                -r + 0.5 * ((2.0 * r).exp() + d * d) - 0.5
            })
            .sum()
    }

    /// Coordinate `c` (0, 1: the shift's axes in σ; 2, 3: the log-scales)
    /// moved by `by` (in those units), the log-scale held within its bounds.
    fn moved(mut self, c: usize, by: f64, sd: f64) -> Self {
        if c < 2 {
            self.shift[c] += by * sd;
        } else {
            let r = &mut self.log_scale[c - 2];
            *r = (*r + by).clamp(-GAUSSIAN_LOG_SCALE, GAUSSIAN_LOG_SCALE);
        }
        self
    }
}

/// What the value of a Gaussian adversary's (β < 0) or ally's (β > 0) step
/// backs up ([`evaluate_gaussian`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Charge {
    /// E_q[g] − β KL(q ‖ p), Eq. 11's augmented reward in expectation: the
    /// variational bound of Eq. 7 with q restricted to the family. For β < 0 it
    /// lies between the entropic value (q* itself) and the risk-neutral one
    /// (q = p is in the family).
    Bound,
    /// E_q[g] alone: App. E.1's r̂ = r, the critic target of the defaults,
    /// whose q still maximises the charged bound (Eq. 15).
    Reward,
}

/// What a fixed policy is worth against the best Gaussian q_d of each state:
/// the fixed point of
///
///   V(s) = E_{q_s}[r + γ (1 − done) V(s')] (− β KL(q_s ‖ p) with [`Charge::Bound`]),
///   q_s = argmax over the family of E_q[(r + γ (1 − done) V(s'))/β] − KL(q ‖ p),
///
/// with a = `policy(s)` read once per node and q_s the [`GaussianTilt`] that
/// Eq. 15 would fit at (s, a) against V itself. Found as policy iteration
/// finds a policy, here the adversary's (β < 0) or ally's (β > 0): each round
/// fits every node's tilt against the current V by a pattern search on the
/// shift and the per-axis log-scale that starts from the last round's tilt
/// ([`Solution::gaussian_fit`]), then evaluates V under the fitted tilts to a
/// largest change below `tol`; it stops when a round's fit moves V by less
/// than `tol`, or after `max_rounds`. Returns V on the grid (its `sweeps`
/// counts all rounds' sweeps, its `residual` is the last fit's change of V),
/// each node's tilt, and the rounds run. Set beside [`evaluate_fixed`] (q*
/// unrestricted), it separates what §4's Gaussian family can express from
/// what a learned q_φ reaches.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_gaussian(
    env: &Stochastic2dConfig,
    gamma: f64,
    beta: f64,
    resolution: Resolution,
    policy: impl FnMut([f64; 2]) -> [f64; 2],
    charge: Charge,
    tol: f64,
    max_rounds: usize,
    threads: usize,
) -> Result<(Solution, Vec<GaussianTilt>, usize), SolveError> {
    let mut sol = solve(env, gamma, beta, resolution, tol, 0, threads)?;
    let n = resolution.nodes;
    let actions = sol.at_nodes(policy);
    let value = |sol: &Solution, s: [f64; 2], a: [f64; 2], tilt: &GaussianTilt| {
        let mean = sol.gaussian_mean(s, a, tilt);
        match charge {
            Charge::Bound if beta.is_finite() => mean - beta * tilt.kl(sol.env.noise_std),
            _ => mean,
        }
    };
    let mut tilts = vec![GaussianTilt::default(); n * n];
    let (mut sweeps, mut rounds, mut change) = (0, 0, f64::INFINITY);
    while rounds < max_rounds && change >= tol {
        if rounds > 0 {
            // Fit: one sweep whose backup first fits the node's tilt.
            (sol.sweeps, sol.residual) = (0, f64::INFINITY);
            iterate(
                &mut sol,
                &mut tilts,
                0.0,
                1,
                threads,
                |sol, s, idx, tilt| {
                    *tilt = sol.gaussian_fit(s, actions[idx], *tilt);
                    value(sol, s, actions[idx], tilt)
                },
            );
            sweeps += 1;
            change = sol.residual;
        }
        // Evaluate under the fitted tilts.
        (sol.sweeps, sol.residual) = (0, f64::INFINITY);
        iterate(
            &mut sol,
            &mut tilts,
            tol,
            10_000,
            threads,
            |sol, s, idx, tilt| value(sol, s, actions[idx], tilt),
        );
        sweeps += sol.sweeps;
        rounds += 1;
    }
    (sol.sweeps, sol.residual) = (sweeps, change);
    Ok((sol, tilts, rounds))
}

/// [`iterate`] for a backup that carries nothing between sweeps.
fn iterate_values(
    sol: &mut Solution,
    tol: f64,
    max_sweeps: usize,
    threads: usize,
    backup: impl Fn(&Solution, [f64; 2], usize) -> f64 + Sync,
) {
    let n = sol.resolution.nodes;
    let mut none = vec![(); n * n];
    iterate(
        sol,
        &mut none,
        tol,
        max_sweeps,
        threads,
        |sol, s, idx, _| backup(sol, s, idx),
    );
}

/// Sweeps of V(node) ← `backup`(sol, node, its index, its state) until the
/// largest change falls below `tol` or `max_sweeps` have run (rows split over
/// `threads`; the result does not depend on the split). `state` holds what a
/// backup carries from one sweep to the next at each node (`()` where nothing).
fn iterate<S: Send>(
    sol: &mut Solution,
    state: &mut [S],
    tol: f64,
    max_sweeps: usize,
    threads: usize,
    backup: impl Fn(&Solution, [f64; 2], usize, &mut S) -> f64 + Sync,
) {
    let n = sol.resolution.nodes;
    assert_eq!(state.len(), n * n, "one state per grid node");
    let threads = threads.clamp(1, n);
    let rows_per = n.div_ceil(threads);
    let backup = &backup;
    while sol.sweeps < max_sweeps && sol.residual >= tol {
        let mut next = vec![0.0; n * n];
        let residual = std::thread::scope(|scope| {
            let sol: &Solution = sol;
            let handles: Vec<_> = next
                .chunks_mut(rows_per * n)
                .zip(state.chunks_mut(rows_per * n))
                .enumerate()
                .map(|(c, (chunk, states))| {
                    scope.spawn(move || {
                        let mut res: f64 = 0.0;
                        for (r, (row, row_states)) in
                            chunk.chunks_mut(n).zip(states.chunks_mut(n)).enumerate()
                        {
                            let j = c * rows_per + r;
                            for (i, (out, st)) in row.iter_mut().zip(row_states).enumerate() {
                                let v = backup(sol, sol.node(i, j), j * n + i, st);
                                res = res.max((v - sol.v[j * n + i]).abs());
                                *out = v;
                            }
                        }
                        res
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("value iteration thread panicked"))
                .fold(0.0f64, f64::max)
        });
        sol.v = next;
        sol.residual = residual;
        sol.sweeps += 1;
    }
}

impl Solution {
    fn spacing(&self) -> f64 {
        2.0 * self.env.half_width / (self.resolution.nodes - 1) as f64
    }

    pub(crate) fn node(&self, i: usize, j: usize) -> [f64; 2] {
        let h = self.env.half_width;
        let d = self.spacing();
        [-h + d * i as f64, -h + d * j as f64]
    }

    /// `f` at every grid node, once each, in the nodes' index order (a fixed
    /// policy's actions, a learned V read onto the grid).
    pub fn at_nodes<T>(&self, mut f: impl FnMut([f64; 2]) -> T) -> Vec<T> {
        let n = self.resolution.nodes;
        (0..n * n)
            .map(|idx| f(self.node(idx % n, idx / n)))
            .collect()
    }

    /// The index of the grid node nearest `s` (held to the grid).
    pub fn nearest_node(&self, s: [f64; 2]) -> usize {
        let (n, h, d) = (self.resolution.nodes, self.env.half_width, self.spacing());
        let k = |x: f64| (((x + h) / d).round().max(0.0) as usize).min(n - 1);
        k(s[1]) * n + k(s[0])
    }

    /// V at a state of the square, bilinear between grid nodes.
    pub fn value(&self, s: [f64; 2]) -> f64 {
        let n = self.resolution.nodes;
        let h = self.env.half_width;
        let d = self.spacing();
        let top = (n - 1) as f64;
        let fx = ((s[0] + h) / d).clamp(0.0, top);
        let fy = ((s[1] + h) / d).clamp(0.0, top);
        let (i, j) = ((fx as usize).min(n - 2), (fy as usize).min(n - 2));
        let (tx, ty) = (fx - i as f64, fy - j as f64);
        let g = |i: usize, j: usize| self.v[j * n + i];
        (1.0 - ty) * ((1.0 - tx) * g(i, j) + tx * g(i + 1, j))
            + ty * ((1.0 - tx) * g(i, j + 1) + tx * g(i + 1, j + 1))
    }

    /// V and its gradient at a state of the square: the bilinear
    /// interpolant's, which is 0 across an axis where `s` lies beyond the
    /// grid (V is held at its edge value there).
    pub fn value_grad(&self, s: [f64; 2]) -> (f64, [f64; 2]) {
        let n = self.resolution.nodes;
        let h = self.env.half_width;
        let d = self.spacing();
        let top = (n - 1) as f64;
        let (rx, ry) = ((s[0] + h) / d, (s[1] + h) / d);
        let (fx, fy) = (rx.clamp(0.0, top), ry.clamp(0.0, top));
        let (i, j) = ((fx as usize).min(n - 2), (fy as usize).min(n - 2));
        let (tx, ty) = (fx - i as f64, fy - j as f64);
        let g = |i: usize, j: usize| self.v[j * n + i];
        let (g00, g10, g01, g11) = (g(i, j), g(i + 1, j), g(i, j + 1), g(i + 1, j + 1));
        let v = (1.0 - ty) * ((1.0 - tx) * g00 + tx * g10) + ty * ((1.0 - tx) * g01 + tx * g11);
        let inside = |r: f64| {
            if (0.0..=top).contains(&r) {
                1.0 / d
            } else {
                0.0
            }
        };
        let dx = ((1.0 - ty) * (g10 - g00) + ty * (g11 - g01)) * inside(rx);
        let dy = ((1.0 - tx) * (g01 - g00) + tx * (g11 - g10)) * inside(ry);
        (v, [dx, dy])
    }

    /// The unit action of heading k.
    pub fn heading(&self, k: usize) -> [f64; 2] {
        let th = std::f64::consts::TAU * k as f64 / self.resolution.headings as f64;
        [th.cos(), th.sin()]
    }

    /// Q(s, a_k) = β log E exp((r + γ (1 − done) V(s'))/β), or E[r + γ (1 − done) V(s')]
    /// for infinite β, over the noise rule's outcomes.
    pub fn q(&self, s: [f64; 2], k: usize) -> f64 {
        self.q_action(s, self.heading(k))
    }

    /// Q(s, a) as [`Solution::q`], for any action a.
    pub fn q_action(&self, s: [f64; 2], a: [f64; 2]) -> f64 {
        // `solve` builds at most MAX_RULE² outcomes (asserted there).
        let mut returns = [0.0f64; MAX_RULE * MAX_RULE];
        let returns = self.backups(s, a, &mut returns);
        let weights = self.outcomes.iter().map(|o| o.1);
        if self.beta.is_infinite() {
            return returns.iter().zip(weights).map(|(g, w)| g * w).sum();
        }
        // β log Σ w exp(g/β), shifted by the largest exponent.
        let top = returns
            .iter()
            .map(|g| g / self.beta)
            .fold(f64::NEG_INFINITY, f64::max);
        let sum: f64 = returns
            .iter()
            .zip(weights)
            .map(|(g, w)| w * (g / self.beta - top).exp())
            .sum();
        self.beta * (top + sum.ln())
    }

    /// KL(q* ‖ p) of the exact E-step's variational dynamics at (s, a), in
    /// nats: with q*(s') ∝ p(s') exp(g(s')/β), g the backup, it is
    /// E_q*[g − Q(s, a)]/β over the noise rule's outcomes (0 for infinite β).
    /// How far the optimal adversary (β < 0) or ally (β > 0) of the solved V
    /// moves the next state from the true dynamics in one step.
    pub fn tilt_kl(&self, s: [f64; 2], a: [f64; 2]) -> f64 {
        if self.beta.is_infinite() {
            return 0.0;
        }
        let mut logw = [0.0f64; MAX_RULE * MAX_RULE];
        let logw = self.backups(s, a, &mut logw);
        logw.iter_mut().for_each(|g| *g /= self.beta);
        let top = logw.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let weights: Vec<f64> = logw
            .iter()
            .zip(&self.outcomes)
            .map(|(l, o)| o.1 * (l - top).exp())
            .collect();
        let z: f64 = weights.iter().sum();
        let log_z = top + z.ln();
        weights
            .iter()
            .zip(logw.iter())
            .map(|(w, l)| w / z * (l - log_z))
            .sum::<f64>()
            .max(0.0)
    }

    /// E_q[r + γ (1 − done) V(s')] under the Gaussian `tilt` of (s, a), by the
    /// noise rule moved and scaled with it.
    pub fn gaussian_mean(&self, s: [f64; 2], a: [f64; 2], tilt: &GaussianTilt) -> f64 {
        let scale = [tilt.log_scale[0].exp(), tilt.log_scale[1].exp()];
        self.outcomes
            .iter()
            .map(|&(z, w)| {
                let to = [
                    s[0] + a[0] + tilt.shift[0] + scale[0] * z[0],
                    s[1] + a[1] + tilt.shift[1] + scale[1] * z[1],
                ];
                w * self.backup(s, to)
            })
            .sum()
    }

    /// Eq. 15's objective for a Gaussian q at (s, a), against the solved V:
    /// E_q[(r + γ (1 − done) V(s'))/β] − KL(q ‖ p).
    pub fn gaussian_bound(&self, s: [f64; 2], a: [f64; 2], tilt: &GaussianTilt) -> f64 {
        self.gaussian_mean(s, a, tilt) / self.beta - tilt.kl(self.env.noise_std)
    }

    /// The Gaussian q that maximises [`Solution::gaussian_bound`] at (s, a), by
    /// a pattern search from `start` or from p, whichever is better: each of the four coordinates moved by
    /// ±h (σ for the shift, log σ for the scale), the best kept while it
    /// gains, h halved from 0.5 when none does, until h < 10⁻⁴. A local
    /// optimum, as Eq. 15's gradient steps find one. For infinite β the KL is
    /// all that counts: q = p.
    pub fn gaussian_fit(&self, s: [f64; 2], a: [f64; 2], start: GaussianTilt) -> GaussianTilt {
        if self.beta.is_infinite() {
            return GaussianTilt::default();
        }
        let sd = self.env.noise_std;
        let mut best = (start, self.gaussian_bound(s, a, &start));
        let none = GaussianTilt::default();
        let at_p = self.gaussian_bound(s, a, &none);
        if at_p > best.1 {
            best = (none, at_p);
        }
        let mut h = GAUSSIAN_STEP.0;
        while h >= GAUSSIAN_STEP.1 {
            let at = best.0;
            for c in 0..4 {
                for by in [h, -h] {
                    let t = at.moved(c, by, sd);
                    let f = self.gaussian_bound(s, a, &t);
                    if f > best.1 {
                        best = (t, f);
                    }
                }
            }
            if best.0 == at {
                h /= 2.0;
            }
        }
        best.0
    }

    /// The backups of (s, a) at the noise rule's outcomes, written into `out`
    /// (sized by MAX_RULE², which `solve` asserts the rule fits).
    fn backups<'a>(&self, s: [f64; 2], a: [f64; 2], out: &'a mut [f64]) -> &'a mut [f64] {
        for (slot, &(z, _)) in out.iter_mut().zip(&self.outcomes) {
            *slot = self.backup(s, [s[0] + a[0] + z[0], s[1] + a[1] + z[1]]);
        }
        &mut out[..self.outcomes.len()]
    }

    /// The return of one move s → s' under the solved V: the environment's
    /// reward of the move, plus γ V(s') where s' is inside the square.
    pub fn backup(&self, s: [f64; 2], to: [f64; 2]) -> f64 {
        match exit(&self.env, s, to) {
            Some((region, p)) => exit_reward(&self.env, region, p),
            None => self.env.step_reward + self.gamma * self.value(to),
        }
    }

    /// One draw from the exact E-step's variational dynamics (Theorem 2 with
    /// Eq. 20; App. A): q*(s'|s, a) ∝ p(s'|s, a) exp((r + γ (1 − done) V(s'))/β),
    /// by sampling-importance-resampling. `noise` holds 2K standard normals,
    /// K candidate moves s' = s + a + σξ of the true dynamics p; one is kept
    /// with probability ∝ exp(backup/β), chosen by `u` ∈ [0, 1). Returns it
    /// and log q*/p there, (backup − Q(s, a))/β, whose normaliser
    /// log E_p exp(backup/β) = Q(s, a)/β comes from the noise rule, not from
    /// the K draws: a rare outcome of large weight (the wall for β < 0) would
    /// bias their mean. 0 for infinite β, where q* = p.
    pub fn sample_tilted(
        &self,
        s: [f64; 2],
        a: [f64; 2],
        noise: &[f64],
        u: f64,
    ) -> ([f64; 2], f64) {
        let sd = self.env.noise_std;
        let k = noise.len() / 2;
        assert!(k >= 1, "sample_tilted needs at least one candidate");
        let cand = |j: usize| {
            [
                s[0] + a[0] + sd * noise[2 * j],
                s[1] + a[1] + sd * noise[2 * j + 1],
            ]
        };
        if self.beta.is_infinite() {
            let j = ((u * k as f64) as usize).min(k - 1);
            return (cand(j), 0.0);
        }
        let logw: Vec<f64> = (0..k)
            .map(|j| self.backup(s, cand(j)) / self.beta)
            .collect();
        let (pick, _, _) = crate::model::snis_pick(|j| logw[j], k, u);
        (cand(pick), logw[pick] - self.q_action(s, a) / self.beta)
    }

    /// The greedy heading at `s` (the first of equal ones).
    pub fn best_heading(&self, s: [f64; 2]) -> usize {
        let mut best = (0, f64::NEG_INFINITY);
        for k in 0..self.resolution.headings {
            let q = self.q(s, k);
            if q > best.1 {
                best = (k, q);
            }
        }
        best.0
    }

    /// The greedy policy's action at `s`, as the environment takes it.
    pub fn action(&self, s: [f64; 2]) -> [f32; 2] {
        let a = self.heading(self.best_heading(s));
        [a[0] as f32, a[1] as f32]
    }
}

/// How the greedy policy's episodes end on the real environment (Fig. 5).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Outcomes {
    pub episodes: usize,
    /// Fractions of episodes: low, medium, high, wall, top, timeout.
    pub low: f64,
    pub medium: f64,
    pub high: f64,
    pub wall: f64,
    pub top: f64,
    pub timeout: f64,
    /// Mean undiscounted return.
    pub mean_return: f64,
    /// Mean |x| where the bottom exits crossed y = −h (NaN if none).
    pub mean_bottom_x: f64,
}

/// Runs `episodes` episodes of the greedy policy on the environment itself
/// (its own noise, seeded from `seed`'s evaluation stream).
pub fn evaluate(sol: &Solution, episodes: usize, max_steps: u32, seed: u64) -> Outcomes {
    evaluate_policy(&sol.env, |s| sol.action(s), episodes, max_steps, seed)
}

/// Runs `episodes` episodes of a deterministic `policy` on the environment
/// `env` (its own noise, seeded from `seed`'s evaluation stream).
pub fn evaluate_policy(
    env_cfg: &Stochastic2dConfig,
    mut policy: impl FnMut([f64; 2]) -> [f32; 2],
    episodes: usize,
    max_steps: u32,
    seed: u64,
) -> Outcomes {
    let mut env = Stochastic2d::new(
        env_cfg.clone(),
        max_steps,
        Stream::new(seed, StreamName::EvalEnv),
    );
    let mut counts = [0usize; 6];
    let (mut total, mut bottom_x, mut bottoms) = (0.0, 0.0, 0usize);
    for _ in 0..episodes {
        let mut obs = env.reset();
        loop {
            let StepResult {
                next_obs,
                reward,
                terminated,
                truncated,
                info,
            } = env.step(&policy([obs[0], obs[1]]));
            total += reward;
            if terminated {
                let slot = match info.exit_region {
                    ExitRegion::Low => 0,
                    ExitRegion::Medium => 1,
                    ExitRegion::High => 2,
                    ExitRegion::Wall => 3,
                    _ => 4,
                };
                if slot < 3 {
                    // Where it crossed y = −h: the bonus over its rate.
                    bottom_x += (reward - env_cfg.step_reward) / env_cfg.bottom_reward_per_x;
                    bottoms += 1;
                }
                counts[slot] += 1;
                break;
            }
            if truncated {
                counts[5] += 1;
                break;
            }
            obs = next_obs;
        }
    }
    let f = |c: usize| c as f64 / episodes.max(1) as f64;
    Outcomes {
        episodes,
        low: f(counts[0]),
        medium: f(counts[1]),
        high: f(counts[2]),
        wall: f(counts[3]),
        top: f(counts[4]),
        timeout: f(counts[5]),
        mean_return: total / episodes.max(1) as f64,
        mean_bottom_x: bottom_x / bottoms as f64,
    }
}

/// V* at a model state, read by the tilt of Eq. 15 in place of V_ψ
/// (`diagnostics.exact_value`), with the bilinear interpolant's gradient.
impl crate::model::ValueOracle for Solution {
    fn value(&self, s: &[f32]) -> f64 {
        Solution::value(self, [s[0] as f64, s[1] as f64])
    }

    fn gradient(&self, s: &[f32]) -> Vec<f64> {
        self.value_grad([s[0] as f64, s[1] as f64]).1.to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    use candle_core::{Device, Tensor};

    use crate::model::{ValueOracle, ValueTarget};

    /// `diagnostics.exact_value`: the tilt reads V* and its gradient flows back
    /// to the model states as the interpolant's slope.
    #[test]
    fn the_exact_value_op_has_the_interpolants_gradient() {
        let env = crate::config::Stochastic2dConfig::default();
        let res = Resolution {
            nodes: 15,
            headings: 8,
            quadrature: 3,
        };
        let sol = Arc::new(solve(&env, 0.9, 4.0, res, 1e-6, 500, 2).unwrap());
        let oracle: Arc<dyn ValueOracle> = sol.clone();
        let net = crate::nn::Mlp::new(
            "v",
            &[2, 4, 1],
            &mut Stream::new(1, crate::rng::StreamName::Init),
            &Device::Cpu,
        )
        .unwrap();
        let never = |_: &[f32], _: &[f32]| false;
        let target = ValueTarget {
            value: &net,
            gamma: 0.9,
            ends: &never,
            clip: None,
            known_reward: None,
            exact_value: Some(&oracle),
        };
        let pts = [[1.23f32, -4.56], [-6.1, -6.7], [0.3, 2.2]];
        let x = candle_core::Var::from_tensor(
            &Tensor::from_vec(pts.concat(), (3, 2), &Device::Cpu).unwrap(),
        )
        .unwrap();
        let v = target.value_at(x.as_tensor()).unwrap();
        let w = Tensor::from_vec(vec![1.0f32, 2.0, -1.0], (3, 1), &Device::Cpu).unwrap();
        let g = (v.clone() * &w)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let dx = g
            .get(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let v = v.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        for (i, p) in pts.iter().enumerate() {
            let (want, grad) = sol.value_grad([p[0] as f64, p[1] as f64]);
            assert!((v[i] as f64 - want).abs() < 1e-4 * (1.0 + want.abs()));
            let k = [1.0, 2.0, -1.0][i];
            for a in 0..2 {
                assert!((dx[2 * i + a] as f64 - k * grad[a]).abs() < 1e-4 * (1.0 + grad[a].abs()));
            }
        }
    }

    /// Policy evaluation: the optimum's own greedy policy is worth V* (the
    /// fixed point of the same operator with the max taken), any other policy
    /// at most V* at every node, and under β < 0 at most its risk-neutral
    /// value (Jensen: β log E exp(G/β) ≤ E G).
    #[test]
    fn evaluate_fixed_values_a_policy_below_the_optimum() {
        let env = Stochastic2dConfig::default();
        let res = Resolution {
            nodes: 29,
            headings: 16,
            quadrature: 5,
        };
        let (gamma, tol) = (0.9, 1e-8);
        let sol = solve(&env, gamma, -2.0, res, tol, 2000, 2).unwrap();
        let greedy = |s: [f64; 2]| sol.heading(sol.best_heading(s));
        let own = evaluate_fixed(&env, gamma, -2.0, res, greedy, tol, 2000, 2).unwrap();
        assert!(own.residual < tol && own.sweeps > 5, "{}", own.sweeps);
        let bound = 10.0 * tol / (1.0 - gamma);
        for (a, b) in own.v.iter().zip(&sol.v) {
            assert!((a - b).abs() < bound, "V^π* {a} against V* {b}");
        }
        // Straight down from anywhere, whatever the risk of the walls.
        let down = |_: [f64; 2]| [0.0, -1.0];
        let averse = evaluate_fixed(&env, gamma, -2.0, res, down, tol, 2000, 2).unwrap();
        let neutral = evaluate_fixed(&env, gamma, f64::INFINITY, res, down, tol, 2000, 2).unwrap();
        let mut strictly = 0;
        for ((a, n), v) in averse.v.iter().zip(&neutral.v).zip(&sol.v) {
            assert!(*a <= v + bound, "V^down {a} above V* {v}");
            assert!(*a <= n + bound, "risk-averse {a} above risk-neutral {n}");
            strictly += usize::from(*a < v - 1.0);
        }
        // Near the side walls straight down is worse than the optimum.
        assert!(strictly > res.nodes, "{strictly}");
    }

    /// Where V is linear, V(s) = c·y, and no move leaves the square, q* is p
    /// shifted by σ²γc/β in y and is itself Gaussian: the pattern search finds
    /// that shift, leaves σ alone, and its KL is q*'s, for either sign of β.
    #[test]
    fn the_gaussian_search_finds_the_linear_values_shift() {
        let env = Stochastic2dConfig::default();
        let (gamma, c) = (0.9, 4.0);
        for beta in [2.0, -2.0, -5.0] {
            let sol = linear_value(gamma, beta, c);
            let (s, a) = ([0.5, -0.5], [0.6, 0.8]);
            let tilt = sol.gaussian_fit(s, a, GaussianTilt::default());
            let sd = env.noise_std;
            let want = sd * sd * gamma * c / beta;
            assert!(tilt.shift[0].abs() < 1e-2 * sd, "β {beta}: {tilt:?}");
            assert!(
                (tilt.shift[1] - want).abs() < 1e-2 * sd,
                "β {beta}: {tilt:?}, want {want}"
            );
            assert!(
                tilt.log_scale.iter().all(|r| r.abs() < 1e-2),
                "β {beta}: {tilt:?}"
            );
            let kl = sd * sd * (gamma * c / beta).powi(2) / 2.0;
            assert!(
                (tilt.kl(sd) - kl).abs() < 1e-3,
                "β {beta}: {} against {kl}",
                tilt.kl(sd)
            );
            assert!((tilt.kl(sd) - sol.tilt_kl(s, a)).abs() < 2e-3);
        }
    }

    /// The Gaussian adversary's value of a fixed policy at β < 0, charged its
    /// KL (Eq. 11), lies between the policy's entropic value (q* is the best
    /// of all q) and its risk-neutral value (p is in the family) at every
    /// node; uncharged (r̂ = r) it is below the risk-neutral value too, and
    /// the adversary moves near the walls.
    #[test]
    fn the_gaussian_adversary_lies_between_the_exact_one_and_none() {
        let env = Stochastic2dConfig::default();
        let res = Resolution {
            nodes: 29,
            headings: 16,
            quadrature: 9,
        };
        let (gamma, beta, tol) = (0.9, -2.0, 1e-6);
        let down = |_: [f64; 2]| [0.0, -1.0];
        let exact = evaluate_fixed(&env, gamma, beta, res, down, tol, 2000, 2).unwrap();
        let neutral = evaluate_fixed(&env, gamma, f64::INFINITY, res, down, tol, 2000, 2).unwrap();
        let gauss = |charge| evaluate_gaussian(&env, gamma, beta, res, down, charge, tol, 50, 2);
        let ((bound, tilts, _), (reward, _, _)) = (
            gauss(Charge::Bound).unwrap(),
            gauss(Charge::Reward).unwrap(),
        );
        assert!(
            bound.residual < tol,
            "{} after {} sweeps",
            bound.residual,
            bound.sweeps
        );
        // q*'s value integrates p's rule, a Gaussian's the rule moved and
        // scaled with it: the two discretisations of the same bound differ
        // most on the square's edge, where the rule straddles the jump of an
        // exit (100 at the walls); the checks hold inside it.
        let slack = 0.1;
        let n = res.nodes;
        let inside =
            |idx: usize| (1..n - 1).contains(&(idx % n)) && (1..n - 1).contains(&(idx / n));
        let mut moved = 0;
        for (idx, tilt) in tilts.iter().enumerate().filter(|(i, _)| inside(*i)) {
            let (e, n, b, r) = (exact.v[idx], neutral.v[idx], bound.v[idx], reward.v[idx]);
            assert!(e <= b + slack, "node {idx}: bound {b} below the exact {e}");
            assert!(
                b <= n + slack,
                "node {idx}: bound {b} above risk-neutral {n}"
            );
            assert!(
                r <= n + slack,
                "node {idx}: r̂ = r {r} above risk-neutral {n}"
            );
            moved += usize::from(tilt.kl(env.noise_std) > 0.1 && b < n - 1.0);
        }
        assert!(moved > n, "{moved}");
    }

    /// The exact tilt's KL: 0 risk-neutrally, positive otherwise, and larger
    /// the smaller |β| (the cheaper a nat is); beside a side wall at β < 0
    /// larger than at the centre, where nothing is at stake within reach.
    #[test]
    fn tilt_kl_grows_as_beta_shrinks_and_near_the_wall() {
        let env = Stochastic2dConfig::default();
        let res = Resolution {
            nodes: 29,
            headings: 16,
            quadrature: 7,
        };
        let (centre, wall, down) = ([0.0, 0.0], [6.0, -3.0], [0.0, -1.0]);
        let neutral = solve(&env, 0.9, f64::INFINITY, res, 1e-6, 2000, 2).unwrap();
        assert_eq!(neutral.tilt_kl(wall, down), 0.0);
        let mut last = 0.0;
        for beta in [-20.0, -5.0, -2.0, -1.0] {
            let sol = solve(&env, 0.9, beta, res, 1e-6, 2000, 2).unwrap();
            let (at_wall, at_centre) = (sol.tilt_kl(wall, down), sol.tilt_kl(centre, down));
            assert!(at_wall > last, "β {beta}: {at_wall} after {last}");
            assert!(at_wall > at_centre, "β {beta}: {at_wall} ≤ {at_centre}");
            assert!(at_centre >= 0.0);
            last = at_wall;
        }
    }

    #[test]
    fn gauss_hermite_rules_integrate_the_normal_moments() {
        let mut last_error = f64::INFINITY;
        // Solution::q's buffer is sized by MAX_RULE: no larger rule exists.
        assert!(gauss_hermite(MAX_RULE + 1).is_none() && gauss_hermite(MAX_RULE + 2).is_none());
        for m in [3, 5, 7, MAX_RULE] {
            let rule = gauss_hermite(m).unwrap();
            assert_eq!(rule.len(), m);
            let moment = |p: i32| rule.iter().map(|(x, w)| w * x.powi(p)).sum::<f64>();
            assert!((moment(0) - 1.0).abs() < 1e-12, "m {m}: mass {}", moment(0));
            assert!(
                (moment(2) - 1.0).abs() < 1e-12,
                "m {m}: variance {}",
                moment(2)
            );
            assert!(
                (moment(4) - 3.0).abs() < 1e-10,
                "m {m}: fourth moment {}",
                moment(4)
            );
            // exp(t·z) has mean exp(t²/2); m points are exact to degree 2m − 1.
            let mgf: f64 = rule.iter().map(|(x, w)| w * (0.8 * x).exp()).sum();
            let error = (mgf - (0.32f64).exp()).abs();
            assert!(
                error < 3e-3 && error < last_error / 10.0,
                "m {m}: mgf {mgf}"
            );
            last_error = error;
        }
        assert!(gauss_hermite(4).is_none());
    }

    /// Without noise the objective is deterministic, so every β gives the
    /// same optimum: from (6, −6.5) with 8 headings the best step is the
    /// diagonal one, which crosses the bottom at x = 6.5 and pays
    /// −0.1 + (100/7)·6.5; from (6, −5.5) it is straight down, then that
    /// diagonal: −0.1 + γ·(that).
    #[test]
    fn without_noise_the_optimum_is_the_best_deterministic_path() {
        let env = Stochastic2dConfig {
            noise_std: 0.0,
            ..Default::default()
        };
        let res = Resolution {
            nodes: 29,
            headings: 8,
            quadrature: 3,
        };
        let one = -0.1 + env.bottom_reward_per_x * 6.5;
        for beta in [4.0, -4.0, f64::INFINITY] {
            let sol = solve(&env, 0.9, beta, res, 1e-10, 200, 2).unwrap();
            assert!(sol.residual < 1e-10, "β {beta}: converged");
            let v = sol.value([6.0, -6.5]);
            assert!(
                (v - one).abs() < 1e-9,
                "β {beta}: V(6, −6.5) = {v}, want {one}"
            );
            assert_eq!(
                sol.best_heading([6.0, -6.5]),
                7,
                "β {beta}: the down-right diagonal"
            );
            let two = -0.1 + 0.9 * one;
            let v = sol.value([6.0, -5.5]);
            assert!(
                (v - two).abs() < 1e-9,
                "β {beta}: V(6, −5.5) = {v}, want {two}"
            );
        }
    }

    /// A solution on a 15-node grid of the default world whose V is the
    /// linear c·y, for the closed forms of a linear value's tilt.
    fn linear_value(gamma: f64, beta: f64, c: f64) -> Solution {
        let res = Resolution {
            nodes: 15,
            headings: 8,
            quadrature: 9,
        };
        let env = Stochastic2dConfig::default();
        let mut sol = solve(&env, gamma, beta, res, 0.0, 0, 1).unwrap();
        for j in 0..res.nodes {
            for i in 0..res.nodes {
                sol.v[j * res.nodes + i] = c * sol.node(i, j)[1];
            }
        }
        sol
    }

    /// Where V is linear, V(s) = c·y, and no move can leave the square, the
    /// exact E-step's q* ∝ p·exp(γ c y'/β) is p shifted by σ²γc/β in y, with
    /// KL(q*‖p) = σ²(γc/β)²/2: the resampled draws and their log-ratios find
    /// both, for either sign of β; for infinite β, q* = p.
    #[test]
    fn sample_tilted_draws_the_exact_variational_dynamics() {
        let env = Stochastic2dConfig::default();
        let (gamma, c) = (0.9, 4.0);
        let mut rng = Stream::new(5, StreamName::Model);
        for beta in [2.0, -2.0, f64::INFINITY] {
            let sol = linear_value(gamma, beta, c);
            let (s, a) = ([0.5, -0.5], [0.6, 0.8]);
            // The noise rule's KL(q* ‖ p) has the same closed form (the rule
            // integrates exp of a linear function nearly exactly).
            let closed = env.noise_std.powi(2) * (gamma * c / beta).powi(2) / 2.0;
            let rule = sol.tilt_kl(s, a);
            assert!(
                (rule - closed).abs() < 1e-3,
                "β {beta}: {rule} against {closed}"
            );
            let draws = 20_000;
            let (mut mx, mut my, mut lr) = (0.0, 0.0, 0.0);
            for _ in 0..draws {
                let noise: Vec<f64> = (0..128).map(|_| rng.normal_f64()).collect();
                let (to, ratio) = sol.sample_tilted(s, a, &noise, rng.uniform_f64(0.0, 1.0));
                mx += to[0] / draws as f64;
                my += to[1] / draws as f64;
                lr += ratio / draws as f64;
            }
            let sd2 = env.noise_std * env.noise_std;
            let shift = sd2 * gamma * c / beta;
            let kl = sd2 * (gamma * c / beta).powi(2) / 2.0;
            assert!((mx - (s[0] + a[0])).abs() < 0.02, "β {beta}: x mean {mx}");
            assert!(
                (my - (s[1] + a[1] + shift)).abs() < 0.02,
                "β {beta}: y mean {my}, want {}",
                s[1] + a[1] + shift
            );
            assert!(
                (lr - kl).abs() < 0.04,
                "β {beta}: mean log q*/p {lr}, KL {kl}"
            );
        }
    }

    /// The gradient of the interpolated V is its central difference between
    /// grid lines, and 0 across an axis beyond the grid.
    #[test]
    fn value_grad_is_the_interpolants_slope() {
        let env = Stochastic2dConfig::default();
        let res = Resolution {
            nodes: 15,
            headings: 8,
            quadrature: 3,
        };
        let sol = solve(&env, 0.9, 4.0, res, 1e-6, 500, 2).unwrap();
        let mut rng = Stream::new(9, StreamName::Model);
        let e = 1e-6;
        for _ in 0..200 {
            let s = [rng.uniform_f64(-6.9, 6.9), rng.uniform_f64(-6.9, 6.9)];
            let (v, g) = sol.value_grad(s);
            assert_eq!(v, sol.value(s));
            let dx = (sol.value([s[0] + e, s[1]]) - sol.value([s[0] - e, s[1]])) / (2.0 * e);
            let dy = (sol.value([s[0], s[1] + e]) - sol.value([s[0], s[1] - e])) / (2.0 * e);
            assert!(
                (g[0] - dx).abs() < 1e-4 * (1.0 + dx.abs()),
                "{s:?}: {} vs {dx}",
                g[0]
            );
            assert!(
                (g[1] - dy).abs() < 1e-4 * (1.0 + dy.abs()),
                "{s:?}: {} vs {dy}",
                g[1]
            );
        }
        let (_, g) = sol.value_grad([8.0, -3.0]);
        assert_eq!(g[0], 0.0);
        assert!(g[1] != 0.0);
    }

    /// With noise, Q is the certainty equivalent of a lottery, so by Jensen's
    /// inequality it orders with β: risk-seeking above neutral above
    /// risk-averse, and both tend to the neutral value as |β| grows.
    #[test]
    fn the_certainty_equivalent_orders_with_beta_and_tends_to_the_mean() {
        let env = Stochastic2dConfig::default();
        let res = Resolution {
            nodes: 15,
            headings: 8,
            quadrature: 7,
        };
        // No sweeps: V = 0, so Q is the one-step lottery alone.
        let q = |beta: f64| {
            solve(&env, 0.9, beta, res, 0.0, 0, 1)
                .unwrap()
                .q([6.0, -6.5], 7)
        };
        let neutral = q(f64::INFINITY);
        let (seek, averse) = (q(4.0), q(-4.0));
        assert!(
            seek > neutral + 1.0 && neutral > averse + 1.0,
            "{seek} {neutral} {averse}"
        );
        assert!((q(1e6) - neutral).abs() < 1e-2 && (q(-1e6) - neutral).abs() < 1e-2);
        // The wall is in reach, so the lottery is wide: the risk-averse value
        // lies far below the mean.
        assert!(neutral - averse > 10.0, "{neutral} {averse}");
    }

    /// The trainer's default grid (`diagnostics.exact_grid`) is the solver's, so
    /// recordings made before the field existed replay on the grid they ran.
    #[test]
    fn the_configs_default_grid_is_the_solvers() {
        let (g, r) = (crate::config::ExactGrid::default(), Resolution::default());
        assert_eq!(
            (g.nodes, g.headings, g.quadrature),
            (r.nodes, r.headings, r.quadrature)
        );
    }

    #[test]
    fn bad_settings_are_refused() {
        let env = Stochastic2dConfig::default();
        let r = Resolution::default();
        assert_eq!(
            solve(&env, 0.9, 0.0, r, 1e-3, 10, 1).err(),
            Some(SolveError::ZeroBeta)
        );
        assert_eq!(
            solve(&env, 1.0, 1.0, r, 1e-3, 10, 1).err(),
            Some(SolveError::Gamma(1.0))
        );
        let q = Resolution { quadrature: 4, ..r };
        assert_eq!(
            solve(&env, 0.9, 1.0, q, 1e-3, 10, 1).err(),
            Some(SolveError::Quadrature(4))
        );
    }

    /// The split of rows between threads does not change a single bit.
    #[test]
    fn threads_do_not_change_the_solution() {
        let env = Stochastic2dConfig::default();
        let res = Resolution {
            nodes: 29,
            headings: 12,
            quadrature: 3,
        };
        let a = solve(&env, 0.9, 8.0, res, 1e-6, 30, 1).unwrap();
        let b = solve(&env, 0.9, 8.0, res, 1e-6, 30, 3).unwrap();
        assert_eq!(a.v, b.v);
        assert_eq!(a.sweeps, b.sweeps);
    }
}
