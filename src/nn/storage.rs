//! The f32 values behind a candle CPU storage and layout, for the in-place
//! ops (Adam's step, Polyak's average).

use candle_core::{CpuStorage, Layout, Result, bail};

/// A contiguous f32 parameter's values in `s`, to update in place.
pub fn slice_mut<'a>(s: &'a mut CpuStorage, l: &Layout) -> Result<&'a mut [f32]> {
    let (a, b) = match l.contiguous_offsets() {
        Some(o) => o,
        None => bail!("in-place update: parameter must be contiguous"),
    };
    match s {
        CpuStorage::F32(v) => Ok(&mut v[a..b]),
        _ => bail!("in-place update: only f32 parameters"),
    }
}

/// A contiguous f32 operand's values in `s`.
pub fn slice<'a>(s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
    let (a, b) = match l.contiguous_offsets() {
        Some(o) => o,
        None => bail!("in-place update: operand must be contiguous"),
    };
    match s {
        CpuStorage::F32(v) => Ok(&v[a..b]),
        _ => bail!("in-place update: only f32 operands"),
    }
}
