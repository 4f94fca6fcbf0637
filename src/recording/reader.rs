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
    #[error("{path} is damaged {reason}, before its run header")]
    Damaged { path: PathBuf, reason: String },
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
    /// Where each attachment lies: the summary's index in an intact file,
    /// the complete attachment records before the damage in a truncated one.
    attachment_index: Vec<mcap::records::AttachmentIndex>,
}

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// The most bytes a chunk may decompress to: a chunk this crate writes holds
/// a few MiB; more than this is a damaged size field, which the MCAP reader
/// would trust and allocate.
pub const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Checks that every length-prefixed field of a record (strings, byte
/// arrays, maps, and the strings inside maps) lies within the record, by
/// the MCAP specification's layout of each opcode: the MCAP parser
/// allocates what a prefix declares before it reads.
fn check_record(op: u8, body: &[u8]) -> Result<(), String> {
    struct Cur<'a> {
        b: &'a [u8],
        i: usize,
    }
    impl Cur<'_> {
        fn skip(&mut self, n: u64, what: &str) -> Result<(), String> {
            let left = (self.b.len() - self.i) as u64;
            if n > left {
                return Err(format!(
                    "{what} of {n} bytes where {left} are left, at byte {} of the record",
                    self.i
                ));
            }
            self.i += n as usize;
            Ok(())
        }
        fn int(&mut self, n: usize, what: &str) -> Result<u64, String> {
            let s = self
                .b
                .get(self.i..self.i + n)
                .ok_or_else(|| format!("record too short for its {what}"))?;
            self.i += n;
            // Fixed fields wider than 8 bytes are only stepped over.
            let mut v = [0u8; 8];
            let k = n.min(8);
            v[..k].copy_from_slice(&s[..k]);
            Ok(u64::from_le_bytes(v))
        }
        fn string(&mut self, what: &str) -> Result<(), String> {
            let n = self.int(4, what)?;
            self.skip(n, what)
        }
        fn string_map(&mut self, what: &str) -> Result<(), String> {
            let n = self.int(4, what)?;
            let end = self.i as u64 + n;
            self.skip(n, what)?;
            let mut m = Cur {
                b: &self.b[..end as usize],
                i: end as usize - n as usize,
            };
            while m.i < m.b.len() {
                m.string(&format!("{what} key"))?;
                m.string(&format!("{what} value"))?;
            }
            Ok(())
        }
    }
    let name = |op: u8| match op {
        0x01 => "header",
        0x03 => "schema",
        0x06 => "chunk",
        0x04 => "channel",
        0x07 => "message index",
        0x08 => "chunk index",
        0x09 => "attachment",
        0x0a => "attachment index",
        0x0b => "statistics",
        0x0c => "metadata",
        0x0d => "metadata index",
        _ => "record",
    };
    let mut c = Cur { b: body, i: 0 };
    let r: Result<(), String> = (|| match op {
        0x01 => {
            c.string("profile")?;
            c.string("library")
        }
        0x03 => {
            c.int(2, "id")?;
            c.string("name")?;
            c.string("encoding")?;
            c.string("data")
        }
        0x04 => {
            c.int(4, "ids")?;
            c.string("topic")?;
            c.string("message encoding")?;
            c.string_map("metadata")
        }
        0x07 => {
            c.int(2, "channel id")?;
            let n = c.int(4, "records")?;
            c.skip(n, "records")
        }
        0x08 => {
            c.int(32, "offsets")?;
            let n = c.int(4, "message index offsets")?;
            c.skip(n, "message index offsets")?;
            c.int(8, "message index length")?;
            c.string("compression")?;
            c.int(16, "sizes")?;
            Ok(())
        }
        0x09 => {
            c.int(16, "times")?;
            c.string("name")?;
            c.string("media type")?;
            let n = c.int(8, "data length")?;
            c.skip(n, "data")?;
            c.int(4, "crc")?;
            Ok(())
        }
        0x0a => {
            c.int(40, "offsets")?;
            c.string("name")?;
            c.string("media type")
        }
        0x0b => {
            c.int(8, "message count")?;
            c.int(2, "schema count")?;
            c.int(32, "counts")?;
            let n = c.int(4, "channel message counts")?;
            c.skip(n, "channel message counts")
        }
        0x0c => {
            c.string("name")?;
            c.string_map("metadata")
        }
        0x0d => {
            c.int(16, "offsets")?;
            c.string("name")
        }
        // A chunk inside a chunk (the specification has none; the MCAP
        // parser reads its header all the same).
        0x06 => {
            c.int(28, "times, size and crc")?;
            c.string("compression")?;
            let n = c.int(8, "compressed size")?;
            c.skip(n, "records")
        }
        _ => Ok(()),
    })();
    r.map_err(|why| format!("{} record with its {why}", name(op)))
}

/// Walks the file's top-level records (opcode, length, body) and checks each
/// chunk's header against its record and [`MAX_CHUNK_BYTES`]. The first
/// malformed record's offset and what is wrong with it; a record that runs
/// past the end of the file is a truncation, which the MCAP reader reports.
pub fn check_chunks(bytes: &[u8]) -> Result<(), (usize, String)> {
    const CHUNK: u8 = 0x06;
    const FOOTER: u8 = 0x02;
    let u64_at = |b: &[u8], i: usize| -> Option<u64> {
        b.get(i..i + 8)
            .map(|s| u64::from_le_bytes(s.try_into().expect("8 bytes")))
    };
    let mut at = MAGIC.len();
    while at < bytes.len() {
        // A record cut short is where a killed run's file ends: the reader
        // stops before it (the MCAP reader would trust its length).
        let Some(len) = u64_at(bytes, at + 1) else {
            return Err((
                at,
                format!(
                    "the file ends inside a record header ({} bytes left)",
                    bytes.len() - at
                ),
            ));
        };
        let body_start = at + 9;
        let remaining = (bytes.len() - body_start) as u64;
        if len == u64::MAX && bytes[at] == CHUNK {
            // The writer sets a chunk's length once the chunk is complete.
            return Err((
                at,
                "the file ends inside the chunk its run was writing".to_string(),
            ));
        }
        if len > remaining {
            return Err((
                at,
                format!(
                    "the file ends inside a record (opcode 0x{:02x}, {len} bytes declared, {remaining} left)",
                    bytes[at]
                ),
            ));
        }
        let body = &bytes[body_start..body_start + len as usize];
        if bytes[at] == FOOTER {
            // The end magic follows, and nothing else.
            let after = bytes.len() - (body_start + len as usize);
            if after <= MAGIC.len() {
                return Ok(());
            }
            return Err((at, format!("a footer record with {after} bytes after it")));
        }
        check_record(bytes[at], body).map_err(|why| (at, why))?;
        if bytes[at] == CHUNK {
            // start time, end time, uncompressed size, crc, compression, compressed size.
            let bad = |why: String| Err((at, format!("chunk record {why}")));
            let Some(uncompressed) = u64_at(body, 16) else {
                return bad(format!("of {len} bytes is shorter than its header"));
            };
            if uncompressed > MAX_CHUNK_BYTES {
                return bad(format!(
                    "declares {uncompressed} uncompressed bytes (more than {MAX_CHUNK_BYTES})"
                ));
            }
            let name_len = body
                .get(28..32)
                .map(|s| u32::from_le_bytes(s.try_into().expect("4 bytes")) as u64);
            let Some(name_len) = name_len.filter(|n| 32 + n + 8 <= len) else {
                return bad(format!(
                    "of {len} bytes has a compression name longer than it"
                ));
            };
            let compressed = u64_at(body, 32 + name_len as usize).unwrap_or(u64::MAX);
            if compressed > len - (32 + name_len + 8) {
                return bad(format!(
                    "declares {compressed} compressed bytes in a record of {len}"
                ));
            }
            if name_len == 0 && compressed != uncompressed {
                return bad(format!(
                    "is uncompressed but declares {compressed} bytes stored and {uncompressed} to read"
                ));
            }
            // The records inside: each within the chunk (the MCAP reader
            // trusts their lengths as it decompresses).
            let name = &body[32..32 + name_len as usize];
            let data_start = 32 + name_len as usize + 8;
            let data = &body[data_start..data_start + compressed as usize];
            let inner = match name {
                b"" => std::borrow::Cow::Borrowed(data),
                b"zstd" => match zstd::bulk::decompress(data, uncompressed as usize) {
                    Ok(v) if v.len() as u64 == uncompressed => std::borrow::Cow::Owned(v),
                    Ok(v) => {
                        return bad(format!(
                            "declares {uncompressed} uncompressed bytes and holds {}",
                            v.len()
                        ));
                    }
                    Err(e) => return bad(format!("does not decompress ({e})")),
                },
                // Left to the MCAP reader, which names what it cannot read.
                _ => std::borrow::Cow::Borrowed(&[][..]),
            };
            let mut i = 0usize;
            while i < inner.len() {
                let Some(n) = u64_at(&inner, i + 1) else {
                    return bad(format!("has a record cut short at byte {i} of its data"));
                };
                if n > (inner.len() - i - 9) as u64 {
                    return bad(format!(
                        "holds a record of {n} bytes at byte {i} of its {} bytes of data",
                        inner.len()
                    ));
                }
                let record = &inner[i + 9..i + 9 + n as usize];
                if let Err(why) = check_record(inner[i], record) {
                    return bad(format!("holds at byte {i} of its data a {why}"));
                }
                i += 9 + n as usize;
            }
        }
        at = body_start + len as usize;
    }
    Ok(())
}

/// The attachment records among the top-level records of `bytes` (a file
/// without its summary, already walked by [`check_chunks`]), up to the first
/// that is cut short or fails its CRC: what a killed run had written whole.
fn attachment_records(bytes: &[u8]) -> Vec<mcap::records::AttachmentIndex> {
    const ATTACHMENT: u8 = 0x09;
    let mut found = Vec::new();
    let mut at = MAGIC.len();
    while let Some(len) = bytes
        .get(at + 1..at + 9)
        .map(|s| u64::from_le_bytes(s.try_into().expect("8 bytes")))
    {
        let body_start = at + 9;
        if len > (bytes.len() - body_start) as u64 {
            break;
        }
        let end = body_start + len as usize;
        if bytes[at] == ATTACHMENT {
            match mcap::parse_record(ATTACHMENT, &bytes[body_start..end]) {
                Ok(mcap::records::Record::Attachment { header, data, .. }) => {
                    found.push(mcap::records::AttachmentIndex {
                        offset: at as u64,
                        length: (end - at) as u64,
                        log_time: header.log_time,
                        create_time: header.create_time,
                        data_size: data.len() as u64,
                        name: header.name,
                        media_type: header.media_type,
                    })
                }
                _ => break,
            }
        }
        at = end;
    }
    found
}

impl Recording {
    pub fn open(path: &Path) -> Result<Recording, RecordingError> {
        let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Recording::from_bytes(path, bytes)
    }

    /// A recording from the bytes of a file (`path` names it in messages).
    /// Any bytes at all: a damaged or hostile file is an error or a
    /// truncated recording, never a panic or an allocation its sizes ask
    /// for (chunks are checked by [`check_chunks`] before the MCAP reader
    /// sees them).
    pub fn from_bytes(path: &Path, bytes: Vec<u8>) -> Result<Recording, RecordingError> {
        if !bytes.starts_with(MAGIC) {
            return Err(RecordingError::NotMcap(path.to_path_buf()));
        }
        // Only the records before the first malformed one are read.
        let (readable, damage) = match check_chunks(&bytes) {
            Ok(()) => (&bytes[..], None),
            Err((offset, why)) => (&bytes[..offset], Some(format!("at byte {offset}: {why}"))),
        };
        let summary = match damage {
            None => mcap::Summary::read(readable).ok().flatten(),
            Some(_) => None,
        };
        let mut messages = Vec::new();
        let mut unknown_topics = Vec::new();
        let mut truncated = None;
        let stream = mcap::MessageStream::new_with_options(
            readable,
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
        let damage_seen = damage.clone();
        if let Some(d) = damage {
            truncated = Some(truncated.map_or(d.clone(), |t| format!("{d}; before it, {t}")));
        }
        if summary.is_none() && truncated.is_none() {
            truncated = Some("the file has no summary section".into());
        }
        let header_msg = messages.iter().find(|m| m.channel == event::HEADER);
        let header = match header_msg {
            None => match damage_seen {
                Some(reason) => {
                    return Err(RecordingError::Damaged {
                        path: path.to_path_buf(),
                        reason,
                    });
                }
                None => return Err(RecordingError::Foreign(path.to_path_buf())),
            },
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
        let attachment_index = match summary {
            Some(s) => s.attachment_indexes,
            None => attachment_records(readable),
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
            attachment_index,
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
            .map(|m| super::format::step_of(m.log_time))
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

    /// The end message, if the run got to write one (an intact file of a
    /// run that completed, was interrupted or diverged).
    pub fn end(&self) -> Result<Option<pb::RunEnd>, RecordingError> {
        let ends = self.payloads(event::END, |e| match e {
            Event::End(m, _) => Some(m),
            _ => None,
        })?;
        Ok(ends.into_iter().last())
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

    /// Names and sizes of the attachments: in a truncated file, those
    /// written whole before it ends.
    pub fn attachments(&self) -> Vec<(String, u64)> {
        self.attachment_index
            .iter()
            .map(|a| (a.name.clone(), a.data_size))
            .collect()
    }

    /// The bytes of the attachment `name`, if the file has it whole (the
    /// last of that name).
    pub fn attachment(&self, name: &str) -> Option<Vec<u8>> {
        let idx = self
            .attachment_index
            .iter()
            .rev()
            .find(|a| a.name == name)?;
        mcap::read::attachment(&self.bytes, idx)
            .ok()
            .map(|a| a.data.into_owned())
    }
}
