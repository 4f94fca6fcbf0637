//! The weights a recording carries: its last `weights-<step>.safetensors`
//! attachment, loaded into networks built from the recording's config.

use std::collections::HashMap;

use anyhow::Context;
use candle_core::{Device, Tensor};

use super::reader::Recording;
use crate::nn::Mlp;

/// The attachment of a run that diverged before its first checkpoint.
pub const INITIAL_WEIGHTS: &str = "weights-initial.safetensors";

/// The last weights attachment: its name and tensors, on the CPU; `None`
/// when the recording has none (a run killed before its end).
pub fn final_weights(rec: &Recording) -> anyhow::Result<Option<(String, HashMap<String, Tensor>)>> {
    let Some((name, _)) = rec
        .attachments()
        .into_iter()
        .filter(|(n, _)| n.starts_with("weights-") && n.ends_with(".safetensors"))
        // The initial weights (a run that diverged before its first
        // checkpoint) come before every checkpoint's.
        .max_by_key(|(n, _)| (n != INITIAL_WEIGHTS, n.clone()))
    else {
        return Ok(None);
    };
    let bytes = rec
        .attachment(&name)
        .with_context(|| format!("{}: cannot read attachment {name}", rec.path.display()))?;
    let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
        .with_context(|| format!("{}: {name} is not a safetensors file", rec.path.display()))?;
    Ok(Some((name, tensors)))
}

/// Sets every parameter of `nets` from `tensors` (named as in the attachment).
pub fn load_into(
    rec: &Recording,
    name: &str,
    tensors: &HashMap<String, Tensor>,
    nets: &[&Mlp],
) -> anyhow::Result<()> {
    for (key, var) in nets.iter().flat_map(|n| n.named_vars()) {
        let t = tensors
            .get(&key)
            .with_context(|| format!("{}: {name} has no tensor {key}", rec.path.display()))?;
        var.set(t).with_context(|| {
            format!("{}: {name}: {key} has the wrong shape", rec.path.display())
        })?;
    }
    Ok(())
}
