//! One cell of a sweep (a recording to make, the command that makes it) and
//! the states a cell can be in.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::config::Config;

/// One run of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// The recording, relative to the current directory.
    pub path: PathBuf,
    /// Its result card, relative to the current directory.
    pub card: PathBuf,
    /// `key=value` config overrides, as `--set` takes them.
    pub overrides: Vec<String>,
    /// Threads a run uses (2 with `schedule.parallel`).
    pub threads: usize,
    /// The config the overrides give, as `rsvac record` resolves it.
    pub config: Config,
}

impl Cell {
    /// The `rsvac record` arguments that run this cell.
    pub fn record_args(&self) -> Vec<String> {
        let mut a = vec!["record".to_string()];
        for o in &self.overrides {
            a.push("--set".into());
            a.push(o.clone());
        }
        // A killed or interrupted recording of the cell is finished, not
        // started again (`record --resume`).
        a.extend([
            "--out".into(),
            self.path.display().to_string(),
            "--resume".into(),
            "--card".into(),
            self.card.display().to_string(),
            "-q".into(),
        ]);
        a
    }

    /// The command as a shell line (each argument single-quoted).
    pub fn command(&self) -> String {
        std::iter::once("rsvac".to_string())
            .chain(self.record_args().iter().map(|a| shell_quote(a)))
            .collect::<Vec<_>>()
            .join(" ")
    }

    pub fn log_path(&self) -> PathBuf {
        self.path.with_extension("log")
    }
}

pub(crate) fn shell_quote(a: &str) -> String {
    if a.chars()
        .all(|c| c.is_ascii_alphanumeric() || "-_./=:%".contains(c))
    {
        a.to_string()
    } else {
        format!("'{}'", a.replace('\'', r"'\''"))
    }
}

/// What a cell's recording state is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum State {
    /// No recording yet.
    Pending,
    /// Intact, with every step of the spec.
    Complete,
    /// A recording that stops short or lacks its summary (killed, pre-empted).
    Truncated,
    /// Its last run exited non-zero.
    Failed,
    /// Submitted to Slurm, waiting for a node.
    Queued,
    /// Running under Slurm.
    Running,
    /// Complete, but recorded with settings other than the spec's (the spec
    /// changed since), or its card is refused: kept, not run, until it is
    /// removed.
    Stale,
    /// Its training diverged (a non-finite value; the recording says where):
    /// a result, kept and not run again, since a re-run diverges the same.
    Diverged,
}

impl State {
    /// As the manifest writes it.
    pub fn name(self) -> &'static str {
        match self {
            State::Pending => "pending",
            State::Complete => "complete",
            State::Truncated => "truncated",
            State::Failed => "failed",
            State::Queued => "queued",
            State::Running => "running",
            State::Stale => "stale",
            State::Diverged => "diverged",
        }
    }

    /// Queued or running under Slurm: its files are being written.
    pub fn in_flight(self) -> bool {
        matches!(self, State::Queued | State::Running)
    }
}
