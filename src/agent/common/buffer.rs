//! Replay buffers: D_env (real experience) and D_model (branched rollouts).
//! Struct-of-arrays rings of f32 rows; minibatches come out as one type,
//! [`Batch`], whichever buffer they are drawn from.

use candle_core::{Device, Result, Tensor};

use crate::rng::Stream;
use crate::state::{Reader, Stateful, Writer};

/// A ring buffer of transitions (s, a, r, s', done).
pub struct Buffer {
    capacity: usize,
    ds: usize,
    da: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    done: Vec<f32>,
}

/// Host-side rows of one batch.
pub struct Rows {
    pub n: usize,
    pub obs: Vec<f32>,
    pub action: Vec<f32>,
    pub reward: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub done: Vec<f32>,
}

/// A minibatch of transitions as tensors: D_env's, with the environment's
/// rewards, or D_model's, whose reward is the augmented r̂ of Eq. 11.
#[derive(Clone)]
pub struct Batch {
    /// s, [n, ds].
    pub obs: Tensor,
    /// a, [n, da].
    pub action: Tensor,
    /// r (D_env) or r̂ (D_model), [n, 1].
    pub reward: Tensor,
    /// s', [n, ds].
    pub next_obs: Tensor,
    /// 1 where s' is terminal, else 0, [n, 1]: a truncated s' is bootstrapped.
    pub done: Tensor,
}

impl Rows {
    /// These rows as a [`Batch`] on `dev`.
    pub fn batch(&self, ds: usize, da: usize, dev: &Device) -> Result<Batch> {
        let n = self.n;
        Ok(Batch {
            obs: Tensor::from_slice(&self.obs, (n, ds), dev)?,
            action: Tensor::from_slice(&self.action, (n, da), dev)?,
            reward: Tensor::from_slice(&self.reward, (n, 1), dev)?,
            next_obs: Tensor::from_slice(&self.next_obs, (n, ds), dev)?,
            done: Tensor::from_slice(&self.done, (n, 1), dev)?,
        })
    }
}

impl Buffer {
    pub fn new(capacity: usize, ds: usize, da: usize) -> Buffer {
        Buffer {
            capacity,
            ds,
            da,
            len: 0,
            next: 0,
            obs: Vec::new(),
            action: Vec::new(),
            reward: Vec::new(),
            next_obs: Vec::new(),
            done: Vec::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn push(&mut self, obs: &[f32], action: &[f32], reward: f32, next_obs: &[f32], done: bool) {
        debug_assert_eq!(obs.len(), self.ds);
        debug_assert_eq!(action.len(), self.da);
        let done = if done { 1.0 } else { 0.0 };
        if self.len < self.capacity {
            self.obs.extend_from_slice(obs);
            self.action.extend_from_slice(action);
            self.reward.push(reward);
            self.next_obs.extend_from_slice(next_obs);
            self.done.push(done);
            self.len += 1;
        } else {
            let i = self.next;
            self.obs[i * self.ds..(i + 1) * self.ds].copy_from_slice(obs);
            self.action[i * self.da..(i + 1) * self.da].copy_from_slice(action);
            self.reward[i] = reward;
            self.next_obs[i * self.ds..(i + 1) * self.ds].copy_from_slice(next_obs);
            self.done[i] = done;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// The rows at `idx`.
    pub fn rows(&self, idx: &[usize]) -> Rows {
        let (ds, da) = (self.ds, self.da);
        let mut r = Rows {
            n: idx.len(),
            obs: Vec::with_capacity(idx.len() * ds),
            action: Vec::with_capacity(idx.len() * da),
            reward: Vec::with_capacity(idx.len()),
            next_obs: Vec::with_capacity(idx.len() * ds),
            done: Vec::with_capacity(idx.len()),
        };
        for &i in idx {
            r.obs.extend_from_slice(&self.obs[i * ds..(i + 1) * ds]);
            r.action
                .extend_from_slice(&self.action[i * da..(i + 1) * da]);
            r.reward.push(self.reward[i]);
            r.next_obs
                .extend_from_slice(&self.next_obs[i * ds..(i + 1) * ds]);
            r.done.push(self.done[i]);
        }
        r
    }

    /// `k` rows drawn uniformly with replacement.
    pub fn sample(&self, rng: &mut Stream, k: usize) -> Rows {
        let idx = rng.indices(self.len, k);
        self.rows(&idx)
    }

    /// Every row, oldest first.
    pub fn all(&self) -> Rows {
        let idx: Vec<usize> = if self.len < self.capacity {
            (0..self.len).collect()
        } else {
            (0..self.capacity)
                .map(|i| (self.next + i) % self.capacity)
                .collect()
        };
        self.rows(&idx)
    }
}

impl Buffer {
    /// The ring's length and next slot, for a buffer rebuilt from the
    /// recording (D_env) to be checked against ([`Buffer::check_place`]).
    pub fn save_place(&self, w: &mut Writer<'_>) {
        w.count("len", self.len as u64);
        w.count("next", self.next as u64);
    }

    /// Whether the rebuilt buffer stands where the snapshot's did.
    pub fn check_place(&self, r: &Reader<'_>) -> anyhow::Result<()> {
        let (len, next) = (r.count("len")?, r.count("next")?);
        if (len, next) != (self.len as u64, self.next as u64) {
            anyhow::bail!(
                "the rebuilt replay buffer holds {} rows (next {}), the snapshot's {len} (next {next})",
                self.len,
                self.next
            );
        }
        Ok(())
    }
}

/// Every row and the ring's place: for D_model, which no recording holds
/// whole (D_env is rebuilt from the recorded transitions instead).
impl Stateful for Buffer {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.count("len", self.len as u64);
        w.count("next", self.next as u64);
        w.f32("obs", &self.obs);
        w.f32("action", &self.action);
        w.f32("reward", &self.reward);
        w.f32("next_obs", &self.next_obs);
        w.f32("done", &self.done);
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        let len = r.index("len", self.capacity)?;
        let next = r.index("next", self.capacity.saturating_sub(1))?;
        let (ds, da) = (self.ds, self.da);
        self.obs = r.f32("obs", len * ds)?.to_vec();
        self.action = r.f32("action", len * da)?.to_vec();
        self.reward = r.f32("reward", len)?.to_vec();
        self.next_obs = r.f32("next_obs", len * ds)?.to_vec();
        self.done = r.f32("done", len)?.to_vec();
        self.len = len;
        self.next = next;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ring_overwrites_the_oldest_rows() {
        let mut b = Buffer::new(3, 1, 1);
        for i in 0..5 {
            let x = i as f32;
            b.push(&[x], &[x], x, &[x], i % 2 == 0);
        }
        assert_eq!(b.len(), 3);
        let all = b.all();
        assert_eq!(all.obs, vec![2.0, 3.0, 4.0]);
        assert_eq!(all.done, vec![1.0, 0.0, 1.0]);
    }
}
