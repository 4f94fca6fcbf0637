//! The forward runners, HalfCheetah-v5 and Swimmer-v5: obs = qpos ‖ qvel
//! (x first), reward = Δx/dt − w·Σa² with x = qpos[0], never terminating.
//! - HalfCheetah: a planar runner; 18 observations, w = 0.1, frame skip 5
//!   (dt 0.05), reset noise qpos U(±0.1), qvel 0.1·N(0, 1).
//! - Swimmer: a three-link swimmer in a viscous fluid; 10 observations
//!   (slider x, slider y, the angles, the velocities), w = 1e-4, frame skip 4
//!   (dt 0.04), reset noise U(±0.1) on qpos and qvel.

use super::sim::{Sim, Spec, Task, TaskStep, VelocityNoise, ctrl_cost};

pub struct Runner {
    spec: Spec,
    ctrl_cost_weight: f64,
}

pub const HALF_CHEETAH: Runner = Runner {
    spec: Spec {
        xml: "half_cheetah.xml",
        frame_skip: 5,
        reset_noise: 0.1,
        velocity_noise: VelocityNoise::Normal,
    },
    ctrl_cost_weight: 0.1,
};

pub const SWIMMER: Runner = Runner {
    spec: Spec {
        xml: "swimmer.xml",
        frame_skip: 4,
        reset_noise: 0.1,
        velocity_noise: VelocityNoise::Uniform,
    },
    ctrl_cost_weight: 1e-4,
};

impl Task for Runner {
    fn spec(&self) -> Spec {
        self.spec
    }

    fn obs(&self, sim: &Sim) -> Vec<f64> {
        [sim.qpos(), sim.qvel()].concat()
    }

    fn step(&self, sim: &mut Sim, action: &[f32]) -> TaskStep {
        let before = sim.qpos()[0];
        sim.do_simulation(action);
        let after = sim.qpos()[0];
        let x_velocity = (after - before) / sim.dt();
        TaskStep {
            // forward_reward_weight = 1.0
            reward: 1.0 * x_velocity - ctrl_cost(self.ctrl_cost_weight, action),
            terminated: false,
            x_position: after,
        }
    }

    fn is_terminal(&self, _obs: &[f32]) -> bool {
        false
    }
}
