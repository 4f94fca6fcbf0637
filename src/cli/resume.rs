//! `rsvac resume`: finish a run that was killed (a truncated recording) or
//! interrupted (SIGINT, SIGTERM), into one file that holds the whole run
//! (docs/architecture.md, "Resuming a run").
//!
//! A recording made with `recording.snapshot_every` carries the learner's
//! whole state every so many steps (docs/architecture.md, "Snapshots").
//! Resume goes on from the last snapshot the file holds whole and that is
//! the run's own: its SHA-256 is the one its message names, and its
//! networks, restored, hash to the checkpoint recorded at its step (else
//! the snapshot before it). The new file gets the old one's messages and
//! attachments up to that snapshot as they are; the run goes on from it,
//! and every message it emits that the old file holds (the steps after the
//! snapshot that were recorded before the kill) is checked against the
//! recorded one. The cost is the steps after the snapshot, not the run.
//!
//! Without a snapshot (or with `--verify-prefix`), resume re-runs the
//! recorded config from step 0 on a live environment, as `record` did, and
//! checks each message the re-run emits against the recording's, in order,
//! on every deterministic channel (the transitions hold the actions and
//! what the environment did with them, so the live environment is
//! re-stepped through the recorded actions and checked against them). The
//! prefix then costs what it cost the first time; what the re-run adds is
//! the proof that the file it finishes is the run it says it is.
//!
//! Past the end of the recording the run goes on live. The new file is
//! written beside the old one and takes its name once it holds every
//! message the old one had: at any moment the path names the longer of the
//! two, and a resume that is itself killed can be resumed.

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
use crate::state::State;
use crate::trainer::{Run, RunSummary, Trainer};
use prost::Message as _;
use sha2::{Digest as _, Sha256};

#[derive(Debug, Args)]
pub struct ResumeArgs {
    /// The recording of the killed or interrupted run.
    pub file: PathBuf,
    /// Write the whole run here and leave FILE as it is (default: the new
    /// file replaces FILE once it holds everything FILE held).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Re-run the whole recorded prefix from step 0 and check every message
    /// of it, rather than go on from the file's last snapshot.
    #[arg(long)]
    pub verify_prefix: bool,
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
    let outcome = resume(&rec, &out, a.verify_prefix, a.quiet, &viz)?;
    Ok(report(&rec, &out, outcome))
}

/// What [`resume`] did.
pub enum Outcome {
    /// The file holds a complete run already.
    Complete,
    /// The run was re-run through its prefix (`matched` messages, `steps`
    /// transitions), or from the snapshot after `snapshot` steps through the
    /// messages recorded after it, and went on into `out`.
    Resumed {
        summary: Box<RunSummary>,
        /// The steps before the snapshot it went on from, and the messages
        /// copied from the old file up to it.
        snapshot: Option<(u64, usize)>,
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
            snapshot,
            matched,
            prefix,
            steps: _,
        } if matched < prefix => {
            let what = match snapshot {
                None => format!("{file}'s recorded prefix"),
                Some((n, _)) => format!("what {file} recorded after its snapshot after step {n}"),
            };
            println!(
                "interrupted while re-running {what} ({matched} of its {prefix} messages identical so far); {file} is as it was"
            );
            super::common::stop_status(&summary.stop, &rec.path)
        }
        Outcome::Resumed {
            summary,
            snapshot,
            matched,
            prefix: _,
            steps,
        } => {
            let how = match snapshot {
                None => format!(
                    "after its {steps} recorded steps (every one of its {matched} messages re-run and identical)"
                ),
                Some((n, copied)) => format!(
                    "from its snapshot after step {n} of its {steps} recorded steps ({copied} messages copied, the {matched} after it re-run and identical)"
                ),
            };
            println!(
                "resumed {file} {how}: {} steps, {} episodes, {} updates in {}",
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
/// file is then as it was. `verify_prefix` re-runs the prefix from step 0
/// even where the file holds a snapshot to go on from.
pub fn resume(
    rec: &Recording,
    out: &Path,
    verify_prefix: bool,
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
    let offline = match &rec.header.source {
        None => None,
        Some(p) => Some(offline_source(&rec.path, p)?),
    };
    let make_source = || -> anyhow::Result<Box<dyn Source>> {
        Ok(match &offline {
            None => Box::new(Live {
                env: crate::env::make(&cfg, Stream::new(cfg.seed, StreamName::Env))?,
            }),
            Some(t) => Box::new(Recorded::new(t.clone(), false)),
        })
    };
    // Everything the new file must hold to replace the old one: every
    // checked message but the interruption's end message.
    let resumes = |m: &&RecordedMessage| m.channel.checked() && m.channel != event::END;
    let total = rec.messages.iter().filter(resumes).count();
    let start = match verify_prefix {
        true => None,
        false => {
            let (start, notes) = from_snapshot(rec, &cfg, &make_source)?;
            for n in notes {
                eprintln!("rsvac: {file}: {n}");
            }
            start
        }
    };
    let mut header = Trainer::new(&cfg, false)?.header(rec.header.source.clone());
    header.fork = rec.header.fork.clone();
    // Re-run from step 0, a fork's steps re-run under the configs they ran
    // under (crate::fork).
    let (mut trainer, mut source, cut): (Box<dyn Run>, Box<dyn Source>, _) = match start {
        Some(s) => (Box::new(s.trainer), s.source, Some((s.cut, s.steps))),
        None if rec.header.fork.is_some() => {
            let segments = crate::fork::lineage(&rec.header).with_context(|| format!("{file}"))?;
            let first = &segments[0].0;
            let env = crate::env::make(first, Stream::new(first.seed, StreamName::Env))?;
            let lineage = crate::fork::Lineage::new(segments, true)?.live();
            (Box::new(lineage), Box::new(Live { env }), None)
        }
        None => (Box::new(Trainer::new(&cfg, true)?), make_source()?, None),
    };
    // What the run must reproduce: the checked messages after the snapshot
    // (after the header's place without one).
    let after = cut.map_or(0, |(i, _)| i + 1);
    let expected: VecDeque<RecordedMessage> = rec.messages[after..]
        .iter()
        .filter(resumes)
        .cloned()
        .collect();
    let copied = rec.messages[..after]
        .iter()
        .filter(|m| m.channel != event::HOST)
        .count();
    let steps = rec.count(event::TRANSITION);
    // The same file, however its two paths are spelled.
    let same = out == rec.path
        || (out.exists()
            && std::fs::canonicalize(out).ok() == std::fs::canonicalize(&rec.path).ok());
    let staged = same.then(|| {
        let mut name = rec.path.as_os_str().to_owned();
        name.push(".resuming");
        (PathBuf::from(name), total)
    });
    let tmp = staged.as_ref().map(|s| s.0.clone());
    let prefix = expected.len();
    let mut check = PrefixCheck {
        expected,
        matched: 0,
        interrupted: false,
    };
    let mut copy = |sink: &mut dyn Sink| copy_prefix(rec, after, true, sink);
    let to = super::common::ToFile {
        out,
        quiet,
        viz,
        staged,
        check: Some(&mut check),
        prefix: cut.map(|_| &mut copy as super::common::Prefix<'_>),
    };
    let result = super::common::train_to_file(&mut *trainer, &mut *source, header, &cfg, to);
    // A new file still under its staging name has less than the old one (the
    // resume was interrupted before it had all of it): the old one stays.
    if let Some(t) = tmp.as_ref().filter(|t| result.is_ok() && t.exists()) {
        let _ = std::fs::remove_file(t);
    }
    match result {
        Ok(summary) => Ok(Outcome::Resumed {
            summary: Box::new(summary),
            snapshot: cut.map(|(_, n)| (n, copied)),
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

/// A trainer restored from a snapshot of the run, ready to go on.
pub(crate) struct Start {
    pub(crate) trainer: Trainer,
    pub(crate) source: Box<dyn Source>,
    /// The snapshot's message in `rec.messages`: it and everything before
    /// it are copied.
    pub(crate) cut: usize,
    /// The steps before it.
    pub(crate) steps: u64,
}

/// The last snapshot in `rec` the run can go on from, restored (`None`
/// where there is none), and why each later one is not used, or why none
/// is. `cfg` is the recorded config.
fn from_snapshot(
    rec: &Recording,
    cfg: &Config,
    make_source: &dyn Fn() -> anyhow::Result<Box<dyn Source>>,
) -> anyhow::Result<(Option<Start>, Vec<String>)> {
    if rec.count(event::SNAPSHOT) == 0 {
        return Ok((None, Vec::new()));
    }
    // Copied, the old file's messages must be what this build emits.
    if !this_builds(rec, cfg)? {
        let why = format!(
            "recorded by rsvac {} (commit {}), not this build: its prefix is re-run from step 0 to be checked",
            rec.header.crate_version, rec.header.git_commit
        );
        return Ok((None, vec![why]));
    }
    restore_snapshot(rec, cfg, make_source)
}

/// `rec`'s snapshots: (their message's place in `rec.messages`, message).
pub(crate) fn snapshots(rec: &Recording) -> Vec<(usize, pb::Snapshot)> {
    rec.messages
        .iter()
        .enumerate()
        .filter(|(_, m)| m.channel == event::SNAPSHOT)
        .filter_map(|(i, m)| match Event::decode(m.channel, &m.data) {
            Ok(Event::Snapshot(s, _)) => Some((i, s)),
            _ => None,
        })
        .collect()
}

/// Whether `rec`'s header is the one this build writes for its recorded
/// config `cfg` (version, commit, config, provenance): then its messages
/// are what this build emits, and may be copied into a file that goes on.
pub(crate) fn this_builds(rec: &Recording, cfg: &Config) -> anyhow::Result<bool> {
    let mut ours = Trainer::new(cfg, false)?.header(rec.header.source.clone());
    ours.fork = rec.header.fork.clone();
    let recorded = rec.messages.iter().find(|m| m.channel == event::HEADER);
    Ok(cfg.to_toml() == rec.header.config_toml
        && recorded.map(|m| &m.data) == Some(&ours.encode_to_vec()))
}

/// [`from_snapshot`] past its check of the header: each snapshot, last
/// first, read, checked and restored into a trainer of `cfg` (what `rsvac
/// fuzz` runs on damaged files). A fork's snapshots before its fork are
/// its parent's, of another config: never these.
pub(crate) fn restore_snapshot(
    rec: &Recording,
    cfg: &Config,
    make_source: &dyn Fn() -> anyhow::Result<Box<dyn Source>>,
) -> anyhow::Result<(Option<Start>, Vec<String>)> {
    let forked = rec.header.fork.as_ref().map_or(0, |f| f.step);
    let mut notes = Vec::new();
    let transitions = rec.transitions()?;
    let checkpoints = checkpoints(rec)?;
    for (cut, s) in snapshots(rec).into_iter().rev() {
        let steps = s.step + 1;
        if steps < forked {
            break;
        }
        let mut source = make_source()?;
        match restore_at(rec, cfg, cut, &s, &transitions, &checkpoints, &mut *source) {
            Ok(trainer) => {
                let start = Start {
                    trainer,
                    source,
                    cut,
                    steps,
                };
                return Ok((Some(start), notes));
            }
            Err(e) => notes.push(format!(
                "its snapshot after step {steps} is not used: {e:#}"
            )),
        }
    }
    notes.push("no snapshot to go on from: its prefix is re-run from step 0".into());
    Ok((None, notes))
}

/// `rec`'s checkpoint messages, decoded.
pub(crate) fn checkpoints(rec: &Recording) -> anyhow::Result<Vec<pb::Checkpoint>> {
    Ok(rec
        .events(event::CHECKPOINT)?
        .into_iter()
        .filter_map(|e| match e {
            Event::Checkpoint(c, _) => Some(c),
            _ => None,
        })
        .collect())
}

/// A trainer of `cfg` restored from the snapshot `s` (message `cut` of
/// `rec`) and `source` with it, after checking that its attachment is
/// whole and the one its message names, and that its networks hash to the
/// checkpoint `rec` recorded at its step (a signal's snapshot, after the
/// run's last step, has none to be held to). `transitions` and
/// `checkpoints` are `rec`'s ([`checkpoints`]).
pub(crate) fn restore_at(
    rec: &Recording,
    cfg: &Config,
    cut: usize,
    s: &pb::Snapshot,
    transitions: &[pb::Transition],
    checkpoints: &[pb::Checkpoint],
    source: &mut dyn Source,
) -> anyhow::Result<Trainer> {
    let steps = s.step + 1;
    let bytes = rec
        .attachment(&s.attachment)
        .context("its attachment is not in the file whole")?;
    if bytes.len() as u64 != s.size || hex::encode(Sha256::digest(&bytes)) != s.sha256 {
        anyhow::bail!("its attachment is not the one its message names (size, SHA-256)");
    }
    let state = State::from_bytes(&bytes)?;
    let signal = rec.messages[cut + 1..]
        .iter()
        .all(|m| m.channel == event::END || m.channel == event::HOST);
    let at = checkpoints.iter().find(|c| c.step == s.step);
    if at.is_none() && !signal {
        anyhow::bail!("the file has no checkpoint at its step");
    }
    let prefix: Vec<pb::Transition> = transitions
        .iter()
        .take_while(|t| t.step < steps)
        .cloned()
        .collect();
    let mut trainer = Trainer::new(cfg, true)?;
    let restored = trainer.resume_from(&state, &prefix, source)?;
    if let Some(at) = at
        && restored.networks != at.networks
    {
        anyhow::bail!("its networks do not hash to the checkpoint recorded after step {steps}");
    }
    Ok(trainer)
}

/// Writes `rec`'s first `upto` messages but its host records (and its
/// header, unless `header`) into `sink`,
/// with the attachments they name: the new file's copy of the old one up
/// to a snapshot.
pub(crate) fn copy_prefix(
    rec: &Recording,
    upto: usize,
    header: bool,
    sink: &mut dyn Sink,
) -> anyhow::Result<()> {
    let attached = |name: &str| -> anyhow::Result<Option<std::sync::Arc<Vec<u8>>>> {
        match name.is_empty() {
            true => Ok(None),
            false => rec
                .attachment(name)
                .map(|b| Some(std::sync::Arc::new(b)))
                .with_context(|| {
                    format!(
                        "{}: attachment {name} is not in the file",
                        rec.path.display()
                    )
                }),
        }
    };
    for (i, m) in rec.messages[..upto].iter().enumerate() {
        if m.channel == event::HOST || (!header && m.channel == event::HEADER) {
            continue;
        }
        let e = Event::decode(m.channel, &m.data).with_context(|| {
            format!(
                "{}: message {i} ({}) does not decode",
                rec.path.display(),
                m.channel.topic
            )
        })?;
        let e = match e {
            Event::Checkpoint(c, _) => {
                let w = attached(&c.attachment)?;
                Event::Checkpoint(c, w)
            }
            Event::Snapshot(s, _) => {
                let b = attached(&s.attachment)?;
                Event::Snapshot(s, b)
            }
            Event::End(e, _) => {
                let w = attached(&e.weights_attachment)?;
                Event::End(e, w)
            }
            e => e,
        };
        sink.event(&e)?;
    }
    Ok(())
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
pub(crate) mod tests {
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

    /// Every attachment `r` holds, by name, with its bytes, sorted.
    pub(crate) fn attachments(r: &Recording) -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<_> = r
            .attachments()
            .into_iter()
            .map(|(n, _)| {
                let b = r.attachment(&n).unwrap();
                (n, b)
            })
            .collect();
        v.sort();
        v
    }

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
        let prefix: Vec<pb::Transition> = rec
            .transitions()
            .unwrap()
            .into_iter()
            .filter(|t| t.step < at)
            .collect();
        let mut t = Trainer::new(&cfg, true).unwrap();
        let mut live = Live {
            env: crate::env::make(&cfg, Stream::new(cfg.seed, StreamName::Env)).unwrap(),
        };
        t.resume_from(&State::from_bytes(&bytes).unwrap(), &prefix, &mut live)
            .unwrap();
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

    /// Records `cfg` (snapshots every `every` steps) whole, then cuts the
    /// file short as `kill -9` would at several points (a third in, two
    /// inside the first snapshot's attachment, between the first two
    /// snapshots, inside the last one's attachment, after it), resumes each
    /// in place, and checks the result against the whole run: no difference
    /// on any deterministic channel (`rsvac diff`), the same attachments
    /// (weights and snapshots) byte for byte, and a resume that went on from
    /// the last snapshot the file holds whole (re-ran its prefix where it
    /// holds none).
    fn killed_runs_resume_from_their_snapshots(cfg: &Config, every: u64) {
        let mut cfg = cfg.clone();
        cfg.recording.snapshot_every = every;
        let what = format!("{} on {}", cfg.agent, cfg.env.name);
        let dir = tempfile::tempdir().unwrap();
        let whole = dir.path().join("whole.mcap");
        let viz = crate::view::Targets::default();
        super::super::record::record(&cfg, &whole, true, &viz).unwrap();
        let bytes = std::fs::read(&whole).unwrap();
        let full = Recording::open(&whole).unwrap();
        let snaps: Vec<(u64, usize, usize)> = full
            .events(event::SNAPSHOT)
            .unwrap()
            .into_iter()
            .map(|e| match e {
                // Steps before it, where its attachment starts, its size.
                Event::Snapshot(s, _) => {
                    let at = bytes
                        .windows(s.attachment.len())
                        .position(|w| w == s.attachment.as_bytes())
                        .expect("the snapshot's attachment");
                    (s.step + 1, at, s.size as usize)
                }
                e => panic!("{e:?}"),
            })
            .collect();
        assert!(snaps.len() >= 2, "{what}: snapshots {snaps:?}");
        let (first, last) = (snaps[0], snaps[snaps.len() - 1]);
        let end = |s: (u64, usize, usize)| s.1 + s.2 + 100;
        // Where the file is cut, and the snapshot the resume goes on from.
        let cuts = [
            // Inside the first snapshot: none whole, the prefix is re-run.
            (first.1 + 1000, None),
            ((end(first) + snaps[1].1) / 2, Some(first.0)),
            (last.1 + 1000, Some(snaps[snaps.len() - 2].0)),
            ((end(last) + bytes.len()) / 2, Some(last.0)),
        ];
        for (i, (cut, from)) in cuts.into_iter().enumerate() {
            let path = dir.path().join(format!("killed{i}.mcap"));
            std::fs::write(&path, &bytes[..cut]).unwrap();
            let rec = Recording::open(&path).unwrap();
            assert!(rec.truncated.is_some(), "{what}: cut {i}");
            let outcome = super::resume(&rec, &path, false, true, &viz).unwrap();
            let super::Outcome::Resumed { snapshot, .. } = outcome else {
                panic!("{what}: cut {i} is complete");
            };
            assert_eq!(snapshot.map(|s| s.0), from, "{what}: cut {i}");
            let resumed = Recording::open(&path).unwrap();
            let (text, same) = super::super::diff::render(&full, &resumed);
            assert!(same, "{what}: cut {i} (from {from:?}): {text}");
            assert!(
                attachments(&resumed) == attachments(&full),
                "{what}: cut {i}: the attachments differ"
            );
        }
    }

    /// Every agent on the 2D world, and rsVAC-SAC with dual β, a slow V_ψ
    /// and q_d's trust region (its q̄_d and η in the snapshot), killed at
    /// three points, resumes from its snapshots into the run never killed.
    #[test]
    fn a_killed_run_resumes_from_its_last_whole_snapshot_to_the_bits_of_the_run_never_killed() {
        for mut cfg in crate::trainer::tests::snapshot_cases_2d() {
            cfg.recording.flush_min_steps = 10;
            cfg.recording.flush_max_steps = 20;
            killed_runs_resume_from_their_snapshots(&cfg, 120);
        }
    }

    /// The same on MuJoCo: every agent on InvertedPendulum, TD3 and
    /// rsVAC-TD3 on HalfCheetah.
    #[cfg(feature = "mujoco")]
    #[test]
    fn a_killed_mujoco_run_resumes_from_its_last_whole_snapshot_to_the_bits_of_the_run_never_killed()
     {
        for mut cfg in crate::trainer::tests::snapshot_cases_mujoco() {
            cfg.seed = 5;
            cfg.steps = 360;
            if cfg.agent != AgentKind::Mg {
                cfg.schedule.start_steps = 60;
            }
            cfg.recording.checkpoint_every = 60;
            cfg.recording.flush_min_steps = 10;
            cfg.recording.flush_max_steps = 20;
            cfg.eval.every = 120;
            cfg.eval.episodes = 1;
            killed_runs_resume_from_their_snapshots(&cfg, 120);
        }
    }

    /// The fuzzing seed with snapshots (tests/fuzz/, docs/fuzzing.md) goes
    /// on from its last under the path `rsvac fuzz` drives: were its config
    /// no longer this version's, or its snapshots no longer readable, the
    /// fuzzer would damage a file whose snapshots it never restores.
    #[test]
    fn the_fuzzing_seed_with_snapshots_restores_from_its_last() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fuzz/seed-2d-snapshots.mcap");
        let rec = Recording::open(&path).unwrap();
        let cfg = Config::from_recorded_toml(&rec.header.config_toml).unwrap();
        assert_eq!(cfg.to_toml(), rec.header.config_toml);
        let live = || -> anyhow::Result<Box<dyn crate::source::Source>> {
            let env = crate::env::make(&cfg, Stream::new(cfg.seed, StreamName::Env))?;
            Ok(Box::new(Live { env }))
        };
        let (start, notes) = super::restore_snapshot(&rec, &cfg, &live).unwrap();
        assert_eq!(start.map(|s| s.steps), Some(200), "{notes:?}");
    }

    /// A snapshot whose bytes are whole but not the run's (here a run's at
    /// the same step with another learning rate, its size and SHA-256 in
    /// the message made to fit) restores networks that do not hash to the
    /// checkpoint recorded there: resume says so and goes on from the one
    /// before, into the run never cut.
    #[test]
    fn a_snapshot_that_is_not_the_runs_gives_way_to_the_one_before() {
        let mut cfg = Config::for_run("stochastic2d", AgentKind::RsvacTd3);
        cfg.steps = 360;
        cfg.schedule.start_steps = 60;
        cfg.recording.checkpoint_every = 40;
        cfg.recording.snapshot_every = 120;
        cfg.recording.flush_min_steps = 10;
        cfg.recording.flush_max_steps = 20;
        let dir = tempfile::tempdir().unwrap();
        let whole = dir.path().join("whole.mcap");
        let viz = crate::view::Targets::default();
        super::super::record::record(&cfg, &whole, true, &viz).unwrap();
        let rec = Recording::open(&whole).unwrap();
        let snaps: Vec<(usize, pb::Snapshot)> = rec
            .messages
            .iter()
            .enumerate()
            .filter(|(_, m)| m.channel == event::SNAPSHOT)
            .map(|(i, m)| match Event::decode(m.channel, &m.data).unwrap() {
                Event::Snapshot(s, _) => (i, s),
                e => panic!("{e:?}"),
            })
            .collect();
        assert_eq!(snaps.len(), 2);
        let mut other = cfg.clone();
        other.td3.lr = 1e-3;
        let elsewhere = dir.path().join("other.mcap");
        super::super::record::record(&other, &elsewhere, true, &viz).unwrap();
        let foreign = Recording::open(&elsewhere)
            .unwrap()
            .attachment(&snaps[1].1.attachment)
            .unwrap();
        // The file up to 100 messages past the second snapshot, that one
        // carrying the other run's bytes.
        let path = dir.path().join("swapped.mcap");
        let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut sink = crate::recording::McapSink::new(file, &cfg.recording).unwrap();
        let upto = snaps[1].0 + 100;
        let mut head = crate::sink::Memory::default();
        super::copy_prefix(&rec, upto, true, &mut head).unwrap();
        for e in head.0 {
            let e = match e {
                Event::Snapshot(s, _) if s.step == snaps[1].1.step => Event::Snapshot(
                    pb::Snapshot {
                        size: foreign.len() as u64,
                        sha256: hex::encode(Sha256::digest(&foreign)),
                        ..s
                    },
                    Some(std::sync::Arc::new(foreign.clone())),
                ),
                e => e,
            };
            crate::sink::Sink::event(&mut sink, &e).unwrap();
        }
        crate::sink::Sink::finish(&mut sink).unwrap();
        let cut = Recording::open(&path).unwrap();
        let (_, notes) = super::from_snapshot(&cut, &cfg, &|| {
            let env = crate::env::make(&cfg, Stream::new(cfg.seed, StreamName::Env))?;
            Ok(Box::new(Live { env }) as Box<dyn crate::source::Source>)
        })
        .unwrap();
        assert_eq!(
            notes,
            [format!(
                "its snapshot after step {} is not used: its networks do not hash to the checkpoint recorded after step {}",
                snaps[1].1.step + 1,
                snaps[1].1.step + 1
            )]
        );
        let outcome = super::resume(&cut, &path, false, true, &viz).unwrap();
        let super::Outcome::Resumed { snapshot, .. } = outcome else {
            panic!("complete");
        };
        assert_eq!(snapshot.map(|s| s.0), Some(snaps[0].1.step + 1));
        let resumed = Recording::open(&path).unwrap();
        let (text, same) = super::super::diff::render(&rec, &resumed);
        assert!(same, "{text}");
    }
}
