//! The recording format's fixed facts: its schemas, its version, its
//! simulated clock and the name of its config record.

/// The compiled FileDescriptorSet of `proto/`, stored in every schema record.
pub const DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/rsvac_descriptor.bin"));

/// [`DESCRIPTOR_SET`] less its comments: the schema records of result cards
/// (src/card.rs), which keep few messages and so would be mostly schemas.
pub const DESCRIPTOR_SET_COMPACT: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/rsvac_descriptor_compact.bin"));

/// Bumped when the meaning of a recorded field changes.
pub const FORMAT_VERSION: u32 = 1;

/// One environment step of simulated time, in nanoseconds.
const NS_PER_STEP: u64 = 1_000_000;

/// Simulated time: one environment step is one millisecond. MCAP log and
/// publish times are this, never the wall clock, so identical runs give
/// identical files.
pub fn sim_time_ns(step: u64) -> u64 {
    step.saturating_mul(NS_PER_STEP)
}

/// The step a simulated time belongs to: the inverse of [`sim_time_ns`].
pub fn step_of(log_time_ns: u64) -> u64 {
    log_time_ns / NS_PER_STEP
}

/// The name of the MCAP metadata record holding the config.
pub const CONFIG_METADATA: &str = "rsvac.config";
