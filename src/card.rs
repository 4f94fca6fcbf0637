//! Result cards: a recording less its bulk, small enough to commit, with the
//! digests that let anyone re-run its config and check the result
//! (docs/sweeps.md, "Result cards").
//!
//! A 10⁶-step MuJoCo recording is about a gigabyte, nearly all of it
//! transitions, rollout batches and metrics. What a figure draws and a
//! reader checks is small: the header (what ran), the evaluations, the
//! episodes' returns, the reward fields, the checkpoints' parameter hashes
//! and how the run ended. A card keeps exactly those messages, as recorded
//! (evaluations less their per-episode paths), and adds one message,
//! [`pb::Card`], that digests every checked message of the full recording
//! (every deterministic channel but the header): in all, per channel, and
//! at every checkpoint. So:
//! - `rsvac figure` reads a card as it reads a recording, and draws the same
//!   numbers;
//! - re-running the card's config ([`rerun`]) and digesting the run as it
//!   goes ([`Digests`] is a [`Sink`]) reproduces the card's digests, or
//!   [`compare`] names where it first differs: the checkpoint interval and
//!   channels, and the kept message and field where one differs;
//! - a prefix of a run (`--until STEP`) is checked against the digests at
//!   the card's checkpoints within it;
//! - a card that was edited after it was made fails its own `kept_digest`
//!   when it is opened ([`Card::open`]), before any figure reads it.
//!
//! Digests are SHA-256 over each message's topic, a 0 byte, its log time
//! and length (8 bytes each, little-endian) and its bytes, in recorded
//! order. The header is left out of the recording's digest, since it names
//! the binary that wrote it (its commit); the card keeps it whole, and a
//! re-run is compared with it field by field, its config as a config.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use prost::Message as _;
use sha2::{Digest as _, Sha256};

use crate::config::Config;
use crate::event::{self, Channel, Event};
use crate::pb;
use crate::recording::reader::RecordedMessage;
use crate::recording::{Recording, sim_time_ns, step_of};
use crate::sink::Sink;

/// Bumped when what a card keeps or how it digests changes.
pub const CARD_VERSION: u32 = 1;

/// The file extension of a card.
pub const EXTENSION: &str = "card";

/// The channels a card keeps.
fn kept(c: Channel) -> bool {
    [
        event::HEADER,
        event::HOST,
        event::EPISODE,
        event::EVAL,
        event::REWARD_FIELD,
        event::CHECKPOINT,
        event::END,
    ]
    .contains(&c)
}

/// A kept message as the card stores it: an evaluation less its episodes'
/// paths (a MuJoCo evaluation records one episode's observations, 1,000
/// rows; on Ant that is 0.4 MB an evaluation), everything else as recorded.
fn stored(c: Channel, data: &[u8]) -> Cow<'_, [u8]> {
    if c == event::EVAL
        && let Ok(mut e) = pb::Evaluation::decode(data)
        && !e.paths.is_empty()
    {
        e.paths.clear();
        return Cow::Owned(e.encode_to_vec());
    }
    Cow::Borrowed(data)
}

fn absorb(h: &mut Sha256, topic: &str, log_time: u64, data: &[u8]) {
    h.update(topic.as_bytes());
    h.update([0u8]);
    h.update(log_time.to_le_bytes());
    h.update((data.len() as u64).to_le_bytes());
    h.update(data);
}

fn hex_of(h: &Sha256) -> String {
    hex::encode(h.clone().finalize())
}

/// Running digests of one channel.
#[derive(Clone, Default)]
struct Running {
    messages: u64,
    sha: Sha256,
}

fn channel_digests(m: &BTreeMap<&'static str, Running>) -> Vec<pb::ChannelDigest> {
    m.iter()
        .map(|(topic, r)| pb::ChannelDigest {
            topic: topic.to_string(),
            messages: r.messages,
            sha256: hex_of(&r.sha),
        })
        .collect()
}

/// Digests a run's messages as they come (from a recording, or live as a
/// [`Sink`]) and keeps what a card keeps.
#[derive(Default)]
pub struct Digests {
    all: Sha256,
    messages: u64,
    channels: BTreeMap<&'static str, Running>,
    since_checkpoint: BTreeMap<&'static str, Running>,
    checkpoints: Vec<pb::CardCheckpoint>,
    kept: Vec<RecordedMessage>,
    last_step: u64,
}

impl Digests {
    /// One message, as recorded.
    pub fn add(&mut self, channel: Channel, log_time: u64, data: &[u8]) {
        if kept(channel) {
            self.kept.push(RecordedMessage {
                channel,
                log_time,
                data: stored(channel, data).into_owned(),
            });
        }
        if !channel.checked() {
            return;
        }
        absorb(&mut self.all, channel.topic, log_time, data);
        self.messages += 1;
        for m in [&mut self.channels, &mut self.since_checkpoint] {
            let r = m.entry(channel.topic).or_default();
            r.messages += 1;
            absorb(&mut r.sha, channel.topic, log_time, data);
        }
        if channel == event::TRANSITION {
            self.last_step = step_of(log_time);
        }
        if channel == event::CHECKPOINT {
            let since = std::mem::take(&mut self.since_checkpoint);
            self.checkpoints.push(pb::CardCheckpoint {
                step: step_of(log_time),
                messages: self.messages,
                digest: hex_of(&self.all),
                channels: channel_digests(&since),
            });
        }
    }

    /// The card of what was added; `source` names the recording it came
    /// from (its file's sha256 and size), if one.
    pub fn card(self, path: &Path, source: Option<(String, u64)>) -> anyhow::Result<Card> {
        let header = self
            .kept
            .iter()
            .find(|m| m.channel == event::HEADER)
            .and_then(|m| pb::RunHeader::decode(&m.data[..]).ok())
            .ok_or_else(|| {
                anyhow::anyhow!("{}: no run header to make a card of", path.display())
            })?;
        let (source_sha256, source_bytes) = source.unwrap_or_default();
        let card = pb::Card {
            step: self.last_step,
            card_version: CARD_VERSION,
            digest: hex_of(&self.all),
            messages: self.messages,
            channels: channel_digests(&self.channels),
            checkpoints: self.checkpoints,
            kept_digest: kept_digest(&self.kept),
            source_sha256,
            source_bytes,
        };
        Ok(Card {
            path: path.to_path_buf(),
            header,
            messages: self.kept,
            card,
        })
    }
}

impl Sink for Digests {
    fn event(&mut self, e: &Event) -> anyhow::Result<()> {
        self.add(e.channel(), sim_time_ns(e.step()), &e.encode());
        Ok(())
    }
}

/// Over a card's header and checked messages as stored.
fn kept_digest(messages: &[RecordedMessage]) -> String {
    let mut h = Sha256::new();
    for m in messages
        .iter()
        .filter(|m| m.channel == event::HEADER || m.channel.checked())
    {
        absorb(&mut h, m.channel.topic, m.log_time, &m.data);
    }
    hex::encode(h.finalize())
}

/// A result card: the kept messages, in recorded order, and the digests.
#[derive(Debug, Clone)]
pub struct Card {
    pub path: PathBuf,
    pub header: pb::RunHeader,
    /// The kept messages as stored (header and host records included).
    pub messages: Vec<RecordedMessage>,
    pub card: pb::Card,
}

impl Card {
    /// The card of an intact, complete recording (`card_path` is where it
    /// will be written, named in its errors).
    pub fn of_recording(rec: &Recording, card_path: &Path) -> anyhow::Result<Card> {
        if is_card(rec) {
            anyhow::bail!("{} is a card already", rec.path.display());
        }
        rec.require_intact()?;
        match rec.end()? {
            Some(e) if e.stop() == pb::Stop::Completed => {}
            Some(e) => anyhow::bail!(
                "{}: a card is made of a completed run, and this one stopped early ({})",
                rec.path.display(),
                e.reason
            ),
            None => anyhow::bail!(
                "{}: a card is made of a completed run, and this one has no end message",
                rec.path.display()
            ),
        }
        let mut d = Digests::default();
        for m in &rec.messages {
            d.add(m.channel, m.log_time, &m.data);
        }
        let size = std::fs::metadata(&rec.path).map_or(0, |m| m.len());
        d.card(card_path, Some((rec.sha256.clone(), size)))
    }

    /// Sets `kept_digest` to the digest of the card's messages as they are
    /// now: what making a card does last. (A card edited and sealed again
    /// opens, and its re-run names the edit.)
    pub fn seal(&mut self) {
        self.card.kept_digest = kept_digest(&self.messages);
    }

    /// Writes the card as an MCAP file (the recording's own format, so that
    /// every reader of recordings reads it).
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        use anyhow::Context as _;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        // Written whole to a temporary file, then renamed: a card on disk is
        // always complete.
        let tmp = path.with_extension("card.tmp");
        let file = std::fs::File::create(&tmp)
            .with_context(|| format!("cannot create {}", tmp.display()))?;
        let rec_cfg = crate::config::RecordingConfig::default();
        let mut sink =
            crate::recording::McapSink::compact(std::io::BufWriter::new(file), &rec_cfg)?.at(path);
        for m in &self.messages {
            let e = Event::decode(m.channel, &m.data)
                .with_context(|| format!("a kept {} message does not decode", m.channel.topic))?;
            sink.event(&e)?;
        }
        sink.event(&Event::Card(self.card.clone()))?;
        sink.finish()?;
        std::fs::rename(&tmp, path)
            .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))
    }

    /// Reads a card and checks that its messages are the ones it was made
    /// with: one line naming the file if not.
    pub fn open(path: &Path) -> anyhow::Result<Card> {
        let rec = Recording::open(path)?;
        Card::from_read(rec)
    }

    /// The card a read file holds, checked as [`Card::open`] checks it.
    pub fn from_read(rec: Recording) -> anyhow::Result<Card> {
        let (card, messages) = parse(&rec)?;
        Ok(Card {
            path: rec.path,
            header: rec.header,
            messages,
            card,
        })
    }

    /// The config the card's run ran with.
    pub fn config(&self) -> anyhow::Result<Config> {
        Config::from_recorded_toml(&self.header.config_toml).map_err(|e| {
            anyhow::anyhow!(
                "{}: its config does not parse in this rsvac: {e}",
                self.path.display()
            )
        })
    }
}

/// Checks a read card as [`Card::open`] does (for readers that take cards
/// as recordings: `rsvac figure`, `rsvac info`).
pub fn check(rec: &Recording) -> anyhow::Result<pb::Card> {
    parse(rec).map(|(card, _)| card)
}

/// A read card's digests and kept messages, checked: one card message, its
/// last; only kept channels; the kept messages those it was made with.
fn parse(rec: &Recording) -> anyhow::Result<(pb::Card, Vec<RecordedMessage>)> {
    let path = rec.path.clone();
    if let Some(t) = &rec.truncated {
        anyhow::bail!("{} is a damaged card ({t})", path.display());
    }
    let cards: Vec<(usize, pb::Card)> = rec
        .messages
        .iter()
        .enumerate()
        .filter(|(_, m)| m.channel == event::CARD)
        .map(|(i, m)| {
            pb::Card::decode(&m.data[..])
                .map(|c| (i, c))
                .map_err(|e| anyhow::anyhow!("{}: its card does not decode ({e})", path.display()))
        })
        .collect::<anyhow::Result<_>>()?;
    let card = match cards.as_slice() {
        [(i, c)] if *i + 1 == rec.messages.len() => c.clone(),
        [] => anyhow::bail!("{} is a recording, not a card", path.display()),
        _ => anyhow::bail!(
            "{} is not a card as rsvac writes them (its card message is not its one last message)",
            path.display()
        ),
    };
    if card.card_version > CARD_VERSION {
        anyhow::bail!(
            "{}: card version {} is newer than this rsvac's ({CARD_VERSION})",
            path.display(),
            card.card_version
        );
    }
    let messages: Vec<RecordedMessage> = rec
        .messages
        .iter()
        .filter(|m| m.channel != event::CARD)
        .cloned()
        .collect();
    if let Some(m) = messages.iter().find(|m| !kept(m.channel)) {
        anyhow::bail!(
            "{}: a card keeps no {} messages, and this one has some",
            path.display(),
            m.channel.topic
        );
    }
    if kept_digest(&messages) != card.kept_digest {
        anyhow::bail!(
            "{}: its messages are not the ones the card was made with (the card was edited or damaged): refused",
            path.display()
        );
    }
    Ok((card, messages))
}

/// Whether a read file is a card (its last message is on `/rsvac/card`).
pub fn is_card(rec: &Recording) -> bool {
    rec.messages
        .last()
        .is_some_and(|m| m.channel == event::CARD)
}

/// Makes the card of the recording at `recording` and writes it to `out`.
pub fn make(recording: &Path, out: &Path) -> anyhow::Result<Card> {
    let rec = Recording::open(recording)?;
    let card = Card::of_recording(&rec, out)?;
    card.write(out)?;
    Ok(card)
}

/// Re-runs `cfg` live (the first `until` steps, or all), digesting every
/// message as the recording would hold it; nothing is written.
pub fn rerun(cfg: &Config, until: Option<u64>, quiet: bool) -> anyhow::Result<Card> {
    use crate::rng::{Stream, StreamName};
    let mut trainer = crate::trainer::Trainer::new(cfg, true)?;
    if let Some(s) = until {
        trainer.stop_after(s);
    }
    let header = trainer.header(None);
    let mut live = crate::source::Live {
        env: crate::env::make(cfg, Stream::new(cfg.seed, StreamName::Env))?,
    };
    let mut digests = Digests::default();
    let steps = until.map_or(cfg.steps, |s| s.min(cfg.steps));
    let mut progress = crate::sink::Progress::new(steps, quiet);
    {
        let mut fan = crate::sink::Fanout(vec![&mut digests, &mut progress]);
        trainer.run(&mut live, &mut fan, header)?;
    }
    progress.finish()?;
    digests.card(Path::new("(the re-run)"), None)
}

/// What comparing a re-run (or another recording) with a card found.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Everything checked agrees: what was checked, in words.
    Match(String),
    /// The first difference, in words.
    Differs(String),
}

/// The first kept, checked message that differs between `a` (the card's)
/// and `b` (the re-run's) among those before step `until`, in words.
fn first_kept_difference(a: &Card, b: &Card, until: Option<u64>) -> Option<String> {
    let pick = |c: &Card| -> Vec<RecordedMessage> {
        c.messages
            .iter()
            .filter(|m| m.channel.checked())
            .filter(|m| until.is_none_or(|u| step_of(m.log_time) < u))
            .cloned()
            .collect()
    };
    let (ma, mb) = (pick(a), pick(b));
    for (x, y) in ma.iter().zip(&mb) {
        if x.channel != y.channel || x.log_time != y.log_time {
            return Some(format!(
                "the card has {} at step {} where the re-run has {} at step {}",
                x.channel.topic,
                step_of(x.log_time),
                y.channel.topic,
                step_of(y.log_time)
            ));
        }
        if x.data != y.data {
            let d = crate::compare::first_difference(x.channel.schema, &x.data, &y.data);
            return Some(format!(
                "at step {} on {}: field {}: card = {}, re-run = {}",
                step_of(x.log_time),
                x.channel.topic,
                d.field,
                d.expected,
                d.actual
            ));
        }
    }
    match ma.len().cmp(&mb.len()) {
        std::cmp::Ordering::Equal => None,
        std::cmp::Ordering::Greater => Some(format!(
            "the re-run ends its kept messages before the card's {} at step {}",
            ma[mb.len()].channel.topic,
            step_of(ma[mb.len()].log_time)
        )),
        std::cmp::Ordering::Less => Some(format!(
            "the re-run has a {} at step {} that the card lacks",
            mb[ma.len()].channel.topic,
            step_of(mb[ma.len()].log_time)
        )),
    }
}

/// The channels whose digests differ between two lists, in words.
fn differing_channels(a: &[pb::ChannelDigest], b: &[pb::ChannelDigest]) -> String {
    let find = |l: &[pb::ChannelDigest], t: &str| l.iter().find(|c| c.topic == t).cloned();
    let mut topics: Vec<&str> = a.iter().chain(b).map(|c| c.topic.as_str()).collect();
    topics.sort();
    topics.dedup();
    let out: Vec<String> = topics
        .into_iter()
        .filter_map(|t| match (find(a, t), find(b, t)) {
            (Some(x), Some(y)) if x == y => None,
            (Some(x), Some(y)) if x.messages != y.messages => Some(format!(
                "{t} ({} messages in the card, {} in the re-run)",
                x.messages, y.messages
            )),
            (Some(_), Some(_)) => Some(format!("{t} (as many messages, other bytes)")),
            (Some(x), None) => Some(format!(
                "{t} ({} messages in the card, none in the re-run)",
                x.messages
            )),
            (None, Some(y)) => Some(format!(
                "{t} (none in the card, {} in the re-run)",
                y.messages
            )),
            (None, None) => None,
        })
        .collect();
    out.join(", ")
}

/// The header fields that name a run (all but the binary's version and
/// commit), compared; the config as a config, so that a newer rsvac's
/// defaults for keys the card predates do not count.
fn header_difference(a: &Card, b: &Card) -> Option<String> {
    let (x, y) = (&a.header, &b.header);
    let fields = [
        ("env", x.env.clone(), y.env.clone()),
        ("agent", x.agent.clone(), y.agent.clone()),
        ("seed", x.seed.to_string(), y.seed.to_string()),
        ("beta", format!("{:?}", x.beta), format!("{:?}", y.beta)),
        (
            "total_steps",
            x.total_steps.to_string(),
            y.total_steps.to_string(),
        ),
        (
            "rollout_every",
            x.rollout_every.to_string(),
            y.rollout_every.to_string(),
        ),
        ("obs_dim", x.obs_dim.to_string(), y.obs_dim.to_string()),
        (
            "action_dim",
            x.action_dim.to_string(),
            y.action_dim.to_string(),
        ),
    ];
    if let Some((f, v, w)) = fields.iter().find(|(_, v, w)| v != w) {
        return Some(format!(
            "the run header differs: {f}: card = {v}, re-run = {w}"
        ));
    }
    let (ca, cb) = (
        Config::from_recorded_toml(&x.config_toml),
        Config::from_recorded_toml(&y.config_toml),
    );
    match (ca, cb) {
        (Ok(p), Ok(q)) if p == q => None,
        _ => Some("the run header's config differs".into()),
    }
}

/// Compares `b` (a re-run's card, or another recording's) with the card
/// `a`: the whole run, or with `until` its first `until` steps (checked at
/// `a`'s checkpoints within them and on its kept messages before them).
pub fn compare(a: &Card, b: &Card, until: Option<u64>) -> Outcome {
    if let Some(d) = header_difference(a, b) {
        return Outcome::Differs(d);
    }
    let mut prev = 0u64;
    let mut checked = 0usize;
    for (i, cp) in a.card.checkpoints.iter().enumerate() {
        if until.is_some_and(|u| cp.step >= u) {
            break;
        }
        let other = b.card.checkpoints.get(i);
        if other.is_some_and(|o| o == cp) {
            prev = cp.step;
            checked += 1;
            continue;
        }
        let mut text = match other {
            None => format!(
                "the re-run has no checkpoint {} (the card's at step {})",
                i + 1,
                cp.step
            ),
            Some(o) if o.step != cp.step => format!(
                "checkpoint {} is at step {} in the card and at step {} in the re-run",
                i + 1,
                cp.step,
                o.step
            ),
            Some(o) => format!(
                "first difference after step {prev}, by the checkpoint at step {}: {}",
                cp.step,
                differing_channels(&cp.channels, &o.channels)
            ),
        };
        if let Some(k) = first_kept_difference(a, b, Some(cp.step + 1)) {
            text += &format!("; the first kept message that differs: {k}");
        }
        return Outcome::Differs(text);
    }
    match until {
        Some(u) => {
            if let Some(k) = first_kept_difference(a, b, Some(u)) {
                return Outcome::Differs(format!("in the first {u} steps: {k}"));
            }
            let kept = a
                .messages
                .iter()
                .filter(|m| m.channel.checked() && step_of(m.log_time) < u)
                .count();
            Outcome::Match(format!(
                "the first {u} steps match: the digests at {checked} checkpoint{} (to step {prev}) and {kept} kept messages",
                if checked == 1 { "" } else { "s" }
            ))
        }
        None => {
            if a.card.digest == b.card.digest && a.card.messages == b.card.messages {
                if let Some(k) = first_kept_difference(a, b, None) {
                    // Equal digests of unequal kept messages: the card's
                    // own messages are not the recording's.
                    return Outcome::Differs(format!(
                        "the digests agree but a kept message does not: {k}"
                    ));
                }
                return Outcome::Match(format!(
                    "{} messages on {} channels match the card's digest {}…, and its {} checkpoints",
                    a.card.messages,
                    a.card.channels.len(),
                    &a.card.digest[..12.min(a.card.digest.len())],
                    a.card.checkpoints.len()
                ));
            }
            let mut text = format!(
                "first difference after step {prev} (its last checkpoint): {}",
                differing_channels(&a.card.channels, &b.card.channels)
            );
            if let Some(k) = first_kept_difference(a, b, None) {
                text += &format!("; the first kept message that differs: {k}");
            }
            Outcome::Differs(text)
        }
    }
}
