//! `rsvac bench`: training throughput with the paper's settings (Table 1),
//! with the MCAP recording on and off.

use std::io::BufWriter;
use std::time::Instant;

use clap::Args;

use super::common::build_config;
use crate::agent::PhaseTimes;
use crate::event::Event;
use crate::recording::McapSink;
use crate::rng::{Stream, StreamName};
use crate::sink::{Fanout, Sink};
use crate::source::Live;
use crate::trainer::Trainer;

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Timed training steps (after the warm-up).
    #[arg(long, default_value_t = 2000)]
    pub steps: u64,
    /// Untimed warm-up steps with random actions that fill D_env first.
    #[arg(long, default_value_t = 500)]
    pub warmup: u64,
    /// Repetitions of each measurement, recording off and on alternating; the
    /// medians are reported, and the overhead as the median of the pairs.
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Environment (default: the config's, stochastic2d).
    #[arg(long)]
    pub env: Option<String>,
    /// Agent (default: rsvac-sac).
    #[arg(long, value_enum)]
    pub agent: Option<crate::config::AgentKind>,
    /// Any config field, as KEY=VALUE (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

/// Notes the wall time of the first and last training update, and how long
/// each snapshot took: the trainer takes one right after emitting its
/// checkpoint, so the time from that event to the snapshot's is its
/// serialisation and hash.
#[derive(Default)]
struct Clock {
    first: Option<Instant>,
    last: Option<Instant>,
    updates: u64,
    previous: Option<Instant>,
    /// (milliseconds, bytes) of each snapshot.
    snapshots: Vec<(f64, u64)>,
}

impl Sink for Clock {
    fn event(&mut self, e: &Event) -> anyhow::Result<()> {
        let now = Instant::now();
        match e {
            Event::Metrics(_) => {
                self.first.get_or_insert(now);
                self.last = Some(now);
                self.updates += 1;
            }
            Event::Snapshot(s, _) => {
                if let Some(p) = self.previous {
                    let ms = now.duration_since(p).as_secs_f64() * 1000.0;
                    self.snapshots.push((ms, s.size));
                }
            }
            _ => {}
        }
        self.previous = Some(now);
        Ok(())
    }
}

/// One timed run: ms per step, where the step's time went, the snapshots.
type Timed = (f64, PhaseTimes, Vec<(f64, u64)>);

fn once(cfg: &crate::config::Config, record: bool) -> anyhow::Result<Timed> {
    let mut trainer = Trainer::new(cfg, false)?;
    let header = trainer.header(None);
    let mut live = Live {
        env: crate::env::make(cfg, Stream::new(cfg.seed, StreamName::Env))?,
    };
    let mut clock = Clock::default();
    if record {
        let path = std::env::temp_dir().join(format!("rsvac-bench-{}.mcap", std::process::id()));
        let mcap = McapSink::new(
            BufWriter::new(std::fs::File::create(&path)?),
            &cfg.recording,
        )?;
        // As `record` does: the recorder on its own thread.
        let mut mcap = crate::sink::Background::new(mcap, 256);
        let mut fan = Fanout(vec![&mut clock, &mut mcap]);
        trainer.run(&mut live, &mut fan, header)?;
        fan.finish()?;
        std::fs::remove_file(&path).ok();
    } else {
        trainer.run(&mut live, &mut clock, header)?;
    }
    let (Some(a), Some(b)) = (clock.first, clock.last) else {
        anyhow::bail!("no training step ran: raise --steps");
    };
    let ms = b.duration_since(a).as_secs_f64() * 1000.0 / (clock.updates.max(2) - 1) as f64;
    Ok((ms, trainer.times().unwrap_or_default(), clock.snapshots))
}

pub fn run(a: BenchArgs) -> anyhow::Result<u8> {
    let mut lines = vec![
        format!("steps={}", a.warmup + a.steps),
        format!("schedule.start_steps={}", a.warmup),
        "eval.every=0".to_string(),
    ];
    if let Some(e) = &a.env {
        lines.push(format!("env.name={e:?}"));
    }
    if let Some(g) = a.agent {
        lines.push(format!("agent={:?}", g.as_str()));
    }
    lines.extend(a.set.iter().cloned());
    let cfg = build_config(None, None, &lines)?;
    let host = super::common::host_info(cfg.schedule.kernels);
    println!(
        "rsvac bench: {} on {}, {} timed steps after {} warm-up, median of {}; {} gemm thread(s), cpu {} [{}], kernels {} ({})",
        cfg.agent,
        cfg.env.name,
        a.steps,
        a.warmup,
        a.repeat,
        host.threads,
        host.cpu,
        host.cpu_features,
        cfg.schedule.kernels.as_str(),
        host.gemm_kernels
    );
    // Recording off and on alternate, so that the VM's drift between minutes
    // falls on both alike; the overhead is the median of the pairs' ratios.
    let mut runs: [Vec<Timed>; 2] = [Vec::new(), Vec::new()];
    for _ in 0..a.repeat.max(1) {
        for record in [false, true] {
            runs[record as usize].push(once(&cfg, record)?);
        }
    }
    let parts: Vec<PhaseTimes> = runs[0].iter().map(|(_, t, _)| t.clone()).collect();
    let median = |mut v: Vec<f64>| {
        v.sort_by(|x, y| x.total_cmp(y));
        v[v.len() / 2]
    };
    for record in [false, true] {
        let mut ms: Vec<f64> = runs[record as usize].iter().map(|(m, _, _)| *m).collect();
        ms.sort_by(|x, y| x.total_cmp(y));
        let m = ms[ms.len() / 2];
        println!(
            "  recording {:<3}  {:>7.3} ms/step  {:>7.1} steps/s   (runs: {})",
            if record { "on" } else { "off" },
            m,
            1000.0 / m,
            ms.iter()
                .map(|x| format!("{x:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let ratios: Vec<f64> = runs[0]
        .iter()
        .zip(&runs[1])
        .map(|((off, _, _), (on, _, _))| 100.0 * (on / off - 1.0))
        .collect();
    println!(
        "  recording overhead: {:+.1}% (median of {} pairs run off then on: {})",
        median(ratios.clone()),
        ratios.len(),
        ratios
            .iter()
            .map(|x| format!("{x:+.1}%"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    // `recording.snapshot_every`: what one snapshot costs the training thread.
    let snaps: Vec<(f64, u64)> = runs.iter().flatten().flat_map(|r| r.2.clone()).collect();
    if !snaps.is_empty() {
        let ms = median(snaps.iter().map(|s| s.0).collect());
        println!(
            "  snapshots: {} taken, {:.1} ms each (median; serialising and hashing {:.2} MB on the training thread), {:.3} ms per step at one every {} steps",
            snaps.len(),
            ms,
            snaps[0].1 as f64 / 1e6,
            ms / cfg.recording.snapshot_every as f64,
            cfg.recording.snapshot_every
        );
    }
    // The parts of a step are rsVAC's (E-step, rollouts, V_ψ); the other
    // agents keep none, their step being one update.
    if parts.iter().any(|t| t.steps > 0) && cfg.agent.learns_model() {
        let line = crate::agent::rsvac::breakdown(&parts, cfg.schedule.parallel);
        println!("{line}");
    }
    Ok(0)
}
