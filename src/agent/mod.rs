//! The M-step's actor-critic (§4.2). rsVAC admits any actor-critic trained on
//! the variational model's rollouts; SAC is the one built so far.

pub mod actor;
pub mod sac;
