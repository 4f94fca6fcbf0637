//! The configuration tree: every tunable of a run, with the paper's settings as
//! defaults (App. E.2, Table 1 for the 2D world).
//!
//! The same tree is read from TOML (`--config FILE.toml`), patched by flags
//! (`--beta`, `--seed`, `--steps`, and `--set section.key=value` for any field),
//! validated once, and written into the run header, from which `rsvac replay`
//! rebuilds the run. Unknown keys are rejected so a typo never passes silently.
//!
//! Each section's type, defaults and own checks live beside the code that
//! reads it (`crate::agent::sac::config`, `crate::model::config`, ...; `tree.rs`
//! names them all); here are the root, the defaults per task (`build.rs`),
//! TOML (`io.rs`), the checks that join sections (`validate.rs`) and the
//! spellings of earlier versions (`translate.rs`).

mod build;
mod io;
#[cfg(test)]
mod tests;
mod translate;
mod tree;
mod validate;

pub use build::RISK_AVERSE_TRUST_KL;
pub use translate::{MOVED, RECORDED_BEFORE, RECORDED_REMOVED};
pub use tree::*;
