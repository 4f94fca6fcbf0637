//! Small dense networks on candle, initialised from our own seeded stream.
//!
//! - [`Mlp`]: ReLU hidden layers and a linear head, weights stored `[in, out]`
//!   and named `{net}.l{i}.weight` / `.bias` (stable checkpoint keys).
//! - [`fused`]: one op per MLP call, whose backward pass writes the
//!   parameters' gradients into the network's buffers ([`Mlp::grads`]).
//! - [`Adam`]: plain Adam (no weight decay), fused and in place, reading them.
//! - [`polyak`]: in-place target update θ' ← τθ + (1 − τ)θ'.
//!
//! Determinism (docs/determinism.md): candle cannot seed its CPU RNG, so no candle
//! initialiser is used. Parameters are drawn from the `init` stream in sorted
//! name order: Xavier-uniform weights, zero biases (the reference SAC's init).

pub mod adam;
pub mod fused;
pub mod gaussian;
pub mod gemm;
pub mod health;
pub mod mlp;
mod storage;

pub use adam::Adam;
pub use fused::Dense;
pub use mlp::{Mlp, cat, polyak};
