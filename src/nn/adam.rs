//! Fused in-place Adam.
//!
//! candle's `AdamW` spends about 13 full-size ops per tensor, each allocating
//! (docs/performance.md); this one walks each parameter once, in place.
//! It is plain Adam (Kingma & Ba 2015) with bias correction and no weight
//! decay, as SAC and the paper's Table 1 use ("Network optimizer: Adam").

use std::sync::{Arc, Mutex};

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, DType, InplaceOp1, Layout, Result, Storage, Tensor, Var, bail};

use super::fused::{SharedGrads, lock};
use super::health::{Health, describe, first_non_finite};
use super::mlp::Mlp;
use super::storage::{slice, slice_mut};
use crate::state::{Reader, Stateful, Writer};

/// Adam over a fixed list of parameters.
pub struct Adam {
    /// What the parameters are ("critic"), in a divergence's report.
    name: String,
    health: Arc<Health>,
    vars: Vec<Var>,
    /// Where each parameter's gradient is: a network's buffer (the fused
    /// backward pass writes it, src/nn/fused.rs), else candle's gradient store.
    sources: Vec<Option<(SharedGrads, usize)>>,
    /// Each network's buffers once, cleared before every backward pass.
    nets: Vec<SharedGrads>,
    state: Vec<Mutex<Moments>>,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    t: i32,
}

struct Moments {
    m: Vec<f32>,
    v: Vec<f32>,
}

/// The step count and every parameter's moments, in the order of its
/// parameters (the networks' sorted names). The learning rate is the config's.
impl Stateful for Adam {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.count("t", self.t as u64);
        w.count("params", self.state.len() as u64);
        for (i, state) in self.state.iter().enumerate() {
            let s = lock_moments(state)?;
            w.f32(&format!("m{i}"), &s.m);
            w.f32(&format!("v{i}"), &s.v);
        }
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        self.t = i32::try_from(r.count("t")?)
            .map_err(|_| anyhow::anyhow!("snapshot: Adam's step count is out of range"))?;
        if r.count("params")? != self.state.len() as u64 {
            anyhow::bail!("the snapshot's optimiser has another number of parameters");
        }
        for (i, state) in self.state.iter().enumerate() {
            let mut s = lock_moments(state)?;
            let n = s.m.len();
            s.m.copy_from_slice(r.f32(&format!("m{i}"), n)?);
            s.v.copy_from_slice(r.f32(&format!("v{i}"), n)?);
        }
        Ok(())
    }
}

fn lock_moments(m: &Mutex<Moments>) -> anyhow::Result<std::sync::MutexGuard<'_, Moments>> {
    m.lock()
        .map_err(|_| anyhow::anyhow!("Adam's moments poisoned by a panic"))
}

impl Adam {
    /// Adam over the parameters of `nets`, each network's in sorted name
    /// order, reading their gradients from the networks' own buffers.
    pub fn for_nets(nets: &[&Mlp], lr: f64) -> Adam {
        let mut vars = Vec::new();
        let mut sources = Vec::new();
        for net in nets {
            for (_, var, i) in net.params() {
                vars.push(var);
                sources.push(Some((net.grads().clone(), i)));
            }
        }
        let mut adam = Adam::new(vars, lr);
        adam.sources = sources;
        adam.nets = nets.iter().map(|n| n.grads().clone()).collect();
        adam
    }

    /// Adam with β₁ = 0.9, β₂ = 0.999, ε = 1e-8 (PyTorch's defaults), over
    /// variables whose gradients candle's gradient store holds.
    pub fn new(vars: Vec<Var>, lr: f64) -> Adam {
        let state = vars
            .iter()
            .map(|v| {
                Mutex::new(Moments {
                    m: vec![0.0; v.elem_count()],
                    v: vec![0.0; v.elem_count()],
                })
            })
            .collect();
        Adam {
            name: "network".into(),
            health: super::health::current(),
            sources: vec![None; vars.len()],
            nets: Vec::new(),
            vars,
            state,
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            t: 0,
        }
    }

    /// Names the parameters in a divergence's report ("critic loss NaN").
    /// The step size.
    pub fn lr(&self) -> f64 {
        self.lr
    }

    pub fn named(mut self, name: &str) -> Adam {
        self.name = name.into();
        self
    }

    /// The run's health this optimiser reports to (src/nn/health.rs).
    pub fn health(&self) -> &Health {
        &self.health
    }

    /// One step with each parameter's gradient from its network's buffer
    /// or, where that holds none, from `grads` (a parameter without a
    /// gradient is left as it is, its moments untouched). A non-finite
    /// gradient, or a parameter the step leaves non-finite, is reported to
    /// the run's health and fails the step.
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step_from(Some(grads))
    }

    /// One step with the gradients the networks' buffers hold, after
    /// backward passes started by the caller ([`Adam::clear`] first).
    pub fn step_buffers(&mut self) -> Result<()> {
        self.step_from(None)
    }

    /// Marks the networks' gradient buffers stale: what the next backward
    /// passes write is what the next step reads.
    pub fn clear(&self) -> Result<()> {
        for net in &self.nets {
            lock(net)?.clear();
        }
        Ok(())
    }

    fn step_from(&mut self, grads: Option<&GradStore>) -> Result<()> {
        self.t += 1;
        let bc1 = 1.0 - self.beta1.powi(self.t);
        let bc2 = 1.0 - self.beta2.powi(self.t);
        for ((var, state), source) in self.vars.iter().zip(&self.state).zip(&self.sources) {
            if !var.device().is_cpu() {
                bail!("rsvac Adam: only the CPU device is implemented");
            }
            fn op<'a>(
                adam: &'a Adam,
                state: &'a Mutex<Moments>,
                g: &'a [f32],
                bc: (f64, f64),
            ) -> AdamOp<'a> {
                AdamOp {
                    state,
                    grad: g,
                    lr: adam.lr,
                    beta1: adam.beta1,
                    beta2: adam.beta2,
                    eps: adam.eps,
                    bc1: bc.0,
                    bc2: bc.1,
                    name: &adam.name,
                    health: &adam.health,
                }
            }
            if let Some((buffers, i)) = source {
                let buffers = lock(buffers)?;
                if let Some(g) = buffers.get(*i) {
                    var.as_tensor()
                        .inplace_op1(&op(self, state, g, (bc1, bc2)))?;
                    continue;
                }
            }
            let Some(g) = grads.and_then(|g| g.get(var)) else {
                continue;
            };
            let g = g.detach().contiguous()?;
            let (gs, gl) = g.storage_and_layout();
            let Storage::Cpu(gs) = &*gs else {
                bail!("rsvac Adam: only the CPU device is implemented")
            };
            var.as_tensor()
                .inplace_op1(&op(self, state, slice(gs, gl)?, (bc1, bc2)))?;
        }
        Ok(())
    }

    /// Computes the gradient of `loss` and steps; a non-finite loss is
    /// reported (and fails the step) before anything is computed from it.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        self.check_loss(loss)?;
        self.clear()?;
        let grads = loss.backward()?;
        self.step(&grads)
    }

    /// Reports a non-finite loss to the run's health (and fails).
    pub fn check_loss(&self, loss: &Tensor) -> Result<()> {
        // A scalar f32 loss (every one the agents minimise) is read in
        // place; anything else is converted first.
        let bad = match (loss.rank(), loss.dtype()) {
            (0, DType::F32) => Some(loss.to_scalar::<f32>()? as f64).filter(|x| !x.is_finite()),
            _ => {
                let values = loss.flatten_all()?.to_dtype(DType::F64)?.to_vec1::<f64>()?;
                values.into_iter().find(|x| !x.is_finite())
            }
        };
        match bad {
            Some(x) => Err(self
                .health
                .report(format!("{} loss {}", self.name, describe(x)))),
            None => Ok(()),
        }
    }
}

struct AdamOp<'a> {
    state: &'a Mutex<Moments>,
    /// The parameter's gradient, contiguous.
    grad: &'a [f32],
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    bc1: f64,
    bc2: f64,
    name: &'a str,
    health: &'a Health,
}

impl InplaceOp1 for AdamOp<'_> {
    fn name(&self) -> &'static str {
        "rsvac-adam"
    }

    fn cpu_fwd(&self, s1: &mut CpuStorage, l1: &Layout) -> Result<()> {
        let p = slice_mut(s1, l1)?;
        let g = self.grad;
        let mut st = self
            .state
            .lock()
            .map_err(|_| candle_core::Error::Msg("adam state poisoned".into()))?;
        let Moments { m, v } = &mut *st;
        if p.len() != g.len() || m.len() != p.len() {
            bail!("rsvac-adam: parameter and gradient sizes differ");
        }
        let k = AdamStep {
            b1: self.beta1 as f32,
            b2: self.beta2 as f32,
            step: (self.lr / self.bc1) as f32,
            inv_bc2: (1.0 / self.bc2) as f32,
            eps: self.eps as f32,
        };
        if !k.run(p, g, m, v) {
            let (what, x) = match first_non_finite(g) {
                Some(x) => ("gradient", x),
                None => ("parameter", first_non_finite(p).unwrap_or(f32::NAN)),
            };
            return Err(self
                .health
                .report(format!("{} {what} {}", self.name, describe(x as f64))));
        }
        Ok(())
    }
}

/// The per-element constants of one Adam step.
#[derive(Clone, Copy)]
struct AdamStep {
    b1: f32,
    b2: f32,
    /// lr / (1 − β₁ᵗ)
    step: f32,
    /// 1 / (1 − β₂ᵗ)
    inv_bc2: f32,
    eps: f32,
}

impl AdamStep {
    /// m ← β₁m + (1−β₁)g, v ← β₂v + (1−β₂)g², p ← p − step·m / (√(v/(1−β₂ᵗ)) + ε).
    ///
    /// Moments that decay below f32's smallest normal number are set to 0.
    /// A weight whose gradient is exactly 0 (a dead ReLU unit) has moments
    /// that shrink geometrically into the subnormal range, and every
    /// arithmetic instruction on a subnormal takes a microcode assist: 100×
    /// slower, which made this loop 16% of a training step. The flush cannot
    /// move a parameter: the update it drops is below |m|·lr/ε < 5·10⁻³⁴, and
    /// under ε a dropped v cannot change √v + ε.
    ///
    /// Returns whether every gradient and updated parameter is finite: the
    /// test is folded into the loop (an OR of comparisons, which vectorises
    /// with it), so the check reads no memory a second time.
    #[inline(always)]
    fn apply(self, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) -> bool {
        let flush = |x: f32| if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x };
        let mut ok = true;
        // Zipped iterators carry no bounds checks, so the loop vectorises.
        for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            *m = flush(self.b1 * *m + (1.0 - self.b1) * g);
            *v = flush(self.b2 * *v + (1.0 - self.b2) * g * g);
            *p -= self.step * *m / ((*v * self.inv_bc2).sqrt() + self.eps);
            // Non-short-circuit `&`: branch-free, so the loop stays vector code.
            ok &= g.is_finite() & p.is_finite();
        }
        ok
    }

    /// The same loop compiled for AVX-512 (16 lanes).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn apply_avx512(self, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) -> bool {
        self.apply(p, g, m, v)
    }

    /// The same loop compiled for AVX (8 lanes; AVX2 CPUs without AVX-512).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    fn apply_avx(self, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) -> bool {
        self.apply(p, g, m, v)
    }

    /// Runs the widest version this CPU has. Every operation is IEEE-rounded
    /// (no fused multiply-add: enabling a target feature does not let the
    /// compiler contract a product and a sum), so all give the same bits.
    fn run(self, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F, checked just above.
                return unsafe { self.apply_avx512(p, g, m, v) };
            }
            if std::arch::is_x86_feature_detected!("avx") {
                // SAFETY: the CPU has AVX, checked just above.
                return unsafe { self.apply_avx(p, g, m, v) };
            }
        }
        self.apply(p, g, m, v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// Matches a hand-computed Adam trajectory on f(x) = x² from x = 1.
    #[test]
    fn adam_follows_the_textbook_update() {
        let x = Var::new(&[1.0f32], &Device::Cpu).unwrap();
        let mut opt = Adam::new(vec![x.clone()], 0.1);
        let (mut xr, mut m, mut v) = (1.0f64, 0.0f64, 0.0f64);
        for t in 1..=5 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            opt.backward_step(&loss).unwrap();
            let g = 2.0 * xr;
            m = 0.9 * m + 0.1 * g;
            v = 0.999 * v + 0.001 * g * g;
            let mh = m / (1.0 - 0.9f64.powi(t));
            let vh = v / (1.0 - 0.999f64.powi(t));
            xr -= 0.1 * mh / (vh.sqrt() + 1e-8);
            let got = x.as_tensor().to_vec1::<f32>().unwrap()[0] as f64;
            assert!((got - xr).abs() < 1e-5, "step {t}: {got} vs {xr}");
        }
    }

    /// A weight whose gradient turns 0 keeps its value to the bit, and its
    /// moments end at exactly 0 instead of lingering as subnormals.
    #[test]
    fn decayed_moments_are_flushed_without_moving_the_parameter() {
        let k = AdamStep {
            b1: 0.9,
            b2: 0.999,
            step: 3e-4,
            inv_bc2: 1.0,
            eps: 1e-8,
        };
        let (mut p, mut m, mut v) = (vec![0.25f32], vec![0.0f32], vec![0.0f32]);
        k.apply(&mut p, &[1e-3], &mut m, &mut v);
        let after_first = p[0];
        let mut flushed_at = None;
        for i in 0..200_000 {
            let before = p[0];
            k.apply(&mut p, &[0.0], &mut m, &mut v);
            assert!(m[0] == 0.0 || m[0].is_normal(), "m subnormal: {}", m[0]);
            assert!(v[0] == 0.0 || v[0].is_normal(), "v subnormal: {}", v[0]);
            if m[0] == 0.0 && v[0] == 0.0 && flushed_at.is_none() {
                flushed_at = Some(i);
            }
            if m[0] < 1e-30 {
                // Far below anything that moves a parameter of this size.
                assert_eq!(p[0].to_bits(), before.to_bits(), "step {i}");
            }
        }
        assert!(flushed_at.is_some(), "moments never reached 0");
        assert!(p[0] < after_first);
    }

    /// The AVX-512 and AVX loops give the scalar loop's bits, subnormals included.
    #[test]
    fn the_wide_loops_match_the_portable_one() {
        #[cfg(target_arch = "x86_64")]
        {
            let mut s = crate::rng::Stream::new(5, crate::rng::StreamName::Init);
            let n = 1003;
            let mut g = s.normals(n);
            for (i, x) in g.iter_mut().enumerate() {
                if i % 7 == 0 {
                    *x *= 1e-40; // subnormal gradients
                } else if i % 11 == 0 {
                    *x = 0.0;
                }
            }
            let p0 = s.normals(n);
            let m0: Vec<f32> = s.normals(n).iter().map(|x| x * 1e-37).collect();
            let v0: Vec<f32> = s.normals(n).iter().map(|x| x.abs() * 1e-36).collect();
            let k = AdamStep {
                b1: 0.9,
                b2: 0.999,
                step: 3e-4 / 0.1,
                inv_bc2: 1.0 / 0.001,
                eps: 1e-8,
            };
            let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            let (mut p1, mut m1, mut v1) = (p0.clone(), m0.clone(), v0.clone());
            k.apply(&mut p1, &g, &mut m1, &mut v1);
            type Loop = fn(AdamStep, &mut [f32], &[f32], &mut [f32], &mut [f32]) -> bool;
            let mut wide: Vec<(&str, Loop)> = Vec::new();
            if std::arch::is_x86_feature_detected!("avx512f") {
                // SAFETY: the CPU has AVX-512F, checked just above.
                wide.push(("avx512", |k, p, g, m, v| unsafe {
                    k.apply_avx512(p, g, m, v)
                }));
            }
            if std::arch::is_x86_feature_detected!("avx") {
                // SAFETY: the CPU has AVX, checked just above.
                wide.push(("avx", |k, p, g, m, v| unsafe { k.apply_avx(p, g, m, v) }));
            }
            for (name, f) in wide {
                let (mut p2, mut m2, mut v2) = (p0.clone(), m0.clone(), v0.clone());
                f(k, &mut p2, &g, &mut m2, &mut v2);
                assert_eq!(bits(&p1), bits(&p2), "{name}");
                assert_eq!(bits(&m1), bits(&m2), "{name}");
                assert_eq!(bits(&v1), bits(&v2), "{name}");
            }
        }
    }
}
