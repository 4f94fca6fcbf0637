//! `rsvac resume`: finish a run that was killed (a truncated recording) or
//! interrupted (SIGINT, SIGTERM), into one file that holds the whole run
//! (docs/architecture.md, "Resuming a run").
//!
//! A run's state (networks, optimiser moments, buffers, random streams, the
//! environment's simulator) is not in its recording, but everything that
//! made it is: the config, the seed, and every step's messages. So resume
//! re-runs the recorded config from step 0 on a live environment, as
//! `record` did, and checks each message the re-run emits against the
//! recording's, in order, on every deterministic channel (the transitions
//! hold the actions and what the environment did with them, so the live
//! environment is re-stepped through the recorded actions and checked
//! against them). Past the end of the recording it goes on live. The new
//! file is written beside the old one and takes its name once it holds
//! every message the old one had: at any moment the path names the longer
//! of the two, and a resume that is itself killed can be resumed.
//!
//! The prefix costs what it cost the first time (it is recomputed, not
//! loaded); what resume adds over re-recording is the proof that the file
//! it finishes is the run it says it is.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;

use crate::compare::first_difference;
use crate::config::Config;
use crate::event::{self, Event};
use crate::pb;
use crate::recording::reader::RecordedMessage;
use crate::recording::{Recording, step_of};
use crate::rng::{Stream, StreamName};
use crate::sink::Sink;
use crate::source::{Divergence, Live, Recorded, Source};
use crate::trainer::{RunSummary, Trainer};

#[derive(Debug, Args)]
pub struct ResumeArgs {
    /// The recording of the killed or interrupted run.
    pub file: PathBuf,
    /// Write the whole run here and leave FILE as it is (default: the new
    /// file replaces FILE once it holds everything FILE held).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    #[command(flatten)]
    pub viz: super::common::RerunArgs,
}

/// Checks each event on a checked channel against the next message of the
/// recorded prefix; past the prefix, lets everything through.
struct PrefixCheck {
    expected: VecDeque<RecordedMessage>,
    matched: usize,
    /// The re-run was interrupted (a signal to resume itself): what it did
    /// not get to is not a difference.
    interrupted: bool,
}

impl Sink for PrefixCheck {
    fn event(&mut self, e: &Event) -> anyhow::Result<()> {
        let c = e.channel();
        if !c.checked() {
            return Ok(());
        }
        if let Event::End(end, _) = e
            && end.stop() == pb::Stop::Interrupted
        {
            self.interrupted = true;
            return Ok(());
        }
        let Some(m) = self.expected.pop_front() else {
            return Ok(());
        };
        let data = e.encode();
        let d = if m.channel != c || step_of(m.log_time) != e.step() {
            Some(Divergence {
                step: e.step(),
                field: format!("message {} of the recorded prefix", self.matched),
                expected: format!("{} at step {}", m.channel.topic, step_of(m.log_time)),
                actual: format!("{} at step {}", c.topic, e.step()),
            })
        } else if m.data != data {
            let d = first_difference(c.schema, &m.data, &data);
            Some(Divergence {
                step: e.step(),
                field: format!("{} {}", c.topic, d.field),
                expected: d.expected,
                actual: d.actual,
            })
        } else {
            None
        };
        if let Some(d) = d {
            return Err(anyhow::Error::from(d).context("its recorded prefix does not verify"));
        }
        self.matched += 1;
        Ok(())
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        if self.interrupted {
            return Ok(());
        }
        match self.expected.front() {
            None => Ok(()),
            Some(m) => Err(anyhow::Error::from(Divergence {
                step: step_of(m.log_time),
                field: format!("{} (message count)", m.channel.topic),
                expected: format!("{} more recorded messages", self.expected.len()),
                actual: "the re-run ended".into(),
            })
            .context("its recorded prefix does not verify")),
        }
    }
}

pub fn run(a: ResumeArgs) -> anyhow::Result<u8> {
    let rec = Recording::open(&a.file)?;
    let out = a.out.clone().unwrap_or_else(|| a.file.clone());
    let viz = a.viz.targets()?;
    let outcome = resume(&rec, &out, a.quiet, &viz)?;
    Ok(report(&rec, &out, outcome))
}

/// What [`resume`] did.
pub enum Outcome {
    /// The file holds a complete run already.
    Complete,
    /// The run was re-run through its prefix (`matched` messages, `steps`
    /// transitions) and went on into `out`.
    Resumed {
        summary: Box<RunSummary>,
        matched: usize,
        /// The messages of the recorded prefix (more than `matched` if the
        /// resume was itself interrupted before it re-ran them all).
        prefix: usize,
        steps: usize,
    },
}

/// Prints what `outcome` means and returns the exit status.
pub fn report(rec: &Recording, out: &Path, outcome: Outcome) -> u8 {
    let file = rec.path.display();
    match outcome {
        Outcome::Complete => {
            println!(
                "{file} is complete ({} of {} steps): nothing to resume",
                rec.header.total_steps, rec.header.total_steps
            );
            0
        }
        Outcome::Resumed {
            summary,
            matched,
            prefix,
            steps: _,
        } if matched < prefix => {
            println!(
                "interrupted while re-running {file}'s recorded prefix ({matched} of its {prefix} messages identical so far); {file} is as it was"
            );
            super::common::stop_status(&summary.stop, &rec.path)
        }
        Outcome::Resumed {
            summary,
            matched,
            prefix: _,
            steps,
        } => {
            println!(
                "resumed {file} after its {steps} recorded steps (every one of its {matched} messages re-run and identical): {} steps, {} episodes, {} updates in {}",
                summary.steps,
                summary.episodes,
                summary.updates,
                out.display()
            );
            super::common::stop_status(&summary.stop, out)
        }
    }
}

/// Finishes the run `rec` holds into `out` (which may be `rec`'s own path:
/// the new file then replaces it once it holds all it held). An error whose
/// chain holds a [`Divergence`] is a prefix that does not verify; `rec`'s
/// file is then as it was.
pub fn resume(
    rec: &Recording,
    out: &Path,
    quiet: bool,
    viz: &crate::view::Targets,
) -> anyhow::Result<Outcome> {
    let file = rec.path.display();
    if crate::tabular::experiments::is_tabular(&rec.header.env) {
        anyhow::bail!(
            "{file}: a tabular experiment is not resumed; re-run it with `rsvac tabular` (seconds)"
        );
    }
    if let Some(e) = rec.end()? {
        match e.stop() {
            pb::Stop::Completed => return Ok(Outcome::Complete),
            pb::Stop::Diverged => anyhow::bail!(
                "{file}: the run {}; resumed, it would diverge at the same update: record it again with other settings",
                e.reason
            ),
            pb::Stop::Interrupted => {}
        }
    }
    let cfg = Config::from_recorded_toml(&rec.header.config_toml)
        .with_context(|| format!("{file}: the recorded config does not parse in this version"))?;
    if cfg.to_toml() != rec.header.config_toml {
        anyhow::bail!(
            "{file}: recorded by rsvac {} (commit {}) in an older config format; resume continues recordings of this version's format only (record the run again)",
            rec.header.crate_version,
            rec.header.git_commit
        );
    }
    super::replay::warn_host(rec, &cfg)?;
    // Everything the re-run must reproduce: every checked message but the
    // interruption's end message.
    let expected: VecDeque<RecordedMessage> = rec
        .messages
        .iter()
        .filter(|m| m.channel.checked() && m.channel != event::END)
        .cloned()
        .collect();
    let steps = rec.count(event::TRANSITION);
    let mut source: Box<dyn Source> = match &rec.header.source {
        None => Box::new(Live {
            env: crate::env::make(&cfg, Stream::new(cfg.seed, StreamName::Env))?,
        }),
        Some(p) => Box::new(Recorded::new(offline_source(&rec.path, p)?, false)),
    };
    let mut trainer = Trainer::new(&cfg, true)?;
    let header = trainer.header(rec.header.source.clone());
    // The same file, however its two paths are spelled.
    let same = out == rec.path
        || (out.exists()
            && std::fs::canonicalize(out).ok() == std::fs::canonicalize(&rec.path).ok());
    let staged = same.then(|| {
        let mut name = rec.path.as_os_str().to_owned();
        name.push(".resuming");
        (PathBuf::from(name), expected.len())
    });
    let tmp = staged.as_ref().map(|s| s.0.clone());
    let prefix = expected.len();
    let mut check = PrefixCheck {
        expected,
        matched: 0,
        interrupted: false,
    };
    let to = super::common::ToFile {
        out,
        quiet,
        viz,
        staged,
        check: Some(&mut check),
    };
    let result = super::common::train_to_file(&mut trainer, &mut *source, header, &cfg, to);
    // A new file still under its staging name has less than the old one (the
    // resume was interrupted before it had all of it): the old one stays.
    if let Some(t) = tmp.as_ref().filter(|t| result.is_ok() && t.exists()) {
        let _ = std::fs::remove_file(t);
    }
    match result {
        Ok(summary) => Ok(Outcome::Resumed {
            summary: Box::new(summary),
            matched: check.matched,
            prefix,
            steps,
        }),
        Err(e) => {
            // Before its promotion the new file is only a partial copy; after
            // it, this name is gone.
            if let Some(t) = &tmp {
                let _ = std::fs::remove_file(t);
            }
            Err(e.context(format!("cannot resume {file}")))
        }
    }
}

/// The transitions an offline retraining learnt from: its source recording,
/// which must be the file it was made from.
fn offline_source(file: &Path, p: &pb::Provenance) -> anyhow::Result<Vec<pb::Transition>> {
    let src = Recording::open(Path::new(&p.path)).with_context(|| {
        format!(
            "{}: an offline retraining resumes from its source recording",
            file.display()
        )
    })?;
    if src.sha256 != p.sha256 {
        anyhow::bail!(
            "{}: its source {} has changed since (sha256 {}, recorded {})",
            file.display(),
            p.path,
            &src.sha256[..16],
            p.sha256.get(..16).unwrap_or(&p.sha256)
        );
    }
    Ok(src.transitions()?)
}

#[cfg(test)]
mod tests {
    use sha2::{Digest as _, Sha256};

    use crate::config::{AgentKind, Config};
    use crate::event::{self, Event};
    use crate::pb;
    use crate::recording::{Recording, step_of};
    use crate::rng::{Stream, StreamName};
    use crate::sink::Memory;
    use crate::source::Live;
    use crate::state::State;
    use crate::trainer::Trainer;

    /// A recording made with `recording.snapshot_every` carries each
    /// snapshot as the attachment its message names, of the size and
    /// SHA-256 it gives; a run that goes on from the first, with the
    /// recorded transitions before it, emits every checked message the file
    /// holds after it, byte for byte.
    #[test]
    fn a_recording_carries_its_snapshots_and_goes_on_from_them() {
        let mut cfg = Config::for_run("stochastic2d", AgentKind::RsvacTd3);
        cfg.steps = 240;
        cfg.schedule.start_steps = 60;
        cfg.recording.checkpoint_every = 40;
        cfg.recording.snapshot_every = 120;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let viz = crate::view::Targets::default();
        super::super::record::record(&cfg, &path, true, &viz).unwrap();
        let rec = Recording::open(&path).unwrap();
        let snaps: Vec<pb::Snapshot> = rec
            .messages
            .iter()
            .filter(|m| m.channel == event::SNAPSHOT)
            .map(|m| match Event::decode(m.channel, &m.data).unwrap() {
                Event::Snapshot(s, _) => s,
                e => panic!("{e:?} on the snapshot channel"),
            })
            .collect();
        assert_eq!(snaps.iter().map(|s| s.step).collect::<Vec<_>>(), [119]);
        let s = &snaps[0];
        let bytes = rec.attachment(&s.attachment).unwrap();
        assert_eq!(
            (bytes.len() as u64, hex::encode(Sha256::digest(&bytes))),
            (s.size, s.sha256.clone())
        );
        let at = s.step + 1;
        let prefix = rec
            .transitions()
            .unwrap()
            .into_iter()
            .filter(|t| t.step < at)
            .collect();
        let mut t = Trainer::new(&cfg, true).unwrap();
        t.resume_from(State::from_bytes(&bytes).unwrap(), prefix);
        let mut live = Live {
            env: crate::env::make(&cfg, Stream::new(cfg.seed, StreamName::Env)).unwrap(),
        };
        let mut sink = Memory::default();
        t.run(&mut live, &mut sink, t.header(None)).unwrap();
        let resumed: Vec<(&str, u64, Vec<u8>)> = sink
            .0
            .iter()
            .filter(|e| e.channel().checked())
            .map(|e| (e.channel().topic, e.step(), e.encode()))
            .collect();
        let recorded: Vec<(&str, u64, Vec<u8>)> = rec
            .messages
            .iter()
            .filter(|m| m.channel.checked() && step_of(m.log_time) >= at)
            .map(|m| (m.channel.topic, step_of(m.log_time), m.data.clone()))
            .collect();
        assert!(
            recorded.len() > 200,
            "{} messages after the snapshot",
            recorded.len()
        );
        assert_eq!(resumed, recorded);
    }
}
