//! `rsvac bench-env`: environment steps per second on uniformly random
//! actions, resetting at every episode end, with no agent and no recording:
//! the cost of the environment alone. `scripts/bench-envs` sets it beside
//! Gymnasium's Python environments (scripts/bench_gym.py) on the same machine.

use std::time::Instant;

use clap::Args;

use super::common::build_config;
use crate::config::ENVS;
use crate::rng::{Stream, StreamName};

#[derive(Debug, Args)]
pub struct BenchEnvArgs {
    /// Environments to time (default: every one this binary has).
    pub envs: Vec<String>,
    /// Timed steps per environment.
    #[arg(long, default_value_t = 20_000)]
    pub steps: u64,
    /// Repetitions; the median is reported.
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
}

/// Steps per second of `steps` random steps on `env`.
fn once(env: &str, steps: u64) -> anyhow::Result<f64> {
    let cfg = build_config(None, None, &[format!("env.name={env:?}")])?;
    let mut e = crate::env::make(&cfg, Stream::new(0, StreamName::Env))?;
    let mut rng = Stream::new(0, StreamName::Policy);
    let da = e.action_dim();
    e.reset();
    let start = Instant::now();
    for _ in 0..steps {
        let a: Vec<f32> = (0..da).map(|_| rng.uniform(-1.0, 1.0)).collect();
        let r = e.step(&a);
        if r.terminated || r.truncated {
            e.reset();
        }
    }
    Ok(steps as f64 / start.elapsed().as_secs_f64())
}

pub fn run(a: BenchEnvArgs) -> anyhow::Result<u8> {
    let envs: Vec<String> = if a.envs.is_empty() {
        ENVS.iter()
            .filter(|e| cfg!(feature = "mujoco") || !crate::config::MUJOCO_ENVS.contains(e))
            .map(|e| e.to_string())
            .collect()
    } else {
        a.envs.clone()
    };
    println!(
        "rsvac bench-env: {} random steps per environment, median of {}",
        a.steps, a.repeat
    );
    for env in &envs {
        let mut runs: Vec<f64> = (0..a.repeat.max(1))
            .map(|_| once(env, a.steps))
            .collect::<anyhow::Result<_>>()?;
        runs.sort_by(|x, y| x.total_cmp(y));
        println!("  {env:<18} {:>10.0} steps/s", runs[runs.len() / 2]);
    }
    Ok(0)
}
