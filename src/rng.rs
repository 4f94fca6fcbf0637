//! Named, seeded random streams (docs/determinism.md).
//!
//! Every source of randomness is a [`Stream`] derived from `(run seed, stream name)`
//! by hashing both with SHA-256 into a ChaCha12 key. Streams are independent of each
//! other, so adding a draw to one stream never shifts another: the environment's
//! stream is separate from the agent's, and replay, which never steps an
//! environment, consumes exactly the agent's streams in the same order.

use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha12Rng;
use rand_distr::{Distribution as _, StandardNormal};
use sha2::{Digest as _, Sha256};

use crate::state::{Reader, Stateful, Writer};

/// The names of all streams. A newtype over `&'static str` would allow typos;
/// an enum makes the set closed and greppable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamName {
    /// The training environment's own noise.
    Env,
    /// The evaluation environment's noise.
    EvalEnv,
    /// Parameter initialisation.
    Init,
    /// Action sampling while acting in the real environment (incl. random warm-up).
    Policy,
    /// Reparameterisation noise of the E-step and the model's rollout samples.
    Model,
    /// Actor/critic reparameterisation noise and rollout actions.
    Actor,
    /// Minibatch and rollout start-state indices.
    Buffer,
    /// The exact E-step's candidate moves and resampling draws
    /// (`model.next_state.draw = exact`), apart so that they shift no other draw.
    ExactEStep,
    /// The resampled E-step's candidate moves and resampling draws
    /// (`model.next_state.draw = resampled`), apart so that they shift no other draw.
    ResampledEStep,
}

impl StreamName {
    pub fn as_str(self) -> &'static str {
        match self {
            StreamName::Env => "env",
            StreamName::EvalEnv => "eval_env",
            StreamName::Init => "init",
            StreamName::Policy => "policy",
            StreamName::Model => "model",
            StreamName::Actor => "actor",
            StreamName::Buffer => "buffer",
            StreamName::ExactEStep => "exact_e_step",
            StreamName::ResampledEStep => "resampled_e_step",
        }
    }
}

/// One seeded stream.
#[derive(Debug, Clone)]
pub struct Stream {
    rng: ChaCha12Rng,
}

impl Stream {
    /// The stream `name` of the run seeded with `seed`.
    pub fn new(seed: u64, name: StreamName) -> Self {
        let mut h = Sha256::new();
        h.update(b"rsvac.rng.v1");
        h.update(seed.to_le_bytes());
        h.update(name.as_str().as_bytes());
        let key: [u8; 32] = h.finalize().into();
        Stream {
            rng: ChaCha12Rng::from_seed(key),
        }
    }

    /// A standard normal draw, in f32.
    /// The generator itself, for code that draws through `rand` directly.
    pub fn rng(&mut self) -> &mut ChaCha12Rng {
        &mut self.rng
    }

    pub fn normal(&mut self) -> f32 {
        StandardNormal.sample(&mut self.rng)
    }

    /// A standard normal draw, in f64.
    pub fn normal_f64(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    /// `n` standard normal draws.
    pub fn normals(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.normal()).collect()
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        self.rng.random_range(lo..hi)
    }

    /// Uniform in `[lo, hi)`, in f64.
    pub fn uniform_f64(&mut self, lo: f64, hi: f64) -> f64 {
        self.rng.random_range(lo..hi)
    }

    /// Uniform index in `0..n`.
    pub fn index(&mut self, n: usize) -> usize {
        self.rng.random_range(0..n)
    }

    /// `k` indices uniform in `0..n`, with replacement.
    pub fn indices(&mut self, n: usize, k: usize) -> Vec<usize> {
        (0..k).map(|_| self.index(n)).collect()
    }
}

/// A stream's place: its key (which names the run's seed and the stream)
/// and how many 32-bit words it has handed out.
impl Stateful for Stream {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.u64("key", &key_words(&self.rng));
        let pos = self.rng.get_word_pos();
        w.u64("word_pos", &[pos as u64, (pos >> 64) as u64]);
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        if r.u64("key", 4)? != key_words(&self.rng) {
            anyhow::bail!("the snapshot's random stream belongs to another seed or stream");
        }
        let pos = r.u64("word_pos", 2)?;
        self.rng
            .set_word_pos(pos[0] as u128 | ((pos[1] as u128) << 64));
        Ok(())
    }
}

fn key_words(rng: &ChaCha12Rng) -> [u64; 4] {
    let key = rng.get_seed();
    std::array::from_fn(|i| {
        u64::from_le_bytes(key[8 * i..8 * i + 8].try_into().unwrap_or_default())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restored_stream_draws_on_where_it_was() {
        let mut a = Stream::new(7, StreamName::Model);
        a.normals(5);
        a.uniform(0.0, 1.0);
        let mut s = crate::state::State::default();
        a.save(&mut s.writer("s")).unwrap();
        let mut b = Stream::new(7, StreamName::Model);
        b.restore(&s.reader("s")).unwrap();
        assert_eq!(a.normals(9), b.normals(9));
        let mut other = Stream::new(8, StreamName::Model);
        assert!(other.restore(&s.reader("s")).is_err());
    }

    #[test]
    fn same_seed_and_name_give_the_same_draws() {
        let a: Vec<f32> = Stream::new(7, StreamName::Env).normals(8);
        let b: Vec<f32> = Stream::new(7, StreamName::Env).normals(8);
        assert_eq!(a, b);
    }

    #[test]
    fn names_and_seeds_separate_streams() {
        let a = Stream::new(7, StreamName::Env).normals(4);
        let b = Stream::new(7, StreamName::Policy).normals(4);
        let c = Stream::new(8, StreamName::Env).normals(4);
        assert_ne!(a, b);
        assert_ne!(a, c);
    }
}
