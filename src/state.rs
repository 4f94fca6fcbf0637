//! A learner's state between two environment steps, for snapshots: what a
//! run needs to go on from that step with the bits of the run that never
//! stopped (docs/architecture.md, "Snapshots").
//!
//! A [`State`] is a flat map from names ("agent/td3/q1.l0.weight",
//! "trainer/cursor") to arrays of f32, f64 or u64, written as one safetensors
//! blob (1-D tensors, little-endian) and read back with every name, type
//! and length checked: a damaged or foreign snapshot is an error naming
//! what does not fit, never a panic. Each part of the learner saves and
//! restores itself through [`Stateful`] under a scope of its own
//! ([`Writer::scope`], [`Reader::scope`]), so names never collide and a
//! part's layout is written beside its fields.
//!
//! What a run's recording already holds is not stored twice: the replay
//! buffer of real transitions is rebuilt from the recorded transitions
//! (`Agent::observe` before the restore), so a snapshot's size is that of
//! the networks, their optimisers and the small state around them.

use std::collections::BTreeMap;

use anyhow::{Context as _, bail};
use safetensors::{Dtype, View};

/// One named array.
#[derive(Debug, Clone, PartialEq)]
pub enum Array {
    F32(Vec<f32>),
    F64(Vec<f64>),
    U64(Vec<u64>),
    U8(Vec<u8>),
}

impl Array {
    fn kind(&self) -> &'static str {
        match self {
            Array::F32(_) => "f32",
            Array::F64(_) => "f64",
            Array::U64(_) => "u64",
            Array::U8(_) => "u8",
        }
    }

    fn len(&self) -> usize {
        match self {
            Array::F32(v) => v.len(),
            Array::F64(v) => v.len(),
            Array::U64(v) => v.len(),
            Array::U8(v) => v.len(),
        }
    }
}

/// The element types of the arrays.
pub trait Element: Sized {
    const KIND: &'static str;
    /// The values of `a` if it holds this type.
    fn of(a: &Array) -> Option<&[Self]>;
}

macro_rules! element {
    ($t:ty, $variant:ident) => {
        impl Element for $t {
            const KIND: &'static str = stringify!($t);
            fn of(a: &Array) -> Option<&[$t]> {
                match a {
                    Array::$variant(v) => Some(v),
                    _ => None,
                }
            }
        }
    };
}

element!(f32, F32);
element!(f64, F64);
element!(u64, U64);
element!(u8, U8);

/// A whole snapshot: named arrays.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct State {
    arrays: BTreeMap<String, Array>,
}

/// The bytes of one array, as safetensors writes them.
struct Bytes {
    dtype: Dtype,
    shape: [usize; 1],
    data: Vec<u8>,
}

impl View for &Bytes {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        std::borrow::Cow::Borrowed(&self.data)
    }
    fn data_len(&self) -> usize {
        self.data.len()
    }
}

impl State {
    /// The part of the state under `scope`, to write.
    pub fn writer(&mut self, scope: &str) -> Writer<'_> {
        Writer {
            state: self,
            prefix: format!("{scope}/"),
        }
    }

    /// The part of the state under `scope`, to read.
    pub fn reader(&self, scope: &str) -> Reader<'_> {
        Reader {
            state: self,
            prefix: format!("{scope}/"),
        }
    }

    /// The state as one safetensors blob.
    pub fn to_bytes(&self) -> anyhow::Result<Vec<u8>> {
        let bytes: Vec<(String, Bytes)> = self
            .arrays
            .iter()
            .map(|(name, a)| {
                let (dtype, data) = match a {
                    Array::F32(v) => (Dtype::F32, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
                    Array::F64(v) => (Dtype::F64, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
                    Array::U64(v) => (Dtype::U64, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
                    Array::U8(v) => (Dtype::U8, v.clone()),
                };
                let shape = [a.len()];
                (name.clone(), Bytes { dtype, shape, data })
            })
            .collect();
        safetensors::serialize(bytes.iter().map(|(n, b)| (n.as_str(), b)), None)
            .context("cannot serialise the snapshot")
    }

    /// A state from [`State::to_bytes`]'s blob; any other bytes are an error.
    pub fn from_bytes(bytes: &[u8]) -> anyhow::Result<State> {
        let st = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| anyhow::anyhow!("not a snapshot: {e}"))?;
        let mut arrays = BTreeMap::new();
        for (name, view) in st.tensors() {
            let [n] = view.shape() else {
                bail!("snapshot array {name} is not one-dimensional");
            };
            let data = view.data();
            let width = match view.dtype() {
                Dtype::U8 => 1,
                Dtype::F32 => 4,
                Dtype::F64 | Dtype::U64 => 8,
                other => bail!("snapshot array {name} has type {other:?}"),
            };
            if data.len() != n * width {
                bail!("snapshot array {name}: {} bytes for {n} values", data.len());
            }
            let a = match view.dtype() {
                Dtype::U8 => Array::U8(data.to_vec()),
                Dtype::F32 => Array::F32(
                    data.chunks_exact(4)
                        .map(|c| f32::from_le_bytes(c.try_into().unwrap_or_default()))
                        .collect(),
                ),
                Dtype::F64 => Array::F64(
                    data.chunks_exact(8)
                        .map(|c| f64::from_le_bytes(c.try_into().unwrap_or_default()))
                        .collect(),
                ),
                _ => Array::U64(
                    data.chunks_exact(8)
                        .map(|c| u64::from_le_bytes(c.try_into().unwrap_or_default()))
                        .collect(),
                ),
            };
            arrays.insert(name, a);
        }
        Ok(State { arrays })
    }
}

/// Writes arrays under a scope.
pub struct Writer<'a> {
    state: &'a mut State,
    prefix: String,
}

impl Writer<'_> {
    /// The part under `name` within this scope.
    pub fn scope(&mut self, name: &str) -> Writer<'_> {
        Writer {
            prefix: format!("{}{name}/", self.prefix),
            state: self.state,
        }
    }

    fn put(&mut self, key: &str, a: Array) {
        self.state.arrays.insert(format!("{}{key}", self.prefix), a);
    }

    pub fn f32(&mut self, key: &str, v: &[f32]) {
        self.put(key, Array::F32(v.to_vec()));
    }

    pub fn f64(&mut self, key: &str, v: &[f64]) {
        self.put(key, Array::F64(v.to_vec()));
    }

    pub fn u64(&mut self, key: &str, v: &[u64]) {
        self.put(key, Array::U64(v.to_vec()));
    }

    pub fn bytes(&mut self, key: &str, v: &[u8]) {
        self.put(key, Array::U8(v.to_vec()));
    }

    /// One counter.
    pub fn count(&mut self, key: &str, n: u64) {
        self.u64(key, &[n]);
    }

    /// One f64 value.
    pub fn value(&mut self, key: &str, x: f64) {
        self.f64(key, &[x]);
    }

    /// A part that saves itself, under `name`.
    pub fn part(&mut self, name: &str, p: &dyn Stateful) -> anyhow::Result<()> {
        p.save(&mut self.scope(name))
    }
}

/// Reads arrays under a scope, checking each one's type and length.
pub struct Reader<'a> {
    state: &'a State,
    prefix: String,
}

impl Reader<'_> {
    /// The part under `name` within this scope.
    pub fn scope(&self, name: &str) -> Reader<'_> {
        Reader {
            prefix: format!("{}{name}/", self.prefix),
            state: self.state,
        }
    }

    /// Whether the state holds the array `key` (of a part that is there
    /// only sometimes).
    pub fn has(&self, key: &str) -> bool {
        self.state
            .arrays
            .contains_key(&format!("{}{key}", self.prefix))
    }

    /// The byte array `key`, of any length.
    pub fn bytes_any(&self, key: &str) -> anyhow::Result<&[u8]> {
        self.array(key, None)
    }

    fn get(&self, key: &str) -> anyhow::Result<&Array> {
        let name = format!("{}{key}", self.prefix);
        self.state
            .arrays
            .get(&name)
            .with_context(|| format!("the snapshot has no {name}"))
    }

    fn mismatch(&self, key: &str, a: &Array, want: &str) -> anyhow::Error {
        anyhow::anyhow!(
            "snapshot array {}{key} holds {} {} values, this run's {want}",
            self.prefix,
            a.len(),
            a.kind()
        )
    }

    /// The array `key` of `T`, which must hold `n` values (any number
    /// with `None`).
    pub fn array<T: Element>(&self, key: &str, n: Option<usize>) -> anyhow::Result<&[T]> {
        let a = self.get(key)?;
        match T::of(a) {
            Some(v) if n.is_none_or(|n| v.len() == n) => Ok(v),
            _ => Err(self.mismatch(
                key,
                a,
                &match n {
                    Some(n) => format!("has {n} {}", T::KIND),
                    None => format!("is {}", T::KIND),
                },
            )),
        }
    }

    /// The f32 array `key`, which must hold `n` values.
    pub fn f32(&self, key: &str, n: usize) -> anyhow::Result<&[f32]> {
        self.array(key, Some(n))
    }

    /// The f32 array `key`, of any length.
    pub fn f32_any(&self, key: &str) -> anyhow::Result<&[f32]> {
        self.array(key, None)
    }

    /// The f64 array `key`, which must hold `n` values.
    pub fn f64(&self, key: &str, n: usize) -> anyhow::Result<&[f64]> {
        self.array(key, Some(n))
    }

    /// The f64 array `key`, of any length.
    pub fn f64_any(&self, key: &str) -> anyhow::Result<&[f64]> {
        self.array(key, None)
    }

    /// The u64 array `key`, which must hold `n` values.
    pub fn u64(&self, key: &str, n: usize) -> anyhow::Result<&[u64]> {
        self.array(key, Some(n))
    }

    /// The u64 array `key`, of any length.
    pub fn u64_any(&self, key: &str) -> anyhow::Result<&[u64]> {
        self.array(key, None)
    }

    /// One counter.
    pub fn count(&self, key: &str) -> anyhow::Result<u64> {
        Ok(self.u64(key, 1)?[0])
    }

    /// One counter that must fit `usize` and be at most `max`.
    pub fn index(&self, key: &str, max: usize) -> anyhow::Result<usize> {
        let n = self.count(key)?;
        match usize::try_from(n) {
            Ok(i) if i <= max => Ok(i),
            _ => bail!("snapshot value {}{key} = {n} is past {max}", self.prefix),
        }
    }

    /// One f64 value.
    pub fn value(&self, key: &str) -> anyhow::Result<f64> {
        Ok(self.f64(key, 1)?[0])
    }

    /// A part that restores itself, from under `name`.
    pub fn part(&self, name: &str, p: &mut dyn Stateful) -> anyhow::Result<()> {
        p.restore(&self.scope(name))
    }
}

/// A part of the learner that a snapshot holds: it writes what it needs to
/// go on, and restores it into a part built from the same config.
pub trait Stateful {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()>;
    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_survives_its_bytes_and_refuses_what_does_not_fit() {
        let mut s = State::default();
        let mut w = s.writer("agent");
        w.f32("w", &[1.5, -0.0, f32::MIN_POSITIVE]);
        w.scope("td3").count("updates", u64::MAX);
        w.value("beta", -1.0 / 3.0);
        let bytes = s.to_bytes().unwrap();
        let back = State::from_bytes(&bytes).unwrap();
        assert_eq!(back, s);
        let r = back.reader("agent");
        assert_eq!(r.scope("td3").count("updates").unwrap(), u64::MAX);
        assert_eq!(r.value("beta").unwrap(), -1.0 / 3.0);
        let e = r.f32("w", 4).unwrap_err().to_string();
        assert!(e.contains("agent/w holds 3 f32 values"), "{e}");
        let e = r.count("w").unwrap_err().to_string();
        assert!(e.contains("has 1 u64"), "{e}");
        let e = r.count("missing").unwrap_err().to_string();
        assert_eq!(e, "the snapshot has no agent/missing");
        // Any truncation is an error, never a panic.
        for n in 0..bytes.len() {
            assert!(State::from_bytes(&bytes[..n]).is_err(), "{n} bytes");
        }
    }
}
