//! Minari datasets (Farama's offline-RL format; the `minari` package 0.5,
//! its arrow storage): a risky-MuJoCo or 2D-world recording's training
//! episodes written as a dataset that `minari.load_dataset` opens, and a
//! dataset read back for offline retraining (docs/minari.md).
//!
//! A dataset `NAMESPACE/NAME-vN` under a datasets root (what
//! `MINARI_DATASETS_PATH` names) is the directory `ROOT/NAMESPACE/NAME-vN/data/`:
//! - `metadata.json`: the dataset's metadata, as Minari writes it (the
//!   spaces and the Gymnasium `EnvSpec` (none for the 2D world) as JSON
//!   strings, the counts, the id,
//!   the Minari version), with `rsvac` beside it: the source recording, its
//!   SHA-256, agent, β, seed, commit, config, and the risky region;
//! - `K/part-0.arrow` for each episode K: one Arrow IPC file of one record
//!   batch, T + 1 rows for T steps, as Minari's arrow storage writes it:
//!   `observations` (T + 1 rows, the last the final observation), `actions`,
//!   `rewards`, `terminations`, `truncations` (padded with a zero row, which
//!   Minari's reader drops), and `infos` (T + 1 rows: the reset's, then each
//!   step's): `x_position`, `in_risky_region` and, on the 2D world,
//!   `exit_region`;
//! - `K/metadata.json`: `{"id": K, "total_steps": T}`.
//!
//! Actions are the Gymnasium environment's: rsvac's agents act in
//! [−1, 1]^d (`crate::env::Rescaled`), so a recorded action a is written as
//! the f32 product a·high, what the environment was given.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, bail};
use arrow_array::{
    ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, RecordBatch,
    StructArray,
};
use arrow_schema::{DataType, Field, Schema};
use serde_json::json;
use sha2::{Digest as _, Sha256};

use crate::config::Config;
use crate::env::risky::{RiskyConfig, RiskySide};
use crate::pb;
use crate::recording::Recording;

/// The Minari release whose format this module writes (and whose
/// `supported_dataset_versions` a reader checks); scripts/setup installs it.
pub const MINARI_VERSION: &str = "0.5.3";

/// The Gymnasium environment an rsvac MuJoCo task is: v5, with the x
/// position kept in the observation (rsvac's tasks observe it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gymnasium {
    pub id: &'static str,
    pub entry_point: &'static str,
    pub reward_threshold: f64,
    /// `exclude_current_positions_from_observation = False` in its kwargs.
    pub keeps_position: bool,
    /// The upper bound of every coordinate of its (symmetric) action box,
    /// float32 of the model's ctrlrange; a test checks it, and the sizes,
    /// against MuJoCo's.
    pub action_high: f32,
    pub obs_dim: usize,
    pub action_dim: usize,
}

/// The Gymnasium counterpart of rsvac environment `name`, if it has one.
pub fn gymnasium(name: &str) -> Option<Gymnasium> {
    let g =
        |id, entry_point, reward_threshold, keeps_position, action_high, (obs_dim, action_dim)| {
            Gymnasium {
                id,
                entry_point,
                reward_threshold,
                keeps_position,
                action_high,
                obs_dim,
                action_dim,
            }
        };
    Some(match name {
        "inverted-pendulum" => g(
            "InvertedPendulum-v5",
            "gymnasium.envs.mujoco.inverted_pendulum_v5:InvertedPendulumEnv",
            950.0,
            false,
            3.0,
            (4, 1),
        ),
        "half-cheetah" => g(
            "HalfCheetah-v5",
            "gymnasium.envs.mujoco.half_cheetah_v5:HalfCheetahEnv",
            4800.0,
            true,
            1.0,
            (18, 6),
        ),
        "swimmer" => g(
            "Swimmer-v5",
            "gymnasium.envs.mujoco.swimmer_v5:SwimmerEnv",
            360.0,
            true,
            1.0,
            (10, 2),
        ),
        "ant" => g(
            "Ant-v5",
            "gymnasium.envs.mujoco.ant_v5:AntEnv",
            6000.0,
            true,
            1.0,
            (107, 8),
        ),
        _ => return None,
    })
}

/// What an export and a reading need of an rsvac environment: its sizes,
/// its action bound, its Gymnasium counterpart (the MuJoCo tasks) or none
/// (the 2D world, which Minari then knows by its spaces alone), and whether
/// its episodes end in exit regions (the 2D world's bands, walls and top).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Task {
    pub obs_dim: usize,
    pub action_dim: usize,
    pub action_high: f32,
    pub gym: Option<Gymnasium>,
    pub exits: bool,
}

/// The task of rsvac environment `name`, if it can be a Minari dataset.
pub fn task(name: &str) -> Option<Task> {
    match name {
        // The 2D world's action is a direction in [−1, 1]², as recorded.
        "stochastic2d" => Some(Task {
            obs_dim: 2,
            action_dim: 2,
            action_high: 1.0,
            gym: None,
            exits: true,
        }),
        _ => gymnasium(name).map(|g| Task {
            obs_dim: g.obs_dim,
            action_dim: g.action_dim,
            action_high: g.action_high,
            gym: Some(g),
            exits: false,
        }),
    }
}

/// Where a run's `in_risky_region` flag is set, from its config: a MuJoCo
/// task's region, or the 2D world's |x| ≥ 0.8·half width (its high band,
/// next to the side walls; `crate::env::stochastic2d`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Region {
    Mujoco(RiskyConfig),
    World2d { at_least: f64 },
}

impl Region {
    pub fn of(cfg: &Config) -> Option<Region> {
        match cfg.env.name.as_str() {
            "stochastic2d" => Some(Region::World2d {
                at_least: crate::env::stochastic2d::MEDIUM_FRACTION
                    * cfg.env.stochastic2d.half_width,
            }),
            name => cfg.env.mujoco.risky(name).map(|r| Region::Mujoco(*r)),
        }
    }

    pub fn contains(&self, x: f64) -> bool {
        match self {
            Region::Mujoco(r) => r.contains(x),
            Region::World2d { at_least } => x.abs() >= *at_least,
        }
    }

    /// As the metadata's `rsvac.risky_region` holds it.
    fn json(&self) -> serde_json::Value {
        match self {
            Region::Mujoco(r) => json!({
                "side": match r.side { RiskySide::Above => "above", RiskySide::Below => "below" },
                "threshold": r.threshold,
                "noise_std": r.noise_std,
            }),
            Region::World2d { at_least } => json!({"side": "abs_at_least", "threshold": at_least}),
        }
    }
}

/// An exit region as the infos' `exit_region` strings name it: `none`,
/// `low`, `medium`, `high`, `wall`, `top`.
pub fn exit_name(r: pb::ExitRegion) -> String {
    r.as_str_name()
        .trim_start_matches("EXIT_REGION_")
        .to_ascii_lowercase()
}

fn exit_of(name: &str) -> Option<pb::ExitRegion> {
    pb::ExitRegion::from_str_name(&format!("EXIT_REGION_{}", name.to_ascii_uppercase()))
}

/// Checks a Minari dataset id, `(namespace/)name(-vN)`, as Minari's
/// `DATASET_ID_RE` reads it: names of letters, digits, `-` and `_`, the
/// namespace possibly nested with `/`. A version is required here, so that
/// the id is one `minari.load_dataset` finds as given.
pub fn check_id(id: &str) -> anyhow::Result<()> {
    let word = |s: &str| {
        !s.is_empty()
            && s.chars()
                .all(|c| c == '-' || c == '_' || c.is_ascii_alphanumeric())
    };
    let (namespace, name) = match id.rsplit_once('/') {
        Some((ns, name)) => (Some(ns), name),
        None => (None, id),
    };
    let versioned = name.rsplit_once("-v").is_some_and(|(n, v)| {
        !n.is_empty() && !v.is_empty() && v.bytes().all(|b| b.is_ascii_digit())
    });
    if !versioned || !word(name) || namespace.is_some_and(|ns| !ns.split('/').all(word)) {
        bail!(
            "{id:?} is not a Minari dataset id: (namespace/)name-vN, of letters, digits, '-' and '_'"
        );
    }
    Ok(())
}

/// The default id of a recording's dataset:
/// `rsvac/ENV-AGENT[-betaB]-seedS-v0` (β for the agents that have one, its
/// `.` written `p`).
pub fn default_id(h: &pb::RunHeader) -> String {
    let beta = if h.agent.starts_with("rsvac") {
        format!("-beta{}", h.beta).replace('.', "p")
    } else {
        String::new()
    };
    format!("rsvac/{}-{}{beta}-seed{}-v0", h.env, h.agent, h.seed)
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Exported {
    /// The dataset's `data/` directory.
    pub data: PathBuf,
    pub episodes: usize,
    pub steps: usize,
    /// Training episodes left out: the run's last, unfinished one.
    pub unfinished: usize,
}

/// Writes the complete training episodes of `rec` (those numbered in
/// `episodes`, all by default) as Minari dataset `id` under the datasets
/// root `root`. Refuses a recording of a task that is neither a MuJoCo
/// task nor the 2D world (a tabular one),
/// a dataset that exists, and an empty selection.
pub fn export(
    rec: &Recording,
    root: &Path,
    id: &str,
    episodes: Option<std::ops::Range<u64>>,
) -> anyhow::Result<Exported> {
    check_id(id)?;
    let h = &rec.header;
    let path = rec.path.display();
    let Some(task) = task(&h.env) else {
        bail!(
            "{path}: a recording of {:?}; Minari export takes the MuJoCo tasks and the 2D world",
            h.env
        );
    };
    let cfg = Config::from_recorded_toml(&h.config_toml)
        .with_context(|| format!("{path}: its recorded config"))?;
    let region =
        Region::of(&cfg).with_context(|| format!("{path}: no risky region for {:?}", h.env))?;
    let (ds, da) = (h.obs_dim as usize, h.action_dim as usize);
    let transitions = rec.transitions()?;
    // The complete episodes, each its run of transitions.
    let mut split: Vec<&[pb::Transition]> = Vec::new();
    let mut start = 0;
    for (i, t) in transitions.iter().enumerate() {
        if t.obs.len() != ds || t.next_obs.len() != ds || t.action.len() != da {
            bail!(
                "{path}: the transition at step {} has {} observations and {} actions, the header {ds} and {da}",
                t.step,
                t.obs.len(),
                t.action.len()
            );
        }
        let first = &transitions[start];
        if t.episode != first.episode || t.t as usize != i - start {
            bail!(
                "{path}: the transition at step {} is step {} of episode {}, which does not follow step {} of episode {}",
                t.step,
                t.t,
                t.episode,
                i - start,
                first.episode
            );
        }
        if t.terminated || t.truncated {
            split.push(&transitions[start..=i]);
            start = i + 1;
        }
    }
    let unfinished = usize::from(start < transitions.len());
    if let Some(r) = &episodes {
        split.retain(|e| r.contains(&e[0].episode));
    }
    if split.is_empty() {
        bail!("{path}: no complete training episode to export (of those selected)");
    }

    let dataset = root.join(id);
    let data = dataset.join("data");
    if data.join("metadata.json").exists() {
        bail!(
            "{}: a dataset is already there; remove it or give another --id",
            data.display()
        );
    }
    std::fs::create_dir_all(&data).with_context(|| format!("creating {}", data.display()))?;
    if let Some((namespace, _)) = id.rsplit_once('/') {
        // Minari's namespace metadata (what `minari` writes for a new one).
        let ns = root.join(namespace).join("namespace_metadata.json");
        if !ns.exists() {
            write(&ns, b"{}")?;
        }
    }
    let mut steps = 0;
    for (k, e) in split.iter().enumerate() {
        let dir = data.join(k.to_string());
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let batch = episode_batch(e, ds, da, &task, &region)?;
        let file = dir.join("part-0.arrow");
        let out =
            std::fs::File::create(&file).with_context(|| format!("creating {}", file.display()))?;
        let mut w = arrow_ipc::writer::FileWriter::try_new(out, &batch.schema())
            .with_context(|| format!("writing {}", file.display()))?;
        w.write(&batch)
            .and_then(|()| w.finish())
            .with_context(|| format!("writing {}", file.display()))?;
        let meta = json!({"id": k, "total_steps": e.len()});
        write(&dir.join("metadata.json"), meta.to_string().as_bytes())?;
        steps += e.len();
    }
    let meta = dataset_metadata(rec, &cfg, &task, &region, id, split.len(), steps, &data)?;
    write(&data.join("metadata.json"), meta.as_bytes())?;
    Ok(Exported {
        data,
        episodes: split.len(),
        steps,
        unfinished,
    })
}

fn write(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// One episode's record batch: T + 1 rows (module docs).
fn episode_batch(
    e: &[pb::Transition],
    ds: usize,
    da: usize,
    task: &Task,
    region: &Region,
) -> anyhow::Result<RecordBatch> {
    let high = task.action_high;
    let n = e.len();
    let mut obs: Vec<f64> = Vec::with_capacity((n + 1) * ds);
    obs.extend_from_slice(&e[0].obs);
    let mut actions: Vec<f32> = Vec::with_capacity((n + 1) * da);
    let (mut rewards, mut terms, mut truncs) = (
        Vec::with_capacity(n + 1),
        Vec::with_capacity(n + 1),
        Vec::with_capacity(n + 1),
    );
    // The reset's info: where the episode starts (x is the observation's
    // first coordinate in every task here) and whether that is in the region.
    let x0 = e[0].obs[0];
    let (mut xs, mut inside) = (vec![x0], vec![region.contains(x0)]);
    let mut exits = vec![exit_name(pb::ExitRegion::None)];
    for t in e {
        obs.extend_from_slice(&t.next_obs);
        actions.extend(t.action.iter().map(|a| a * high));
        rewards.push(t.reward);
        terms.push(t.terminated);
        truncs.push(t.truncated);
        let info = t.info.as_ref();
        xs.push(info.map_or(0.0, |i| i.x_position));
        inside.push(info.is_some_and(|i| i.in_risky_region));
        exits.push(exit_name(
            info.map_or(pb::ExitRegion::None, |i| i.exit_region()),
        ));
    }
    actions.extend(std::iter::repeat_n(0.0, da));
    rewards.push(0.0);
    terms.push(false);
    truncs.push(false);

    let list = |values: ArrayRef, item: DataType, dim: usize| -> anyhow::Result<ArrayRef> {
        let field = Arc::new(Field::new("item", item, true));
        Ok(Arc::new(FixedSizeListArray::try_new(
            field,
            i32::try_from(dim)?,
            values,
            None,
        )?))
    };
    let mut infos = vec![
        (
            Arc::new(Field::new("x_position", DataType::Float64, true)),
            Arc::new(Float64Array::from(xs)) as ArrayRef,
        ),
        (
            Arc::new(Field::new("in_risky_region", DataType::Boolean, true)),
            Arc::new(BooleanArray::from(inside)) as ArrayRef,
        ),
    ];
    if task.exits {
        infos.push((
            Arc::new(Field::new("exit_region", DataType::Utf8, true)),
            Arc::new(arrow_array::StringArray::from(exits)) as ArrayRef,
        ));
    }
    let infos = StructArray::from(infos);
    let columns: Vec<(&str, ArrayRef)> = vec![
        (
            "observations",
            list(Arc::new(Float64Array::from(obs)), DataType::Float64, ds)?,
        ),
        (
            "actions",
            list(Arc::new(Float32Array::from(actions)), DataType::Float32, da)?,
        ),
        ("rewards", Arc::new(Float64Array::from(rewards))),
        ("terminations", Arc::new(BooleanArray::from(terms))),
        ("truncations", Arc::new(BooleanArray::from(truncs))),
        ("infos", Arc::new(infos)),
    ];
    let schema = Schema::new(
        columns
            .iter()
            .map(|(name, a)| Field::new(*name, a.data_type().clone(), true))
            .collect::<Vec<_>>(),
    );
    Ok(RecordBatch::try_new(
        Arc::new(schema),
        columns.into_iter().map(|(_, a)| a).collect(),
    )?)
}

/// A Gymnasium `Box` as Minari's `serialize_space` writes it (Python's JSON,
/// which spells infinities `Infinity`).
fn box_space(dtype: &str, low: &[f64], high: &[f64]) -> String {
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| match *x {
                x if x == f64::INFINITY => "Infinity".to_string(),
                x if x == f64::NEG_INFINITY => "-Infinity".to_string(),
                x => format!("{x:?}"),
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    format!(
        "{{\"type\": \"Box\", \"dtype\": \"{dtype}\", \"shape\": [{}], \"low\": [{}], \"high\": [{}]}}",
        low.len(),
        list(low),
        list(high)
    )
}

#[allow(clippy::too_many_arguments)]
fn dataset_metadata(
    rec: &Recording,
    cfg: &Config,
    task: &Task,
    region: &Region,
    id: &str,
    episodes: usize,
    steps: usize,
    data: &Path,
) -> anyhow::Result<String> {
    let h = &rec.header;
    let (ds, da) = (h.obs_dim as usize, h.action_dim as usize);
    let env_spec = task.gym.map(|gym| {
        let kwargs = if gym.keeps_position {
            json!({"exclude_current_positions_from_observation": false})
        } else {
            json!({})
        };
        json!({
            "id": gym.id,
            "entry_point": gym.entry_point,
            "reward_threshold": gym.reward_threshold,
            "nondeterministic": false,
            "max_episode_steps": cfg.env.max_episode_steps,
            "order_enforce": true,
            "disable_env_checker": false,
            "kwargs": kwargs,
            "additional_wrappers": [],
            "vector_entry_point": null,
        })
    });
    let high = f64::from(task.action_high);
    let run = format!(
        "an rsvac run ({}, β = {}, seed {}, {} steps)",
        h.agent, h.beta, h.seed, h.total_steps
    );
    let source = format!(
        "The recording {} (sha256 {}) holds the run.",
        rec.path.display(),
        rec.sha256
    );
    let description = match (task.gym, region) {
        (Some(gym), Region::Mujoco(r)) => format!(
            "The training episodes of {run} on Gymnasium's {} with N(0, {}²) noise on the reward of every step where x {} {} (the risky region of §6.3). infos: x_position and in_risky_region, the reset's first, then each step's. {source}",
            gym.id,
            r.noise_std,
            if r.side == RiskySide::Above { ">" } else { "<" },
            r.threshold
        ),
        (_, Region::World2d { at_least }) => format!(
            "The training episodes of {run} on the stochastic 2D world of §6.2 (rsvac's; no Gymnasium counterpart): start near (0, 0) in the square |x|, |y| <= {}, move by a unit direction plus N(0, {}² I) noise, leave through the bottom for (100/7)|x|, the sides or the top for -100. infos: x_position, in_risky_region (|x| >= {at_least}) and exit_region (none, low, medium, high, wall, top), the reset's first, then each step's. {source}",
            cfg.env.stochastic2d.half_width, cfg.env.stochastic2d.noise_std
        ),
        (None, Region::Mujoco(_)) => unreachable!("every MuJoCo task has a Gymnasium counterpart"),
    };
    // Minari's `dataset_size`: the MB of the files under data/, to 0.1.
    let size: u64 = walkdir::WalkDir::new(data)
        .into_iter()
        .filter_map(Result::ok)
        .filter_map(|e| e.metadata().ok())
        .filter(|m| m.is_file())
        .map(|m| m.len())
        .sum();
    let mut meta = json!({
        "total_episodes": episodes,
        "total_steps": steps,
        "data_format": "arrow",
        "observation_space": box_space("float64", &vec![f64::NEG_INFINITY; ds], &vec![f64::INFINITY; ds]),
        "action_space": box_space("float32", &vec![-high; da], &vec![high; da]),
        "dataset_size": (size as f64 / 1e5).round() / 10.0,
        "dataset_id": id,
        "minari_version": MINARI_VERSION,
        "algorithm_name": h.agent,
        "author": ["rsvac"],
        "code_permalink": format!("rsvac {} (commit {})", h.crate_version, h.git_commit),
        "description": description,
        "rsvac": {
            "source": rec.path.display().to_string(),
            "source_sha256": rec.sha256,
            "git_commit": h.git_commit,
            "agent": h.agent,
            "beta": h.beta,
            "seed": h.seed,
            "steps": h.total_steps,
            "env": h.env,
            "risky_region": region.json(),
            "config_toml": h.config_toml,
        },
    });
    if let Some(spec) = env_spec {
        meta["env_spec"] = json!(spec.to_string());
        meta["requirements"] = json!(["gymnasium[mujoco]==1.4.0", "mujoco==3.17.0"]);
    }
    Ok(meta.to_string())
}

/// A Minari dataset read back (arrow storage): its episodes as rows, before
/// they are transitions of a config's task ([`Dataset::transitions`]).
#[derive(Debug, Clone)]
pub struct Dataset {
    /// The dataset's `data/` directory.
    pub data: PathBuf,
    pub id: String,
    /// The rsvac environment its Gymnasium `env_spec` is.
    pub env: String,
    /// SHA-256 over its metadata.json and every episode's files, in order
    /// (each as its path under data/, its length and its bytes).
    pub sha256: String,
    pub episodes: Vec<Rows>,
}

/// One episode as Minari stores it, the padding row dropped: T steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Rows {
    /// T + 1 observations of `obs_dim` values, row-major.
    pub observations: Vec<f64>,
    /// T actions of `action_dim` values, in the Gymnasium environment's box.
    pub actions: Vec<f32>,
    pub rewards: Vec<f64>,
    pub terminations: Vec<bool>,
    pub truncations: Vec<bool>,
    /// infos' `x_position` and `in_risky_region`, T + 1 rows (the reset's
    /// first), where the dataset has them.
    pub x_position: Option<Vec<f64>>,
    pub in_risky_region: Option<Vec<bool>>,
    /// infos' `exit_region` (the 2D world's), T + 1 rows.
    pub exit_region: Option<Vec<pb::ExitRegion>>,
}

/// The most episodes a dataset may declare: far more than any here, and a
/// bound on what a damaged `total_episodes` makes us look for.
const MAX_EPISODES: u64 = 10_000_000;

impl Dataset {
    /// Reads the dataset at `path`: its directory (holding `data/`) or its
    /// `data/` directory. Everything a damaged or foreign dataset can be is
    /// an error naming the file: not a Minari dataset, another storage
    /// format, an environment rsvac has not, an observation or action shape
    /// that is not the task's, a file cut short.
    pub fn read(path: &Path) -> anyhow::Result<Dataset> {
        let data = if path.join("data").join("metadata.json").is_file() {
            path.join("data")
        } else {
            path.to_path_buf()
        };
        let meta_path = data.join("metadata.json");
        let meta_bytes = std::fs::read(&meta_path).map_err(|e| {
            anyhow::anyhow!(
                "{}: not a Minari dataset (no data/metadata.json: {e})",
                path.display()
            )
        })?;
        let bad = |what: String| anyhow::anyhow!("{}: {what}", meta_path.display());
        let meta: serde_json::Value = serde_json::from_slice(&meta_bytes)
            .map_err(|e| bad(format!("not the JSON of a Minari dataset's metadata: {e}")))?;
        let text = |key: &str| {
            meta.get(key)
                .and_then(|v| v.as_str())
                .ok_or_else(|| bad(format!("no {key:?} string")))
        };
        let format = text("data_format")?;
        if format != "arrow" {
            anyhow::bail!(
                "{}: data_format {format:?}: rsvac reads Minari's arrow storage only",
                meta_path.display()
            );
        }
        let id = text("dataset_id")?.to_string();
        // A MuJoCo task by its Gymnasium env_spec; the 2D world, which has
        // none, by the `rsvac` metadata an export of it carries.
        let (env, task) = if meta.get("env_spec").is_none()
            && meta.pointer("/rsvac/env").and_then(|v| v.as_str()) == Some("stochastic2d")
        {
            (
                "stochastic2d",
                task("stochastic2d").expect("the 2D world is a task"),
            )
        } else {
            let spec: serde_json::Value = serde_json::from_str(text("env_spec")?)
                .map_err(|e| bad(format!("env_spec is not JSON: {e}")))?;
            let gym_id = spec.get("id").and_then(|v| v.as_str()).unwrap_or("");
            let Some((env, gym)) = crate::config::MUJOCO_ENVS
                .iter()
                .find_map(|n| gymnasium(n).filter(|g| g.id == gym_id).map(|g| (*n, g)))
            else {
                anyhow::bail!(
                    "{}: env_spec {gym_id:?}: rsvac's tasks are {} (and its 2D world, exported by rsvac)",
                    meta_path.display(),
                    crate::config::MUJOCO_ENVS
                        .iter()
                        .filter_map(|n| gymnasium(n).map(|g| g.id))
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            };
            let kept = spec
                .pointer("/kwargs/exclude_current_positions_from_observation")
                .and_then(|v| v.as_bool())
                .map(|exclude| !exclude);
            if gym.keeps_position && kept != Some(true) {
                anyhow::bail!(
                    "{}: {gym_id} without exclude_current_positions_from_observation=False: rsvac's {env} observes x ({} values)",
                    meta_path.display(),
                    gym.obs_dim
                );
            }
            (env, task(env).expect("a MuJoCo task"))
        };
        let space = |key: &str, want: usize| -> anyhow::Result<()> {
            // Python's JSON spells infinite bounds `Infinity`; only the shape is read.
            let s = text(key)?
                .replace("-Infinity", "null")
                .replace("Infinity", "null");
            let v: serde_json::Value =
                serde_json::from_str(&s).map_err(|e| bad(format!("{key} is not JSON: {e}")))?;
            let shape: Vec<u64> = v
                .get("shape")
                .and_then(|s| s.as_array())
                .map(|a| a.iter().filter_map(|x| x.as_u64()).collect())
                .unwrap_or_default();
            if v.get("type").and_then(|t| t.as_str()) != Some("Box") || shape != [want as u64] {
                anyhow::bail!(
                    "{}: {key} {}: rsvac's {env} needs a Box of shape [{want}]",
                    meta_path.display(),
                    text(key)?
                );
            }
            Ok(())
        };
        space("observation_space", task.obs_dim)?;
        space("action_space", task.action_dim)?;
        let total = meta
            .get("total_episodes")
            .and_then(|v| v.as_u64())
            .filter(|&n| (1..=MAX_EPISODES).contains(&n))
            .ok_or_else(|| bad("no total_episodes between 1 and 10⁷".into()))?;

        let mut digest = Sha256::new();
        digest.update(b"metadata.json");
        digest.update((meta_bytes.len() as u64).to_le_bytes());
        digest.update(&meta_bytes);
        let mut episodes = Vec::with_capacity(total.min(100_000) as usize);
        for k in 0..total {
            let dir = data.join(k.to_string());
            let files = episode_files(&dir)?;
            let mut batches = Vec::new();
            for f in &files {
                let bytes = std::fs::read(f).with_context(|| format!("reading {}", f.display()))?;
                let rel = f
                    .strip_prefix(&data)
                    .unwrap_or(f)
                    .to_string_lossy()
                    .into_owned();
                digest.update(rel.as_bytes());
                digest.update((bytes.len() as u64).to_le_bytes());
                digest.update(&bytes);
                if f.extension().is_some_and(|e| e == "arrow") {
                    batches.extend(
                        read_arrow(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", f.display()))?,
                    );
                }
            }
            let rows = rows(&batches, task.obs_dim, task.action_dim)
                .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
            episodes.push(rows);
        }
        Ok(Dataset {
            data,
            id,
            env: env.to_string(),
            sha256: hex::encode(digest.finalize()),
            episodes,
        })
    }

    /// Every step as the transition a recording would hold: global steps
    /// and episodes numbered from 0, actions mapped back into the agent's
    /// [−1, 1]^d (a/high in f32), x from the infos or else the next
    /// observation's first coordinate, the region flag from the infos or
    /// else `region` at that x, the exit region from the infos or else
    /// none. An episode that ends in neither a termination nor a
    /// truncation (the data stops there) is truncated at its last step.
    pub fn transitions(&self, region: &Region) -> Vec<pb::Transition> {
        let task = task(&self.env).expect("read() found the task");
        let (ds, da) = (task.obs_dim, task.action_dim);
        let mut out = Vec::new();
        for (k, e) in self.episodes.iter().enumerate() {
            let n = e.rewards.len();
            for t in 0..n {
                let next_obs = e.observations[(t + 1) * ds..(t + 2) * ds].to_vec();
                let x = e.x_position.as_ref().map_or(next_obs[0], |x| x[t + 1]);
                let in_risky_region = e
                    .in_risky_region
                    .as_ref()
                    .map_or_else(|| region.contains(x), |r| r[t + 1]);
                let exit = e
                    .exit_region
                    .as_ref()
                    .map_or(pb::ExitRegion::None, |r| r[t + 1]);
                out.push(pb::Transition {
                    step: out.len() as u64,
                    episode: k as u64,
                    t: t as u32,
                    obs: e.observations[t * ds..(t + 1) * ds].to_vec(),
                    action: e.actions[t * da..(t + 1) * da]
                        .iter()
                        .map(|a| a / task.action_high)
                        .collect(),
                    reward: e.rewards[t],
                    next_obs,
                    terminated: e.terminations[t],
                    truncated: e.truncations[t] || (t + 1 == n && !e.terminations[t]),
                    info: Some(pb::Info {
                        x_position: x,
                        in_risky_region,
                        exit_region: exit as i32,
                    }),
                });
            }
        }
        out
    }
}

/// The files of episode directory `dir` that Minari's arrow storage reads
/// (all but `metadata.json` and names starting with `_` or `.`), sorted.
fn episode_files(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}: an episode's directory", dir.display()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            p.is_file()
                && name != "metadata.json"
                && !name.starts_with('_')
                && !name.starts_with('.')
        })
        .collect();
    files.sort();
    if !files
        .iter()
        .any(|f| f.extension().is_some_and(|e| e == "arrow"))
    {
        anyhow::bail!("{}: no .arrow file", dir.display());
    }
    Ok(files)
}

/// The record batches of an Arrow IPC file held in `bytes`. arrow's reader
/// trusts the footer's block offsets and lengths (it allocates what they
/// say and slices without checks), so they are checked against the file
/// first; a panic inside it is caught as an error, never a crash.
fn read_arrow(bytes: &[u8]) -> anyhow::Result<Vec<RecordBatch>> {
    const MAGIC: &[u8] = b"ARROW1";
    let n = bytes.len();
    if n < 2 * MAGIC.len() + 4 + 2 || !bytes.starts_with(MAGIC) || !bytes.ends_with(MAGIC) {
        anyhow::bail!("not an Arrow IPC file (or cut short)");
    }
    let footer_len = i32::from_le_bytes(bytes[n - 10..n - 6].try_into().expect("4 bytes"));
    let footer_start = usize::try_from(footer_len)
        .ok()
        .and_then(|l| (n - 10).checked_sub(l))
        .filter(|&s| s >= 8)
        .ok_or_else(|| anyhow::anyhow!("its footer length {footer_len} does not fit the file"))?;
    let footer = arrow_ipc::root_as_footer(&bytes[footer_start..n - 10])
        .map_err(|e| anyhow::anyhow!("its footer is damaged: {e}"))?;
    if footer.schema().is_none() {
        anyhow::bail!("its footer has no schema");
    }
    let blocks = footer.recordBatches().into_iter().flatten();
    let dictionaries = footer.dictionaries().into_iter().flatten();
    for b in blocks.chain(dictionaries) {
        let (offset, meta, body) = (b.offset(), i64::from(b.metaDataLength()), b.bodyLength());
        let fits = offset >= 8
            && meta >= 8
            && body >= 0
            && offset
                .checked_add(meta)
                .and_then(|e| e.checked_add(body))
                .is_some_and(|end| end <= footer_start as i64);
        if !fits {
            anyhow::bail!("a block (offset {offset}, {meta} + {body} bytes) lies outside the file");
        }
    }
    let read = || -> Result<Vec<RecordBatch>, arrow_schema::ArrowError> {
        arrow_ipc::reader::FileReader::try_new(std::io::Cursor::new(bytes), None)?.collect()
    };
    match quietly(read) {
        Ok(Ok(batches)) => Ok(batches),
        Ok(Err(e)) => anyhow::bail!("{e}"),
        Err(why) => anyhow::bail!("{CAUGHT}: {why}"),
    }
}

/// What `rsvac fuzz` runs on one damaged episode file (an episode of
/// InvertedPendulum): the reader and the rows. Returns the message of a
/// panic inside arrow's reader that [`read_arrow`] caught (the user got
/// it as one line), which the fuzzer counts apart.
pub fn exercise(bytes: &[u8]) -> Option<String> {
    match read_arrow(bytes) {
        Ok(batches) => {
            let _ = rows(&batches, 4, 1);
            None
        }
        Err(e) => Some(e.to_string()).filter(|m| m.starts_with(CAUGHT)),
    }
}

/// What arrow's reader raised when it panicked, as an error: runs `f` with
/// the panic hook silenced on this thread (one line for the user, not a
/// panic's report), the hook as it was for every other panic.
pub const CAUGHT: &str = "arrow's reader failed on it";

fn quietly<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    use std::cell::Cell;
    use std::panic::{AssertUnwindSafe, catch_unwind};
    thread_local!(static QUIET: Cell<bool> = const { Cell::new(false) });
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !QUIET.with(Cell::get) {
                previous(info)
            }
        }));
    });
    QUIET.with(|q| q.set(true));
    let r = catch_unwind(AssertUnwindSafe(f));
    QUIET.with(|q| q.set(false));
    r.map_err(|p| {
        p.downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic".into())
    })
}

/// One episode's rows from its record batches (module docs: T + 1 rows).
fn rows(batches: &[RecordBatch], ds: usize, da: usize) -> Result<Rows, String> {
    use arrow_array::Array as _;
    use arrow_array::cast::AsArray as _;
    use arrow_array::types::{Float32Type, Float64Type, Int64Type};
    let column = |name: &str| -> Result<Vec<ArrayRef>, String> {
        batches
            .iter()
            .map(|b| {
                b.column_by_name(name)
                    .cloned()
                    .ok_or(format!("no {name:?} column"))
            })
            .collect()
    };
    let floats = |a: &ArrayRef, what: &str| -> Result<Vec<f64>, String> {
        if a.null_count() > 0 {
            return Err(format!("{what} has nulls"));
        }
        match a.data_type() {
            DataType::Float64 => Ok(a.as_primitive::<Float64Type>().values().to_vec()),
            DataType::Float32 => Ok(a
                .as_primitive::<Float32Type>()
                .values()
                .iter()
                .map(|&x| f64::from(x))
                .collect()),
            DataType::Int64 => Ok(a
                .as_primitive::<Int64Type>()
                .values()
                .iter()
                .map(|&x| x as f64)
                .collect()),
            t => Err(format!("{what} is {t}, not numbers")),
        }
    };
    let lists = |name: &str, dim: usize| -> Result<Vec<f64>, String> {
        let mut out = Vec::new();
        for a in column(name)? {
            let Some(l) = a.as_fixed_size_list_opt() else {
                return Err(format!(
                    "{name:?} is {}, not fixed-size lists",
                    a.data_type()
                ));
            };
            if l.value_length() as usize != dim {
                return Err(format!(
                    "{name:?} has {} values a row; the task has {dim}",
                    l.value_length()
                ));
            }
            if l.values().len() < l.len() * dim {
                return Err(format!("{name:?} holds fewer values than its rows"));
            }
            let values = l.values().slice(0, l.len() * dim);
            out.extend(floats(&values, name)?);
        }
        Ok(out)
    };
    let bools = |a: &ArrayRef, what: &str| -> Result<Vec<bool>, String> {
        match a.as_boolean_opt() {
            Some(b) if b.null_count() == 0 => Ok(b.values().iter().collect()),
            _ => Err(format!(
                "{what} is {}, not booleans without nulls",
                a.data_type()
            )),
        }
    };
    let observations = lists("observations", ds)?;
    let actions = lists("actions", da)?;
    let rewards = column("rewards")?
        .iter()
        .map(|a| floats(a, "rewards"))
        .collect::<Result<Vec<_>, _>>()?
        .concat();
    let flags = |name: &str| -> Result<Vec<bool>, String> {
        column(name)?
            .iter()
            .map(|a| bools(a, name))
            .collect::<Result<Vec<_>, _>>()
            .map(|v| v.concat())
    };
    let (terminations, truncations) = (flags("terminations")?, flags("truncations")?);
    let rows = observations.len() / ds;
    if rows < 2 {
        return Err("an episode of no steps".into());
    }
    let n = rows - 1;
    if actions.len() != rows * da
        || rewards.len() != rows
        || terminations.len() != rows
        || truncations.len() != rows
    {
        return Err(format!(
            "columns of different lengths: {rows} observations, {} actions, {} rewards, {} terminations, {} truncations",
            actions.len() / da,
            rewards.len(),
            terminations.len(),
            truncations.len()
        ));
    }
    let mut x_position = None;
    let mut in_risky_region = None;
    let mut exit_region = None;
    if batches.iter().all(|b| b.column_by_name("infos").is_some()) {
        let (mut xs, mut flags, mut exits) = (Some(Vec::new()), Some(Vec::new()), Some(Vec::new()));
        for a in column("infos")? {
            let Some(s) = a.as_struct_opt() else {
                return Err(format!("\"infos\" is {}, not a struct", a.data_type()));
            };
            match (s.column_by_name("x_position"), xs.as_mut()) {
                (Some(x), Some(v)) => v.extend(floats(x, "infos.x_position")?),
                _ => xs = None,
            }
            match (s.column_by_name("in_risky_region"), flags.as_mut()) {
                (Some(r), Some(v)) => v.extend(bools(r, "infos.in_risky_region")?),
                _ => flags = None,
            }
            match (s.column_by_name("exit_region"), exits.as_mut()) {
                (Some(r), Some(v)) => {
                    let Some(names) = r.as_string_opt::<i32>().filter(|n| n.null_count() == 0)
                    else {
                        return Err(format!(
                            "infos.exit_region is {}, not strings",
                            r.data_type()
                        ));
                    };
                    for n in names.iter().flatten() {
                        v.push(
                            exit_of(n)
                                .ok_or(format!("infos.exit_region {n:?} is not an exit region"))?,
                        );
                    }
                }
                _ => exits = None,
            }
        }
        x_position = xs.filter(|v| v.len() == rows);
        in_risky_region = flags.filter(|v| v.len() == rows);
        exit_region = exits.filter(|v| v.len() == rows);
    }
    let actions: Vec<f32> = actions[..n * da].iter().map(|&a| a as f32).collect();
    Ok(Rows {
        observations,
        actions,
        rewards: rewards[..n].to_vec(),
        terminations: terminations[..n].to_vec(),
        truncations: truncations[..n].to_vec(),
        x_position,
        in_risky_region,
        exit_region,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dataset_ids_are_checked_as_minari_parses_them() {
        for ok in [
            "rsvac/half-cheetah-td3-seed1-v0",
            "x-v12",
            "a/b_c/d-e-v3",
            "rsvac/ip-beta-0p5-v0",
        ] {
            assert!(check_id(ok).is_ok(), "{ok}");
        }
        for bad in [
            "x", "x-v", "-v0", "a b-v0", "/x-v0", "a//b-v0", "a/-v0", "x.y-v0", "x-v1a",
        ] {
            assert!(check_id(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_default_id_names_the_run_and_is_a_valid_id() {
        let h = pb::RunHeader {
            env: "half-cheetah".into(),
            agent: "rsvac-sac".into(),
            seed: 3,
            beta: -0.5,
            ..Default::default()
        };
        assert_eq!(
            default_id(&h),
            "rsvac/half-cheetah-rsvac-sac-beta-0p5-seed3-v0"
        );
        check_id(&default_id(&h)).unwrap();
        let h = pb::RunHeader {
            agent: "td3".into(),
            ..h
        };
        assert_eq!(default_id(&h), "rsvac/half-cheetah-td3-seed3-v0");
    }

    #[test]
    fn python_json_spells_infinite_bounds_infinity() {
        assert_eq!(
            box_space("float32", &[-3.0], &[3.0]),
            r#"{"type": "Box", "dtype": "float32", "shape": [1], "low": [-3.0], "high": [3.0]}"#
        );
        assert!(
            box_space("float64", &[f64::NEG_INFINITY; 2], &[f64::INFINITY; 2])
                .contains(r#""low": [-Infinity, -Infinity], "high": [Infinity, Infinity]"#)
        );
    }
}
