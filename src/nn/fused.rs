//! One fused op per MLP for candle's CPU backend: the whole forward pass as one
//! graph node, keeping its hidden activations, and a backward pass of our own
//! that computes exactly the gradients that are needed and writes the
//! parameters' straight into the network's gradient buffers ([`Grads`]), which
//! the optimiser reads (src/nn/adam.rs).
//!
//! Why (docs/performance.md, "Training speed"): with a node per layer, candle's
//! autograd added for every network call a dozen graph nodes, a zero-filled
//! gradient tensor per parameter and per activation that the backward pass
//! then added into, and an allocation for each; all of it on top of the
//! products. Here a call is one node; the backward pass walks the layers in
//! reverse, masks ReLU in place, and writes dW and db where Adam reads them.
//!
//! The arithmetic is that of candle's autograd over per-layer ops, in the
//! same order: each layer's output is its bias plus one gemm (x·W, `[in, out]`
//! weights, no transposes), ReLU between layers; the backward pass's products
//! are g·Wᵀ (only where the input's gradient is needed), xᵀ·g and the column
//! sums of g (only for a trainable network), and a parameter reached twice in
//! one backward pass sums its gradients in the order candle's graph visits
//! them (first + second). The gradient candle kept was 0 + g, where g is
//! written here: they differ only in the sign of a zero, which no later
//! operation can turn into a different number (Adam's moments start at +0 and
//! are sums). Every product runs on the kernels `schedule.kernels` selects
//! ([`super::gemm`]), single-threaded in each call; a large one's rows may
//! be computed in two calls on two threads ([`by_rows`]), which gives the
//! same bits.
//!
//! The network's parameters are not arguments of the op: a call takes the
//! input and the network's *handle*, a one-element variable that tells
//! candle's graph whether gradients flow to the weights (a trainable call
//! passes the handle itself, a frozen call a detached copy). Its own gradient
//! is never formed.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Storage, Tensor, Var, bail};

use super::gemm::{Kernels, Strided, gemm_into, selected, writes_once};

/// One dense layer's parameters.
#[derive(Debug, Clone)]
pub struct Dense {
    pub weight: Var,
    pub bias: Var,
}

/// One network's parameter gradients from its last backward pass, a buffer
/// per parameter in layer order (`l0.weight`, `l0.bias`, `l1.weight`, …).
#[derive(Debug)]
pub struct Grads {
    slots: Vec<Slot>,
}

#[derive(Debug)]
struct Slot {
    data: Vec<f32>,
    /// Written in the current backward pass ([`Grads::clear`] starts one).
    fresh: bool,
}

impl Grads {
    pub(super) fn new(sizes: impl IntoIterator<Item = usize>) -> Grads {
        let slots = sizes
            .into_iter()
            .map(|n| Slot {
                data: vec![0.0; n],
                fresh: false,
            })
            .collect();
        Grads { slots }
    }

    /// Marks every buffer stale: the next backward pass writes them anew.
    pub fn clear(&mut self) {
        for s in &mut self.slots {
            s.fresh = false;
        }
    }

    /// Parameter `i`'s gradient, if the backward pass since the last
    /// [`Grads::clear`] reached it.
    pub fn get(&self, i: usize) -> Option<&[f32]> {
        let s = self.slots.get(i)?;
        s.fresh.then_some(s.data.as_slice())
    }

    /// Writes a gradient into parameter `i`'s buffer through `write(dst,
    /// accumulate)`; `write` overwrites `dst`. A buffer already written in
    /// this pass gets the new gradient computed into `scratch` and added to
    /// it: old + new, the sum candle's gradient store forms.
    fn put(&mut self, i: usize, scratch: &mut Vec<f32>, write: impl FnOnce(&mut [f32])) {
        let s = &mut self.slots[i];
        if s.fresh {
            scratch.clear();
            scratch.resize(s.data.len(), 0.0);
            write(scratch);
            for (d, g) in s.data.iter_mut().zip(scratch.iter()) {
                *d += g;
            }
        } else {
            write(&mut s.data);
            s.fresh = true;
        }
    }
}

/// A shared handle on a network's gradient buffers.
pub type SharedGrads = Arc<Mutex<Grads>>;

pub(super) fn lock(g: &SharedGrads) -> Result<std::sync::MutexGuard<'_, Grads>> {
    g.lock()
        .map_err(|_| candle_core::Error::Msg("network gradients poisoned".into()))
}

/// Reused activation and gradient buffers of one network, so that a call
/// allocates only its output (which candle owns).
#[derive(Debug, Default)]
pub struct Pool(Mutex<Vec<Vec<f32>>>);

impl Pool {
    /// A buffer of `len` floats, its contents unspecified (every user
    /// overwrites all of it).
    fn take(&self, len: usize) -> Vec<f32> {
        let mut v = self
            .0
            .lock()
            .ok()
            .and_then(|mut p| {
                let i = p.iter().position(|v| v.capacity() >= len)?;
                Some(p.swap_remove(i))
            })
            .unwrap_or_default();
        v.resize(len, 0.0);
        v
    }

    fn give(&self, v: Vec<f32>) {
        if let Ok(mut p) = self.0.lock()
            && p.len() < 32
        {
            p.push(v);
        }
    }
}

/// The MLP's output for `x` `[n, in]`: ReLU after every layer but the last.
/// `handle` is the network's handle variable (trainable) or a detached copy
/// of it (frozen).
pub(super) fn forward(
    layers: &[Dense],
    grads: &SharedGrads,
    pool: &Arc<Pool>,
    x: &Tensor,
    handle: &Tensor,
    trainable: bool,
) -> Result<Tensor> {
    let x = x.contiguous()?;
    let op = MlpOp {
        layers: layers.to_vec(),
        trainable,
        grads: grads.clone(),
        pool: pool.clone(),
        kernels: selected(),
        saved: Mutex::new(Vec::new()),
        // Activations are kept only where a backward pass can come.
        keep: trainable || x.track_op(),
    };
    if op.keep {
        x.apply_op2_arc(handle, Arc::new(Box::new(op)))
    } else {
        x.apply_op2_no_bwd(handle, &op)
    }
}

struct MlpOp {
    layers: Vec<Dense>,
    trainable: bool,
    grads: SharedGrads,
    pool: Arc<Pool>,
    kernels: Kernels,
    /// The hidden layers' outputs (after ReLU), for the backward pass.
    saved: Mutex<Vec<Vec<f32>>>,
    keep: bool,
}

impl Drop for MlpOp {
    fn drop(&mut self) {
        if let Ok(saved) = self.saved.get_mut() {
            for v in saved.drain(..) {
                self.pool.give(v);
            }
        }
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

/// A tensor's f32 data, read in place.
fn cpu_data<'a>(s: &'a Storage, l: &Layout, what: &str) -> Result<&'a [f32]> {
    match s {
        Storage::Cpu(cs) => f32_slice(cs, l, what),
        _ => bail!("{what}: the fused MLP runs on the CPU only"),
    }
}

fn poisoned() -> candle_core::Error {
    candle_core::Error::Msg("rsvac-mlp activations poisoned".into())
}

impl CustomOp2 for MlpOp {
    fn name(&self) -> &'static str {
        "rsvac-mlp"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        _: &CpuStorage,
        _: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (n, mut d_prev) = lx.shape().dims2()?;
        let x = f32_slice(sx, lx, "rsvac-mlp x")?;
        let last = self.layers.len() - 1;
        let mut saved = Vec::with_capacity(last);
        // The current layer's input, once it is a hidden layer's output.
        let mut h: Option<Vec<f32>> = None;
        for (i, l) in self.layers.iter().enumerate() {
            let (ws, wl) = l.weight.as_tensor().storage_and_layout();
            let (bs, bl) = l.bias.as_tensor().storage_and_layout();
            let (w, b) = (
                cpu_data(&ws, wl, "rsvac-mlp weight")?,
                cpu_data(&bs, bl, "rsvac-mlp bias")?,
            );
            let (d_in, d_out) = wl.shape().dims2()?;
            if d_in != d_prev || b.len() != d_out {
                bail!("rsvac-mlp: layer {i} is [{d_in}, {d_out}], its input has {d_prev} columns");
            }
            // The output: x·W plus the bias in every row, then ReLU.
            let mut y = match i == last {
                true => vec![0.0; n * d_out],
                false => self.pool.take(n * d_out),
            };
            let input = h.as_deref().unwrap_or(x);
            let relu = i != last;
            // Where gemm writes x·W as accumulated, bias + x·W is the one
            // rounding its `dst + acc` makes with the bias pre-filled, so the
            // bias can be added in the ReLU's pass; elsewhere gemm adds into
            // the pre-filled bias its own way.
            let once = writes_once(n, d_out, d_in);
            let kernels = self.kernels;
            by_rows(n, d_out, d_in, &mut y, |i0, y| {
                let rows = y.len() / d_out;
                if !once {
                    for row in y.chunks_exact_mut(d_out) {
                        row.copy_from_slice(b);
                    }
                }
                let x = &input[i0 * d_in..];
                gemm_into(
                    kernels,
                    y,
                    (rows, d_out, d_in),
                    !once,
                    Strided::new(x, d_in, 1),
                    Strided::new(w, d_out, 1),
                );
                if once || relu {
                    for row in y.chunks_exact_mut(d_out) {
                        for (v, b) in row.iter_mut().zip(b) {
                            let s = if once { *v + b } else { *v };
                            *v = if relu { s.max(0.0) } else { s };
                        }
                    }
                }
            });
            match (h.replace(y), self.keep) {
                (Some(input), true) => saved.push(input),
                (Some(input), false) => self.pool.give(input),
                (None, _) => {}
            }
            d_prev = d_out;
        }
        if self.keep {
            *self.saved.lock().map_err(|_| poisoned())? = saved;
        }
        let y = h.unwrap_or_default();
        Ok((CpuStorage::F32(y), Shape::from((n, d_prev))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        _handle: &Tensor,
        _y: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let saved = self.saved.lock().map_err(|_| poisoned())?;
        let mut grads = match self.trainable {
            true => Some(lock(&self.grads)?),
            false => None,
        };
        let want_dx = x.track_op();
        let x = x.contiguous()?;
        let grad = grad.contiguous()?;
        let (xs, xl) = x.storage_and_layout();
        let (gs, gl) = grad.storage_and_layout();
        let x0 = cpu_data(&xs, xl, "rsvac-mlp x")?;
        let g_out = cpu_data(&gs, gl, "rsvac-mlp gradient")?;
        let n = xl.shape().dims2()?.0;
        let mut scratch = Vec::new();
        // The gradient at the current layer's output, once it is a hidden one's.
        let mut cur: Option<Vec<f32>> = None;
        let mut dx = None;
        for i in (0..self.layers.len()).rev() {
            let (ws, wl) = self.layers[i].weight.as_tensor().storage_and_layout();
            let w = cpu_data(&ws, wl, "rsvac-mlp weight")?;
            let (d_in, d_out) = wl.shape().dims2()?;
            let g = cur.as_deref().unwrap_or(g_out);
            let input: &[f32] = if i == 0 { x0 } else { &saved[i - 1] };
            if let Some(grads) = grads.as_mut() {
                // dW = xᵀ · g, [in, out].
                let kernels = self.kernels;
                grads.put(2 * i, &mut scratch, |dw| {
                    by_rows(d_in, d_out, n, dw, |i0, dw| {
                        let rows = dw.len() / d_out;
                        let x = &input[i0..];
                        gemm_into(
                            kernels,
                            dw,
                            (rows, d_out, n),
                            false,
                            Strided::new(x, 1, d_in),
                            Strided::new(g, d_out, 1),
                        )
                    })
                });
                // db = Σ over rows of g.
                grads.put(2 * i + 1, &mut scratch, |db| {
                    db.fill(0.0);
                    for row in g.chunks_exact(d_out) {
                        for (o, v) in db.iter_mut().zip(row) {
                            *o += v;
                        }
                    }
                });
            }
            if i == 0 && !want_dx {
                break;
            }
            // The input's gradient g · Wᵀ, [n, in].
            let mut gi = match i {
                0 => vec![0.0f32; n * d_in],
                _ => self.pool.take(n * d_in),
            };
            let (kernels, mask) = (self.kernels, i.checked_sub(1).map(|j| &saved[j]));
            by_rows(n, d_in, d_out, &mut gi, |i0, gi| {
                let rows = gi.len() / d_in;
                let g = &g[i0 * d_out..];
                gemm_into(
                    kernels,
                    gi,
                    (rows, d_in, d_out),
                    false,
                    Strided::new(g, d_out, 1),
                    Strided::new(w, 1, d_out),
                );
                // Through the ReLU of layer i − 1: g ⊙ 1[y > 0].
                if let Some(y) = mask {
                    for (g, y) in gi.iter_mut().zip(&y[i0 * d_in..]) {
                        *g = if *y > 0.0 { *g } else { 0.0 };
                    }
                }
            });
            if i == 0 {
                dx = Some(Tensor::from_vec(gi, (n, d_in), x.device())?);
                break;
            }
            if let Some(done) = cur.replace(gi) {
                self.pool.give(done);
            }
        }
        if let Some(done) = cur {
            self.pool.give(done);
        }
        Ok((dx, None))
    }
}

/// Products smaller than this many multiply-adds run whole on one thread.
/// Handing half of one to the other thread costs about 1.2 µs on the EPYC
/// (a half taken back by its poster 1.16 µs, one run by an idle worker
/// 1.24 µs beyond its own time: `run_halves` with empty and 20 µs halves), 5%
/// of the smallest product split here (about 23 µs).
const SPLIT_MIN: usize = 1 << 20;

/// Computes the `m` rows of an m×n product of depth `k` into `dst` [m×n] by
/// `rows(i0, dst_rows)`, which writes rows i0.. of the product and whatever
/// follows from them row by row. A product large enough is split at m/2 and
/// its second half posted to the worker lent to this thread
/// ([`crate::worker::run_halves`]),
/// where both halves are products gemm writes once ([`writes_once`]): each
/// entry is then one register's multiply-adds in depth order, whichever
/// rows it shares a call with, so the bits are those of one call (tested
/// in `src/nn/gemm.rs`).
fn by_rows(m: usize, n: usize, k: usize, dst: &mut [f32], rows: impl Fn(usize, &mut [f32]) + Sync) {
    let cut = m / 2;
    let dst = &mut dst[..m * n];
    if m * n * k >= SPLIT_MIN
        && writes_once(m, n, k)
        && writes_once(cut, n, k)
        && writes_once(m - cut, n, k)
        && crate::worker::sharing()
    {
        let (top, bottom) = dst.split_at_mut(cut * n);
        let rows = &rows;
        crate::worker::run_halves(|| rows(cut, bottom), || rows(0, top));
    } else {
        rows(0, dst);
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Tensor, Var};

    use crate::nn::mlp::Mlp;
    use crate::rng::{Stream, StreamName};

    /// candle's own ops over the same parameters: the reference autograd.
    fn reference(net: &Mlp, x: &Tensor, frozen: bool) -> Tensor {
        let vars = net.named_vars();
        let layers = vars.len() / 2;
        let mut h = x.clone();
        for i in 0..layers {
            let get = |what: &str| {
                let name = format!("{}.l{i}.{what}", net.name());
                let v = &vars.iter().find(|(n, _)| *n == name).unwrap().1;
                match frozen {
                    true => v.as_detached_tensor(),
                    false => v.as_tensor().clone(),
                }
            };
            h = h.matmul(&get("weight")).unwrap();
            h = h.broadcast_add(&get("bias")).unwrap();
            if i + 1 < layers {
                h = h.relu().unwrap();
            }
        }
        h
    }

    fn host(t: &Tensor) -> Vec<f32> {
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    }

    /// max |a − b| / max |b|, and whether they agree to the bit.
    fn compare(a: &[f32], b: &[f32]) -> (f64, bool) {
        assert_eq!(a.len(), b.len());
        let scale = b
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs() as f64))
            .max(1e-30);
        let err = a
            .iter()
            .zip(b)
            .fold(0.0f64, |m, (x, y)| m.max((*x as f64 - *y as f64).abs()));
        let same = a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        (err / scale, same)
    }

    /// The fused op's output, input gradient and parameter gradients equal
    /// candle's autograd over per-layer ops on the same inputs, for the
    /// agents' shapes (2×256 ReLU hidden layers, a linear head), trainable
    /// and frozen weights, a tracked and an untracked input, and batches of
    /// 1, 7, 128 and 256 rows: to 1e-6 of the largest entry, and to the bit
    /// where both sum in the same order (reported, not required).
    #[test]
    fn matches_candle_autograd_on_every_shape_the_agents_use() {
        let dev = Device::Cpu;
        let mut s = Stream::new(21, StreamName::Init);
        let mut worst = 0.0f64;
        let (mut exact, mut total) = (0, 0);
        // 2D actor and critic, a model net, HalfCheetah's critic.
        for dims in [
            [3, 256, 256, 4],
            [5, 256, 256, 1],
            [9, 256, 256, 2],
            [23, 256, 256, 1],
        ] {
            let net = Mlp::new("n", &dims, &mut s, &dev).unwrap();
            for rows in [1, 7, 128, 256] {
                for (frozen, tracked) in [(false, false), (false, true), (true, true)] {
                    let xv = s.normals(rows * dims[0]);
                    let x = Var::from_vec(xv, (rows, dims[0]), &dev).unwrap();
                    let input = match tracked {
                        true => x.as_tensor().clone(),
                        false => x.as_detached_tensor(),
                    };
                    let up =
                        Tensor::from_vec(s.normals(rows * dims[3]), (rows, dims[3]), &dev).unwrap();
                    let y1 = match frozen {
                        true => net.forward_frozen(&input).unwrap(),
                        false => net.forward(&input).unwrap(),
                    };
                    let y2 = reference(&net, &input, frozen);
                    let mut pairs = vec![("y".to_string(), host(&y1), host(&y2))];
                    net.grads().lock().unwrap().clear();
                    let g1 = (&y1 * &up).unwrap().sum_all().unwrap().backward().unwrap();
                    let g2 = (&y2 * &up).unwrap().sum_all().unwrap().backward().unwrap();
                    match tracked {
                        true => pairs.push((
                            "dx".into(),
                            host(g1.get(&x).unwrap()),
                            host(g2.get(&x).unwrap()),
                        )),
                        false => assert!(g1.get(&x).is_none() && g2.get(&x).is_none()),
                    }
                    let fused = net.gradients().unwrap();
                    for ((name, var), (_, g)) in net.named_vars().iter().zip(&fused) {
                        match frozen {
                            true => assert!(g.is_none() && g2.get(var).is_none(), "{name}"),
                            false => {
                                let want = host(g2.get(var).unwrap());
                                pairs.push((name.clone(), g.clone().unwrap(), want));
                            }
                        }
                        // The weights never enter candle's gradient store.
                        assert!(g1.get(var).is_none(), "{name}");
                    }
                    for (what, a, b) in pairs {
                        let (err, same) = compare(&a, &b);
                        assert!(
                            err <= 1e-6,
                            "{dims:?} rows {rows} frozen {frozen}: {what} differs by {err:e}"
                        );
                        worst = worst.max(err);
                        exact += usize::from(same);
                        total += 1;
                    }
                }
            }
        }
        eprintln!("fused MLP against candle: worst {worst:e}; {exact} of {total} to the bit");
    }

    /// A network called twice in one loss sums its gradients, as candle does,
    /// and a new backward pass after `clear` starts them afresh.
    #[test]
    fn two_calls_in_one_loss_sum_their_gradients() {
        let dev = Device::Cpu;
        let mut s = Stream::new(22, StreamName::Init);
        let net = Mlp::new("n", &[4, 16, 16, 2], &mut s, &dev).unwrap();
        let a = Tensor::from_vec(s.normals(12), (3, 4), &dev).unwrap();
        let b = Tensor::from_vec(s.normals(20), (5, 4), &dev).unwrap();
        let loss = |y1: Tensor, y2: Tensor| {
            let l = (y1.sqr().unwrap().sum_all().unwrap() + y2.sum_all().unwrap()).unwrap();
            l.backward().unwrap()
        };
        for _ in 0..2 {
            net.grads().lock().unwrap().clear();
            loss(net.forward(&a).unwrap(), net.forward(&b).unwrap());
            let g2 = loss(reference(&net, &a, false), reference(&net, &b, false));
            for ((name, var), (_, g)) in net.named_vars().iter().zip(net.gradients().unwrap()) {
                let (err, _) = compare(&g.unwrap(), &host(g2.get(var).unwrap()));
                assert!(err <= 1e-6, "{name}: {err:e}");
            }
        }
    }

    /// A frozen call with an untracked input builds no graph at all.
    #[test]
    fn a_frozen_call_on_data_tracks_nothing() {
        let dev = Device::Cpu;
        let mut s = Stream::new(23, StreamName::Init);
        let net = Mlp::new("n", &[2, 8, 1], &mut s, &dev).unwrap();
        let x = Tensor::from_vec(s.normals(6), (3, 2), &dev).unwrap();
        assert!(!net.forward_frozen(&x).unwrap().track_op());
        assert!(net.forward(&x).unwrap().track_op());
    }

    /// With a worker lent to the calling thread, which then computes the
    /// large products' rows in two halves, one of them on the worker while it
    /// idles, the output, the input's gradient and every parameter gradient
    /// are the bits of the same calls on one thread: trainable and frozen
    /// networks, the agents' shapes, batches of 128 and 256.
    #[test]
    fn a_lent_worker_gives_the_bits_of_one_thread() {
        let dev = Device::Cpu;
        let w = crate::worker::Worker::new("fused-test").unwrap();
        let mut s = Stream::new(5, StreamName::Init);
        for dims in [[24, 256, 256, 1], [17, 256, 256, 6], [42, 256, 256, 2]] {
            let net = Mlp::new("net", &dims, &mut s, &dev).unwrap();
            for n in [128, 256] {
                let x0 = s.normals(n * dims[0]);
                let weights = Tensor::from_vec(s.normals(n * dims[3]), (n, dims[3]), &dev).unwrap();
                let run = |lend: bool, frozen: bool| -> Vec<Vec<u32>> {
                    let _lent = lend.then(|| w.helper().share_products());
                    super::lock(net.grads()).unwrap().clear();
                    let x = Var::from_vec(x0.clone(), (n, dims[0]), &dev).unwrap();
                    let y = match frozen {
                        true => net.forward_frozen(x.as_tensor()).unwrap(),
                        false => net.forward(x.as_tensor()).unwrap(),
                    };
                    let g = (&y * &weights)
                        .unwrap()
                        .sum_all()
                        .unwrap()
                        .backward()
                        .unwrap();
                    let mut out = vec![host(&y), host(g.get(x.as_tensor()).unwrap())];
                    if !frozen {
                        for (_, grad) in net.gradients().unwrap() {
                            out.push(grad.unwrap());
                        }
                    }
                    out.iter()
                        .map(|v| v.iter().map(|f| f.to_bits()).collect())
                        .collect()
                };
                for frozen in [false, true] {
                    let one = run(false, frozen);
                    assert_eq!(one.len(), if frozen { 2 } else { 8 });
                    let two = run(true, frozen);
                    for (i, (a, b)) in two.iter().zip(&one).enumerate() {
                        assert!(
                            a == b,
                            "{dims:?}, {n} rows, frozen {frozen}: part {i} differs"
                        );
                    }
                }
            }
        }
    }
}
