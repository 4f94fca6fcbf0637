//! The stochastic continuous 2D world of §6.2 (Figs. 4, 5, 7).
//!
//! The agent starts in the centre of the square |x| ≤ 7, |y| ≤ 7, picks a unit
//! direction a (‖a‖₂ = 1) and moves to s' = s + a + ξ with ξ ~ N(0, 0.5² I).
//! The episode ends when s' leaves the square. Every step pays −0.1; leaving
//! through the bottom adds (100/7)·|x|, through the left or right side −100.
//!
//! Choices where the paper is silent (all config fields, `env.stochastic2d`):
//! - The top edge costs −100, as in the reference code.
//! - The exit edge is the one the segment s → s' crosses first, and x in the
//!   bottom bonus is x where it crosses y = −7, so the bonus lies in [0, 100]
//!   and a corner exit is never rewarded for overshooting the side.
//! - The per-step −0.1 is also paid on the exit step.
//! - Episodes are capped at `env.max_episode_steps` (1000, as the reference),
//!   which sets `truncated`.
//! - The reference evaluates reward and termination on the pre-step state, so
//!   its episodes last one step after leaving; here the step that leaves ends
//!   the episode, as Gymnasium environments do.
//!
//! Actions: the environment takes a direction and normalises it (a zero vector
//! does not move the agent). rsVAC's heading policy produces a = (cos θ, sin θ)
//! from a Gaussian angle θ (src/agent/actor.rs), so its actions are unit vectors.
//!
//! The exit region (Fig. 5) is classified from the exit x: low |x| < 2.8,
//! medium < 5.6, high ≤ 7 for the bottom edge; `wall` for either side, `top`
//! for the top edge.

pub mod config;

use super::api::{Env, FieldProbe, Info, StepResult};
use crate::pb::ExitRegion;
use crate::rng::Stream;
use crate::state::{Reader, Stateful, Writer};
pub use config::{ActionKind2d, Exit2d, HeadingDensity, Stochastic2dConfig};

pub struct Stochastic2d {
    cfg: Stochastic2dConfig,
    max_steps: u32,
    rng: Stream,
    pos: [f64; 2],
    t: u32,
}

/// Low/medium/high boundaries of Fig. 5, as fractions of the half width (2.8/7, 5.6/7).
pub const LOW_FRACTION: f64 = 0.4;
pub const MEDIUM_FRACTION: f64 = 0.8;

impl Stochastic2d {
    pub fn new(cfg: Stochastic2dConfig, max_steps: u32, rng: Stream) -> Self {
        Stochastic2d {
            cfg,
            max_steps,
            rng,
            pos: [0.0, 0.0],
            t: 0,
        }
    }

    /// Fig. 5's region of a bottom exit at `x`.
    pub fn bottom_region(&self, x: f64) -> ExitRegion {
        bottom_region(&self.cfg, x)
    }
}

/// Fig. 5's region of a bottom exit at `x`.
pub fn bottom_region(cfg: &Stochastic2dConfig, x: f64) -> ExitRegion {
    let ax = x.abs() / cfg.half_width;
    if ax < LOW_FRACTION {
        ExitRegion::Low
    } else if ax < MEDIUM_FRACTION {
        ExitRegion::Medium
    } else {
        ExitRegion::High
    }
}

/// The edge the segment `from → to` crosses first and the crossing point, or
/// `None` while `to` lies in the square.
pub fn exit(
    cfg: &Stochastic2dConfig,
    from: [f64; 2],
    to: [f64; 2],
) -> Option<(ExitRegion, [f64; 2])> {
    let h = cfg.half_width;
    if to[0].abs() <= h && to[1].abs() <= h {
        return None;
    }
    let d = [to[0] - from[0], to[1] - from[1]];
    // Parameter t ∈ [0, 1] at which each edge is crossed, if it is: 0 for a
    // start on the edge itself, so a step outwards from x = 7 leaves through
    // the side rather than later through the bottom with a bonus beyond 100.
    let cross = |coord: usize, bound: f64| -> Option<f64> {
        let dc = d[coord];
        if dc == 0.0 {
            return None;
        }
        let t = (bound - from[coord]) / dc;
        ((0.0..=1.0).contains(&t) && (to[coord] - bound) * bound.signum() > 0.0).then_some(t)
    };
    let mut best: Option<(f64, ExitRegion, usize, f64)> = None;
    for (coord, bound, region) in [
        (1, -h, ExitRegion::Low), // bottom; refined below
        (0, -h, ExitRegion::Wall),
        (0, h, ExitRegion::Wall),
        (1, h, ExitRegion::Top),
    ] {
        if let Some(t) = cross(coord, bound)
            && best.is_none_or(|b| t < b.0)
        {
            best = Some((t, region, coord, bound));
        }
    }
    // A start state already outside the square (possible only through the
    // reset noise) counts as leaving through the nearest violated edge.
    let (t, region, coord, bound) = best.unwrap_or_else(|| {
        if to[1] < -h {
            (0.0, ExitRegion::Low, 1, -h)
        } else if to[1] > h {
            (0.0, ExitRegion::Top, 1, h)
        } else {
            (0.0, ExitRegion::Wall, 0, to[0].signum() * h)
        }
    });
    let mut p = [from[0] + t * d[0], from[1] + t * d[1]];
    p[coord] = bound;
    let region = if region == ExitRegion::Low {
        bottom_region(cfg, p[0])
    } else {
        region
    };
    Some((region, p))
}

/// With `exit = next_step`: the region of a state outside the square and the
/// point its bonus is paid at (the state itself), by the authors' order:
/// a side if |x| > h, else the top if y > h, else the bottom; `None` inside.
pub fn outside(cfg: &Stochastic2dConfig, s: [f64; 2]) -> Option<(ExitRegion, [f64; 2])> {
    let h = cfg.half_width;
    if s[0].abs() > h {
        Some((ExitRegion::Wall, s))
    } else if s[1] > h {
        Some((ExitRegion::Top, s))
    } else if s[1] < -h {
        Some((bottom_region(cfg, s[0]), s))
    } else {
        None
    }
}

/// How the step `from → to` ends: the exit region and the point its bonus
/// is paid at, or `None` for an ordinary step (`exit` decides which).
pub fn step_exit(
    cfg: &Stochastic2dConfig,
    from: [f64; 2],
    to: [f64; 2],
) -> Option<(ExitRegion, [f64; 2])> {
    match cfg.exit {
        Exit2d::Crossing => exit(cfg, from, to),
        Exit2d::NextStep => outside(cfg, from),
    }
}

/// The reward of a step that leaves through `region` at `p`: the per-step
/// reward plus the edge's bonus (the bottom's grows with |x| at the crossing).
pub fn exit_reward(cfg: &Stochastic2dConfig, region: ExitRegion, p: [f64; 2]) -> f64 {
    cfg.step_reward
        + match region {
            ExitRegion::Wall => cfg.side_reward,
            ExitRegion::Top => cfg.top_reward,
            _ => cfg.bottom_reward_per_x * p[0].abs(),
        }
}

/// The agent's position, the episode's step count and the noise stream.
impl Stateful for Stochastic2d {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.f64("pos", &self.pos);
        w.count("t", self.t as u64);
        w.part("rng", &self.rng)
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        let p = r.f64("pos", 2)?;
        self.pos = [p[0], p[1]];
        self.t = u32::try_from(r.count("t")?)
            .map_err(|_| anyhow::anyhow!("snapshot: the episode's step count is out of range"))?;
        r.part("rng", &mut self.rng)
    }
}

impl Env for Stochastic2d {
    fn obs_dim(&self) -> usize {
        2
    }

    fn action_dim(&self) -> usize {
        2
    }

    fn reset(&mut self) -> Vec<f64> {
        let h = self.cfg.half_width;
        let sd = self.cfg.start_noise_std;
        self.pos = if sd > 0.0 {
            [
                (sd * self.rng.normal_f64()).clamp(-h, h),
                (sd * self.rng.normal_f64()).clamp(-h, h),
            ]
        } else {
            [0.0, 0.0]
        };
        self.t = 0;
        self.pos.to_vec()
    }

    fn step(&mut self, action: &[f32]) -> StepResult {
        let (ax, ay) = (action[0] as f64, action[1] as f64);
        let norm = (ax * ax + ay * ay).sqrt();
        let dir = match self.cfg.action {
            ActionKind2d::Box if ax.is_finite() && ay.is_finite() => {
                [ax.clamp(-1.0, 1.0), ay.clamp(-1.0, 1.0)]
            }
            ActionKind2d::Direction if norm > 0.0 && norm.is_finite() => [ax / norm, ay / norm],
            _ => [0.0, 0.0],
        };
        let sd = self.cfg.noise_std;
        let noise = [sd * self.rng.normal_f64(), sd * self.rng.normal_f64()];
        let from = self.pos;
        let to = [from[0] + dir[0] + noise[0], from[1] + dir[1] + noise[1]];
        self.pos = to;
        self.t += 1;
        let (reward, terminated, region) = match step_exit(&self.cfg, from, to) {
            None => (self.cfg.step_reward, false, ExitRegion::None),
            Some((region, p)) => (exit_reward(&self.cfg, region, p), true, region),
        };
        let truncated = !terminated && self.t >= self.max_steps;
        StepResult {
            next_obs: to.to_vec(),
            reward,
            terminated,
            truncated,
            info: Info {
                x_position: to[0],
                in_risky_region: to[0].abs() >= MEDIUM_FRACTION * self.cfg.half_width,
                exit_region: region,
            },
        }
    }

    fn is_terminal(&self, next_obs: &[f32]) -> bool {
        let h = self.cfg.half_width as f32;
        next_obs[0].abs() > h || next_obs[1].abs() > h
    }

    fn ends(&self, obs: &[f32], next_obs: &[f32]) -> bool {
        match self.cfg.exit {
            Exit2d::Crossing => self.is_terminal(next_obs),
            Exit2d::NextStep => self.is_terminal(obs),
        }
    }

    fn known_reward(&self, obs: &[f32], next_obs: &[f32]) -> Option<f32> {
        let from = [obs[0] as f64, obs[1] as f64];
        let to = [next_obs[0] as f64, next_obs[1] as f64];
        Some(match step_exit(&self.cfg, from, to) {
            Some((region, p)) => exit_reward(&self.cfg, region, p),
            None => self.cfg.step_reward,
        } as f32)
    }

    fn model_clip(&self) -> Option<f32> {
        (self.cfg.model_clip > 0.0).then_some(self.cfg.model_clip as f32)
    }

    fn field_probe(&self, grid: usize) -> Option<FieldProbe> {
        let h = self.cfg.half_width as f32;
        let mut states = Vec::with_capacity(grid * grid * 2);
        for j in 0..grid {
            for i in 0..grid {
                let x = -h + 2.0 * h * i as f32 / (grid - 1) as f32;
                let y = -h + 2.0 * h * j as f32 / (grid - 1) as f32;
                states.extend([x, y]);
            }
        }
        // Fig. 7's colours: up (black), right (green), down (blue), left (red).
        Some(FieldProbe {
            states,
            actions: vec![0.0, 1.0, 1.0, 0.0, 0.0, -1.0, -1.0, 0.0],
            action_names: ["up", "right", "down", "left"].map(String::from).to_vec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::StreamName;

    fn env(noise: f64) -> Stochastic2d {
        let cfg = Stochastic2dConfig {
            noise_std: noise,
            start_noise_std: 0.0,
            ..Default::default()
        };
        Stochastic2d::new(cfg, 1000, Stream::new(1, StreamName::Env))
    }

    /// `diagnostics.known_reward` and `Env::ends`: over 200 random episodes
    /// the reward and the done flag the learner computes for each transition
    /// s → s' are the ones the environment gave it, in the default world
    /// (headings, exits on the crossing) and in the authors' (box actions,
    /// exits on the next step: an episode ends exactly on a step that starts
    /// outside, and a bottom exit pays the bonus of that state's x).
    #[test]
    fn known_reward_and_ends_are_the_environments_reward_and_done() {
        for authors in [false, true] {
            let mut e = env(0.5);
            if authors {
                e.cfg.exit = Exit2d::NextStep;
                e.cfg.action = ActionKind2d::Box;
            }
            let mut rng = Stream::new(3, StreamName::Policy);
            let (mut exits, mut steps, mut bottom) = (0, 0, 0);
            let mut obs = e.reset();
            while exits < 200 {
                let a = match authors {
                    false => {
                        let th = rng.uniform(-3.2, 3.2);
                        [th.cos(), th.sin()]
                    }
                    true => [rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.0)],
                };
                let r = e.step(&a);
                let s: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
                let s2: Vec<f32> = r.next_obs.iter().map(|&v| v as f32).collect();
                let known = e.known_reward(&s, &s2).unwrap();
                assert!(
                    (known as f64 - r.reward).abs() < 1e-3,
                    "{known} vs {}",
                    r.reward
                );
                assert_eq!(e.ends(&s, &s2), r.terminated);
                if authors {
                    assert_eq!(r.terminated, e.is_terminal(&s));
                    if r.terminated && s[1] < -7.0 && s[0].abs() <= 7.0 {
                        bottom += 1;
                        let bonus = 100.0 / 7.0 * s[0].abs() as f64 - 0.1;
                        assert!((r.reward - bonus).abs() < 1e-4, "{} vs {bonus}", r.reward);
                    }
                }
                steps += 1;
                obs = if r.terminated || r.truncated {
                    exits += 1;
                    e.reset()
                } else {
                    r.next_obs
                };
            }
            assert!(steps > exits);
            assert!(!authors || bottom > 20, "{bottom} bottom exits");
        }
    }

    /// `exit = next_step`: the move that leaves is an ordinary step; the next
    /// one, from outside, ends the episode and pays that state's bonus.
    #[test]
    fn exits_on_the_next_step_pay_the_outside_states_bonus() {
        let mut e = env(0.0);
        e.cfg.exit = Exit2d::NextStep;
        e.reset();
        let mut rewards = Vec::new();
        let r = loop {
            let r = e.step(&[1.0, -1.0]);
            rewards.push(r.reward);
            if r.terminated {
                break r;
            }
            assert!(rewards.len() < 12);
        };
        // Unit diagonal steps of 1/√2: the 10th leaves (x = y = 7.07), the 11th ends.
        assert_eq!(rewards.len(), 11);
        assert!(rewards[..10].iter().all(|r| *r == -0.1));
        assert_eq!(r.info.exit_region, ExitRegion::Wall);
        assert_eq!(r.reward, -0.1 - 100.0);
    }

    #[test]
    fn deterministic_walk_down_exits_bottom_centre_with_bonus_of_its_x() {
        let mut e = env(0.0);
        assert_eq!(e.reset(), vec![0.0, 0.0]);
        let mut last = None;
        for _ in 0..8 {
            let r = e.step(&[0.0, -1.0]);
            if r.terminated {
                last = Some(r);
                break;
            }
            assert_eq!(r.reward, -0.1);
        }
        let r = last.expect("leaves through the bottom within 8 steps");
        assert_eq!(r.info.exit_region, ExitRegion::Low);
        assert!((r.reward - (-0.1)).abs() < 1e-12, "x = 0 earns no bonus");
    }

    #[test]
    fn exits_are_classified_by_the_first_edge_crossed() {
        let e = env(0.0);
        // Bottom near the right corner: high region, bonus (100/7)·6.5.
        let (reg, p) = exit(&e.cfg, [6.5, -6.5], [6.5, -7.5]).unwrap();
        assert_eq!(reg, ExitRegion::High);
        assert_eq!(p, [6.5, -7.0]);
        // Crosses the side before the bottom.
        let (reg, _) = exit(&e.cfg, [6.8, -6.0], [7.8, -7.1]).unwrap();
        assert_eq!(reg, ExitRegion::Wall);
        // Crosses the bottom before the side.
        let (reg, p) = exit(&e.cfg, [6.0, -6.8], [7.1, -7.8]).unwrap();
        assert_eq!(reg, ExitRegion::High);
        assert!(p[0] < 7.0);
        assert_eq!(
            exit(&e.cfg, [0.0, 6.5], [0.0, 7.5]).unwrap().0,
            ExitRegion::Top
        );
        assert_eq!(
            exit(&e.cfg, [3.0, -6.9], [3.0, -7.1]).unwrap().0,
            ExitRegion::Medium
        );
        assert!(exit(&e.cfg, [0.0, 0.0], [1.0, 1.0]).is_none());
        // From the side edge itself, outwards and down: the side, not the bottom.
        let (reg, p) = exit(&e.cfg, [7.0, -6.5], [7.7, -7.2]).unwrap();
        assert_eq!((reg, p[0]), (ExitRegion::Wall, 7.0));
    }

    #[test]
    fn noise_has_the_configured_scale() {
        let mut e = env(0.5);
        let n = 20_000;
        let mut sum = 0.0;
        let mut sq = 0.0;
        for _ in 0..n {
            e.pos = [0.0, 0.0];
            let r = e.step(&[1.0, 0.0]);
            let dx = r.next_obs[1];
            sum += dx;
            sq += dx * dx;
        }
        let mean = sum / n as f64;
        let sd = (sq / n as f64 - mean * mean).sqrt();
        assert!(mean.abs() < 0.02 && (sd - 0.5).abs() < 0.02, "{mean} {sd}");
    }

    #[test]
    fn episodes_truncate_at_the_cap() {
        let mut e = Stochastic2d::new(
            Stochastic2dConfig {
                noise_std: 0.0,
                ..Default::default()
            },
            3,
            Stream::new(1, StreamName::Env),
        );
        e.reset();
        // Walk in a small square so the agent never leaves.
        let r1 = e.step(&[1.0, 0.0]);
        let r2 = e.step(&[-1.0, 0.0]);
        let r3 = e.step(&[1.0, 0.0]);
        assert!(!r1.truncated && !r2.truncated && r3.truncated && !r3.terminated);
    }
}
