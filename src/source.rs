//! Where real transitions come from (docs/architecture.md, "Data flow"): a live environment, or a
//! recording. The trainer is the same code in both modes; verification lives
//! here, in the recorded source, which compares every action the trainer
//! proposes with the recorded one, bit for bit.

use crate::env::{Env, Info, StepResult};
use crate::pb;
use crate::state::{Reader, Stateful, Writer};

/// The first point where a replay departs from its recording.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("diverged at step {step}: {field} expected {expected}, got {actual}")]
pub struct Divergence {
    pub step: u64,
    pub field: String,
    pub expected: String,
    pub actual: String,
}

#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error(transparent)]
    Diverged(#[from] Divergence),
    #[error(
        "the recording holds {recorded} transitions but the run needs step {step}; replay with at most --steps {recorded}"
    )]
    Exhausted { step: u64, recorded: usize },
    #[error("the recording is inconsistent at step {step}: {what}")]
    Inconsistent { step: u64, what: String },
}

/// Where real transitions come from. Its [`Stateful`] part is where it
/// stands between two steps: the live environment's state, or the replay's
/// place in the recording.
pub trait Source: Stateful {
    /// Starts an episode and returns its first observation.
    fn reset(&mut self) -> Result<Vec<f64>, SourceError>;
    /// Applies `action` at global step `step`; returns the outcome and the
    /// action actually taken (the recorded one in offline replay).
    fn step(&mut self, step: u64, action: &[f32]) -> Result<(StepResult, Vec<f32>), SourceError>;
}

/// Steps a real environment.
pub struct Live {
    pub env: Box<dyn Env>,
}

impl Stateful for Live {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        self.env.save(w)
    }
    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        self.env.restore(r)
    }
}

impl Source for Live {
    fn reset(&mut self) -> Result<Vec<f64>, SourceError> {
        Ok(self.env.reset())
    }

    fn step(&mut self, _step: u64, action: &[f32]) -> Result<(StepResult, Vec<f32>), SourceError> {
        Ok((self.env.step(action), action.to_vec()))
    }
}

/// Plays back recorded transitions. In `verify` mode each proposed action must
/// equal the recorded one to the bit; otherwise (offline retraining) the
/// recorded action is what the trainer learns from.
pub struct Recorded {
    transitions: Vec<pb::Transition>,
    next: usize,
    verify: bool,
}

impl Recorded {
    pub fn new(transitions: Vec<pb::Transition>, verify: bool) -> Recorded {
        Recorded {
            transitions,
            next: 0,
            verify,
        }
    }

    fn peek(&self, step: u64) -> Result<&pb::Transition, SourceError> {
        self.transitions
            .get(self.next)
            .ok_or(SourceError::Exhausted {
                step,
                recorded: self.transitions.len(),
            })
    }
}

fn bits(v: &[f32]) -> String {
    let vals: Vec<String> = v
        .iter()
        .map(|x| format!("{x:?} (0x{:08x})", x.to_bits()))
        .collect();
    format!("[{}]", vals.join(", "))
}

impl Stateful for Recorded {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.count("next", self.next as u64);
        Ok(())
    }
    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        self.next = r.index("next", self.transitions.len())?;
        Ok(())
    }
}

impl Source for Recorded {
    fn reset(&mut self) -> Result<Vec<f64>, SourceError> {
        let step = self.next as u64;
        let t = self.peek(step)?;
        if t.t != 0 {
            return Err(SourceError::Inconsistent {
                step: t.step,
                what: format!("an episode starts with in-episode index {}", t.t),
            });
        }
        Ok(t.obs.clone())
    }

    fn step(&mut self, step: u64, action: &[f32]) -> Result<(StepResult, Vec<f32>), SourceError> {
        let t = self.peek(step)?.clone();
        if t.step != step {
            return Err(SourceError::Inconsistent {
                step,
                what: format!("the next recorded transition is step {}", t.step),
            });
        }
        if self.verify {
            let same = t.action.len() == action.len()
                && t.action
                    .iter()
                    .zip(action)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
            if !same {
                return Err(Divergence {
                    step,
                    field: "action".into(),
                    expected: bits(&t.action),
                    actual: bits(action),
                }
                .into());
            }
        }
        self.next += 1;
        let info = t.info.unwrap_or_default();
        let result = StepResult {
            next_obs: t.next_obs,
            reward: t.reward,
            terminated: t.terminated,
            truncated: t.truncated,
            info: Info {
                x_position: info.x_position,
                in_risky_region: info.in_risky_region,
                exit_region: info.exit_region(),
            },
        };
        Ok((result, t.action))
    }
}

/// True when `err` (or any cause) is a replay divergence: exit status 3.
pub fn is_divergence(err: &anyhow::Error) -> bool {
    err.chain().any(|c| {
        c.downcast_ref::<Divergence>().is_some()
            || matches!(
                c.downcast_ref::<SourceError>(),
                Some(SourceError::Diverged(_))
            )
    })
}
