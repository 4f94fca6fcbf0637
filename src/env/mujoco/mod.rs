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

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context as _;
use mujoco_rs::prelude::*;

use super::{Env, FieldProbe, Info, StepResult};
use crate::config::{Config, RiskyConfig};
use crate::pb::ExitRegion;
use crate::rng::Stream;

/// A MuJoCo model and its state, stepped as Gymnasium's `MujocoEnv` does.
pub struct Sim {
    data: MjData<Arc<MjModel>>,
    frame_skip: usize,
    init_qpos: Vec<f64>,
    init_qvel: Vec<f64>,
}

/// MuJoCo's default log handler also appends every warning to
/// `MUJOCO_LOG.TXT` in the working directory (HalfCheetah's XML draws a
/// deprecation warning on every load); keep the console line, drop the file.
fn quiet_log_file() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        use mujoco_rs::wrappers::mj_logging::{log_config, set_log_config};
        // SAFETY: every use of MuJoCo in rsvac starts with `Sim::load`, which
        // passes through here first; `call_once` holds back other threads
        // until this has run, so none uses MuJoCo meanwhile.
        unsafe { set_log_config(log_config().with_logto_file(false)) };
    });
}

impl Sim {
    fn load(path: &Path, frame_skip: usize) -> anyhow::Result<Sim> {
        quiet_log_file();
        let model = MjModel::from_xml(path)
            .map_err(|e| anyhow::anyhow!("cannot load MuJoCo model {}: {e}", path.display()))?;
        let model = Arc::new(model);
        let data = MjData::new(model.clone());
        let init_qpos = data.qpos().to_vec();
        let init_qvel = data.qvel().to_vec();
        Ok(Sim {
            data,
            frame_skip,
            init_qpos,
            init_qvel,
        })
    }

    /// Control timestep: opt.timestep × frame_skip.
    pub fn dt(&self) -> f64 {
        self.data.model().opt().timestep * self.frame_skip as f64
    }

    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// Position of body `id`'s frame.
    pub fn body_xpos(&self, id: usize) -> [f64; 3] {
        self.data.xpos()[id]
    }

    /// Com-based external forces, one row of 6 per body.
    pub fn cfrc_ext(&self) -> &[[f64; 6]] {
        self.data.cfrc_ext()
    }

    /// Gymnasium's `set_state`: writes qpos and qvel, then mj_forward.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }

    /// Gymnasium's `do_simulation`.
    fn do_simulation(&mut self, action: &[f32]) {
        for (c, &a) in self.data.ctrl_mut().iter_mut().zip(action) {
            *c = a as f64;
        }
        for _ in 0..self.frame_skip {
            self.data.step();
        }
        self.data.rne_post_constraint();
    }

    fn ctrl_range(&self) -> Vec<[f64; 2]> {
        self.data.model().actuator_ctrlrange().to_vec()
    }
}

/// How the reset noise of qvel is drawn (qpos is always U(±scale)).
#[derive(Debug, Clone, Copy, PartialEq)]
enum VelocityNoise {
    Uniform,
    /// scale · N(0, 1)
    Normal,
}

/// What one step of a task gives back, before the risky noise.
struct TaskStep {
    reward: f64,
    terminated: bool,
    x_position: f64,
}

/// A Gymnasium environment's constants.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Spec {
    /// Gymnasium's XML file.
    xml: &'static str,
    frame_skip: usize,
    /// qpos ~ qpos0 + U(±reset_noise); qvel by `velocity_noise` at that scale.
    reset_noise: f64,
    velocity_noise: VelocityNoise,
}

/// One of Gymnasium's environments: its model, observation, reward and
/// termination (the files beside this one).
trait Task: Send + Sync {
    fn spec(&self) -> Spec;
    fn obs(&self, sim: &Sim) -> Vec<f64>;
    /// Applies `action` to `sim` and scores the step (Gymnasium's `step`).
    fn step(&self, sim: &mut Sim, action: &[f32]) -> TaskStep;
    /// The termination function on an observation (for model rollouts).
    fn is_terminal(&self, obs: &[f32]) -> bool;
}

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

/// `np.sum` of a contiguous 1-D float array, in NumPy's order: a plain loop
/// below 8 elements, eight interleaved partial sums up to 128, halves above
/// (numpy/_core/src/umath/loops_utils.h.src, `pairwise_sum`). Generic over
/// f32/f64, because NumPy sums a float32 action in float32.
pub fn np_sum<T>(a: &[T]) -> T
where
    T: Copy + std::ops::Add<Output = T> + From<i8>,
{
    let n = a.len();
    if n < 8 {
        // NumPy starts from −0.0 here; the sign of a zero sum is all it changes.
        let mut res = T::from(0);
        for &x in a {
            res = res + x;
        }
        res
    } else if n <= 128 {
        let mut r = [a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]];
        let body = n - n % 8;
        let mut i = 8;
        while i < body {
            for j in 0..8 {
                r[j] = r[j] + a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &x in &a[body..] {
            res = res + x;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        np_sum(&a[..n2]) + np_sum(&a[n2..])
    }
}

/// Gymnasium's control cost w·Σa², as NumPy computes it for a float32 action:
/// the squares, their sum and the product with w (a Python float, which
/// NumPy 2 casts to the array's type) are all float32.
pub fn ctrl_cost(weight: f64, action: &[f32]) -> f64 {
    let sq: Vec<f32> = action.iter().map(|a| a * a).collect();
    ((weight as f32) * np_sum(&sq)) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn np_sum_follows_numpys_pairwise_order() {
        // Values whose float32 sum depends on the order of additions.
        let a: Vec<f32> = (0..84).map(|i| 1.0 + (i as f32) * 1e-7 * 3.3).collect();
        let sequential = a.iter().fold(0.0f32, |s, &x| s + x);
        let mut r = [0.0f32; 8];
        for (i, &x) in a[..80].iter().enumerate() {
            r[i % 8] = if i < 8 { x } else { r[i % 8] + x };
        }
        let mut pairwise = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &x in &a[80..] {
            pairwise += x;
        }
        assert_eq!(np_sum(&a), pairwise);
        assert_ne!(
            pairwise, sequential,
            "the example must tell the orders apart"
        );
        assert_eq!(np_sum(&[1.0f64, 2.0, 3.0]), 6.0);
        assert_eq!(np_sum::<f64>(&[]), 0.0);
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
