//! InvertedPendulum-v5: a cart (slider x, |x| ≤ 1) balancing a pole.
//! obs = qpos ‖ qvel = [x, θ, ẋ, θ̇]; reward 1 while |θ| ≤ 0.2, and 0 on
//! the step that ends the episode (v5); frame skip 2 (dt 0.04); reset noise
//! U(±0.01) on qpos and qvel. Gymnasium's v5 info has no x_position: it is
//! the cart's qpos[0].

use super::sim::{Sim, Spec, Task, TaskStep, VelocityNoise};

pub struct InvertedPendulum;

fn failed(obs: impl Iterator<Item = f64> + Clone, angle: f64) -> bool {
    !obs.clone().all(f64::is_finite) || angle.abs() > 0.2
}

impl Task for InvertedPendulum {
    fn spec(&self) -> Spec {
        Spec {
            xml: "inverted_pendulum.xml",
            frame_skip: 2,
            reset_noise: 0.01,
            velocity_noise: VelocityNoise::Uniform,
        }
    }

    fn obs(&self, sim: &Sim) -> Vec<f64> {
        [sim.qpos(), sim.qvel()].concat()
    }

    fn step(&self, sim: &mut Sim, action: &[f32]) -> TaskStep {
        sim.do_simulation(action);
        let obs = self.obs(sim);
        let terminated = failed(obs.iter().copied(), obs[1]);
        TaskStep {
            reward: if terminated { 0.0 } else { 1.0 },
            terminated,
            x_position: sim.qpos()[0],
        }
    }

    fn is_terminal(&self, obs: &[f32]) -> bool {
        failed(obs.iter().map(|&x| x as f64), obs[1] as f64)
    }
}
