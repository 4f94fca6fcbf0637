//! A fused dense layer y = act(x·W + b) for candle's CPU backend.
//!
//! Why a custom op (docs/performance.md): candle's autograd computes both
//! matmul gradients even for frozen weights or data inputs, sums bias gradients
//! slowly, and spends several full-size ops on ReLU. This op pre-fills the
//! output with the bias, runs one gemm accumulating into it, applies ReLU in
//! place, and on the way back computes only the gradients that are needed:
//! dx only if x is tracked, dW and db only if W and b are (a frozen network is
//! called with detached weights). Weights are stored `[in, out]`, so no
//! transposes are copied. Every product runs single-threaded on the kernels
//! `schedule.kernels` selects ([`super::gemm`]), which is both faster for
//! 128-row matrices and bit-stable.
//!
//! On a non-CPU device [`linear`] falls back to candle's own ops, so a CUDA
//! device needs no redesign.

use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor, bail};

use super::gemm::{gemm_into, selected};

/// `act(x · w + b)` for x `[n, in]`, w `[in, out]`, b `[out]`.
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor, relu: bool) -> Result<Tensor> {
    if x.device().is_cpu() {
        let x = x.contiguous()?;
        x.apply_op3_arc(w, b, std::sync::Arc::new(Box::new(LinearOp { relu })))
    } else {
        let y = x.matmul(w)?.broadcast_add(b)?;
        if relu { y.relu() } else { Ok(y) }
    }
}

fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [f32]> {
    let data = match s {
        CpuStorage::F32(v) => v.as_slice(),
        _ => bail!("{what}: only f32 is supported"),
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => bail!("{what}: input must be contiguous"),
    }
}

struct LinearOp {
    relu: bool,
}

impl CustomOp3 for LinearOp {
    fn name(&self) -> &'static str {
        "rsvac-linear"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
        sb: &CpuStorage,
        lb: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (n, d_in) = lx.shape().dims2()?;
        let (w_in, d_out) = lw.shape().dims2()?;
        if w_in != d_in || lb.shape().dims1()? != d_out {
            bail!(
                "rsvac-linear: shapes x {:?}, w {:?}, b {:?} do not match",
                lx.shape(),
                lw.shape(),
                lb.shape()
            );
        }
        let x = f32_slice(sx, lx, "rsvac-linear x")?;
        let w = f32_slice(sw, lw, "rsvac-linear w")?;
        let b = f32_slice(sb, lb, "rsvac-linear b")?;
        let mut y = Vec::with_capacity(n * d_out);
        for _ in 0..n {
            y.extend_from_slice(b);
        }
        gemm_into(
            selected(),
            &mut y,
            n,
            d_out,
            d_in,
            true,
            x,
            d_in,
            1,
            w,
            d_out,
            1,
        );
        if self.relu {
            for v in y.iter_mut() {
                *v = v.max(0.0);
            }
        }
        Ok((CpuStorage::F32(y), Shape::from((n, d_out))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        y: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let g = g.contiguous()?;
        let g = if self.relu {
            g.apply_op2_no_bwd(y, &ReluMask)?
        } else {
            g
        };
        let dx = if x.track_op() {
            Some(g.apply_op2_no_bwd(w, &MatMulNT)?)
        } else {
            None
        };
        let dw = if w.track_op() {
            Some(x.apply_op2_no_bwd(&g, &MatMulTN)?)
        } else {
            None
        };
        let db = if b.track_op() {
            Some(g.apply_op1_no_bwd(&ColumnSum)?)
        } else {
            None
        };
        Ok((dx, dw, db))
    }
}

/// g ⊙ 1[y > 0]: the ReLU backward, from the layer's output.
struct ReluMask;

impl CustomOp2 for ReluMask {
    fn name(&self) -> &'static str {
        "rsvac-relu-mask"
    }

    fn cpu_fwd(
        &self,
        sg: &CpuStorage,
        lg: &Layout,
        sy: &CpuStorage,
        ly: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = f32_slice(sg, lg, "relu-mask g")?;
        let y = f32_slice(sy, ly, "relu-mask y")?;
        let out = g
            .iter()
            .zip(y)
            .map(|(&g, &y)| if y > 0.0 { g } else { 0.0 })
            .collect();
        Ok((CpuStorage::F32(out), lg.shape().clone()))
    }
}

/// a[m×k] · b[n×k]ᵀ → [m×n]: the input gradient g · Wᵀ.
struct MatMulNT;

impl CustomOp2 for MatMulNT {
    fn name(&self) -> &'static str {
        "rsvac-matmul-nt"
    }

    fn cpu_fwd(
        &self,
        sa: &CpuStorage,
        la: &Layout,
        sb: &CpuStorage,
        lb: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        // a = g [n, out], b = w [in, out] → g · wᵀ [n, in].
        let (m, k) = la.shape().dims2()?;
        let (n, kb) = lb.shape().dims2()?;
        if k != kb {
            bail!("rsvac-matmul-nt: {:?} · {:?}ᵀ", la.shape(), lb.shape());
        }
        let a = f32_slice(sa, la, "matmul-nt a")?;
        let b = f32_slice(sb, lb, "matmul-nt b")?;
        let mut out = vec![0.0f32; m * n];
        gemm_into(selected(), &mut out, m, n, k, false, a, k, 1, b, 1, k);
        Ok((CpuStorage::F32(out), Shape::from((m, n))))
    }
}

/// a[k×m]ᵀ · b[k×n] → [m×n]: the weight gradient xᵀ · g.
struct MatMulTN;

impl CustomOp2 for MatMulTN {
    fn name(&self) -> &'static str {
        "rsvac-matmul-tn"
    }

    fn cpu_fwd(
        &self,
        sa: &CpuStorage,
        la: &Layout,
        sb: &CpuStorage,
        lb: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (k, m) = la.shape().dims2()?;
        let (kb, n) = lb.shape().dims2()?;
        if k != kb {
            bail!("rsvac-matmul-tn: {:?}ᵀ · {:?}", la.shape(), lb.shape());
        }
        let a = f32_slice(sa, la, "matmul-tn a")?;
        let b = f32_slice(sb, lb, "matmul-tn b")?;
        let mut out = vec![0.0f32; m * n];
        gemm_into(selected(), &mut out, m, n, k, false, a, 1, m, b, n, 1);
        Ok((CpuStorage::F32(out), Shape::from((m, n))))
    }
}

/// Σ over rows of a [n×m] → [m]: the bias gradient.
struct ColumnSum;

impl candle_core::CustomOp1 for ColumnSum {
    fn name(&self) -> &'static str {
        "rsvac-column-sum"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let (n, m) = l.shape().dims2()?;
        let a = f32_slice(s, l, "column-sum")?;
        let mut out = vec![0.0f32; m];
        for row in a.chunks_exact(m).take(n) {
            for (o, v) in out.iter_mut().zip(row) {
                *o += v;
            }
        }
        Ok((CpuStorage::F32(out), Shape::from(m)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Stream, StreamName};
    use candle_core::{Device, Var};

    fn rand(shape: (usize, usize), s: &mut Stream) -> Tensor {
        Tensor::from_vec(s.normals(shape.0 * shape.1), shape, &Device::Cpu).unwrap()
    }

    /// The fused op agrees with candle's own autograd on y, dx, dW and db.
    #[test]
    fn matches_candle_autograd() {
        let mut s = Stream::new(3, StreamName::Init);
        for relu in [false, true] {
            let x = Var::from_tensor(&rand((7, 5), &mut s)).unwrap();
            let w = Var::from_tensor(&rand((5, 4), &mut s)).unwrap();
            let b = Var::from_tensor(&rand((1, 4), &mut s).flatten_all().unwrap()).unwrap();
            let up = rand((7, 4), &mut s);

            let y1 = linear(&x, &w, &b, relu).unwrap();
            let y2 = x.matmul(&w).unwrap().broadcast_add(&b).unwrap();
            let y2 = if relu { y2.relu().unwrap() } else { y2 };
            let diff = (&y1 - &y2).unwrap().abs().unwrap().max_all().unwrap();
            assert!(diff.to_scalar::<f32>().unwrap() < 1e-5);

            let g1 = (y1 * &up).unwrap().sum_all().unwrap().backward().unwrap();
            let g2 = (y2 * &up).unwrap().sum_all().unwrap().backward().unwrap();
            for v in [&x, &w, &b] {
                let a = g1.get(v).unwrap();
                let c = g2.get(v).unwrap();
                let d = (a - c).unwrap().abs().unwrap().max_all().unwrap();
                assert!(d.to_scalar::<f32>().unwrap() < 1e-4, "relu={relu}");
            }
        }
    }

    #[test]
    fn frozen_weights_get_no_gradient_but_inputs_do() {
        let mut s = Stream::new(4, StreamName::Init);
        let x = Var::from_tensor(&rand((3, 2), &mut s)).unwrap();
        let w = Var::from_tensor(&rand((2, 2), &mut s)).unwrap();
        let b = Var::zeros(2, candle_core::DType::F32, &Device::Cpu).unwrap();
        let y = linear(&x, &w.as_detached_tensor(), &b.as_detached_tensor(), true).unwrap();
        let g = y.sum_all().unwrap().backward().unwrap();
        assert!(g.get(&x).is_some());
        assert!(g.get(&w).is_none() && g.get(&b).is_none());
    }
}
