//! HalfCheetah-v5: a planar runner. obs = qpos ‖ qvel (18, rootx first);
//! reward = Δx/dt − 0.1·Σa² with x = qpos[0] (rootx); it never terminates;
//! frame skip 5 (dt 0.05); reset noise qpos U(±0.1), qvel 0.1·N(0, 1).

use super::{Sim, Task, TaskStep, VelocityNoise, ctrl_cost};

pub struct HalfCheetah;

impl Task for HalfCheetah {
    fn xml(&self) -> &'static str {
        "half_cheetah.xml"
    }

    fn frame_skip(&self) -> usize {
        5
    }

    fn reset_noise(&self) -> (f64, VelocityNoise) {
        (0.1, VelocityNoise::Normal)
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
            reward: 1.0 * x_velocity - ctrl_cost(0.1, action),
            terminated: false,
            x_position: after,
        }
    }

    fn is_terminal(&self, _obs: &[f32]) -> bool {
        false
    }
}
