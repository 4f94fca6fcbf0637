//! Forks (docs/architecture.md, "Forks"): a run that goes on from another
//! run's snapshot under changed settings (`rsvac fork FILE --at STEP`), and
//! the lineage of configs a recording's steps ran under, which replay and
//! resume re-run in turn.
//!
//! A fork's file holds its parent's messages up to the snapshot it went on
//! from, then its own. Its header names the parent (path, SHA-256, step)
//! and the configs the copied steps ran under ([`pb::Fork::before`]); a
//! [`Lineage`] re-runs the first of them from step 0 to its end, restores
//! the state it reached into a trainer of the next, and so on to the
//! header's own config: the whole file, from nothing but itself.

use std::sync::Arc;
use std::sync::atomic::AtomicUsize;

use anyhow::Context as _;

use crate::config::Config;
use crate::event::Event;
use crate::pb;
use crate::rng::{Stream, StreamName};
use crate::sink::Sink;
use crate::source::{Live, Source};
use crate::state::State;
use crate::trainer::{Run, RunSummary, Stop, Trainer};

/// The settings a fork may change, as dotted config keys (`*`: any one
/// name): what the learner does from the fork on — the risk parameter,
/// learning rates, discounts, batch sizes, the risky region and its
/// noise, the 2D world's noise and rewards, the schedule, evaluations, what
/// is recorded — and never what fixes the shape or the meaning of what the
/// snapshot holds: the seed (its streams), the agent, the environment and
/// its episode length, network sizes, buffer capacities, MVPI's window,
/// MG's episode batch, whether β is learnt, warm-up length and the
/// diagnostics' switches.
pub const FORKABLE: &[&str] = &[
    "steps",
    "beta",
    "env.mujoco.*.threshold",
    "env.mujoco.*.side",
    "env.mujoco.*.noise_std",
    "env.stochastic2d.noise_std",
    "env.stochastic2d.step_reward",
    "env.stochastic2d.bottom_reward_per_x",
    "env.stochastic2d.side_reward",
    "env.stochastic2d.top_reward",
    "env.stochastic2d.start_noise_std",
    "schedule.model_every",
    "schedule.rollouts",
    "schedule.rollout_length",
    "schedule.updates_per_step",
    "schedule.parallel",
    "schedule.kernels",
    "model.lr",
    "model.batch_size",
    "model.dynamics_log_std_min",
    "model.dynamics_log_std_max",
    "model.reward_log_std_min",
    "model.reward_log_std_max",
    "model.log_ratio",
    "model.log_ratio_estimate",
    "model.value_tau",
    "sac.lr",
    "sac.actor_lr",
    "sac.gamma",
    "sac.tau",
    "sac.batch_size",
    "sac.alpha",
    "sac.target_entropy",
    "sac.target_clip",
    "td3.lr",
    "td3.gamma",
    "td3.tau",
    "td3.batch_size",
    "td3.policy_delay",
    "td3.exploration_noise",
    "td3.target_noise",
    "td3.noise_clip",
    "mvpi.lambda",
    "exptd.risk",
    "exptd.max_exponent",
    "mg.lambda",
    "mg.epochs",
    "mg.minibatch",
    "mg.clip",
    "mg.lr",
    "mg.gamma",
    "mg.gae_lambda",
    "dual_beta.epsilon",
    "dual_beta.lr",
    "eval.every",
    "eval.episodes",
    "recording.field_every",
    "recording.checkpoint_every",
    "recording.weights_every_checkpoint",
    "recording.snapshot_every",
    "recording.flush_min_steps",
    "recording.flush_max_steps",
    "recording.eval_paths",
    "recording.eval_paths_mujoco",
];

/// Whether the dotted `key` is one `pattern` of [`FORKABLE`] names.
fn names(pattern: &str, key: &str) -> bool {
    let (p, k): (Vec<&str>, Vec<&str>) = (pattern.split('.').collect(), key.split('.').collect());
    p.len() == k.len() && p.iter().zip(&k).all(|(p, k)| *p == "*" || p == k)
}

fn forkable(key: &str) -> bool {
    FORKABLE.iter().any(|p| names(p, key))
}

/// Why `child` cannot go on from a snapshot of `parent` taken after `at`
/// steps (one line), or `None` where it can.
pub fn refusal(parent: &Config, child: &Config, at: u64) -> Option<String> {
    if child.steps <= at {
        return Some(format!(
            "steps = {}: a fork at step {at} must run past it",
            child.steps
        ));
    }
    for (key, was, asked) in parent.differences(child) {
        if key.ends_with(".hidden") {
            return Some(format!(
                "{key} = {asked} asked, {was} in the snapshot: a fork keeps its parent's network sizes"
            ));
        }
        if key == "beta" && parent.dual_beta.enabled {
            return Some(format!(
                "beta = {asked} asked: dual β learns β (dual_beta.enabled), whose value at the fork is the snapshot's; change dual_beta.epsilon instead"
            ));
        }
        if !forkable(&key) {
            return Some(format!(
                "{key} = {asked} asked, {was} in the snapshot: it fixes what the snapshot holds and cannot change at a fork (docs/architecture.md, \"Forks\", lists the keys that can)"
            ));
        }
    }
    None
}

/// The configs a recording's steps ran under, oldest first, each with the
/// step count it ran to: the header's own alone for a run that is not a
/// fork.
pub fn lineage(h: &pb::RunHeader) -> anyhow::Result<Vec<(Config, u64)>> {
    let mut out = Vec::new();
    let mut from = 0;
    if let Some(f) = &h.fork {
        if f.before.is_empty() {
            anyhow::bail!("its fork names no config for the steps before it");
        }
        for (i, l) in f.before.iter().enumerate() {
            if l.until <= from {
                anyhow::bail!(
                    "config {} of its lineage ends at step {}, before it starts ({from})",
                    i + 1,
                    l.until
                );
            }
            let cfg = Config::from_recorded_toml(&l.config_toml).with_context(|| {
                format!(
                    "config {} of its lineage does not parse in this version",
                    i + 1
                )
            })?;
            from = l.until;
            out.push((cfg, l.until));
        }
        if from != f.step {
            anyhow::bail!(
                "its lineage ends at step {from}, its fork is at step {}",
                f.step
            );
        }
    }
    if h.total_steps <= from {
        anyhow::bail!(
            "it ends at step {}, before its fork at step {from}",
            h.total_steps
        );
    }
    let cfg = Config::from_recorded_toml(&h.config_toml)
        .context("the recorded config does not parse in this version")?;
    out.push((cfg, h.total_steps));
    Ok(out)
}

/// The part of `parent`'s lineage (as [`lineage`] reads it) that ran its
/// first `at` steps: what a fork of it at `at` records as
/// [`pb::Fork::before`].
pub fn before(parent: &[(Config, u64)], at: u64) -> Vec<pb::Lineage> {
    let mut out = Vec::new();
    let mut from = 0;
    for (cfg, until) in parent {
        if from >= at {
            break;
        }
        out.push(pb::Lineage {
            config_toml: cfg.to_toml(),
            until: (*until).min(at),
        });
        from = *until;
    }
    out
}

/// Runs a lineage's configs in turn on one source: the first from step 0
/// to its end, then each from the state the one before reached (its
/// snapshot there, as a fork went on from it) to its own end. What it
/// emits is what the recording of the lineage's last config holds, header
/// first.
pub struct Lineage {
    segments: Vec<(Config, u64)>,
    evaluate: bool,
    /// A live run: each config after the first steps its own environment
    /// (its region, noise, rewards), in the state the snapshot holds.
    live: bool,
    stop_after: Option<u64>,
    interrupt: Option<Arc<AtomicUsize>>,
    interrupt_after: Option<(u64, i32)>,
}

impl Lineage {
    /// A live lineage: the source `run` is given steps the first config's
    /// environment (the caller makes it of that config), and each later
    /// config steps an environment of its own, made from it and restored
    /// from the snapshot.
    pub fn live(mut self) -> Lineage {
        self.live = true;
        self
    }

    /// `segments` as [`lineage`] returns them; `evaluate` as in
    /// [`Trainer::new`].
    pub fn new(segments: Vec<(Config, u64)>, evaluate: bool) -> anyhow::Result<Lineage> {
        if segments.is_empty() {
            anyhow::bail!("a lineage of no config runs nothing");
        }
        for (i, (cfg, until)) in segments.iter().enumerate() {
            cfg.validate()
                .with_context(|| format!("config {} of the lineage", i + 1))?;
            let last = i + 1 == segments.len();
            let every = cfg.recording.snapshot_every;
            if !last && (every == 0 || !until.is_multiple_of(every) || *until >= cfg.steps) {
                anyhow::bail!(
                    "config {} of the lineage takes no snapshot after step {until} (recording.snapshot_every = {every}, {} steps)",
                    i + 1,
                    cfg.steps
                );
            }
        }
        Ok(Lineage {
            segments,
            evaluate,
            live: false,
            stop_after: None,
            interrupt: None,
            interrupt_after: None,
        })
    }
}

/// Passes every event on, keeping the transitions and the snapshot after
/// step `at` for the next config of the lineage.
struct Tap<'a> {
    inner: &'a mut dyn Sink,
    keep: bool,
    at: u64,
    transitions: &'a mut Vec<pb::Transition>,
    snapshot: Option<Arc<Vec<u8>>>,
}

impl Sink for Tap<'_> {
    fn event(&mut self, e: &Event) -> anyhow::Result<()> {
        if self.keep {
            match e {
                Event::Transition(t) => self.transitions.push(t.clone()),
                Event::Snapshot(s, Some(b)) if s.step + 1 == self.at => {
                    self.snapshot = Some(b.clone())
                }
                _ => {}
            }
        }
        self.inner.event(e)
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        self.inner.finish()
    }
}

impl Run for Lineage {
    fn interrupt_on(&mut self, flag: Arc<AtomicUsize>) {
        self.interrupt = Some(flag);
    }

    fn interrupt_after(&mut self, steps: u64, signal: i32) {
        self.interrupt_after = Some((steps, signal));
    }

    fn stop_after(&mut self, steps: u64) {
        self.stop_after = Some(steps);
    }

    fn run(
        &mut self,
        source: &mut dyn Source,
        sink: &mut dyn Sink,
        header: pb::RunHeader,
    ) -> anyhow::Result<RunSummary> {
        let mut prefix: Vec<pb::Transition> = Vec::new();
        let mut state: Option<State> = None;
        let mut own: Option<Box<dyn Source>> = None;
        let mut from = 0;
        let n = self.segments.len();
        for (i, (cfg, until)) in self.segments.iter().enumerate() {
            let last = i + 1 == n;
            let mut t = Trainer::new(cfg, self.evaluate)?;
            if let Some(f) = &self.interrupt {
                t.interrupt_on(f.clone());
            }
            if let Some((n, signal)) = self.interrupt_after {
                t.interrupt_after(n, signal);
            }
            let stop = match last {
                true => self.stop_after,
                false => Some(self.stop_after.map_or(*until, |s| s.min(*until))),
            };
            if let Some(s) = stop {
                t.stop_after(s);
            }
            if i > 0 && self.live {
                let env = crate::env::make(cfg, Stream::new(cfg.seed, StreamName::Env))?;
                own = Some(Box::new(Live { env }));
            }
            let source: &mut dyn Source = match own.as_mut() {
                Some(s) => &mut **s,
                None => &mut *source,
            };
            if let Some(s) = state.take() {
                t.resume_from(&s, &prefix, source).with_context(|| {
                    format!("config {} of the lineage, from step {from}", i + 1)
                })?;
            }
            let mut tap = Tap {
                inner: &mut *sink,
                keep: !last,
                at: *until,
                transitions: &mut prefix,
                snapshot: None,
            };
            let summary = Trainer::run(&mut t, source, &mut tap, header.clone())?;
            let snapshot = tap.snapshot.take();
            let ended = !matches!(summary.stop, Stop::Completed) || summary.steps < *until;
            if last || ended {
                return Ok(summary);
            }
            let bytes = snapshot.with_context(|| {
                format!(
                    "config {} of the lineage ran to step {until} without its snapshot there",
                    i + 1
                )
            })?;
            state = Some(State::from_bytes(&bytes)?);
            from = *until;
        }
        anyhow::bail!("a lineage of no config runs nothing")
    }
}

#[cfg(test)]
mod tests {
    use super::{FORKABLE, refusal};
    use crate::config::{AgentKind, Config};

    /// What shapes the snapshot is refused with the key named, network
    /// sizes as such; β under dual β is refused; a run must go past the
    /// fork; every other listed key is accepted.
    #[test]
    fn a_fork_changes_only_what_the_snapshot_does_not_fix() {
        let parent = Config::for_run("stochastic2d", AgentKind::RsvacSac);
        let at = 10_000;
        let refused = |lines: &[&str]| -> String {
            let lines: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
            let child = parent.with_overrides(&lines).unwrap();
            refusal(&parent, &child, at).unwrap_or_default()
        };
        let hidden = refused(&["sac.hidden=[64, 64]"]);
        assert!(
            hidden.starts_with("sac.hidden = [64, 64] asked, [256, 256] in the snapshot: a fork keeps its parent's network sizes"),
            "{hidden}"
        );
        assert!(refused(&["model.hidden=[32]"]).contains("network sizes"));
        for (line, key) in [
            ("seed=4", "seed"),
            ("agent=\"sac\"", "agent"),
            ("env_buffer=5000", "env_buffer"),
            ("model.model_buffer=64", "model.model_buffer"),
            ("mvpi.window=100", "mvpi.window"),
            ("dual_beta.enabled=true", "dual_beta.enabled"),
            ("schedule.start_steps=100", "schedule.start_steps"),
            ("env.max_episode_steps=50", "env.max_episode_steps"),
        ] {
            let why = refused(&[line]);
            assert!(
                why.starts_with(&format!("{key} = ")) && why.contains("cannot change at a fork"),
                "{line}: {why:?}"
            );
        }
        assert_eq!(
            refused(&["steps=10000"]),
            "steps = 10000: a fork at step 10000 must run past it"
        );
        let mut dual = parent.clone();
        dual.dual_beta.enabled = true;
        let child = dual.with_overrides(&["beta=-8.0".to_string()]).unwrap();
        assert!(
            refusal(&dual, &child, at)
                .unwrap()
                .contains("dual β learns β")
        );
        for line in [
            "beta=4.0",
            "sac.lr=0.001",
            "env.mujoco.swimmer.noise_std=5.0",
            "env.mujoco.half_cheetah.side=\"above\"",
            "recording.snapshot_every=20000",
            "eval.episodes=5",
            "schedule.kernels=\"portable\"",
        ] {
            assert_eq!(refused(&[line]), "", "{line}");
        }
        // Every listed key names a leaf of the tree (with the optional
        // fields a config leaves out while unset, set).
        let leaves = {
            let mut all = Vec::new();
            let mut full = parent.clone();
            full.sac.actor_lr = Some(full.sac.lr);
            let tree: toml::Table = toml::from_str(&full.to_toml()).unwrap();
            fn walk(p: &str, v: &toml::Value, out: &mut Vec<String>) {
                match v {
                    toml::Value::Table(t) => {
                        for (k, v) in t {
                            let key = if p.is_empty() {
                                k.clone()
                            } else {
                                format!("{p}.{k}")
                            };
                            walk(&key, v, out);
                        }
                    }
                    _ => out.push(p.to_string()),
                }
            }
            walk("", &toml::Value::Table(tree), &mut all);
            all
        };
        for pattern in FORKABLE {
            assert!(
                leaves.iter().any(|l| super::names(pattern, l)),
                "{pattern} names no key of the config"
            );
        }
    }
}
