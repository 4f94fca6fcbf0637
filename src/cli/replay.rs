//! `rsvac replay`: retrain from a recording's transitions alone.
//!
//! Without overrides it verifies (docs/architecture.md, "Replay"): the
//! trainer runs on the recorded transitions with the recorded config and seed;
//! the recorded source checks every proposed action bit for bit, and a
//! verifying sink compares every event the trainer emits with the recorded
//! message on its channel (rollouts, metrics, fields, evaluations, checkpoint
//! hashes…). Evaluations are re-run on their own seeded environment, as the
//! live run ran them. `--until N` verifies the first N steps only. With
//! overrides it retrains offline and writes a new recording whose header
//! names its source.

use std::collections::VecDeque;
use std::io::BufWriter;
use std::path::PathBuf;

use anyhow::Context as _;
use clap::Args;

use super::common::{Overrides, build_config};
use crate::compare::first_difference;
use crate::config::Config;
use crate::event::{self, Channel, Event};
use crate::pb;
use crate::recording::{McapSink, Recording};
use crate::sink::{Fanout, Progress, Sink};
use crate::source::{Divergence, Recorded};
use crate::trainer::{Run, Stop, Trainer};

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The recording to replay.
    pub file: PathBuf,
    #[command(flatten)]
    pub overrides: Overrides,
    /// Verify only the first STEP steps (a prefix), bit for bit: every
    /// message of those steps, evaluations and checkpoints included.
    #[arg(long, value_name = "STEP")]
    pub until: Option<u64>,
    /// Verify on the sequential schedule. By default replay runs the parallel
    /// one (the E-step on a second thread), whatever the recording ran: the
    /// schedule is not part of the result.
    #[arg(long)]
    pub sequential: bool,
    /// Where to write the new recording (offline retraining; optional when verifying).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    #[command(flatten)]
    pub viz: super::common::RerunArgs,
}

/// Channels replay verification compares ([`Channel::checked`]).
fn verified(c: Channel) -> bool {
    c.checked()
}

/// A channel's recorded messages not yet matched: (step, encoded message).
type Pending = VecDeque<(u64, Vec<u8>)>;

/// Compares each emitted event with the next recorded message on its channel.
struct Verifier {
    /// Per channel, the recorded messages not yet matched.
    expected: Vec<(Channel, Pending)>,
    checkpoints: u64,
    /// A prefix replay's length: recorded messages of later steps stay unmatched.
    until: Option<u64>,
}

impl Verifier {
    fn new(rec: &Recording, until: Option<u64>) -> Verifier {
        let expected = event::CHANNELS
            .iter()
            .filter(|c| verified(**c))
            .map(|c| {
                let msgs = rec
                    .messages
                    .iter()
                    .filter(|m| m.channel == *c)
                    .map(|m| (crate::recording::step_of(m.log_time), m.data.clone()))
                    .collect();
                (*c, msgs)
            })
            .collect();
        Verifier {
            expected,
            checkpoints: 0,
            until,
        }
    }
}

/// What a channel's messages are called in a divergence: an evaluation's
/// numbers are its episodes' returns and exits, not a training quantity.
fn what(c: Channel) -> String {
    if c == event::EVAL {
        format!("evaluation ({})", c.topic)
    } else {
        c.topic.to_string()
    }
}

impl Sink for Verifier {
    fn event(&mut self, e: &Event) -> anyhow::Result<()> {
        let c = e.channel();
        if !verified(c) {
            return Ok(());
        }
        let queue = &mut self
            .expected
            .iter_mut()
            .find(|(ch, _)| *ch == c)
            .expect("verified channels are listed")
            .1;
        let actual = e.encode();
        let Some((_, expected)) = queue.pop_front() else {
            return Err(Divergence {
                step: e.step(),
                field: format!("{} (message count)", what(c)),
                expected: "no further message".into(),
                actual: "one more".into(),
            }
            .into());
        };
        if expected != actual {
            let d = first_difference(c.schema, &expected, &actual);
            return Err(Divergence {
                step: e.step(),
                field: format!("{} {}", what(c), d.field),
                expected: d.expected,
                actual: d.actual,
            }
            .into());
        }
        if c == event::CHECKPOINT {
            self.checkpoints += 1;
        }
        Ok(())
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        let until = self.until.unwrap_or(u64::MAX);
        for (c, q) in &self.expected {
            // In a prefix replay, the recorded messages of later steps remain.
            let missing: Vec<u64> = q.iter().map(|m| m.0).filter(|&s| s < until).collect();
            if let Some(&step) = missing.first() {
                return Err(Divergence {
                    step,
                    field: format!("{} (message count)", what(*c)),
                    expected: format!("{} more messages", missing.len()),
                    actual: "none".into(),
                }
                .into());
            }
        }
        Ok(())
    }
}

pub fn run(a: ReplayArgs) -> anyhow::Result<u8> {
    if a.file.is_dir() {
        return retrain_minari(&a);
    }
    let rec = Recording::open(&a.file)?;
    rec.require_intact()?;
    if crate::tabular::experiments::is_tabular(&rec.header.env) {
        return replay_tabular(&a, &rec);
    }
    let recorded_cfg = Config::from_recorded_toml(&rec.header.config_toml).with_context(|| {
        format!(
            "{}: the recorded config does not parse in this version",
            a.file.display()
        )
    })?;
    let transitions = rec.transitions()?;
    if a.overrides.is_empty() {
        verify(&a, &rec, recorded_cfg, transitions)
    } else if a.until.is_some() || a.sequential {
        anyhow::bail!(
            "--until and --sequential verify a recording; with overrides replay retrains (use --steps for a shorter run)"
        )
    } else {
        retrain(&a, &rec, recorded_cfg, transitions)
    }
}

pub(super) fn warn_host(rec: &Recording, cfg: &Config) -> anyhow::Result<()> {
    let here = env!("RSVAC_GIT_COMMIT");
    if rec.header.git_commit != here {
        eprintln!(
            "rsvac: note: recorded by rsvac {} (commit {}), replaying with {} (commit {here})",
            rec.header.crate_version,
            rec.header.git_commit,
            env!("CARGO_PKG_VERSION")
        );
    }
    if let Some(h) = rec.host()? {
        let (then, now) = (
            crate::nn::gemm::recorded_kernels(&h),
            crate::nn::gemm::kernel_name(cfg.schedule.kernels),
        );
        if then != now {
            eprintln!(
                "rsvac: warning: recorded on gemm kernels {then}, replaying on {now} (schedule.kernels = {}): the last bits can differ; `--set schedule.kernels=portable` records runs that replay on every x86-64 CPU with AVX2+FMA",
                cfg.schedule.kernels.as_str()
            );
        }
    }
    Ok(())
}

fn verify(
    a: &ReplayArgs,
    rec: &Recording,
    cfg: Config,
    transitions: Vec<pb::Transition>,
) -> anyhow::Result<u8> {
    warn_host(rec, &cfg)?;
    let end = rec.end()?;
    let stop = end.as_ref().map_or(pb::Stop::Completed, |e| e.stop());
    // An interrupted run is re-run to where it was interrupted, and ends as
    // it did there.
    let interrupted = end.as_ref().filter(|_| stop == pb::Stop::Interrupted);
    let until = match (a.until, interrupted) {
        (Some(0), _) => anyhow::bail!("--until 0: verify at least one step"),
        (Some(n), Some(e)) if n >= e.steps => None,
        (Some(n), _) if n < cfg.steps => Some(n),
        _ => None,
    };
    let mut cfg = cfg;
    // The schedule is not part of the result (tests/cli.rs checks that both
    // give the same bits), so replay takes the faster one; but where a run
    // diverged can depend on it (V_ψ's step, the one update that runs across
    // two steps in the parallel schedule, fails one step later there), so a
    // diverged run is replayed on its own schedule.
    if stop != pb::Stop::Diverged || a.sequential {
        cfg.schedule.parallel = !a.sequential;
    }
    let mut header = Trainer::new(&cfg, false)?.header(rec.header.source.clone());
    header.fork = rec.header.fork.clone();
    // A fork's steps are re-run under the configs they ran under, in turn.
    let mut trainer: Box<dyn Run> = match &rec.header.fork {
        None => Box::new(Trainer::new(&cfg, true)?),
        Some(_) => {
            let mut segments = crate::fork::lineage(&rec.header)
                .with_context(|| format!("{}", a.file.display()))?;
            for (c, _) in &mut segments {
                c.schedule.parallel = cfg.schedule.parallel;
            }
            Box::new(crate::fork::Lineage::new(segments, true)?)
        }
    };
    if let Some(n) = until {
        trainer.stop_after(n);
    }
    if let Some(e) = interrupted
        && until.is_none()
    {
        trainer.interrupt_after(e.steps, e.signal);
    }
    // An offline recording's actions are its source's, not its policy's: only
    // what its trainer computed from them (rollouts, metrics, hashes) is checked.
    let mut source = Recorded::new(transitions, rec.header.source.is_none());
    let mut verifier = Verifier::new(rec, until);
    let mut progress = Progress::new(until.unwrap_or(cfg.steps), a.quiet);
    let mut mcap = match &a.out {
        Some(p) => Some(McapSink::new(
            BufWriter::new(
                std::fs::File::create(p)
                    .with_context(|| format!("cannot create {}", p.display()))?,
            ),
            &cfg.recording,
        )?),
        None => None,
    };
    let viz = a.viz.targets()?;
    let mut rerun = match viz.is_empty() {
        true => None,
        false => Some(crate::view::RerunSink::new(&viz, &header)?),
    };
    let summary = {
        let mut sinks: Vec<&mut dyn Sink> = vec![&mut verifier, &mut progress];
        if let Some(m) = mcap.as_mut() {
            sinks.push(m);
        }
        if let Some(r) = rerun.as_mut() {
            sinks.push(r);
        }
        let mut fan = Fanout(sinks);
        let s = trainer.run(&mut source, &mut fan, header)?;
        fan.finish()?;
        s
    };
    let k = verifier.checkpoints;
    match (until, &summary.stop) {
        (Some(n), _) => println!(
            "reproduced: first {n} of {} steps, {k} checkpoints identical",
            cfg.steps
        ),
        (None, Stop::Completed) => println!(
            "reproduced: {} steps, {k} checkpoints identical",
            summary.steps
        ),
        (None, Stop::Interrupted { signal }) => println!(
            "reproduced: {} of {} steps, to where {} interrupted the run, {k} checkpoints identical; `rsvac resume {}` finishes it",
            summary.steps,
            cfg.steps,
            crate::trainer::signal_name(*signal),
            a.file.display()
        ),
        (None, Stop::Diverged { reason }) => println!(
            "reproduced: the run {reason}, as recorded; {} steps, {k} checkpoints identical",
            summary.steps
        ),
    }
    Ok(0)
}

fn retrain(
    a: &ReplayArgs,
    rec: &Recording,
    base: Config,
    transitions: Vec<pb::Transition>,
) -> anyhow::Result<u8> {
    let lines = a.overrides.lines().map_err(anyhow::Error::msg)?;
    let cfg = build_config(None, Some(base), &lines)?;
    // PPO's ratio is that of its own policy's draws: a recording's actions are
    // another policy's once anything is changed.
    if cfg.agent == crate::config::AgentKind::Mg {
        anyhow::bail!(
            "agent mg learns on-policy and cannot retrain offline from recorded actions; replay {} without overrides to verify it",
            a.file.display()
        );
    }
    if cfg.steps as usize > transitions.len() {
        anyhow::bail!(
            "--steps {} exceeds the {} recorded transitions of {}",
            cfg.steps,
            transitions.len(),
            a.file.display()
        );
    }
    let out = match &a.out {
        Some(p) => p.clone(),
        None => {
            let stem = a
                .file
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_else(|| "replay".into());
            super::common::fresh_recording_path(&format!("{stem}.offline"))
        }
    };
    let provenance = pb::Provenance {
        path: a.file.display().to_string(),
        sha256: rec.sha256.clone(),
        overrides: lines,
        minari_dataset: String::new(),
    };
    let from = format!("{} (sha256 {})", a.file.display(), &rec.sha256[..16]);
    train_offline(a, &cfg, transitions, provenance, &out, &from)
}

/// An offline retraining's run: a trainer of `cfg` on `transitions` (their
/// actions taken, not the policy's), recorded to `out` with `provenance` as
/// its source; says what it retrained `from` and its final evaluation.
fn train_offline(
    a: &ReplayArgs,
    cfg: &Config,
    transitions: Vec<pb::Transition>,
    provenance: pb::Provenance,
    out: &std::path::Path,
    from: &str,
) -> anyhow::Result<u8> {
    let mut trainer = Trainer::new(cfg, true)?;
    let header = trainer.header(Some(provenance));
    let mut source = Recorded::new(transitions, false);
    let viz = a.viz.targets()?;
    let summary = super::common::train_to_file(
        &mut trainer,
        &mut source,
        header,
        cfg,
        super::common::ToFile::new(out, a.quiet, &viz),
    )?;
    println!(
        "retrained offline: {} steps from {from}, written to {}",
        summary.steps,
        out.display()
    );
    let status = super::common::stop_status(&summary.stop, out);
    if status != 0 {
        return Ok(status);
    }
    if let Some(e) = summary.last_eval {
        println!(
            "final evaluation: return {:.1}; {}",
            e.mean_return,
            e.exits()
        );
    }
    Ok(0)
}

/// Offline retraining from a Minari dataset (`crate::minari::Dataset`):
/// a new run of the dataset's task (the defaults for it, then the
/// overrides; `steps` the dataset's transitions unless given) on its
/// transitions, recorded with the dataset's id and digest as its source.
fn retrain_minari(a: &ReplayArgs) -> anyhow::Result<u8> {
    if a.until.is_some() || a.sequential {
        anyhow::bail!(
            "--until and --sequential verify a recording; a Minari dataset is retrained from (use --steps for a shorter run)"
        );
    }
    let data = crate::minari::Dataset::read(&a.file)?;
    let user = a.overrides.lines().map_err(anyhow::Error::msg)?;
    let n: usize = data.episodes.iter().map(|e| e.rewards.len()).sum();
    let mut lines = vec![format!("env.name={:?}", data.env), format!("steps={n}")];
    lines.extend(user.iter().cloned());
    let cfg = build_config(None, None, &lines)?;
    if cfg.env.name != data.env {
        anyhow::bail!(
            "{}: a dataset of {}, not {}: its transitions are that task's",
            a.file.display(),
            data.env,
            cfg.env.name
        );
    }
    if cfg.agent == crate::config::AgentKind::Mg {
        anyhow::bail!(
            "agent mg learns on-policy and cannot retrain offline from a dataset's actions"
        );
    }
    if cfg.steps as usize > n {
        anyhow::bail!(
            "--steps {} exceeds the {n} transitions of {}",
            cfg.steps,
            a.file.display()
        );
    }
    let region = crate::minari::Region::of(&cfg).context("a dataset's task has a risky region")?;
    let transitions = data.transitions(&region);
    let out = match &a.out {
        Some(p) => p.clone(),
        None => {
            let stem = data.id.replace('/', "_");
            super::common::fresh_recording_path(&format!("{stem}.offline"))
        }
    };
    let provenance = pb::Provenance {
        path: data.data.display().to_string(),
        sha256: data.sha256.clone(),
        overrides: user,
        minari_dataset: data.id.clone(),
    };
    let from = format!("Minari dataset {} (sha256 {})", data.id, &data.sha256[..16]);
    train_offline(a, &cfg, transitions, provenance, &out, &from)
}

/// A tabular recording holds no training transitions to learn from: its
/// experiment is re-run from the recorded config and seed, and every message
/// is compared with the recorded one.
fn replay_tabular(a: &ReplayArgs, rec: &Recording) -> anyhow::Result<u8> {
    use crate::tabular::experiments::{self, TabularConfig};
    if a.until.is_some() || a.sequential {
        anyhow::bail!(
            "{}: --until and --sequential are for training runs; a tabular experiment is re-run whole",
            a.file.display()
        );
    }
    if !a.overrides.is_empty() {
        anyhow::bail!(
            "{}: a tabular recording is retrained with `rsvac tabular` and a changed config, not replay overrides",
            a.file.display()
        );
    }
    let cfg = TabularConfig::from_toml(&rec.header.config_toml).map_err(|e| {
        anyhow::anyhow!(
            "{}: the recorded config does not parse in this version: {e}",
            a.file.display()
        )
    })?;
    let mut memory = crate::sink::Memory::default();
    memory.event(&Event::Header(rec.header.clone()))?;
    match rec.header.env.as_str() {
        "three-arms" => {
            experiments::run_three_arms(&cfg, &mut memory)?;
        }
        _ => {
            experiments::run_cliff(&cfg, &mut memory)?;
        }
    }
    let recorded: Vec<&crate::recording::reader::RecordedMessage> = rec
        .messages
        .iter()
        .filter(|m| m.channel.deterministic)
        .collect();
    let emitted: Vec<&Event> = memory
        .0
        .iter()
        .filter(|e| e.channel().deterministic)
        .collect();
    for (i, (m, e)) in recorded.iter().zip(&emitted).enumerate() {
        let bytes = e.encode();
        if m.channel != e.channel() || m.data != bytes {
            let what = if m.channel != e.channel() {
                format!(
                    "channel expected {}, got {}",
                    m.channel.topic,
                    e.channel().topic
                )
            } else {
                let d = first_difference(m.channel.schema, &m.data, &bytes);
                format!(
                    "{} field {} expected {}, got {}",
                    m.channel.topic, d.field, d.expected, d.actual
                )
            };
            println!("diverged at message {i} (step {}): {what}", e.step());
            return Ok(3);
        }
    }
    if recorded.len() != emitted.len() {
        println!(
            "diverged: the recording has {} messages, the re-run {}",
            recorded.len(),
            emitted.len()
        );
        return Ok(3);
    }
    println!("reproduced: {} messages identical", recorded.len());
    Ok(0)
}
