//! The paper's exact-inference experiments (§2.1, §3, §6.1, App. A–C) on
//! finite-horizon tabular MDPs, where every expectation of the variational
//! bound is a finite sum.
//!
//! | paper | here |
//! |---|---|
//! | soft values of the entropic risk (Eq. 2–4), three-arms MDP (Fig. 1) | [`three_arms`] |
//! | the operator T_π (Eq. 8, Theorem 1), optimal q (Theorem 2, Eq. 10) | [`exact::e_step`] |
//! | the M-step on the augmented reward (Eq. 11, App. B) | [`exact::m_step`] |
//! | risky cliff gridworld (Fig. 2a) | [`gridworld`] |
//! | Q-learning baseline | [`qlearning`] |
//! | sample-based rsVAC and tabular VMBPO | [`sampled`] |
//! | dual β (App. C, Eq. 27, 30) | [`exact::solve_dual`] |
//! | the experiments as event streams; their SVG figures | [`experiments`], [`figures`] |
//!
//! Time runs t = 0..T−1 with V_T = 0 (App. A's finite-horizon form), so
//! tables carry a time index and policies may depend on it.

// State and action indices address several tables at once here.
#![allow(clippy::needless_range_loop)]

pub mod exact;
pub mod experiments;
pub mod figures;
pub mod gridworld;
pub mod mdp;
pub mod qlearning;
pub mod sampled;
pub mod three_arms;

pub use mdp::Mdp;
