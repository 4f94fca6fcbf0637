//! Swimmer-v5: a three-link swimmer in a viscous fluid. obs = qpos ‖ qvel
//! (10: slider x, slider y, then the angles and the velocities);
//! reward = Δx/dt − 1e-4·Σa² with x = qpos[0]; it never terminates; frame
//! skip 4 (dt 0.04); reset noise U(±0.1) on qpos and qvel.

use super::{Sim, Task, TaskStep, VelocityNoise, ctrl_cost};

pub struct Swimmer;

impl Task for Swimmer {
    fn xml(&self) -> &'static str {
        "swimmer.xml"
    }

    fn frame_skip(&self) -> usize {
        4
    }

    fn reset_noise(&self) -> (f64, VelocityNoise) {
        (0.1, VelocityNoise::Uniform)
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
            reward: 1.0 * x_velocity - ctrl_cost(1e-4, action),
            terminated: false,
            x_position: after,
        }
    }

    fn is_terminal(&self, _obs: &[f32]) -> bool {
        false
    }
}
