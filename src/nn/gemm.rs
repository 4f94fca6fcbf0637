//! The matrix products of the dense layers, on the kernels `schedule.kernels`
//! selects.
//!
//! gemm dispatches at run time to the widest micro-kernels the CPU has: on an
//! AVX-512 CPU its 16-lane kernels, elsewhere its 8-lane AVX2+FMA ones. The
//! two block and reduce differently, so the same run differs in the last bits
//! between an AVX-512 Xeon and an AVX2 EPYC, and a recording made on one does
//! not replay on the other. [`Kernels::Native`] (the default) keeps gemm's
//! dispatch, for speed on AVX-512 CPUs. [`Kernels::Portable`] calls the
//! AVX2+FMA kernels on every x86-64 CPU that has them, through gemm's own
//! generic driver, and splits products deeper than 512 (whose blocking gemm
//! sizes from the L1 cache) itself, so that the products, and with them every
//! recorded bit, are the same on all such CPUs. On a CPU without AVX2+FMA, or
//! off x86-64, both use gemm's dispatch. Every call is single-threaded
//! (`Parallelism::None`).

use std::sync::atomic::{AtomicBool, Ordering};

/// Which gemm micro-kernels the dense layers run (`schedule.kernels`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kernels {
    /// AVX2+FMA on every x86-64 CPU that has them: the same bits on all of them.
    Portable,
    /// The widest kernels this CPU has (gemm's own dispatch).
    Native,
}

impl Kernels {
    /// The config value's spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Kernels::Portable => "portable",
            Kernels::Native => "native",
        }
    }
}

/// Set by [`select`]; read by every product. One per process: a trainer
/// selects its config's kernels when it starts.
static NATIVE: AtomicBool = AtomicBool::new(true);

/// Makes every later product in this process run `k`'s kernels.
pub fn select(k: Kernels) {
    NATIVE.store(k == Kernels::Native, Ordering::Relaxed);
}

/// The kernels selected now: what the dense layers' products run.
pub fn selected() -> Kernels {
    match NATIVE.load(Ordering::Relaxed) {
        true => Kernels::Native,
        false => Kernels::Portable,
    }
}

/// Whether this CPU runs gemm's AVX2+FMA kernels: every feature their SIMD
/// token asks for (AVX2, FMA, F16C and the SSE levels below them).
fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use gemm_common::simd::{MixedSimd, V3};
        <V3 as MixedSimd<f32, f32, f32, f32>>::try_new().is_some()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The micro-kernels `k` runs on this CPU, by name, for the host record: two
/// hosts whose names agree compute the same bits (with `native`, for products
/// up to 512 deep; deeper, gemm's blocking follows the L1 cache).
pub fn kernel_name(k: Kernels) -> String {
    let arch = std::env::consts::ARCH;
    #[cfg(target_arch = "x86_64")]
    {
        if k == Kernels::Portable && has_fma() {
            return "x86_64 avx2+fma".into();
        }
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "x86_64 avx512f".into();
        }
        if has_fma() {
            return "x86_64 avx2+fma".into();
        }
        format!("{arch} scalar")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = k;
        format!("{arch} gemm dispatch")
    }
}

/// The kernels a recording's products ran on, from its host record: its
/// `gemm_kernels`, or, for recordings made before that field existed (always
/// gemm's dispatch, with AVX-512 built in), what its CPU features imply.
pub fn recorded_kernels(host: &crate::pb::Host) -> String {
    if !host.gemm_kernels.is_empty() {
        return host.gemm_kernels.clone();
    }
    let f: Vec<&str> = host.cpu_features.split(',').collect();
    let arch = &host.arch;
    if arch != "x86_64" {
        format!("{arch} gemm dispatch")
    } else if f.contains(&"avx512f") {
        "x86_64 avx512f".into()
    } else if f.contains(&"avx2") && f.contains(&"fma") {
        "x86_64 avx2+fma".into()
    } else {
        "x86_64 scalar".into()
    }
}

/// A matrix operand of [`gemm_into`]: element (i, j) at `data[i·rs + j·cs]`
/// (row-major: rs = columns, cs = 1; read transposed: the two swapped).
#[derive(Debug, Clone, Copy)]
pub struct Strided<'a> {
    pub data: &'a [f32],
    pub rs: usize,
    pub cs: usize,
}

impl<'a> Strided<'a> {
    pub fn new(data: &'a [f32], rs: usize, cs: usize) -> Strided<'a> {
        Strided { data, rs, cs }
    }
}

/// dst[m×n] (row-major) = (read_dst ? dst : 0) + lhs[m×k] · rhs[k×n], with
/// explicit strides, on `kernels` (the dense layers pass [`selected`]): the
/// portable kernels where this CPU has them, otherwise gemm's dispatch.
pub fn gemm_into(
    kernels: Kernels,
    dst: &mut [f32],
    (m, n, k): (usize, usize, usize),
    read_dst: bool,
    lhs: Strided<'_>,
    rhs: Strided<'_>,
) {
    let Strided {
        data: lhs,
        rs: lhs_rs,
        cs: lhs_cs,
    } = lhs;
    let Strided {
        data: rhs,
        rs: rhs_rs,
        cs: rhs_cs,
    } = rhs;
    assert!(dst.len() >= m * n, "gemm_into: dst too small");
    assert!(m == 0 || k == 0 || lhs.len() > (m - 1) * lhs_rs + (k - 1) * lhs_cs);
    assert!(n == 0 || k == 0 || rhs.len() > (k - 1) * rhs_rs + (n - 1) * rhs_cs);
    let portable = kernels == Kernels::Portable && has_fma();
    // SAFETY: the asserts above bound every index gemm touches: dst rows of
    // length n with row stride n, lhs (i, p) at i*lhs_rs + p*lhs_cs and rhs
    // (p, j) at p*rhs_rs + j*rhs_cs for i < m, j < n, p < k. `fma_gemm` runs
    // only where the CPU has AVX2 and FMA (`has_fma`).
    unsafe {
        let args = (
            dst.as_mut_ptr(),
            lhs.as_ptr(),
            lhs_rs as isize,
            lhs_cs as isize,
            rhs.as_ptr(),
            rhs_rs as isize,
            rhs_cs as isize,
        );
        if portable {
            // gemm splits the depth into blocks of kc = ceil(k / ceil(k / b))
            // with b from the L1 cache's geometry, at least 512: 512 on a
            // 32 KiB 8-way L1, 1024 on a 48 KiB 12-way one. Depths up to 512
            // are one block everywhere; deeper products are split here, by
            // the rule with b = 512, so that no CPU splits them further.
            let (dst, lhs, lhs_rs, lhs_cs, rhs, rhs_rs, rhs_cs) = args;
            let blocks = k.div_ceil(MAX_DEPTH).max(1);
            let kc = k.div_ceil(blocks).max(1);
            let mut depth = 0;
            while depth < k.max(1) {
                let kb = kc.min(k - depth);
                let ops = (
                    dst,
                    lhs.wrapping_offset(depth as isize * lhs_cs),
                    lhs_rs,
                    lhs_cs,
                    rhs.wrapping_offset(depth as isize * rhs_rs),
                    rhs_rs,
                    rhs_cs,
                );
                fma_gemm(m, n, kb, read_dst || depth > 0, ops);
                depth += kc;
            }
        } else {
            let (d, l, lrs, lcs, r, rrs, rcs) = args;
            gemm::gemm(
                m,
                n,
                k,
                d,
                1,
                n as isize,
                read_dst,
                l,
                lcs,
                lrs,
                r,
                rcs,
                rrs,
                1.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
    }
}

/// The deepest product handed to gemm in one call on the portable kernels.
const MAX_DEPTH: usize = 512;

/// Whether gemm computes the m×n×k product through its general
/// micro-kernels in one depth block, accumulating each entry in a register
/// and writing it once: `dst + acc` (one rounding, a fused multiply-add by 1)
/// when it reads dst, `acc` when it does not. Then `b + x·W` with dst
/// pre-filled by b and `x·W` written and b added after are the same bits.
/// gemm-common 0.19 sends depths up to 2 to its outer-product code, one-row
/// or one-column products to its matrix-vector code and products of at most
/// 256 entries to its horizontal kernels, which round otherwise; depths up to
/// 512 are one block on both kernel choices.
pub fn writes_once(m: usize, n: usize, k: usize) -> bool {
    (3..=MAX_DEPTH).contains(&k) && m >= 2 && n >= 2 && m * n > 256
}

type Operands = (*mut f32, *const f32, isize, isize, *const f32, isize, isize);

/// `gemm::gemm` for a row-major dst with the AVX2+FMA kernels named: the
/// same orientation rule (a dst whose columns are closer than its rows is
/// transposed, so the kernels see it column-major) and the same driver call
/// that gemm's dispatch makes on an AVX2 CPU (gemm-common 0.19's
/// `__inject_mod!(fma, f32, 8, V3, false)`), whichever CPU this is.
///
/// # Safety
/// The CPU has AVX2 and FMA; the operands are valid for the shapes and
/// strides given, all strides non-negative.
#[cfg(target_arch = "x86_64")]
unsafe fn fma_gemm(m: usize, n: usize, k: usize, read_dst: bool, ops: Operands) {
    use gemm_common::simd::{MixedSimd, V3};
    use gemm_f32::microkernel::fma::f32 as ukr;
    let (dst, lhs, lhs_rs, lhs_cs, rhs, rhs_rs, rhs_cs) = ops;
    let (dst_cs, dst_rs) = (1isize, n as isize);
    // gemm::gemm's orientation rule (`do_transpose`).
    let (m, n, dst_cs, dst_rs, lhs, lhs_cs, lhs_rs, rhs, rhs_cs, rhs_rs) =
        if dst_cs.abs() < dst_rs.abs() {
            (
                n, m, dst_rs, dst_cs, rhs, rhs_rs, rhs_cs, lhs, lhs_rs, lhs_cs,
            )
        } else {
            (
                m, n, dst_cs, dst_rs, lhs, lhs_cs, lhs_rs, rhs, rhs_cs, rhs_rs,
            )
        };
    const N: usize = 8;
    // SAFETY: as the function's contract.
    unsafe {
        gemm_common::gemm::gemm_basic_generic::<
            _,
            f32,
            N,
            { ukr::MR_DIV_N * N },
            { ukr::NR },
            { ukr::MR_DIV_N },
            { ukr::H_M },
            { ukr::H_N },
        >(
            <V3 as MixedSimd<f32, f32, f32, f32>>::try_new().expect("checked: AVX2 and FMA"),
            m,
            n,
            k,
            dst,
            dst_cs,
            dst_rs,
            read_dst,
            lhs,
            lhs_cs,
            lhs_rs,
            rhs,
            rhs_cs,
            rhs_rs,
            1.0,
            1.0,
            false,
            false,
            false,
            |a, b, c| a * b + c,
            &ukr::UKR,
            &ukr::H_UKR,
            false,
            gemm_common::Parallelism::None,
        );
    }
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn fma_gemm(_: usize, _: usize, _: usize, _: bool, _: Operands) {
    unreachable!("has_fma() is false off x86-64")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Stream, StreamName};

    /// A product's operands, with lhs and rhs also stored transposed.
    struct Operands {
        m: usize,
        n: usize,
        k: usize,
        a: Vec<f32>,
        b: Vec<f32>,
        c0: Vec<f32>,
        bt: Vec<f32>,
        at: Vec<f32>,
    }

    impl Operands {
        fn draw(s: &mut Stream, m: usize, n: usize, k: usize) -> Operands {
            let a = s.normals(m * k);
            let b = s.normals(k * n);
            let c0 = s.normals(m * n);
            let bt = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
            let at = (0..k * m).map(|i| a[(i % m) * k + i / m]).collect();
            Operands {
                m,
                n,
                k,
                a,
                b,
                c0,
                bt,
                at,
            }
        }

        /// Rows i0..i1 of the product into their place in `d`, in `layout`:
        /// lhs and rhs row-major (x·W); rhs read transposed from an [n, k]
        /// buffer (g·Wᵀ); lhs read transposed from [k, m] (xᵀ·g).
        fn rows(&self, g: Kernels, layout: u8, read: bool, d: &mut [f32], i0: usize, i1: usize) {
            let Operands { m, n, k, .. } = *self;
            let (d, r) = (&mut d[i0 * n..i1 * n], i1 - i0);
            let (a, at) = (&self.a[i0 * k..], &self.at[i0..]);
            match layout {
                0 => gemm_into(
                    g,
                    d,
                    (r, n, k),
                    read,
                    Strided::new(a, k, 1),
                    Strided::new(&self.b, n, 1),
                ),
                1 => gemm_into(
                    g,
                    d,
                    (r, n, k),
                    read,
                    Strided::new(a, k, 1),
                    Strided::new(&self.bt, 1, k),
                ),
                _ => gemm_into(
                    g,
                    d,
                    (r, n, k),
                    read,
                    Strided::new(at, 1, m),
                    Strided::new(&self.b, n, 1),
                ),
            }
        }
    }

    /// Both kernel choices compute the product (against a plain f64 sum), in
    /// every layout the dense layers use, including the one-column outputs
    /// that gemm does not transpose and a depth the portable path splits; on
    /// an AVX2 CPU without AVX-512 they run the same kernels and agree bit for
    /// bit up to 512 deep.
    #[test]
    fn both_kernel_choices_compute_the_product() {
        let mut s = Stream::new(7, StreamName::Init);
        for (m, n, k) in [
            (128, 256, 256),
            (128, 1, 256),
            (1, 4, 2),
            (33, 5, 130),
            (7, 64, 1),
            (40, 24, 1100),
        ] {
            let ops = Operands::draw(&mut s, m, n, k);
            let (a, b, c0) = (&ops.a, &ops.b, &ops.c0);
            let want: Vec<f64> = (0..m * n)
                .map(|ij| {
                    let (i, j) = (ij / n, ij % n);
                    c0[ij] as f64
                        + (0..k)
                            .map(|p| a[i * k + p] as f64 * b[p * n + j] as f64)
                            .sum::<f64>()
                })
                .collect();
            let mut outs = Vec::new();
            for kernels in [Kernels::Portable, Kernels::Native] {
                for layout in 0..3 {
                    let mut d = c0.clone();
                    ops.rows(kernels, layout, true, &mut d, 0, m);
                    for (x, w) in d.iter().zip(&want) {
                        assert!((*x as f64 - w).abs() < 1e-3 * (1.0 + w.abs()), "{x} {w}");
                    }
                    outs.push(d);
                }
            }
            // Up to 512 deep the portable path is gemm's own call; deeper, its
            // blocks are its own (gemm's depend on the L1 cache).
            if kernel_name(Kernels::Native) == kernel_name(Kernels::Portable) && k <= MAX_DEPTH {
                assert_eq!(outs[..3], outs[3..], "({m}, {n}, {k})");
            }
        }
    }

    /// A product computed as two calls over complementary row ranges of its
    /// output gives the bits of one call wherever gemm writes each part once
    /// (`writes_once`), which is what lets the fused op split a product's
    /// rows over two threads: each entry is one register's multiply-adds in
    /// depth order, whatever rows share its call. Every shape the agents'
    /// products take (batches of 128 and 256, layers 256 wide, inputs and
    /// heads of the environments' sizes), in the three layouts (x·W, g·Wᵀ,
    /// xᵀ·g), with and without a pre-filled dst, on both kernel choices,
    /// cut in the middle and off it.
    #[test]
    fn a_product_split_by_rows_gives_the_bits_of_one_call() {
        let mut s = Stream::new(9, StreamName::Init);
        let mut compared = 0;
        let shapes = [
            (256, 256, 256),
            (128, 256, 256),
            (256, 256, 128),
            (256, 256, 23),
            (256, 23, 256),
            (23, 256, 256),
            (17, 256, 256),
            (256, 6, 256),
            (128, 256, 42),
            (42, 256, 128),
            (484, 256, 256),
            (256, 256, 512),
        ];
        for (m, n, k) in shapes {
            let ops = Operands::draw(&mut s, m, n, k);
            for kernels in [Kernels::Portable, Kernels::Native] {
                for layout in 0..3 {
                    for read in [false, true] {
                        let rows =
                            |d: &mut [f32], i0, i1| ops.rows(kernels, layout, read, d, i0, i1);
                        let mut whole = ops.c0.clone();
                        rows(&mut whole, 0, m);
                        for cut in [m / 2, m / 2 + 3, 16, m - 11] {
                            if !(writes_once(cut, n, k) && writes_once(m - cut, n, k)) {
                                continue;
                            }
                            let mut d = ops.c0.clone();
                            rows(&mut d, cut, m);
                            rows(&mut d, 0, cut);
                            let same = d
                                .iter()
                                .zip(&whole)
                                .all(|(x, y)| x.to_bits() == y.to_bits());
                            assert!(
                                same,
                                "{kernels:?}, layout {layout}, read {read}: ({m}, {n}, {k}) cut at {cut}"
                            );
                            compared += 1;
                        }
                    }
                }
            }
        }
        assert!(compared >= 200, "{compared} splits compared");
    }
}
