//! The risky cliff gridworld of Fig. 2a: Eysenbach et al.'s stochastic
//! gridworld (4 actions; each moves in the chosen direction or, with
//! probability `slip`, in a uniformly random one) with a wall between start
//! and goal and a cliff below it. The step out of a cliff cell pays
//! `cliff_reward` and returns to the start; the step out of the goal pays
//! `goal_reward` and ends the episode; every other step pays `step_reward`.
//! Rewards depend on (s, a) only and are deterministic, so p(s', r | s, a)
//! factorises as Eq. 8 assumes.
//! The paper publishes neither layout nor rewards: the defaults below are
//! chosen to reproduce its qualitative result (Fig. 2b–d) and are config fields.

use serde::{Deserialize, Serialize};

use super::mdp::Mdp;

/// Up, right, down, left as (Δrow, Δcol); row 0 is drawn at the top.
pub const MOVES: [(i64, i64); 4] = [(-1, 0), (0, 1), (1, 0), (0, -1)];
pub const ACTIONS: [&str; 4] = ["up", "right", "down", "left"];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GridConfig {
    /// Rows of the map: `S` start, `G` goal, `W` wall, `C` cliff, `.` free.
    pub layout: Vec<String>,
    /// Probability that the move goes in a uniformly random direction (the
    /// intended one included) instead of the chosen one.
    pub slip: f64,
    pub step_reward: f64,
    pub cliff_reward: f64,
    pub goal_reward: f64,
    /// Steps per episode, T.
    pub horizon: usize,
}

impl Default for GridConfig {
    fn default() -> Self {
        GridConfig {
            layout: [
                "S....WW....G",
                ".....WW.....",
                ".....WW.....",
                "....CCCC....",
                "............",
                "............",
                "............",
                "............",
            ]
            .map(String::from)
            .to_vec(),
            slip: 0.2,
            step_reward: -0.1,
            cliff_reward: -2.0,
            goal_reward: 2.0,
            horizon: 50,
        }
    }
}

/// The grid as an MDP, with the cell kinds kept for drawing.
#[derive(Debug, Clone)]
pub struct Grid {
    pub rows: usize,
    pub cols: usize,
    pub cells: Vec<u8>,
    pub mdp: Mdp,
    pub goal: usize,
}

impl Grid {
    pub fn new(cfg: &GridConfig) -> Result<Grid, String> {
        let rows = cfg.layout.len();
        let cols = cfg.layout.first().map(|r| r.len()).unwrap_or(0);
        if rows == 0 || cols == 0 || cfg.layout.iter().any(|r| r.len() != cols) {
            return Err("grid.layout: rows must be non-empty and of equal length".into());
        }
        let cells: Vec<u8> = cfg.layout.iter().flat_map(|r| r.bytes()).collect();
        if let Some(c) = cells.iter().find(|c| !b"SGWC.".contains(c)) {
            return Err(format!(
                "grid.layout: unknown cell {:?} (use S G W C .)",
                *c as char
            ));
        }
        let find = |k: u8| -> Result<usize, String> {
            match cells.iter().filter(|&&c| c == k).count() {
                1 => Ok(cells.iter().position(|&c| c == k).unwrap()),
                n => Err(format!(
                    "grid.layout: needs exactly one {:?}, has {n}",
                    k as char
                )),
            }
        };
        let (start, goal) = (find(b'S')?, find(b'G')?);
        if !(0.0..=1.0).contains(&cfg.slip) {
            return Err(format!("grid.slip = {} is not a probability", cfg.slip));
        }
        if cfg.horizon == 0 {
            return Err("grid.horizon must be at least 1".into());
        }
        // Cells, then one absorbing state after the goal.
        let n = rows * cols;
        let end = n;
        let target = |s: usize, a: usize| -> usize {
            let (r, c) = ((s / cols) as i64, (s % cols) as i64);
            let (nr, nc) = (r + MOVES[a].0, c + MOVES[a].1);
            if nr < 0 || nc < 0 || nr >= rows as i64 || nc >= cols as i64 {
                return s;
            }
            let t = nr as usize * cols + nc as usize;
            if cells[t] == b'W' { s } else { t }
        };
        let mut p = vec![vec![Vec::new(); 4]; n + 1];
        let mut r = vec![vec![Vec::new(); 4]; n + 1];
        for s in 0..=n {
            for a in 0..4 {
                let (next, reward) = match cells.get(s) {
                    // The step after entering the goal pays and ends the episode.
                    Some(b'G') => (vec![(end, 1.0)], cfg.goal_reward),
                    // The step after falling pays and returns to the start.
                    Some(b'C') => (vec![(start, 1.0)], cfg.cliff_reward),
                    Some(b'W') | None => (vec![(s, 1.0)], 0.0),
                    Some(_) => {
                        let mut next: Vec<(usize, f64)> = Vec::new();
                        for b in 0..4 {
                            let w = cfg.slip / 4.0 + if b == a { 1.0 - cfg.slip } else { 0.0 };
                            if w > 0.0 {
                                add(&mut next, target(s, b), w);
                            }
                        }
                        (next, cfg.step_reward)
                    }
                };
                p[s][a] = next;
                r[s][a] = vec![(reward, 1.0)];
            }
        }
        let mut terminal = vec![false; n + 1];
        terminal[end] = true;
        let mdp = Mdp {
            n_states: n + 1,
            n_actions: 4,
            p,
            r,
            start,
            terminal,
            horizon: cfg.horizon,
            action_names: ACTIONS.map(String::from).to_vec(),
        };
        mdp.validate()?;
        Ok(Grid {
            rows,
            cols,
            cells,
            mdp,
            goal,
        })
    }

    pub fn is_cliff(&self, s: usize) -> bool {
        self.cells.get(s) == Some(&b'C')
    }

    /// Runs `episodes` episodes of the time-indexed policy `pi` on the true
    /// dynamics: the state-visit histogram of Fig. 2b–d and what it implies.
    pub fn visits(&self, pi: &[f64], episodes: usize, rng: &mut impl rand::Rng) -> Visits {
        self.visits_with(pi, episodes, rng, |_, _, _, _, _, _| {})
    }

    /// [`Grid::visits`], calling `on_step(episode, t, s, a, r, s')` on every transition.
    pub fn visits_with(
        &self,
        pi: &[f64],
        episodes: usize,
        rng: &mut impl rand::Rng,
        mut on_step: impl FnMut(usize, usize, usize, usize, f64, usize),
    ) -> Visits {
        let m = &self.mdp;
        let mut v = Visits {
            counts: vec![0; self.rows * self.cols],
            episodes,
            ..Visits::default()
        };
        let mut steps_to_goal = 0usize;
        for episode in 0..episodes {
            let mut s = m.start;
            let mut fell = false;
            v.counts[s] += 1;
            for t in 0..m.horizon {
                if m.terminal[s] {
                    break;
                }
                let a = super::mdp::sample_action(&pi[m.tsa(t, s, 0)..m.tsa(t, s, 0) + 4], rng);
                let (r, s2) = m.sample(s, a, rng);
                on_step(episode, t, s, a, r, s2);
                v.mean_return += r / episodes as f64;
                if self.is_cliff(s) {
                    v.cliff_falls += 1;
                    fell = true;
                }
                if s == self.goal {
                    v.reached_goal += 1;
                    steps_to_goal += t;
                }
                s = s2;
                if s < v.counts.len() {
                    v.counts[s] += 1;
                }
            }
            if fell {
                v.episodes_with_fall += 1;
            }
        }
        v.mean_steps_to_goal = if v.reached_goal > 0 {
            steps_to_goal as f64 / v.reached_goal as f64
        } else {
            f64::NAN
        };
        v
    }
}

/// State visits over many episodes of one policy (Fig. 2b–d).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Visits {
    /// Visits per cell, row-major.
    pub counts: Vec<u64>,
    pub episodes: usize,
    /// Falls into the cliff (an episode may fall more than once).
    pub cliff_falls: usize,
    pub episodes_with_fall: usize,
    pub reached_goal: usize,
    /// Steps from the start to the goal, over the episodes that reach it.
    pub mean_steps_to_goal: f64,
    pub mean_return: f64,
}

fn add(v: &mut Vec<(usize, f64)>, k: usize, w: f64) {
    match v.iter_mut().find(|(x, _)| *x == k) {
        Some(e) => e.1 += w,
        None => v.push((k, w)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tabular::{exact, qlearning};
    use rand::SeedableRng as _;

    #[test]
    fn the_grid_is_a_valid_mdp_and_the_cliff_returns_to_the_start() {
        let g = Grid::new(&GridConfig::default()).unwrap();
        let m = &g.mdp;
        assert_eq!(m.n_states, g.rows * g.cols + 1);
        let cliff = g.cells.iter().position(|&c| c == b'C').unwrap();
        for a in 0..4 {
            assert_eq!(m.p[cliff][a], vec![(m.start, 1.0)]);
            assert_eq!(m.r[cliff][a], vec![(-2.0, 1.0)]);
        }
        // Slip: the intended move w.p. 1 − slip + slip/4.
        let below_start = m.start + g.cols;
        let down = m.p[m.start][2]
            .iter()
            .find(|(s, _)| *s == below_start)
            .unwrap()
            .1;
        assert!((down - 0.85).abs() < 1e-12);
        assert!(
            Grid::new(&GridConfig {
                layout: vec!["S..".into()],
                ..GridConfig::default()
            })
            .is_err()
        );
    }

    /// Fig. 2b–d: 1000 episodes each of Q-learning, β = 1 and β = −0.5.
    #[test]
    fn cliff_falls_order_seeking_neutral_averse_and_seeking_is_fastest() {
        let g = Grid::new(&GridConfig::default()).unwrap();
        let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(0);
        let visits = |pi: &[f64], rng: &mut rand_chacha::ChaCha12Rng| g.visits(pi, 1000, rng);
        let (seek, _) = exact::solve(&g.mdp, 1.0, 0.5, 300, 1e-9, |_, _, _| {});
        let (avert, _) = exact::solve(&g.mdp, -0.5, 0.5, 300, 1e-9, |_, _, _| {});
        let (_, neutral) = qlearning::learn(
            &g.mdp,
            qlearning::QLearning {
                episodes: 50_000,
                lr: 0.1,
                epsilon: 0.1,
            },
            &mut rng,
            0,
            |_, _| {},
        );
        let (s, n, a) = (
            visits(&seek, &mut rng),
            visits(&neutral, &mut rng),
            visits(&avert, &mut rng),
        );
        assert!(
            s.cliff_falls > n.cliff_falls && n.cliff_falls > a.cliff_falls,
            "falls: seeking {}, neutral {}, averse {}",
            s.cliff_falls,
            n.cliff_falls,
            a.cliff_falls
        );
        assert_eq!(
            a.cliff_falls, 0,
            "the risk-averse policy avoids the cliff entirely"
        );
        assert!(
            s.mean_steps_to_goal < n.mean_steps_to_goal
                && s.mean_steps_to_goal < a.mean_steps_to_goal,
            "steps to goal: seeking {:.2}, neutral {:.2}, averse {:.2}",
            s.mean_steps_to_goal,
            n.mean_steps_to_goal,
            a.mean_steps_to_goal
        );
        for v in [&s, &n, &a] {
            assert!(v.reached_goal > 900, "{v:?}");
        }
    }

    /// Fig. 3b, c: dual β from different starts settles on one value per sign.
    #[test]
    fn dual_beta_converges_to_one_value_from_different_starts() {
        let g = Grid::new(&GridConfig::default()).unwrap();
        for starts in [[0.3, 1.0, 3.0], [-0.3, -1.0, -3.0]] {
            let ends: Vec<(f64, f64)> = starts
                .iter()
                .map(|&b0| {
                    let mut dual =
                        crate::beta::DualBeta::new(crate::beta::Beta::new(b0).unwrap(), 0.05, 0.05);
                    let mut last = (0.0, 0.0);
                    exact::solve_dual(&g.mdp, &mut dual, 0.5, 400, |_, b, kl, _| last = (b, kl));
                    last
                })
                .collect();
            for &(b, kl) in &ends {
                assert!(
                    (b - ends[0].0).abs() < 0.02 * ends[0].0.abs(),
                    "{starts:?} end at {ends:?}"
                );
                assert!(
                    (kl - 0.05).abs() < 0.005,
                    "KL {kl} not at the budget ε = 0.05: {ends:?}"
                );
                assert_eq!(b.signum(), starts[0].signum());
            }
        }
    }
}
