//! Evaluation of the deterministic policy (§6.2's exit regions, §6.3's
//! return and time in the risky region), on an environment of its own with
//! its own seeded stream, so that it never perturbs training; replay re-runs
//! it and compares every number (docs/architecture.md, "Replay").

use crate::config::Config;
use crate::env::{Env, Visited};
use crate::pb;

/// `eval.episodes` episodes of the deterministic policy `act` (an agent's
/// `Agent::act`) on `env`, the
/// evaluation environment, after environment step `step`: the returns'
/// mean and spread, where the episodes ended (the 2D world's exit regions,
/// Fig. 5) and the fraction of steps in the risky region (MuJoCo, §6.3).
/// With `keep_visited`, also every transition the episodes visited.
pub fn evaluate(
    env: &mut dyn Env,
    act: &dyn Fn(&[f32]) -> anyhow::Result<Vec<f32>>,
    cfg: &Config,
    step: u64,
    keep_visited: bool,
) -> anyhow::Result<(pb::Evaluation, Visited)> {
    let mut visited = Visited::default();
    let ds = env.obs_dim();
    let episodes = cfg.eval.episodes.max(1);
    let mut returns = Vec::new();
    let mut lengths = 0u64;
    let mut counts = [0u32; 6];
    let (mut ended, mut risky_steps) = (0u32, 0u64);
    let mut paths = Vec::new();
    for episode in 0..episodes {
        let mut obs = env.reset();
        let mut ret = 0.0;
        // Paths are drawn in the plane from a 2D state, as the body from
        // the observation's qpos elsewhere (MuJoCo).
        let keep = match ds {
            2 => episode < cfg.recording.eval_paths,
            _ => episode < cfg.recording.eval_paths_mujoco,
        };
        let mut path: Vec<f32> = Vec::new();
        loop {
            let o: Vec<f32> = obs.iter().map(|&x| x as f32).collect();
            if keep {
                path.extend_from_slice(&o);
            }
            let a = act(&o)?;
            // A diverged policy never steps an environment (src/nn/health.rs).
            if let Some(x) = crate::nn::health::first_non_finite(&a) {
                let what = format!(
                    "evaluation action {}",
                    crate::nn::health::describe(x as f64)
                );
                return Err(crate::nn::health::Fault::new(what).into());
            }
            let r = env.step(&a);
            if keep_visited {
                visited.obs.extend_from_slice(&o);
                visited.actions.extend_from_slice(&a);
                visited
                    .next_obs
                    .extend(r.next_obs.iter().map(|&x| x as f32));
                visited.x.push(r.info.x_position);
                visited.risky.push(r.info.in_risky_region);
            }
            ret += r.reward;
            lengths += 1;
            risky_steps += r.info.in_risky_region as u64;
            if r.terminated || r.truncated {
                match (r.truncated, r.info.exit_region) {
                    (true, _) => counts[0] += 1,
                    // A termination without an exit region (MuJoCo).
                    (false, pb::ExitRegion::None) => ended += 1,
                    (false, region) => counts[region as usize] += 1,
                }
                if keep {
                    path.extend(r.next_obs.iter().map(|&x| x as f32));
                    paths.push(pb::Path {
                        obs: path,
                        exit_region: r.info.exit_region as i32,
                        truncated: r.truncated,
                    });
                }
                break;
            }
            obs = r.next_obs;
        }
        returns.push(ret);
    }
    let n = episodes as f64;
    let (mean, std_return) = mean_std(&returns);
    let frac = |i: usize| counts[i] as f64 / n;
    let e = pb::Evaluation {
        step,
        episodes,
        mean_return: mean,
        std_return,
        returns,
        mean_length: lengths as f64 / n,
        low: frac(pb::ExitRegion::Low as usize),
        medium: frac(pb::ExitRegion::Medium as usize),
        high: frac(pb::ExitRegion::High as usize),
        wall: frac(pb::ExitRegion::Wall as usize),
        top: frac(pb::ExitRegion::Top as usize),
        timeout: frac(0),
        paths,
        risky_fraction: risky_steps as f64 / lengths.max(1) as f64,
        terminated: ended as f64 / n,
    };
    Ok((e, visited))
}

/// The mean and the population standard deviation (divided by n, as NumPy's
/// `std`) of `xs`: an evaluation's over its episodes, a figure's over seeds.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}
