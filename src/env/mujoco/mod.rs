//! The risky MuJoCo environments of §6.3 (cargo feature `mujoco`).
//!
//! Each is Gymnasium's v5 environment rebuilt on mujoco-rs, from Gymnasium's
//! own XML files (`env.mujoco.assets`, by default the Gymnasium that
//! `scripts/setup` installs) and the same MuJoCo 3.17.0 library, with the
//! x-position kept in the observation (`exclude_current_positions_from_observation=False`,
//! as the paper's agents see it). What Gymnasium does, and so what this does:
//! - `step(a)`: ctrl = a, not clipped (MuJoCo clamps it to ctrlrange; the
//!   control cost uses the raw a); `frame_skip` × mj_step, then
//!   mj_rnePostConstraint (Ant's contact forces need it).
//! - `reset()`: mj_resetData, then qpos = qpos0 + noise, qvel = noise, mj_forward.
//! - Episodes truncate at `env.max_episode_steps` (Gymnasium's TimeLimit: 1000).
//!
//! Gymnasium's actions are float32, and NumPy keeps the control cost
//! w·Σa² in float32 (with its pairwise summation order, [`np_sum`]); the
//! rewards here do the same, so they agree with Gymnasium's bit for bit.
//!
//! The risky variant (after Luo et al. 2024): on every step whose post-step x
//! lies in the environment's risky region ([`crate::config::RiskyConfig`]),
//! the reward gains ε ~ N(0, σ²) drawn from the environment's own stream.
//! σ = 0 gives the plain Gymnasium environment.

mod ant;
mod inverted_pendulum;
mod runner;
mod sim;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context as _;
use mujoco_rs::prelude::*;

use super::api::{Env, FieldProbe, Info, StepResult};
use super::risky::RiskyConfig;
use crate::config::Config;
use crate::pb::ExitRegion;
use crate::rng::Stream;
use crate::state::{Reader, Stateful, Writer};
pub use sim::Sim;
use sim::{Spec, Task, VelocityNoise};
pub use sim::{ctrl_cost, np_sum};

fn task(name: &str) -> Option<Box<dyn Task>> {
    Some(match name {
        "inverted-pendulum" => Box::new(inverted_pendulum::InvertedPendulum),
        "half-cheetah" => Box::new(runner::HALF_CHEETAH),
        "swimmer" => Box::new(runner::SWIMMER),
        "ant" => Box::new(ant::Ant),
        _ => return None,
    })
}

/// Where Gymnasium's XML files are: `configured`, or else where
/// `scripts/setup` links them.
pub fn assets_dir(configured: &str) -> PathBuf {
    if configured.is_empty() {
        PathBuf::from(env!("RSVAC_MUJOCO_ASSETS"))
    } else {
        PathBuf::from(configured)
    }
}

/// A risky Gymnasium MuJoCo environment.
pub struct MujocoEnv {
    task: Box<dyn Task>,
    sim: Sim,
    risky: RiskyConfig,
    rng: Stream,
    max_steps: u32,
    t: u32,
}

impl MujocoEnv {
    /// Environment `name` (one of [`crate::config::MUJOCO_ENVS`]), its XML
    /// read from `assets`.
    pub fn new(
        name: &str,
        assets: &Path,
        risky: RiskyConfig,
        max_steps: u32,
        rng: Stream,
    ) -> anyhow::Result<MujocoEnv> {
        let task = task(name).with_context(|| format!("{name:?} is not a MuJoCo environment"))?;
        let spec = task.spec();
        let path = assets.join(spec.xml);
        if !path.exists() {
            anyhow::bail!(
                "Gymnasium's MuJoCo model {} is missing: run scripts/setup (or set env.mujoco.assets)",
                path.display()
            );
        }
        let sim = Sim::load(&path, spec.frame_skip)?;
        // `env::Rescaled` maps [−1, 1] onto ±high: it needs symmetric boxes.
        if let Some(r) = sim.ctrl_range().iter().find(|r| r[0] != -r[1]) {
            anyhow::bail!("{}: asymmetric action range {r:?}", path.display());
        }
        Ok(MujocoEnv {
            task,
            sim,
            risky,
            rng,
            max_steps,
            t: 0,
        })
    }

    /// The environment `config.env.name`, as configured.
    pub fn from_config(config: &Config, rng: Stream) -> anyhow::Result<MujocoEnv> {
        let name = config.env.name.as_str();
        let risky = *config
            .env
            .mujoco
            .risky(name)
            .with_context(|| format!("{name:?} is not a MuJoCo environment"))?;
        let assets = assets_dir(&config.env.mujoco.assets);
        MujocoEnv::new(name, &assets, risky, config.env.max_episode_steps, rng)
    }

    /// The upper bounds of Gymnasium's action box (float32 of ctrlrange;
    /// every box here is symmetric).
    pub fn action_high(&self) -> Vec<f32> {
        self.sim.ctrl_range().iter().map(|r| r[1] as f32).collect()
    }

    /// Sets the physics state (Gymnasium's `set_state`) and returns the
    /// observation there: how a test starts both implementations from one state.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Vec<f64> {
        self.sim.set_state(qpos, qvel);
        self.task.obs(&self.sim)
    }

    pub fn sim(&self) -> &Sim {
        &self.sim
    }
}

/// The simulator's state, the episode's step count and the noise stream.
impl Stateful for MujocoEnv {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        w.part("sim", &self.sim)?;
        w.count("t", self.t as u64);
        w.part("rng", &self.rng)
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        r.part("sim", &mut self.sim)?;
        self.t = u32::try_from(r.count("t")?)
            .map_err(|_| anyhow::anyhow!("snapshot: the episode's step count is out of range"))?;
        r.part("rng", &mut self.rng)
    }
}

impl Env for MujocoEnv {
    fn obs_dim(&self) -> usize {
        self.task.obs(&self.sim).len()
    }

    fn action_dim(&self) -> usize {
        self.sim.ctrl_range().len()
    }

    fn reset(&mut self) -> Vec<f64> {
        self.sim.data.reset();
        let Spec {
            reset_noise: scale,
            velocity_noise: vel,
            ..
        } = self.task.spec();
        let qpos: Vec<f64> = self
            .sim
            .init_qpos
            .iter()
            .map(|&q| q + self.rng.uniform_f64(-scale, scale))
            .collect();
        let qvel: Vec<f64> = self
            .sim
            .init_qvel
            .iter()
            .map(|&v| {
                v + match vel {
                    VelocityNoise::Uniform => self.rng.uniform_f64(-scale, scale),
                    VelocityNoise::Normal => scale * self.rng.normal_f64(),
                }
            })
            .collect();
        self.t = 0;
        self.set_state(&qpos, &qvel)
    }

    fn step(&mut self, action: &[f32]) -> StepResult {
        let s = self.task.step(&mut self.sim, action);
        self.t += 1;
        let in_risky_region = self.risky.contains(s.x_position);
        let mut reward = s.reward;
        if in_risky_region && self.risky.noise_std > 0.0 {
            reward += self.risky.noise_std * self.rng.normal_f64();
        }
        StepResult {
            next_obs: self.task.obs(&self.sim),
            reward,
            terminated: s.terminated,
            truncated: !s.terminated && self.t >= self.max_steps,
            info: Info {
                x_position: s.x_position,
                in_risky_region,
                exit_region: ExitRegion::None,
            },
        }
    }

    fn is_terminal(&self, next_obs: &[f32]) -> bool {
        self.task.is_terminal(next_obs)
    }

    fn field_probe(&self, _grid: usize) -> Option<FieldProbe> {
        None
    }
}

/// A geom's shape, as MuJoCo's `geom_type` and `geom_size` give it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A plane's half extents in its local x and y (0: infinite in MuJoCo).
    Plane {
        half: [f64; 2],
    },
    Sphere {
        radius: f64,
    },
    /// Along the local z axis, centred on the geom's frame.
    Capsule {
        radius: f64,
        half_length: f64,
    },
    Cylinder {
        radius: f64,
        half_length: f64,
    },
    Ellipsoid {
        half: [f64; 3],
    },
    Box {
        half: [f64; 3],
    },
}

/// One geom of a model: its name, shape and colour.
#[derive(Debug, Clone, PartialEq)]
pub struct Geom {
    pub name: String,
    pub shape: Shape,
    pub rgba: [f32; 4],
}

/// A geom's pose in the world frame: its centre and its rotation matrix
/// (row-major, MuJoCo's `geom_xmat`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub pos: [f64; 3],
    pub mat: [f64; 9],
}

/// An environment's model for drawing: the geoms MuJoCo's forward kinematics
/// poses from a qpos (`mj_kinematics`; no dynamics are computed). Every
/// observation here starts with the full qpos (the x-position kept), so a
/// recorded observation poses the body.
pub struct Kinematics {
    data: MjData<Arc<MjModel>>,
    geoms: Vec<Geom>,
    /// Index of each drawable geom in the model (meshes and height fields
    /// are left out: none of the four tasks has one).
    ids: Vec<usize>,
}

impl Kinematics {
    /// The model of MuJoCo environment `name`, read from `assets`.
    pub fn new(name: &str, assets: &Path) -> anyhow::Result<Kinematics> {
        let task = task(name).with_context(|| format!("{name:?} is not a MuJoCo environment"))?;
        let path = assets.join(task.spec().xml);
        if !path.exists() {
            anyhow::bail!(
                "Gymnasium's MuJoCo model {} is missing: run scripts/setup (or set env.mujoco.assets)",
                path.display()
            );
        }
        let sim = Sim::load(&path, 1)?;
        let model = sim.data.model().clone();
        let (mut geoms, mut ids) = (Vec::new(), Vec::new());
        for (i, ((kind, size), rgba)) in model
            .geom_type()
            .iter()
            .zip(model.geom_size())
            .zip(model.geom_rgba())
            .enumerate()
        {
            let shape = match kind {
                MjtGeomBase::mjGEOM_PLANE => Shape::Plane {
                    half: [size[0], size[1]],
                },
                MjtGeomBase::mjGEOM_SPHERE => Shape::Sphere { radius: size[0] },
                MjtGeomBase::mjGEOM_CAPSULE => Shape::Capsule {
                    radius: size[0],
                    half_length: size[1],
                },
                MjtGeomBase::mjGEOM_CYLINDER => Shape::Cylinder {
                    radius: size[0],
                    half_length: size[1],
                },
                MjtGeomBase::mjGEOM_ELLIPSOID => Shape::Ellipsoid { half: *size },
                MjtGeomBase::mjGEOM_BOX => Shape::Box { half: *size },
                _ => continue,
            };
            // A material's colour replaces the geom's own, as MuJoCo renders it.
            let mat = model.geom_matid()[i];
            let rgba = match usize::try_from(mat) {
                Ok(m) => model.mat_rgba()[m],
                Err(_) => *rgba,
            };
            let name = model
                .id_to_name(MjtObjBase::mjOBJ_GEOM, i)
                .map(str::to_string)
                .unwrap_or_else(|| format!("geom{i}"));
            geoms.push(Geom { name, shape, rgba });
            ids.push(i);
        }
        Ok(Kinematics {
            data: sim.data,
            geoms,
            ids,
        })
    }

    /// The drawable geoms, in model order.
    pub fn geoms(&self) -> &[Geom] {
        &self.geoms
    }

    /// Length of the qpos that [`Kinematics::pose`] reads.
    pub fn nq(&self) -> usize {
        self.data.qpos().len()
    }

    /// Every drawable geom's pose at `qpos` (its first `nq` values are read;
    /// a shorter slice leaves the rest at the model's reference pose).
    pub fn pose(&mut self, qpos: &[f64]) -> Vec<Pose> {
        let n = self.nq().min(qpos.len());
        self.data.qpos_mut()[..n].copy_from_slice(&qpos[..n]);
        self.data.kinematics();
        let (xpos, xmat) = (self.data.geom_xpos(), self.data.geom_xmat());
        self.ids
            .iter()
            .map(|&i| Pose {
                pos: xpos[i],
                mat: xmat[i],
            })
            .collect()
    }
}
