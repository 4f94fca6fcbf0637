//! What the tasks share: a MuJoCo model stepped as Gymnasium's `MujocoEnv`
//! steps it ([`Sim`]), the [`Task`] each environment file implements, and
//! NumPy's summation order for the control cost ([`np_sum`]).

use std::path::Path;
use std::sync::Arc;

use mujoco_rs::prelude::*;

use crate::state::{Reader, Stateful, Writer};

/// A MuJoCo model and its state, stepped as Gymnasium's `MujocoEnv` does.
pub struct Sim {
    pub(super) data: MjData<Arc<MjModel>>,
    pub(super) frame_skip: usize,
    pub(super) init_qpos: Vec<f64>,
    pub(super) init_qvel: Vec<f64>,
}

/// MuJoCo's default log handler also appends every warning to
/// `MUJOCO_LOG.TXT` in the working directory (HalfCheetah's XML draws a
/// deprecation warning on every load); keep the console line, drop the file.
pub(super) fn quiet_log_file() {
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
    pub(super) fn load(path: &Path, frame_skip: usize) -> anyhow::Result<Sim> {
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
    pub(super) fn do_simulation(&mut self, action: &[f32]) {
        for (c, &a) in self.data.ctrl_mut().iter_mut().zip(action) {
            *c = a as f64;
        }
        for _ in 0..self.frame_skip {
            self.data.step();
        }
        self.data.rne_post_constraint();
    }

    pub(super) fn ctrl_range(&self) -> Vec<[f64; 2]> {
        self.data.model().actuator_ctrlrange().to_vec()
    }
}

/// MuJoCo's integration state (`mj_getState` with `mjSTATE_INTEGRATION`:
/// time, qpos, qvel, activations, the solver's warm start, controls and
/// applied forces: everything `mj_step` reads) and the body positions, which
/// a task reads before its step (Ant's torso) and which `mj_step` leaves
/// from before its last integration, so no forward pass recomputes them.
impl Stateful for Sim {
    fn save(&self, w: &mut Writer<'_>) -> anyhow::Result<()> {
        let spec = MjtState::mjSTATE_INTEGRATION as u32;
        w.f64("integration", &self.data.state(spec));
        w.f64("xpos", &self.data.xpos().concat());
        Ok(())
    }

    fn restore(&mut self, r: &Reader<'_>) -> anyhow::Result<()> {
        let spec = MjtState::mjSTATE_INTEGRATION as u32;
        let n = self.data.model().state_size(spec);
        let state = r.f64("integration", n)?;
        self.data
            .set_state(state, spec)
            .map_err(|e| anyhow::anyhow!("snapshot: MuJoCo refuses the state: {e}"))?;
        let nbody = self.data.xpos().len();
        let xpos = r.f64("xpos", 3 * nbody)?;
        for (x, v) in self.data.xpos_mut().iter_mut().zip(xpos.chunks_exact(3)) {
            x.copy_from_slice(v);
        }
        Ok(())
    }
}

/// How the reset noise of qvel is drawn (qpos is always U(±scale)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum VelocityNoise {
    Uniform,
    /// scale · N(0, 1)
    Normal,
}

/// What one step of a task gives back, before the risky noise.
pub(super) struct TaskStep {
    pub(super) reward: f64,
    pub(super) terminated: bool,
    pub(super) x_position: f64,
}

/// A Gymnasium environment's constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Spec {
    /// Gymnasium's XML file.
    pub(super) xml: &'static str,
    pub(super) frame_skip: usize,
    /// qpos ~ qpos0 + U(±reset_noise); qvel by `velocity_noise` at that scale.
    pub(super) reset_noise: f64,
    pub(super) velocity_noise: VelocityNoise,
}

/// One of Gymnasium's environments: its model, observation, reward and
/// termination (the files beside this one).
pub(super) trait Task: Send + Sync {
    fn spec(&self) -> Spec;
    fn obs(&self, sim: &Sim) -> Vec<f64>;
    /// Applies `action` to `sim` and scores the step (Gymnasium's `step`).
    fn step(&self, sim: &mut Sim, action: &[f32]) -> TaskStep;
    /// The termination function on an observation (for model rollouts).
    fn is_terminal(&self, obs: &[f32]) -> bool;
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
