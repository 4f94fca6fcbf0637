//! Sweeps (`rsvac sweep`): a grid of runs named by a spec file, each cell one
//! `rsvac record` whose recording is named after its cell, run locally as
//! processes or as a Slurm job array ([`slurm`]), idempotently: a cell whose
//! recording is complete is skipped, a truncated one is resumed.
//!
//! A spec (TOML):
//!
//! ```toml
//! name = "fig5"                 # recordings/sweeps/fig5/…
//! steps = 30000
//! [grid]                        # config keys, each with its values
//! env = ["stochastic2d"]        # `env` is env.name
//! agent = ["rsvac-sac"]
//! beta = [-3.0, 8.0, 100.0]
//! seed = [0, 1, 2]
//! [set]                         # overrides shared by every cell
//! "recording.rollout_every" = 100
//! ```
//!
//! A cell's recording is `<out>/<name>/<env>/<agent>/<key=value>/…/seed=<s>.mcap`
//! (`out` defaults to `recordings/sweeps`), the grid's other keys in the
//! spec's order; its log beside it (`.log`); the sweep's manifest, listing
//! every cell's command and state, at `<out>/<name>/manifest.toml`.
//!
//! Each complete cell also has a result card (`crate::card`) at
//! `<cards>/<name>/…/seed=<s>.card` (`cards` defaults to `recordings/cards`;
//! the committed specs name `datasets/results`). A cell whose card is there,
//! made with the cell's settings, is done, recording or not: so cells run on
//! one machine or cluster and committed add up with cells run elsewhere.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::Config;

mod cell;
pub mod slurm;

pub use cell::{Cell, State};

/// A sweep spec as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    pub name: String,
    /// Environment steps of every cell.
    pub steps: u64,
    /// Where the sweep's directory goes.
    #[serde(default = "default_out")]
    pub out: PathBuf,
    /// Where its cells' result cards go (`<cards>/<name>/…`).
    #[serde(default = "default_cards")]
    pub cards: PathBuf,
    /// Config keys and their values; the cells are their product.
    pub grid: toml::Table,
    /// Overrides every cell shares.
    #[serde(default)]
    pub set: toml::Table,
    /// The Slurm backend's limits of each task.
    #[serde(default)]
    pub slurm: slurm::SlurmOptions,
}

fn default_out() -> PathBuf {
    PathBuf::from("recordings/sweeps")
}

fn default_cards() -> PathBuf {
    PathBuf::from("recordings/cards")
}

/// A value as a path component: strings bare, numbers as Rust prints them.
fn component(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Float(x) => format!("{x}"),
        other => other.to_string(),
    }
}

/// The config key a grid or set key names (`env` is `env.name`).
fn config_key(k: &str) -> &str {
    match k {
        "env" => "env.name",
        other => other,
    }
}

impl Spec {
    pub fn read(path: &Path) -> anyhow::Result<Spec> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("cannot read sweep spec {}: {e}", path.display()))?;
        toml::from_str(&text).map_err(|e| {
            anyhow::anyhow!(
                "{}: not a sweep spec: {}",
                path.display(),
                e.message().trim()
            )
        })
    }

    /// The sweep's directory.
    pub fn dir(&self) -> PathBuf {
        self.out.join(&self.name)
    }

    /// Every cell, in the grid's order (the last key fastest), each checked
    /// as a config before anything runs.
    pub fn cells(&self) -> anyhow::Result<Vec<Cell>> {
        if self.name.is_empty()
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        {
            anyhow::bail!(
                "sweep name {:?} must be letters, digits, '-', '_' or '.'",
                self.name
            );
        }
        if self.steps == 0 {
            anyhow::bail!("sweep {}: steps must be at least 1", self.name);
        }
        self.slurm
            .validate()
            .map_err(|e| anyhow::anyhow!("sweep {}: {e}", self.name))?;
        let mut axes: Vec<(&str, &Vec<toml::Value>)> = Vec::new();
        for (k, v) in &self.grid {
            match v {
                toml::Value::Array(a) if !a.is_empty() => axes.push((k.as_str(), a)),
                _ => anyhow::bail!(
                    "sweep {}: grid.{k} must be a non-empty list of values",
                    self.name
                ),
            }
        }
        if axes.is_empty() {
            anyhow::bail!("sweep {}: the grid is empty", self.name);
        }
        for k in self.set.keys() {
            if self.grid.contains_key(k) {
                anyhow::bail!("sweep {}: {k} is both in grid and in set", self.name);
            }
        }
        let n: usize = axes.iter().map(|(_, v)| v.len()).product();
        let mut cells = Vec::with_capacity(n);
        for i in 0..n {
            // The i-th point of the product, the last axis fastest.
            let mut rest = i;
            let mut point = vec![None; axes.len()];
            for (a, (_, vals)) in axes.iter().enumerate().rev() {
                point[a] = Some(&vals[rest % vals.len()]);
                rest /= vals.len();
            }
            let point: Vec<(&str, &toml::Value)> = axes
                .iter()
                .zip(point)
                .map(|((k, _), v)| (*k, v.expect("every axis has a value")))
                .collect();
            cells.push(self.cell(&point)?);
        }
        let mut seen = std::collections::BTreeSet::new();
        for c in &cells {
            if !seen.insert(c.path.clone()) {
                anyhow::bail!(
                    "sweep {}: two cells would write {} (a grid key repeats a value)",
                    self.name,
                    c.path.display()
                );
            }
        }
        Ok(cells)
    }

    fn cell(&self, point: &[(&str, &toml::Value)]) -> anyhow::Result<Cell> {
        let mut overrides: Vec<String> = vec![format!("steps={}", self.steps)];
        for (k, v) in self.set.iter() {
            overrides.push(format!("{}={v}", config_key(k)));
        }
        for (k, v) in point {
            overrides.push(format!("{}={v}", config_key(k)));
        }
        let cfg = Config::from_user(None, &overrides)
            .and_then(|c| c.validate().map(|_| c))
            .map_err(|e| {
                let at: Vec<String> = point
                    .iter()
                    .map(|(k, v)| format!("{k}={}", component(v)))
                    .collect();
                anyhow::anyhow!("sweep {}, cell {}: {e}", self.name, at.join(" "))
            })?;
        // env/agent/the other keys/seed: the directories, then the file.
        let value_of = |k: &str| point.iter().find(|(p, _)| *p == k).map(|(_, v)| *v);
        let mut path = self.dir().join(&cfg.env.name).join(cfg.agent.as_str());
        for (k, v) in point {
            if !matches!(*k, "env" | "env.name" | "agent" | "seed") {
                path = path.join(format!("{k}={}", component(v)));
            }
        }
        let file = match value_of("seed") {
            Some(_) => format!("seed={}.mcap", cfg.seed),
            None => "run.mcap".to_string(),
        };
        let path = path.join(file);
        let card = self.cards.join(&self.name).join(
            path.strip_prefix(self.dir())
                .expect("a cell's path is under its sweep's")
                .with_extension(crate::card::EXTENSION),
        );
        Ok(Cell {
            path,
            card,
            overrides,
            threads: if cfg.schedule.parallel { 2 } else { 1 },
            config: cfg,
        })
    }
}

/// The state of the recording at `path`, checked against `steps`.
pub fn state_on_disk(path: &Path, steps: u64) -> State {
    if !path.exists() {
        return State::Pending;
    }
    match crate::recording::Recording::open(path) {
        // An interrupted run's file is intact but stops short.
        Ok(r) if r.truncated.is_none() && r.header.total_steps == steps => {
            match r.end().ok().flatten().map(|e| e.stop()) {
                Some(crate::pb::Stop::Interrupted) => State::Truncated,
                Some(crate::pb::Stop::Diverged) => State::Diverged,
                _ => State::Complete,
            }
        }
        _ => State::Truncated,
    }
}

/// How the config recorded at `path` differs from `cell`'s: the dotted keys
/// whose values differ, with both values; empty when they agree (or the
/// file cannot be read, which [`state_on_disk`] reports).
pub fn settings_differ(path: &Path, cell: &Cell) -> Vec<String> {
    let Ok(rec) = crate::recording::Recording::open(path) else {
        return Vec::new();
    };
    config_differs(&rec.header.config_toml, cell)
}

/// The state of a cell's card: `None` without one; `Complete` when it
/// opens (its messages are the ones it was made with) and was made with
/// the cell's settings, else `Stale` with why.
pub fn card_state(cell: &Cell) -> Option<(State, String)> {
    if !cell.card.exists() {
        return None;
    }
    Some(match crate::card::Card::open(&cell.card) {
        Err(e) => (State::Stale, format!("card refused: {e}")),
        Ok(c) => {
            let d = config_differs(&c.header.config_toml, cell);
            match d.is_empty() {
                true => (State::Complete, String::new()),
                false => (
                    State::Stale,
                    format!(
                        "its card {} was made with other settings ({}); remove it to run the cell again",
                        cell.card.display(),
                        d.join("; ")
                    ),
                ),
            }
        }
    })
}

/// Every card under `dir` that opens, with the config it was made with.
pub fn cards_under(dir: &Path) -> Vec<(PathBuf, Config)> {
    crate::recording::files_under(dir, &[crate::card::EXTENSION])
        .filter_map(|p| {
            let p = p.ok()?;
            let c = crate::card::Card::open(&p).ok()?;
            let cfg = c.config().ok()?;
            Some((p, cfg))
        })
        .collect()
}

/// Whether a run recorded with `recorded` is `cell`'s: the configs agree but
/// for how often the run snapshots itself ([`as_cell_compares`]).
pub fn has_settings(recorded: &Config, cell: &Cell) -> bool {
    as_cell_compares(recorded.clone(), cell) == cell.config
}

/// `recorded` as it is compared with `cell`'s config: with the cell's
/// snapshot interval, which changes only the snapshot channel, which
/// comparisons and cards skip.
fn as_cell_compares(mut recorded: Config, cell: &Cell) -> Config {
    recorded.recording.snapshot_every = cell.config.recording.snapshot_every;
    recorded
}

/// How a recorded config differs from `cell`'s (as [`settings_differ`]);
/// none where [`has_settings`].
pub fn config_differs(recorded_toml: &str, cell: &Cell) -> Vec<String> {
    let recorded = match Config::from_recorded_toml(recorded_toml) {
        Ok(c) => match as_cell_compares(c, cell) {
            c if c == cell.config => return Vec::new(),
            c => c,
        },
        Err(e) => return vec![format!("its config does not parse: {e}")],
    };
    recorded
        .differences(&cell.config)
        .into_iter()
        .map(|(k, a, b)| format!("{k} = {a} recorded, {b} in the spec"))
        .collect()
}

fn is_empty_path(p: &Path) -> bool {
    p.as_os_str().is_empty()
}

/// The manifest: the spec's cells, their commands and states.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    pub name: String,
    pub steps: u64,
    pub backend: String,
    pub cell: Vec<ManifestCell>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ManifestCell {
    pub path: PathBuf,
    /// Its result card (none in a manifest written before cards).
    #[serde(default, skip_serializing_if = "crate::sweep::is_empty_path")]
    pub card: PathBuf,
    pub command: String,
    pub state: State,
    /// The last line of the cell's log when it failed.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub error: String,
    /// Its Slurm array task (`JOB_TASK`) when the Slurm backend ran it last.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub slurm: String,
}

impl Manifest {
    pub fn path(dir: &Path) -> PathBuf {
        dir.join("manifest.toml")
    }

    pub fn write(&self, dir: &Path) -> anyhow::Result<()> {
        let text = toml::to_string(self).expect("a manifest serialises");
        let tmp = dir.join("manifest.toml.tmp");
        std::fs::write(&tmp, text)
            .and_then(|_| std::fs::rename(&tmp, Manifest::path(dir)))
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", Manifest::path(dir).display()))
    }

    pub fn read(dir: &Path) -> anyhow::Result<Manifest> {
        let p = Manifest::path(dir);
        let text = std::fs::read_to_string(&p)
            .map_err(|e| anyhow::anyhow!("no sweep at {}: {e}", p.display()))?;
        toml::from_str(&text)
            .map_err(|e| anyhow::anyhow!("{}: not a sweep manifest: {}", p.display(), e.message()))
    }

    /// The Slurm jobs its cells were last submitted in.
    pub fn slurm_jobs(&self) -> Vec<String> {
        let mut jobs: Vec<String> = self
            .cell
            .iter()
            .filter_map(|c| c.slurm.split_once('_').map(|(j, _)| j.to_string()))
            .collect();
        jobs.sort();
        jobs.dedup();
        jobs
    }

    /// Every cell's state now: its recording when complete, else what
    /// Slurm's queue says of its task (`queue`, from [`slurm::in_queue`]),
    /// else its exit file, else its recording. A local run's failure stays
    /// until a recording completes the cell.
    pub fn observe(&mut self, queue: &BTreeMap<String, State>) {
        for c in &mut self.cell {
            let mut disk = state_on_disk(&c.path, self.steps);
            // A cell done elsewhere: its card, without the recording.
            if disk != State::Complete
                && !is_empty_path(&c.card)
                && crate::card::Card::open(&c.card).is_ok()
            {
                disk = State::Complete;
            }
            let queued = queue.get(&c.slurm).copied();
            let exit = slurm::exit_code(&c.path);
            c.state = match (disk, queued, exit) {
                (State::Complete, _, _) => State::Complete,
                (State::Diverged, None, _) => State::Diverged,
                (_, Some(q), _) => q,
                // A task killed by a signal (time limit, pre-emption) is
                // truncated, not failed: run again, it may complete.
                (_, None, Some(code))
                    if !c.slurm.is_empty() && !matches!(code, 0 | 4) && code < 128 =>
                {
                    State::Failed
                }
                (_, None, _) if c.slurm.is_empty() && c.state == State::Failed => State::Failed,
                (d, None, _) => d,
            };
            match c.state {
                State::Diverged => {
                    c.error = crate::recording::Recording::open(&c.path)
                        .ok()
                        .and_then(|r| r.end().ok().flatten())
                        .map(|e| e.reason)
                        .unwrap_or_default();
                }
                State::Failed => {
                    if c.error.is_empty() || !c.slurm.is_empty() {
                        c.error = last_line(&c.path.with_extension("log"));
                    }
                }
                _ => c.error.clear(),
            }
        }
    }

    /// Counts of each state, in a fixed order.
    pub fn counts(&self) -> BTreeMap<&'static str, usize> {
        let mut m = BTreeMap::new();
        for c in &self.cell {
            *m.entry(c.state.name()).or_insert(0) += 1;
        }
        m
    }
}

/// The last non-empty line of a file (a failed cell's error).
pub fn last_line(path: &Path) -> String {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| {
            t.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(str::to_string)
        })
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> Spec {
        toml::from_str(text).unwrap()
    }

    /// The product of the grid, the last key fastest, each cell named after
    /// its point and carrying its overrides after the shared ones.
    #[test]
    fn cells_are_the_grids_product_named_after_their_point() {
        let s = spec(
            r#"
name = "t"
steps = 200
out = "o"
[grid]
beta = [-3.0, 8.0]
seed = [0, 1]
[set]
"recording.rollout_every" = 100
"#,
        );
        let cells = s.cells().unwrap();
        let paths: Vec<String> = cells.iter().map(|c| c.path.display().to_string()).collect();
        assert_eq!(
            paths,
            [
                "o/t/stochastic2d/rsvac-sac/beta=-3/seed=0.mcap",
                "o/t/stochastic2d/rsvac-sac/beta=-3/seed=1.mcap",
                "o/t/stochastic2d/rsvac-sac/beta=8/seed=0.mcap",
                "o/t/stochastic2d/rsvac-sac/beta=8/seed=1.mcap",
            ]
        );
        assert_eq!(
            cells[2].overrides,
            [
                "steps=200",
                "recording.rollout_every=100",
                "beta=8.0",
                "seed=0"
            ]
        );
        assert!(
            cells[2]
                .command()
                .starts_with("rsvac record --set steps=200 --set")
        );
    }

    /// Bad specs fail before anything runs, in one line naming the cell.
    #[test]
    fn bad_specs_are_refused_with_the_cell_named() {
        for (text, says) in [
            ("name = \"t\"\nsteps = 10\n[grid]\n", "the grid is empty"),
            (
                "name = \"t\"\nsteps = 10\n[grid]\nseed = []\n",
                "grid.seed must be a non-empty list",
            ),
            (
                "name = \"t\"\nsteps = 10\n[grid]\nbeta = [0.0]\n",
                "cell beta=0",
            ),
            (
                "name = \"t\"\nsteps = 10\n[grid]\n\"sac.nope\" = [1]\n",
                "sac.nope",
            ),
            (
                "name = \"a/b\"\nsteps = 10\n[grid]\nseed = [1]\n",
                "must be letters",
            ),
            (
                "name = \"t\"\nsteps = 10\n[grid]\nseed = [1, 1]\n",
                "two cells would write",
            ),
        ] {
            let e = spec(text).cells().unwrap_err().to_string();
            assert!(e.contains(says), "{text}: {e}");
            assert_eq!(e.lines().count(), 1, "{e}");
        }
    }
}
