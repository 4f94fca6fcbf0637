//! Reading a recording back: intact or truncated, rsvac's or foreign.

use std::path::{Path, PathBuf};

use sha2::{Digest as _, Sha256};

use crate::event::{self, Channel, Event};
use crate::pb;

#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "{0} is not an MCAP file (bad magic); rsvac recordings are .mcap files written by `rsvac record`"
    )]
    NotMcap(PathBuf),
    #[error("{0} is an MCAP file but not an rsvac recording (it has no /rsvac/run header)")]
    Foreign(PathBuf),
    #[error("{path} is corrupt: message {index} on {topic} does not decode ({reason})")]
    Corrupt {
        path: PathBuf,
        index: usize,
        topic: String,
        reason: String,
    },
    #[error(
        "{path} is truncated after step {last_step} ({reason}); `rsvac info {path}` shows what it holds"
    )]
    Truncated {
        path: PathBuf,
        last_step: u64,
        reason: String,
    },
}

/// One recorded message.
#[derive(Debug, Clone)]
pub struct RecordedMessage {
    pub channel: Channel,
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// A recording loaded into memory.
pub struct Recording {
    pub path: PathBuf,
    pub sha256: String,
    pub header: pb::RunHeader,
    pub messages: Vec<RecordedMessage>,
    /// Why reading stopped early, for a file without its summary (a killed run).
    pub truncated: Option<String>,
    /// Messages on topics this version does not know (kept for `info`).
    pub unknown_topics: Vec<String>,
    bytes: Vec<u8>,
    summary: Option<mcap::Summary>,
}

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

impl Recording {
    pub fn open(path: &Path) -> Result<Recording, RecordingError> {
        let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        if !bytes.starts_with(MAGIC) {
            return Err(RecordingError::NotMcap(path.to_path_buf()));
        }
        let summary = mcap::Summary::read(&bytes).ok().flatten();
        let mut messages = Vec::new();
        let mut unknown_topics = Vec::new();
        let mut truncated = None;
        let stream = mcap::MessageStream::new_with_options(
            &bytes,
            mcap::read::Options::IgnoreEndMagic.into(),
        )
        .map_err(|_| RecordingError::NotMcap(path.to_path_buf()))?;
        for m in stream {
            match m {
                Ok(m) => match event::channel_by_topic(&m.channel.topic) {
                    Some(channel) => messages.push(RecordedMessage {
                        channel,
                        log_time: m.log_time,
                        data: m.data.into_owned(),
                    }),
                    None => {
                        if !unknown_topics.contains(&m.channel.topic) {
                            unknown_topics.push(m.channel.topic.clone());
                        }
                    }
                },
                Err(e) => {
                    truncated = Some(e.to_string());
                    break;
                }
            }
        }
        if summary.is_none() && truncated.is_none() {
            truncated = Some("the file has no summary section".into());
        }
        let header_msg = messages.iter().find(|m| m.channel == event::HEADER);
        let header = match header_msg {
            None => return Err(RecordingError::Foreign(path.to_path_buf())),
            Some(m) => match Event::decode(m.channel, &m.data) {
                Ok(Event::Header(h)) => h,
                _ => {
                    return Err(RecordingError::Corrupt {
                        path: path.to_path_buf(),
                        index: 0,
                        topic: event::HEADER.topic.into(),
                        reason: "the run header does not decode".into(),
                    });
                }
            },
        };
        let sha256 = hex::encode(Sha256::digest(&bytes));
        Ok(Recording {
            path: path.to_path_buf(),
            sha256,
            header,
            messages,
            truncated,
            unknown_topics,
            bytes,
            summary,
        })
    }

    /// Fails with a clear error if the file was not finished.
    pub fn require_intact(&self) -> Result<(), RecordingError> {
        match &self.truncated {
            None => Ok(()),
            Some(reason) => Err(RecordingError::Truncated {
                path: self.path.clone(),
                last_step: self.last_step(),
                reason: reason.clone(),
            }),
        }
    }

    /// The last step of any recorded transition.
    pub fn last_step(&self) -> u64 {
        self.messages
            .iter()
            .rev()
            .find(|m| m.channel == event::TRANSITION)
            .map(|m| super::step_of(m.log_time))
            .unwrap_or(0)
    }

    /// Decodes every message of `channel`, in recorded order.
    pub fn events(&self, channel: Channel) -> Result<Vec<Event>, RecordingError> {
        self.messages
            .iter()
            .enumerate()
            .filter(|(_, m)| m.channel == channel)
            .map(|(i, m)| {
                Event::decode(m.channel, &m.data).map_err(|e| RecordingError::Corrupt {
                    path: self.path.clone(),
                    index: i,
                    topic: channel.topic.into(),
                    reason: e.to_string(),
                })
            })
            .collect()
    }

    /// Every message of every known channel, decoded, in recorded order.
    pub fn all_events(&self) -> Result<Vec<Event>, RecordingError> {
        self.messages
            .iter()
            .enumerate()
            .map(|(i, m)| {
                Event::decode(m.channel, &m.data).map_err(|e| RecordingError::Corrupt {
                    path: self.path.clone(),
                    index: i,
                    topic: m.channel.topic.into(),
                    reason: e.to_string(),
                })
            })
            .collect()
    }

    /// The messages of one channel, in order, unwrapped by `pick`.
    fn payloads<T>(
        &self,
        channel: Channel,
        pick: impl FnMut(Event) -> Option<T>,
    ) -> Result<Vec<T>, RecordingError> {
        Ok(self.events(channel)?.into_iter().filter_map(pick).collect())
    }

    /// Where the run ran: the last host record (the one written at the end adds
    /// the wall time and speed), or the start's in a truncated file; `None` in
    /// a recording without one.
    pub fn host(&self) -> Result<Option<pb::Host>, RecordingError> {
        let hosts = self.payloads(event::HOST, |e| match e {
            Event::Host(h) => Some(h),
            _ => None,
        })?;
        Ok(hosts.into_iter().last())
    }

    /// Every recorded transition, in order.
    pub fn transitions(&self) -> Result<Vec<pb::Transition>, RecordingError> {
        self.payloads(event::TRANSITION, |e| match e {
            Event::Transition(t) => Some(t),
            _ => None,
        })
    }

    pub fn count(&self, channel: Channel) -> usize {
        self.messages
            .iter()
            .filter(|m| m.channel == channel)
            .count()
    }

    /// Names and sizes of the attachments (intact files only).
    pub fn attachments(&self) -> Vec<(String, u64)> {
        self.summary
            .as_ref()
            .map(|s| {
                s.attachment_indexes
                    .iter()
                    .map(|a| (a.name.clone(), a.data_size))
                    .collect()
            })
            .unwrap_or_default()
    }

    /// The bytes of the attachment `name`, if the file is intact and has it.
    pub fn attachment(&self, name: &str) -> Option<Vec<u8>> {
        let s = self.summary.as_ref()?;
        let idx = s.attachment_indexes.iter().find(|a| a.name == name)?;
        mcap::read::attachment(&self.bytes, idx)
            .ok()
            .map(|a| a.data.into_owned())
    }
}
