//! The command line (docs/architecture.md, "Command line and errors"). Parsing is clap's; each subcommand lives
//! in its own file with a `run` returning the exit status. Exit codes: 0
//! success, 1 error, 2 usage, 3 divergence (replay) or difference (diff),
//! 4 training diverged (a non-finite value), 130 / 143 a run interrupted by
//! SIGINT / SIGTERM.

pub mod bench;
pub mod bench_env;
pub mod card;
pub mod common;
pub mod diff;
pub mod exact2d;
pub mod export;
pub mod figure;
pub mod fork;
pub mod fuzz;
pub mod info;
pub mod record;
pub mod replay;
pub mod resume;
pub mod sweep;
pub mod tabular;
pub mod view;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "rsvac",
    version,
    about = "Risk-sensitive variational actor-critic: train, record, replay, compare"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train on a live environment and record everything to MCAP.
    Record(record::RecordArgs),
    /// Retrain from a recording's transitions: verify it (no overrides) or
    /// retrain offline with overrides into a new recording.
    Replay(replay::ReplayArgs),
    /// Finish a killed or interrupted run: re-run its recorded prefix,
    /// checking every message, then go on live into a file of the whole run.
    Resume(resume::ResumeArgs),
    /// A new run from a recording's snapshot with changed settings (β, a
    /// learning rate, the risky region's noise…): its prefix is the
    /// recording's, its header names it.
    Fork(fork::ForkArgs),
    /// What a recording holds: run, channels and counts, final evaluation, integrity.
    Info(info::InfoArgs),
    /// The first differing message of two recordings' deterministic channels.
    Diff(diff::DiffArgs),
    /// Training speed in env steps/s, with recording on and off.
    Bench(bench::BenchArgs),
    /// Environment speed alone: random steps per second.
    BenchEnv(bench_env::BenchEnvArgs),
    /// The paper's tabular experiments (Fig. 1–3): exact inference, recorded and plotted.
    Tabular(tabular::TabularArgs),
    /// The exact optimum of the 2D world's entropic objective (value iteration
    /// on a grid) and where its episodes end, optionally beside a recording's.
    Exact2d(exact2d::Exact2dArgs),
    /// Draw a recording in the Rerun viewer (live over gRPC, or into an .rrd file).
    View(view::ViewArgs),
    /// The paper's figures from recordings: mean ± std over seeds (SVG and CSV).
    Figure(figure::FigureArgs),
    /// Run a grid of recordings from a spec, skipping complete cells; `status NAME` reads one back.
    Sweep(sweep::SweepArgs),
    /// Result cards: a recording less its bulk, with digests that a re-run is checked against.
    Card(card::CardArgs),
    /// A recording in another tool's format: `minari`, an offline-RL dataset.
    Export(export::ExportArgs),
    /// Damaged copies of recordings and configs through every reader,
    /// counting panics, crashes and hangs (docs/fuzzing.md).
    #[command(hide = true)]
    Fuzz(fuzz::FuzzArgs),
}
