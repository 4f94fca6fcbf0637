//! The MCAP sink: the canonical record of a run.

use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::path::Path;

use anyhow::Context as _;

use super::format::{CONFIG_METADATA, DESCRIPTOR_SET, DESCRIPTOR_SET_COMPACT, sim_time_ns};
use crate::config::RecordingConfig;
use crate::event::{CHANNELS, Event};
use crate::sink::Sink;

/// Writes events to MCAP. The run header's chunk is closed at once; then
/// chunks are closed at the first episode end after `flush_min_steps` steps
/// and at the latest every `flush_max_steps` steps, so a run killed with
/// `kill -9` loses at most that many steps.
pub struct McapSink<W: Write + Seek> {
    writer: Option<mcap::Writer<W>>,
    /// Per entry of [`CHANNELS`], its id once its first message registered it.
    channel_ids: Vec<Option<u16>>,
    sequences: Vec<u32>,
    last_flush_step: u64,
    flush_min_steps: u64,
    flush_max_steps: u64,
    /// Messages written so far on the channels a resumed prefix is checked on.
    checked: usize,
    promote: Option<Promote>,
    /// The file, named in every error (a full disk: which file lost what).
    file: Option<std::path::PathBuf>,
    /// The FileDescriptorSet each schema record carries.
    descriptors: &'static [u8],
}

/// A resumed run's file replaces the truncated one it continues once it
/// holds all of that one's messages on disk (`rsvac resume`,
/// src/cli/resume.rs): so the path names, at every moment, the longer of the two.
struct Promote {
    after: usize,
    from: std::path::PathBuf,
    to: std::path::PathBuf,
}

impl<W: Write + Seek> McapSink<W> {
    pub fn new(out: W, cfg: &RecordingConfig) -> anyhow::Result<Self> {
        Self::with_schemas(out, cfg, DESCRIPTOR_SET, true)
    }

    /// A sink for a file of few messages (a result card, src/card.rs): its
    /// schema records carry the descriptor set less its comments
    /// ([`DESCRIPTOR_SET_COMPACT`]) and are not repeated in the
    /// summary, where they would be most of the file.
    pub fn compact(out: W, cfg: &RecordingConfig) -> anyhow::Result<Self> {
        Self::with_schemas(out, cfg, DESCRIPTOR_SET_COMPACT, false)
    }

    fn with_schemas(
        out: W,
        cfg: &RecordingConfig,
        descriptors: &'static [u8],
        repeat_schemas: bool,
    ) -> anyhow::Result<Self> {
        let writer = mcap::WriteOptions::new()
            .repeat_schemas(repeat_schemas)
            .repeat_channels(repeat_schemas)
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .profile("rsvac")
            .library(concat!("rsvac ", env!("CARGO_PKG_VERSION")))
            .create(out)
            .context("cannot start the MCAP file")?;
        Ok(McapSink {
            writer: Some(writer),
            sequences: vec![0; CHANNELS.len()],
            channel_ids: vec![None; CHANNELS.len()],
            last_flush_step: 0,
            flush_min_steps: cfg.flush_min_steps,
            flush_max_steps: cfg.flush_max_steps,
            checked: 0,
            promote: None,
            file: None,
            descriptors,
        })
    }

    /// Names `file` in this sink's errors.
    pub fn at(mut self, file: &Path) -> Self {
        self.file = Some(file.to_path_buf());
        self
    }

    fn named(&self, e: anyhow::Error) -> anyhow::Error {
        match &self.file {
            Some(f) => e.context(f.display().to_string()),
            None => e,
        }
    }

    /// Renames the file `from` (this sink's) to `to` at the first flush
    /// after `after` messages on the checked channels
    /// ([`crate::event::Channel::checked`]) are written.
    pub fn promote_after(mut self, after: usize, from: &Path, to: &Path) -> Self {
        self.promote = Some(Promote {
            after,
            from: from.to_path_buf(),
            to: to.to_path_buf(),
        });
        self
    }

    fn promote_if_due(&mut self) -> anyhow::Result<()> {
        if let Some(p) = self.promote.take_if(|p| self.checked >= p.after) {
            std::fs::rename(&p.from, &p.to).with_context(|| {
                format!("cannot rename {} to {}", p.from.display(), p.to.display())
            })?;
        }
        Ok(())
    }

    fn writer(&mut self) -> anyhow::Result<&mut mcap::Writer<W>> {
        self.writer
            .as_mut()
            .context("the MCAP file is already finished")
    }

    fn flush(&mut self, step: u64) -> anyhow::Result<()> {
        self.writer()?
            .flush()
            .context("cannot flush the MCAP file")?;
        self.last_flush_step = step;
        self.promote_if_due()
    }
}

fn attach<W: Write + Seek>(
    w: &mut mcap::Writer<W>,
    time: u64,
    name: &str,
    weights: &[u8],
) -> anyhow::Result<()> {
    w.attach(&mcap::Attachment {
        log_time: time,
        create_time: time,
        name: name.into(),
        media_type: "application/x-safetensors".into(),
        data: std::borrow::Cow::Borrowed(weights),
    })
    .context("cannot write an attachment to the MCAP file")
}

impl<W: Write + Seek> Sink for McapSink<W> {
    fn event(&mut self, event: &Event) -> anyhow::Result<()> {
        self.write(event).map_err(|e| self.named(e))
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        self.close().map_err(|e| self.named(e))
    }
}

impl<W: Write + Seek> McapSink<W> {
    fn write(&mut self, event: &Event) -> anyhow::Result<()> {
        let index = CHANNELS
            .iter()
            .position(|c| *c == event.channel())
            .expect("every event's channel is in CHANNELS");
        let step = event.step();
        let time = sim_time_ns(step);
        let channel_id = match self.channel_ids[index] {
            Some(id) => id,
            None => {
                let c = CHANNELS[index];
                let descriptors = self.descriptors;
                let w = self.writer()?;
                let schema = w.add_schema(c.schema, "protobuf", descriptors)?;
                let id = w.add_channel(schema, c.topic, "protobuf", &BTreeMap::new())?;
                self.channel_ids[index] = Some(id);
                id
            }
        };
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequences[index],
            log_time: time,
            publish_time: time,
        };
        self.sequences[index] += 1;
        if event.channel().checked() {
            self.checked += 1;
        }
        let data = event.encode();
        let w = self.writer()?;
        w.write_to_known_channel(&header, &data)
            .context("cannot write to the MCAP file")?;
        match event {
            Event::Header(h) => {
                let metadata = BTreeMap::from([
                    ("config_toml".to_string(), h.config_toml.clone()),
                    ("seed".to_string(), h.seed.to_string()),
                    ("env".to_string(), h.env.clone()),
                    ("agent".to_string(), h.agent.clone()),
                    ("crate_version".to_string(), h.crate_version.clone()),
                    ("git_commit".to_string(), h.git_commit.clone()),
                ]);
                w.write_metadata(&mcap::records::Metadata {
                    name: CONFIG_METADATA.into(),
                    metadata,
                })?;
                // The header goes to disk at once: a run killed before its
                // first chunk still names its config, and resumes.
                self.flush(0)?;
            }
            Event::Checkpoint(c, Some(weights)) => {
                attach(w, time, &c.attachment, weights)?;
            }
            Event::Snapshot(s, Some(bytes)) => {
                attach(w, time, &s.attachment, bytes)?;
            }
            Event::End(e, Some(weights)) => {
                attach(w, time, &e.weights_attachment, weights)?;
            }
            Event::Episode(_) if step >= self.last_flush_step + self.flush_min_steps => {
                self.flush(step)?;
            }
            Event::Transition(_) if step >= self.last_flush_step + self.flush_max_steps => {
                self.flush(step)?;
            }
            _ => {}
        }
        Ok(())
    }

    fn close(&mut self) -> anyhow::Result<()> {
        if let Some(mut w) = self.writer.take() {
            w.finish().context("cannot finish the MCAP file")?;
            w.into_inner()
                .flush()
                .context("cannot write the MCAP file")?;
        }
        self.promote_if_due()
    }
}
