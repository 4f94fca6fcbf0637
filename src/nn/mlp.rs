//! [`Mlp`]: ReLU hidden layers and a linear head, weights stored `[in, out]`
//! and named `{net}.l{i}.weight` / `.bias` (stable checkpoint keys), each call
//! one fused op ([`super::fused`]); and Polyak's in-place target average.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, DType, Device, InplaceOp2, Layout, Result, Tensor, Var};
use sha2::{Digest as _, Sha256};

use super::fused::{self, Dense};
use super::storage::{slice, slice_mut};
use crate::rng::Stream;
use crate::state::{Reader, Writer};

/// A multilayer perceptron with ReLU between layers and a linear output.
/// On the CPU a call is one fused op ([`fused`]) whose backward pass writes
/// the parameters' gradients into the network's own buffers ([`Mlp::grads`]),
/// which [`Adam::for_nets`] reads.
#[derive(Debug, Clone)]
pub struct Mlp {
    name: String,
    layers: Vec<Dense>,
    /// Tells candle's graph whether a call's gradients reach the weights
    /// ([`fused`]); not a parameter.
    handle: Var,
    grads: fused::SharedGrads,
    pool: Arc<fused::Pool>,
}

impl Mlp {
    /// `dims` = [input, hidden…, output].
    pub fn new(name: &str, dims: &[usize], init: &mut Stream, device: &Device) -> Result<Mlp> {
        let mut layers = Vec::with_capacity(dims.len() - 1);
        for (d_in, d_out) in dims.iter().zip(&dims[1..]) {
            // Xavier/Glorot uniform: U(−a, a), a = √(6 / (in + out)).
            let a = (6.0 / (*d_in + *d_out) as f32).sqrt();
            let bias = Var::zeros(*d_out, DType::F32, device)?;
            let w: Vec<f32> = (0..d_in * d_out).map(|_| init.uniform(-a, a)).collect();
            let weight = Var::from_tensor(&Tensor::from_vec(w, (*d_in, *d_out), device)?)?;
            layers.push(Dense { weight, bias });
        }
        Mlp::assemble(name, layers, device)
    }

    fn assemble(name: &str, layers: Vec<Dense>, device: &Device) -> Result<Mlp> {
        let sizes = layers
            .iter()
            .flat_map(|l| [l.weight.elem_count(), l.bias.elem_count()]);
        Ok(Mlp {
            name: name.to_string(),
            grads: Arc::new(Mutex::new(fused::Grads::new(sizes))),
            handle: Var::zeros(1, DType::F32, device)?,
            pool: Arc::default(),
            layers,
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// Forward pass that tracks gradients to the parameters (and to `x` if tracked).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, false)
    }

    /// Forward pass of a frozen network: gradients flow to `x` but never to the
    /// weights, and none are computed for them.
    pub fn forward_frozen(&self, x: &Tensor) -> Result<Tensor> {
        self.run(x, true)
    }

    fn run(&self, x: &Tensor, frozen: bool) -> Result<Tensor> {
        if x.device().is_cpu() {
            let handle = match frozen {
                true => self.handle.as_detached_tensor(),
                false => self.handle.as_tensor().clone(),
            };
            return fused::forward(&self.layers, &self.grads, &self.pool, x, &handle, !frozen);
        }
        // Elsewhere candle's own ops, whose gradients land in its gradient
        // store (which Adam reads where a network's buffers hold none).
        let last = self.layers.len() - 1;
        let mut h = x.clone();
        for (i, l) in self.layers.iter().enumerate() {
            let (w, b) = if frozen {
                (l.weight.as_detached_tensor(), l.bias.as_detached_tensor())
            } else {
                (l.weight.as_tensor().clone(), l.bias.as_tensor().clone())
            };
            h = h.matmul(&w)?.broadcast_add(&b)?;
            if i != last {
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    /// The gradient buffers the fused backward pass writes.
    pub fn grads(&self) -> &fused::SharedGrads {
        &self.grads
    }

    /// Parameters with their checkpoint names and the index of their
    /// gradient buffer in [`Mlp::grads`], in sorted name order.
    pub fn params(&self) -> Vec<(String, Var, usize)> {
        let mut v: Vec<(String, Var, usize)> = self
            .layers
            .iter()
            .enumerate()
            .flat_map(|(i, l)| {
                [
                    (
                        format!("{}.l{i}.bias", self.name),
                        l.bias.clone(),
                        2 * i + 1,
                    ),
                    (
                        format!("{}.l{i}.weight", self.name),
                        l.weight.clone(),
                        2 * i,
                    ),
                ]
            })
            .collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    /// Each parameter's gradient from the backward passes since the last
    /// [`fused::Grads::clear`] (`None` where none reached it), in sorted
    /// name order.
    pub fn gradients(&self) -> Result<Vec<(String, Option<Vec<f32>>)>> {
        let g = fused::lock(&self.grads)?;
        Ok(self
            .params()
            .into_iter()
            .map(|(n, _, i)| (n, g.get(i).map(<[f32]>::to_vec)))
            .collect())
    }

    /// Parameters with their checkpoint names, in sorted name order.
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        self.params().into_iter().map(|(n, v, _)| (n, v)).collect()
    }

    pub fn vars(&self) -> Vec<Var> {
        self.named_vars().into_iter().map(|(_, v)| v).collect()
    }

    pub fn parameter_count(&self) -> usize {
        self.vars().iter().map(|v| v.elem_count()).sum()
    }

    /// A network `name` with fresh parameters equal to this one's (no draws
    /// from any stream), e.g. the starting point of a Polyak-averaged copy.
    pub fn copied(&self, name: &str) -> Result<Mlp> {
        let layers = self
            .layers
            .iter()
            .map(|l| {
                Ok(Dense {
                    weight: Var::from_tensor(&l.weight.as_detached_tensor().copy()?)?,
                    bias: Var::from_tensor(&l.bias.as_detached_tensor().copy()?)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Mlp::assemble(name, layers, self.handle.device())
    }

    /// Copies all parameters of `other` (same shapes) into this network.
    pub fn copy_from(&self, other: &Mlp) -> Result<()> {
        for (a, b) in self.vars().iter().zip(other.vars()) {
            a.set(&b.as_detached_tensor().copy()?)?;
        }
        Ok(())
    }

    /// Polyak averaging θ' ← τθ + (1 − τ)θ' from `source` into `self`.
    pub fn polyak_from(&self, source: &Mlp, tau: f64) -> Result<()> {
        for (t, s) in self.vars().iter().zip(source.vars()) {
            polyak(t, &s, tau)?;
        }
        Ok(())
    }

    /// SHA-256 over every parameter's little-endian f32 bytes, in sorted name order.
    pub fn hash(&self) -> Result<String> {
        let mut h = Sha256::new();
        for (name, v) in self.named_vars() {
            h.update(name.as_bytes());
            for x in v.flatten_all()?.to_vec1::<f32>()? {
                h.update(x.to_le_bytes());
            }
        }
        Ok(hex::encode(h.finalize()))
    }

    /// Every parameter as a host tensor, for safetensors.
    pub fn tensors(&self) -> Vec<(String, Tensor)> {
        self.named_vars()
            .into_iter()
            .map(|(n, v)| (n, v.as_detached_tensor()))
            .collect()
    }
}

impl Mlp {
    /// Every parameter into a snapshot, by its checkpoint name ("q1.l0.weight").
    pub fn save_params(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        for (name, v) in self.named_vars() {
            w.f32(&name, &v.flatten_all()?.to_vec1::<f32>()?);
        }
        Ok(())
    }

    /// Every parameter from a snapshot, shapes checked.
    pub fn restore_params(&self, r: &Reader<'_>) -> anyhow::Result<()> {
        for (name, v) in self.named_vars() {
            let data = r.f32(&name, v.elem_count())?;
            v.set(&Tensor::from_slice(data, v.shape(), v.device())?)?;
        }
        Ok(())
    }
}

/// Concatenates row-major blocks along the feature axis: [s, a] → network input.
pub fn cat(parts: &[&Tensor]) -> Result<Tensor> {
    Tensor::cat(parts, 1)
}

struct PolyakOp {
    tau: f32,
}

impl InplaceOp2 for PolyakOp {
    fn name(&self) -> &'static str {
        "rsvac-polyak"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<()> {
        let t = slice_mut(s1, l1)?;
        let s = slice(s2, l2)?;
        for (t, s) in t.iter_mut().zip(s) {
            *t = self.tau * s + (1.0 - self.tau) * *t;
        }
        Ok(())
    }
}

/// target ← τ·source + (1 − τ)·target, in place.
pub fn polyak(target: &Var, source: &Var, tau: f64) -> Result<()> {
    if target.device().is_cpu() {
        target
            .as_tensor()
            .inplace_op2(&source.as_detached_tensor(), &PolyakOp { tau: tau as f32 })
    } else {
        let mixed =
            ((source.as_detached_tensor() * tau)? + (target.as_detached_tensor() * (1.0 - tau))?)?;
        target.set(&mixed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polyak_mixes_in_place() {
        let t = Var::new(&[0.0f32, 10.0], &Device::Cpu).unwrap();
        let s = Var::new(&[1.0f32, 0.0], &Device::Cpu).unwrap();
        polyak(&t, &s, 0.25).unwrap();
        assert_eq!(t.as_tensor().to_vec1::<f32>().unwrap(), vec![0.25, 7.5]);
    }
}
