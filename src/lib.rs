//! # rsvac — risk-sensitive variational actor-critic, recorded and replayable
//!
//! rsVAC (Granados et al., ICLR 2025) optimises the entropic
//! risk measure β log E[exp(Σr/β)] (Eq. 1) through a variational bound (Eq. 5):
//! the E-step fits prior models p_θ of the dynamics and reward (Eq. 12) and
//! variational models q_φ tilted by the risk parameter (Eq. 14, 15); the M-step
//! trains an actor-critic on q_φ's rollouts with the augmented reward (Eq. 11,
//! 16, 17). β > 0 is risk-seeking, β < 0 risk-averse.
//!
//! ## Data flow (docs/architecture.md, "Data flow")
//!
//! ```text
//!  Source ──transitions──▶ Trainer ──events──▶ Sinks
//!  (source::Live / source::Recorded)  (trainer)  (recording::McapSink, view::RerunSink, sink::Progress)
//! ```
//!
//! | paper concept | module |
//! |---|---|
//! | risk parameter β, dual β (App. C, Eq. 27, 30) | [`beta`] |
//! | prior and variational models (§4.1, Eq. 12–15) | [`model`] |
//! | actor-critic (§4.2, Eq. 16, 17) | [`agent`] |
//! | Algorithm 1 | [`trainer`] |
//! | the exact optimum of the 2D world, and its V* and q* oracles | [`exact2d`] |
//! | environments: the 2D world (§6.2), the risky MuJoCo tasks (§6.3, feature `mujoco`) | [`env`] |
//! | recording contract (MCAP, protobuf) | [`recording`], [`event`] |
//! | result cards: a recording less its bulk, with its digests | [`card`] |
//! | the Rerun viewer: live stream, `.rrd`, blueprint | [`view`] |
//! | exact inference on tabular MDPs (§2.1, §3, §6.1, App. A–C) | [`tabular`] |
//! | determinism: named random streams | [`rng`] |
//! | forks of a run at a snapshot, and the lineage replay re-runs | [`fork`] |
//! | Minari datasets (offline RL's format) from recordings | [`minari`] |

pub mod agent;
pub mod beta;
pub mod card;
pub mod cli;
pub mod compare;
pub mod config;
pub mod env;
pub mod evaluation;
pub mod event;
pub mod exact2d;
pub mod figure;
pub mod fork;
pub mod fuzz;
pub mod minari;
pub mod model;
pub mod nn;
pub mod recording;
pub mod rng;
pub mod sink;
pub mod source;
pub mod state;
pub mod sweep;
pub mod tabular;
pub mod trainer;
pub mod view;
pub mod worker;

/// The protobuf types of `proto/rsvac/v1/rsvac.proto`.
pub mod pb {
    #![allow(clippy::all, missing_docs)]
    include!(concat!(env!("OUT_DIR"), "/rsvac.v1.rs"));
}
