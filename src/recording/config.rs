//! The recording's section, `recording` (read by `super::writer` and the run
//! loop, `crate::trainer`).

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecordingConfig {
    /// Record one rollout batch every this many training steps (1 = every rollout).
    pub rollout_every: u64,
    /// Record the dynamics field every this many env steps (0 = never).
    pub field_every: u64,
    /// Grid points per axis of the dynamics field (Fig. 7).
    pub field_grid: usize,
    /// Bins of x of the reward field recorded with every evaluation, for
    /// agents that learn a reward model (0 = none; `pb::RewardField`).
    pub reward_field_bins: usize,
    /// Checkpoint (parameter hashes) every this many env steps, and at the end.
    pub checkpoint_every: u64,
    /// Attach the weights (safetensors) to every checkpoint, not only the last.
    pub weights_every_checkpoint: bool,
    /// Attach a snapshot of the learner's whole state (`pb::Snapshot`) after
    /// every this many env steps but the last, right after that step's
    /// checkpoint: a multiple of `checkpoint_every` (0 = none).
    pub snapshot_every: u64,
    /// Close the current MCAP chunk at the first episode end after this many
    /// steps since the last flush...
    pub flush_min_steps: u64,
    /// ...and in any case after this many steps: a crash loses at most this much.
    pub flush_max_steps: u64,
    /// Record the visited states of this many evaluation episodes (Fig. 4;
    /// environments with a 2D state only).
    pub eval_paths: u32,
    /// Record the observations of this many evaluation episodes on the other
    /// environments (MuJoCo: the body drawn in Rerun from their qpos).
    pub eval_paths_mujoco: u32,
}

impl Default for RecordingConfig {
    fn default() -> Self {
        RecordingConfig {
            rollout_every: 1,
            field_every: 1000,
            field_grid: 11,
            reward_field_bins: 0,
            checkpoint_every: 10_000,
            weights_every_checkpoint: false,
            snapshot_every: 0,
            flush_min_steps: 100,
            flush_max_steps: 1000,
            eval_paths: 10,
            eval_paths_mujoco: 0,
        }
    }
}

impl RecordingConfig {
    /// This section's own constraints.
    pub fn validate(&self) -> Result<(), String> {
        if self.rollout_every == 0 || self.flush_max_steps == 0 || self.field_grid < 2 {
            return Err("recording.rollout_every and flush_max_steps ≥ 1, field_grid ≥ 2".into());
        }
        let c = self.checkpoint_every;
        if self.snapshot_every > 0 && (c == 0 || !self.snapshot_every.is_multiple_of(c)) {
            return Err(format!(
                "recording.snapshot_every = {}: a multiple of recording.checkpoint_every ({c}), or 0",
                self.snapshot_every
            ));
        }
        if self.reward_field_bins > 1000 {
            return Err(format!(
                "recording.reward_field_bins = {}: at most 1000",
                self.reward_field_bins
            ));
        }
        Ok(())
    }
}
