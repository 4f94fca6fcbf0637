//! MVPI-TD3: mean-variance policy iteration (Zhang, Liu and Whiteson 2021),
//! the first risk-averse baseline of §6.3 (Figs. 6 and 9), on TD3 as the
//! paper's comparison runs it (the `mvpi` and `td3` config sections).
//!
//! MVPI trades the mean of the per-step reward R, under the policy's
//! (normalised, discounted) state-action occupancy, against its variance:
//!
//!   J_λ(π) = E[R] − λ·Var(R) = E[R − λR²] + λ·(E[R])².
//!
//! The square of the mean is a maximum over a dual variable y (Fenchel:
//! (E[R])² = max_y 2y·E[R] − y²), so
//!
//!   J_λ(π) = max_y E[R − λR² + 2λyR] − λy²,
//!
//! and MVPI ascends it by block coordinates, alternating
//! 1. y ← E[R] under the current policy, the maximiser for fixed π; as the
//!    reference implementation does, the mean of the latest `mvpi.window`
//!    (10⁴) rewards of the training episodes;
//! 2. a risk-neutral policy step on the augmented reward
//!    r̂ = r − λr² + 2λyr: one TD3 update (`crate::agent::td3`) on a minibatch
//!    of D_env, whose critic target is r̂ + γ(1 − d)·min Q'(s', ã'). The
//!    replay buffer keeps the real r; only the update sees r̂.
//!
//! With λ = 0, r̂ = r bit for bit and MVPI-TD3 is TD3: the same draws from
//! the same streams in the same order (`mvpi_with_lambda_zero_is_td3_bit_for_bit`
//! in tests/cli.rs checks every recorded message against `--agent td3`).

pub mod config;

use std::collections::VecDeque;

use candle_core::Tensor;

use super::common::{AcStats, ActorCritic, Batch};
use super::td3::{Td3Nets, Td3Variant};
use crate::config::Config;
use crate::pb;
use crate::rng::Stream;
use crate::state::{Reader, Stateful, Writer};
pub use config::MvpiConfig;

/// The latest `window` training rewards, whose mean is MVPI's y.
#[derive(Debug, Clone)]
pub struct RewardWindow {
    rewards: VecDeque<f32>,
    window: usize,
}

impl RewardWindow {
    pub fn new(window: usize) -> RewardWindow {
        RewardWindow {
            rewards: VecDeque::with_capacity(window),
            window,
        }
    }

    /// How many rewards it holds.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Adds the newest reward, dropping the oldest past `window`.
    pub fn push(&mut self, r: f32) {
        if self.rewards.len() == self.window {
            self.rewards.pop_front();
        }
        self.rewards.push_back(r);
    }

    /// y = the mean of the rewards held, summed oldest first in f64 (a sum
    /// afresh each time: no running total to drift); 0 before any.
    pub fn mean(&self) -> f64 {
        match self.rewards.len() {
            0 => 0.0,
            n => self.rewards.iter().map(|&r| r as f64).sum::<f64>() / n as f64,
        }
    }
}

/// r̂ = r − λr² + 2λyr, row by row of the batch's rewards [n, 1].
pub fn augmented_reward(r: &Tensor, lambda: f64, y: f64) -> candle_core::Result<Tensor> {
    (r - (r.sqr()? * lambda)?)? + (r * (2.0 * lambda * y))?
}

/// MVPI's part of TD3 (`Td3::with_variant`): the window of rewards, and
/// TD3's update on r̂.
pub struct Mvpi {
    lambda: f64,
    rewards: RewardWindow,
    /// y at the last update.
    y: f64,
}

impl Mvpi {
    pub fn new(cfg: &Config) -> Mvpi {
        Mvpi {
            lambda: cfg.mvpi.lambda,
            rewards: RewardWindow::new(cfg.mvpi.window),
            y: 0.0,
        }
    }
}

/// y at the last update (the reward window is rebuilt with D_env, from the
/// recorded rewards).
impl Stateful for Mvpi {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.value("y", self.y);
        w.count("window_len", self.rewards.len() as u64);
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        self.y = r.value("y")?;
        if r.count("window_len")? != self.rewards.len() as u64 {
            anyhow::bail!("the rebuilt reward window of MVPI does not match the snapshot's");
        }
        Ok(())
    }
}

impl Td3Variant for Mvpi {
    /// Into the window of y.
    fn observe_reward(&mut self, reward: f32) {
        self.rewards.push(reward);
    }

    fn update(
        &mut self,
        nets: &mut Td3Nets,
        b: &Batch,
        rng: &mut Stream,
    ) -> anyhow::Result<AcStats> {
        // Step 1: y ← E[R], the mean of the latest training rewards.
        self.y = self.rewards.mean();
        // Step 2: a TD3 update on r̂ = r − λr² + 2λyr.
        let b = Batch {
            reward: augmented_reward(&b.reward, self.lambda, self.y)?,
            ..b.clone()
        };
        Ok(ActorCritic::update(nets, &b, rng)?)
    }

    fn fill_metrics(&self, m: &mut pb::Metrics) {
        m.risk = self.lambda as f32;
        m.mvpi_y = self.y as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn rows(t: &Tensor) -> Vec<f32> {
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    }

    /// r̂ against values worked by hand: λ = 0.5, y = 2:
    /// r = 3 → 3 − 4.5 + 6 = 4.5; r = −1 → −1 − 0.5 − 2 = −3.5; r = 0 → 0;
    /// r = 0.5 → 0.5 − 0.125 + 1 = 1.375.
    #[test]
    fn the_augmented_reward_matches_hand_computed_values() {
        let r = Tensor::from_vec(vec![3f32, -1.0, 0.0, 0.5], (4, 1), &Device::Cpu).unwrap();
        assert_eq!(
            rows(&augmented_reward(&r, 0.5, 2.0).unwrap()),
            vec![4.5, -3.5, 0.0, 1.375]
        );
        // λ = 0 leaves every reward's bits as they are, whatever y.
        let odd = vec![0.1f32, -7.3e-5, 12345.678, -0.3, 1.0 / 3.0];
        let r = Tensor::from_vec(odd.clone(), (5, 1), &Device::Cpu).unwrap();
        let same = rows(&augmented_reward(&r, 0.0, 0.731).unwrap());
        assert_eq!(
            same.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            odd.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
    }

    /// With y at the batch's own mean, the batch mean of r̂ is
    /// E[r] − λ·E[r²] + 2λ·E[r]², i.e. E[r] − λ·Var(r) + λ·E[r]²: the
    /// objective J_λ plus the constant λy² that the y step removes.
    #[test]
    fn at_y_equal_to_the_mean_the_augmented_mean_is_the_mean_variance_objective() {
        let v = [1.0f64, 2.0, 4.0, -3.0, 0.5, 7.0];
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        let lambda = 0.3;
        let r = Tensor::from_vec(
            v.iter().map(|&x| x as f32).collect::<Vec<_>>(),
            (v.len(), 1),
            &Device::Cpu,
        )
        .unwrap();
        let got = rows(&augmented_reward(&r, lambda, mean).unwrap())
            .iter()
            .map(|&x| x as f64)
            .sum::<f64>()
            / n;
        let want = mean - lambda * var + lambda * mean * mean;
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
    }

    /// y is the mean of the latest `window` rewards: 0 before any, then
    /// the mean of all while fewer, then of the last `window` only.
    #[test]
    fn y_is_the_mean_of_the_latest_window_rewards() {
        let mut w = RewardWindow::new(3);
        assert_eq!(w.mean(), 0.0);
        w.push(1.0);
        assert_eq!(w.mean(), 1.0);
        w.push(2.0);
        assert_eq!(w.mean(), 1.5);
        w.push(6.0);
        assert_eq!(w.mean(), 3.0);
        w.push(10.0); // drops the 1
        assert_eq!(w.mean(), 6.0);
        w.push(-18.0); // drops the 2
        assert_eq!(w.mean(), -2.0 / 3.0);
    }
}
