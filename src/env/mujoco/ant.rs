//! Ant-v5: a quadruped on a plane. obs = qpos (15: x, y, z, quaternion,
//! 8 joints) ‖ qvel (14) ‖ the external contact forces of bodies 1..13,
//! clipped to [−1, 1] (78): 107 values. reward = v_x + 1·healthy − 0.5·Σa²
//! − 5e-4·Σ clip(cfrc_ext)² (all 14 bodies), with v_x from the torso's
//! frame (body 1) before and after the step; healthy = the state is finite
//! and z ∈ [0.2, 1.0]; it terminates when unhealthy. Frame skip 5 (dt 0.05);
//! reset noise qpos U(±0.1) (the quaternion too, not renormalised),
//! qvel 0.1·N(0, 1). x_position is qpos[0].

use super::sim::{Sim, Spec, Task, TaskStep, VelocityNoise, ctrl_cost, np_sum};

pub struct Ant;

const TORSO: usize = 1;
const HEALTHY_Z: (f64, f64) = (0.2, 1.0);

fn clipped_contact_forces(sim: &Sim) -> impl Iterator<Item = f64> + '_ {
    sim.cfrc_ext().iter().flatten().map(|f| f.clamp(-1.0, 1.0))
}

fn healthy(state: impl Iterator<Item = f64> + Clone, z: f64) -> bool {
    state.clone().all(f64::is_finite) && HEALTHY_Z.0 <= z && z <= HEALTHY_Z.1
}

impl Task for Ant {
    fn spec(&self) -> Spec {
        Spec {
            xml: "ant.xml",
            frame_skip: 5,
            reset_noise: 0.1,
            velocity_noise: VelocityNoise::Normal,
        }
    }

    fn obs(&self, sim: &Sim) -> Vec<f64> {
        let mut obs = [sim.qpos(), sim.qvel()].concat();
        // Body 0 is the world.
        obs.extend(clipped_contact_forces(sim).skip(6));
        obs
    }

    fn step(&self, sim: &mut Sim, action: &[f32]) -> TaskStep {
        let before = sim.body_xpos(TORSO)[0];
        sim.do_simulation(action);
        let after = sim.body_xpos(TORSO)[0];
        let x_velocity = (after - before) / sim.dt();
        let state = sim.qpos().iter().chain(sim.qvel()).copied();
        let is_healthy = healthy(state, sim.qpos()[2]);
        let healthy_reward = if is_healthy { 1.0 } else { 0.0 };
        let squares: Vec<f64> = clipped_contact_forces(sim).map(|f| f * f).collect();
        let contact_cost = 5e-4 * np_sum(&squares);
        let costs = ctrl_cost(0.5, action) + contact_cost;
        TaskStep {
            reward: (x_velocity + healthy_reward) - costs,
            terminated: !is_healthy,
            x_position: sim.qpos()[0],
        }
    }

    fn is_terminal(&self, obs: &[f32]) -> bool {
        // qpos ‖ qvel is the first 29 values; z is the third.
        let state = obs[..29].iter().map(|&x| x as f64);
        !healthy(state, obs[2] as f64)
    }
}
