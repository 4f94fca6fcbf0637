//! `rsvac fork`: a new run that goes on from a recorded run's snapshot
//! with changed settings (docs/architecture.md, "Forks"): "what if this
//! policy had switched to β = −8 after 10⁵ steps", without the 10⁵ steps
//! again.
//!
//! The new file holds the parent's messages up to the snapshot (its
//! header replaced by the fork's, which names the parent, its SHA-256 and
//! the step, and the configs the copied steps ran under), then the steps
//! the fork ran live under its own config. `rsvac replay` of it re-runs
//! those configs in turn from step 0 ([`crate::fork::Lineage`]) and checks
//! every message, the parent's copied ones included; the parent file is
//! not needed for it.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;

use super::common::{Overrides, build_config};
use crate::config::Config;
use crate::event::Event;
use crate::pb;
use crate::recording::Recording;
use crate::rng::{Stream, StreamName};
use crate::sink::Sink;
use crate::source::{Live, Source};

#[derive(Debug, Args)]
pub struct ForkArgs {
    /// The recording to fork: a live run recorded by this build with a
    /// snapshot after STEP steps (`rsvac info FILE` lists its snapshots).
    pub file: PathBuf,
    /// Go on from the snapshot after this many steps.
    #[arg(long, value_name = "STEP")]
    pub at: u64,
    #[command(flatten)]
    pub overrides: Overrides,
    /// Output file (default: recordings/<FILE's name>.fork<STEP>.mcap).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    #[command(flatten)]
    pub viz: super::common::RerunArgs,
}

pub fn run(a: ForkArgs) -> anyhow::Result<u8> {
    let rec = Recording::open(&a.file)?;
    let file = a.file.display();
    let lines = a.overrides.lines().map_err(anyhow::Error::msg)?;
    let at = a.at;
    let out = match &a.out {
        Some(p) => p.clone(),
        None => {
            let stem = a
                .file
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_else(|| "run".into());
            super::common::fresh_recording_path(&format!("{stem}.fork{at}"))
        }
    };
    let viz = a.viz.targets()?;
    let summary = fork(&rec, at, &lines, &out, a.quiet, &viz)?;
    println!(
        "forked {file} (sha256 {}) after step {at} with {}: {} steps, {} episodes, {} updates in {}",
        &rec.sha256[..16],
        match lines.is_empty() {
            true => "its own settings".to_string(),
            false => lines.join(" "),
        },
        summary.steps,
        summary.episodes,
        summary.updates,
        out.display()
    );
    let status = super::common::stop_status(&summary.stop, &out);
    if status != 0 {
        return Ok(status);
    }
    if let Some(e) = &summary.last_eval {
        println!("{}", super::common::final_evaluation(e));
    }
    println!("  verify:   rsvac replay {}", out.display());
    Ok(0)
}

/// Forks the run `rec` holds after `at` steps with the overrides `lines`
/// into `out`: checks that the fork can be made (this build's run, a
/// snapshot on its cadence there, only keys [`crate::fork::refusal`]
/// allows changed), restores the snapshot into a trainer of the new config
/// and runs it live to its end, the parent's messages before the snapshot
/// copied first.
pub fn fork(
    rec: &Recording,
    at: u64,
    lines: &[String],
    out: &Path,
    quiet: bool,
    viz: &crate::view::Targets,
) -> anyhow::Result<crate::trainer::RunSummary> {
    let file = rec.path.display();
    if crate::tabular::experiments::is_tabular(&rec.header.env) {
        anyhow::bail!("{file}: a tabular experiment has no snapshots to fork");
    }
    if rec.header.source.is_some() {
        anyhow::bail!(
            "{file}: an offline retraining learns from another run's actions; fork a live run"
        );
    }
    let parent = Config::from_recorded_toml(&rec.header.config_toml)
        .with_context(|| format!("{file}: the recorded config does not parse in this version"))?;
    // The copied messages must be what this build emits, for the fork to
    // replay.
    if !super::resume::this_builds(rec, &parent)? {
        anyhow::bail!(
            "{file}: recorded by rsvac {} (commit {}), not this build (commit {}): fork it with the build that recorded it, or record it again",
            rec.header.crate_version,
            rec.header.git_commit,
            env!("RSVAC_GIT_COMMIT")
        );
    }
    let snaps = super::resume::snapshots(rec);
    let Some((cut, snap)) = snaps.iter().find(|(_, s)| s.step + 1 == at).cloned() else {
        let have: Vec<String> = snaps
            .iter()
            .map(|(_, s)| (s.step + 1).to_string())
            .collect();
        anyhow::bail!(
            "{file} has no snapshot after step {at}: {}",
            match have.is_empty() {
                true => format!(
                    "it has none (record with --set recording.snapshot_every=N, a multiple of recording.checkpoint_every = {})",
                    parent.recording.checkpoint_every
                ),
                false => format!("its snapshots are after steps {}", have.join(", ")),
            }
        );
    };
    let lineage = crate::fork::lineage(&rec.header).with_context(|| format!("{file}"))?;
    // Where the snapshot was taken, the config of the steps before it.
    let mut from = 0;
    let (taker, _) = lineage
        .iter()
        .find(|(_, until)| {
            let inside = at > from && at <= *until;
            from = *until;
            inside
        })
        .with_context(|| format!("{file}: its lineage does not reach step {at}"))?;
    if !at.is_multiple_of(taker.recording.snapshot_every.max(1)) {
        anyhow::bail!(
            "{file}: its snapshot after step {at} was taken by a signal, not on the run's cadence (recording.snapshot_every = {}): fork at one of the others",
            taker.recording.snapshot_every
        );
    }
    // The steps before the snapshot ran under `taker` (a fork's parent's
    // config, where the snapshot is before its own fork): the new run is
    // `taker` changed as asked.
    let cfg = build_config(None, Some(taker.clone()), lines)?;
    if let Some(why) = crate::fork::refusal(taker, &cfg, at) {
        anyhow::bail!("cannot fork {file}: {why}");
    }
    if out == rec.path
        || (out.exists()
            && std::fs::canonicalize(out).ok() == std::fs::canonicalize(&rec.path).ok())
    {
        anyhow::bail!("{file}: a fork is written beside its parent, not over it (--out)");
    }
    let mut source: Box<dyn Source> = Box::new(Live {
        env: crate::env::make(&cfg, Stream::new(cfg.seed, StreamName::Env))?,
    });
    let transitions = rec.transitions()?;
    let checkpoints = super::resume::checkpoints(rec)?;
    let mut trainer = super::resume::restore_at(
        rec,
        &cfg,
        cut,
        &snap,
        &transitions,
        &checkpoints,
        &mut *source,
    )
    .with_context(|| format!("cannot fork {file} at its snapshot after step {at}"))?;
    let mut header = trainer.header(None);
    header.fork = Some(pb::Fork {
        path: rec.path.display().to_string(),
        sha256: rec.sha256.clone(),
        step: at,
        overrides: lines.to_vec(),
        before: crate::fork::before(&lineage, at),
    });
    let head = header.clone();
    let mut copy = |sink: &mut dyn Sink| -> anyhow::Result<()> {
        sink.event(&Event::Header(head.clone()))?;
        super::resume::copy_prefix(rec, cut + 1, false, sink)
    };
    let to = super::common::ToFile {
        prefix: Some(&mut copy),
        ..super::common::ToFile::new(out, quiet, viz)
    };
    super::common::train_to_file(&mut trainer, &mut *source, header, &cfg, to)
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use crate::cli::resume::tests::attachments;
    use crate::config::{AgentKind, Config};
    use crate::recording::{Recording, step_of};

    /// Each checked message of `r`: (channel, step, bytes), in file order.
    fn checked(r: &Recording) -> Vec<(&'static str, u64, Vec<u8>)> {
        r.messages
            .iter()
            .filter(|m| m.channel.checked())
            .map(|m| (m.channel.topic, step_of(m.log_time), m.data.clone()))
            .collect()
    }

    /// `rsvac replay FILE`: Ok(0) when every message reproduces.
    fn replays(path: &Path) -> anyhow::Result<u8> {
        crate::cli::replay::run(crate::cli::replay::ReplayArgs {
            file: path.to_path_buf(),
            overrides: Default::default(),
            until: None,
            sequential: false,
            out: None,
            quiet: true,
            viz: Default::default(),
        })
    }

    /// Settings each agent's fork changes: its own section's, and the
    /// environment's, schedule's, evaluations' and recording's that every
    /// agent reads.
    fn changes(cfg: &Config) -> Vec<String> {
        let mut v: Vec<&str> = vec![
            "steps=420",
            "env.stochastic2d.noise_std=0.8",
            "env.stochastic2d.step_reward=-0.2",
            "eval.every=60",
            "eval.episodes=3",
            "recording.checkpoint_every=20",
            "recording.snapshot_every=180",
            "schedule.parallel=false",
        ];
        let td3 = [
            "td3.lr=0.001",
            "td3.gamma=0.95",
            "td3.tau=0.01",
            "td3.batch_size=64",
            "td3.policy_delay=3",
            "td3.exploration_noise=0.3",
            "td3.target_noise=0.1",
            "td3.noise_clip=0.3",
        ];
        let sac = [
            "sac.lr=0.001",
            "sac.gamma=0.95",
            "sac.tau=0.01",
            "sac.batch_size=64",
            "sac.alpha=0.05",
        ];
        let model = [
            "model.lr=0.001",
            "model.batch_size=64",
            "model.log_ratio=\"dynamics\"",
            "schedule.model_every=2",
            "schedule.rollouts=64",
            "schedule.updates_per_step=2",
        ];
        match cfg.agent {
            AgentKind::Td3 => v.extend(td3),
            AgentKind::SacNets => v.extend(sac),
            AgentKind::RsvacTd3 => v.extend(td3.into_iter().chain(model).chain(["beta=4.0"])),
            AgentKind::RsvacSac if cfg.dual_beta.enabled => {
                v.extend(sac.into_iter().chain(model));
                v.extend(["dual_beta.epsilon=0.5", "dual_beta.lr=0.01"]);
            }
            AgentKind::RsvacSac => v.extend(sac.into_iter().chain(model).chain(["beta=-8.0"])),
            AgentKind::MvpiTd3 => v.extend(["mvpi.lambda=0.8", "td3.lr=0.001"]),
            AgentKind::ExptdTd3 => v.extend(["exptd.risk=-2.0", "exptd.max_exponent=10.0"]),
            AgentKind::Mg => v.extend([
                "mg.lambda=0.5",
                "mg.epochs=3",
                "mg.minibatch=32",
                "mg.clip=0.1",
                "mg.lr=0.001",
                "mg.gamma=0.95",
                "mg.gae_lambda=0.9",
            ]),
        }
        v.into_iter().map(String::from).collect()
    }

    /// For every agent on the 2D world (and rsVAC-SAC with dual β): a fork
    /// that changes nothing is its parent, message for message and
    /// attachment for attachment, its header but its provenance aside; a
    /// fork that changes its agent's settings holds its parent's messages
    /// before the fork and others after it, and replays bit for bit from
    /// itself alone; so does a fork of that fork after its own fork point
    /// and one before it.
    #[test]
    fn forks_copy_their_parents_prefix_go_on_as_asked_and_replay() {
        let viz = crate::view::Targets::default();
        for mut cfg in crate::trainer::tests::snapshot_cases_2d() {
            cfg.recording.snapshot_every = 120;
            let what = format!("{} on {}", cfg.agent, cfg.env.name);
            let dir = tempfile::tempdir().unwrap();
            let parent = dir.path().join("parent.mcap");
            super::super::record::record(&cfg, &parent, true, &viz).unwrap();
            let p = Recording::open(&parent).unwrap();

            let same = dir.path().join("same.mcap");
            super::fork(&p, 240, &[], &same, true, &viz).unwrap();
            let s = Recording::open(&same).unwrap();
            assert_eq!(checked(&s), checked(&p), "{what}: the unchanged fork");
            assert!(attachments(&s) == attachments(&p), "{what}: attachments");
            let f = s.header.fork.as_ref().expect("a fork's header names it");
            assert_eq!(
                (f.path.as_str(), f.sha256.as_str(), f.step),
                (parent.to_str().unwrap(), p.sha256.as_str(), 240),
                "{what}"
            );
            assert_eq!(f.before.len(), 1, "{what}");
            assert_eq!(f.before[0].config_toml, p.header.config_toml, "{what}");

            let lines = changes(&cfg);
            let changed = dir.path().join("changed.mcap");
            super::fork(&p, 240, &lines, &changed, true, &viz).unwrap();
            let c = Recording::open(&changed).unwrap();
            let before = |r: &Recording| -> Vec<_> {
                checked(r).into_iter().filter(|m| m.1 < 240).collect()
            };
            assert_eq!(before(&c), before(&p), "{what}: the copied prefix");
            assert_ne!(
                checked(&c),
                checked(&p),
                "{what}: {lines:?} changed nothing"
            );
            assert_eq!(c.header.total_steps, 420, "{what}");
            assert_eq!(replays(&changed).unwrap(), 0, "{what}: the fork replays");

            if cfg.agent == AgentKind::RsvacTd3 {
                // Its own snapshot after 360 steps (every 180 from the fork's
                // config), and its parent's after 120, before its fork.
                for at in [360, 120] {
                    let again = dir.path().join(format!("again{at}.mcap"));
                    let more = ["td3.tau=0.02".to_string()];
                    super::fork(&c, at, &more, &again, true, &viz).unwrap();
                    let a = Recording::open(&again).unwrap();
                    let lineage = &a.header.fork.as_ref().unwrap().before;
                    assert_eq!(lineage.len(), if at == 360 { 2 } else { 1 }, "{what}");
                    assert_eq!(replays(&again).unwrap(), 0, "{what}: fork at {at}");
                }
            }
        }
    }

    /// A fork killed inside its copied prefix, between its fork and its
    /// own first snapshot, and after that one, resumes into the fork never
    /// killed: from the lineage re-run from step 0 (the whole snapshot
    /// before the fork is the parent's, of another config), from the
    /// snapshot it was forked at, and from its own.
    #[test]
    fn a_killed_fork_resumes_to_the_bits_of_the_fork_never_killed() {
        let viz = crate::view::Targets::default();
        let mut cfg = crate::trainer::tests::snapshot_cases_2d()
            .into_iter()
            .find(|c| c.agent == AgentKind::RsvacTd3)
            .unwrap();
        cfg.recording.snapshot_every = 120;
        cfg.recording.flush_min_steps = 10;
        cfg.recording.flush_max_steps = 20;
        let dir = tempfile::tempdir().unwrap();
        let parent = dir.path().join("parent.mcap");
        super::super::record::record(&cfg, &parent, true, &viz).unwrap();
        let p = Recording::open(&parent).unwrap();
        let whole = dir.path().join("fork.mcap");
        let lines = changes(&cfg);
        super::fork(&p, 240, &lines, &whole, true, &viz).unwrap();
        let bytes = std::fs::read(&whole).unwrap();
        let full = Recording::open(&whole).unwrap();
        // Where each snapshot's attachment starts, and its size.
        let place = |step: u64| -> (usize, usize) {
            let name = format!("snapshot-{:09}.safetensors", step - 1);
            let at = bytes
                .windows(name.len())
                .position(|w| w == name.as_bytes())
                .unwrap();
            let size = full.attachment(&name).unwrap().len();
            (at, size)
        };
        let (s240, n240) = place(240);
        let (s360, n360) = place(360);
        let cuts = [
            (s240 + 1000, None),
            ((s240 + n240 + s360) / 2, Some(240)),
            ((s360 + n360 + bytes.len()) / 2, Some(360)),
        ];
        for (i, (cut, from)) in cuts.into_iter().enumerate() {
            let path = dir.path().join(format!("killed{i}.mcap"));
            std::fs::write(&path, &bytes[..cut]).unwrap();
            let rec = Recording::open(&path).unwrap();
            assert!(rec.truncated.is_some(), "cut {i}");
            let outcome = super::super::resume::resume(&rec, &path, false, true, &viz).unwrap();
            let super::super::resume::Outcome::Resumed { snapshot, .. } = outcome else {
                panic!("cut {i} is complete");
            };
            assert_eq!(snapshot.map(|s| s.0), from, "cut {i}");
            let resumed = Recording::open(&path).unwrap();
            let (text, same) = super::super::diff::render(&full, &resumed);
            assert!(same, "cut {i} (from {from:?}): {text}");
            assert!(attachments(&resumed) == attachments(&full), "cut {i}");
        }
    }
}
