//! Fuzzing every reader of a file a user may hand us (`rsvac fuzz`,
//! docs/fuzzing.md): a structure-aware mutator of MCAP recordings and of
//! config TOML, and [`exercise`], which runs on one input what `info`,
//! `diff`, `view` and `replay` read from a recording (or what `--config`
//! reads from a TOML file), in process.
//!
//! The mutator knows the MCAP layout: it finds the top-level records
//! (opcode, u64 length, body) and, inside each zstd chunk, the records the
//! chunk holds. Besides blind damage (truncation, bit flips, overwritten
//! bytes) it sets length and size fields to hostile values, changes
//! opcodes and compression names, splices records, and mutates the
//! protobuf messages inside a chunk before compressing it again with its
//! sizes and CRC made consistent, so that the damage reaches the decoders
//! behind the MCAP layer (protobuf, the embedded config TOML, the
//! safetensors attachment).

use std::path::Path;

use rand::{Rng as _, RngCore as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;

const MAGIC_LEN: usize = 8;
const CHUNK: u8 = 0x06;
const ATTACHMENT: u8 = 0x09;

/// A top-level record: its offset, opcode and body range.
#[derive(Debug, Clone, Copy)]
struct Rec {
    at: usize,
    op: u8,
    body: (usize, usize),
}

fn records(bytes: &[u8], start: usize) -> Vec<Rec> {
    let mut out = Vec::new();
    let mut at = start;
    while at + 9 <= bytes.len() {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().expect("8 bytes"));
        let body = at + 9;
        if len > (bytes.len() - body) as u64 {
            break;
        }
        out.push(Rec {
            at,
            op: bytes[at],
            body: (body, body + len as usize),
        });
        at = body + len as usize;
    }
    out
}

/// Values a size field is set to.
fn hostile(rng: &mut ChaCha8Rng, was: u64) -> u64 {
    match rng.random_range(0..10) {
        0 => 0,
        1 => 1,
        2 => 0x7fff_ffff,
        3 => u64::MAX,
        4 => u64::MAX / 2,
        5 => was.wrapping_add(1),
        6 => was.wrapping_sub(1),
        7 => was.wrapping_mul(2),
        8 => 1 << rng.random_range(20..64),
        _ => rng.next_u64(),
    }
}

fn put_u64(b: &mut [u8], i: usize, v: u64) {
    if i + 8 <= b.len() {
        b[i..i + 8].copy_from_slice(&v.to_le_bytes());
    }
}

/// One damaged copy of `seed` (an MCAP file), chosen by `rng`.
pub fn mutate_mcap(seed: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut b = seed.to_vec();
    let recs = records(&b, MAGIC_LEN);
    let pick = |rng: &mut ChaCha8Rng| {
        recs[rng
            .random_range(0..recs.len().max(1))
            .min(recs.len().saturating_sub(1))]
    };
    let n = b.len().max(1);
    match rng.random_range(0..12) {
        // Truncated anywhere, or at or just after a record's boundary.
        0 => b.truncate(rng.random_range(0..n)),
        1 if !recs.is_empty() => {
            let r = pick(rng);
            b.truncate((r.at + rng.random_range(0..18)).min(b.len()));
        }
        // Bit flips, 1 to 20.
        2 => {
            for _ in 0..rng.random_range(1..=20) {
                let i = rng.random_range(0..n);
                if i < b.len() {
                    b[i] ^= 1 << rng.random_range(0..8);
                }
            }
        }
        // 1 to 8 random bytes overwritten.
        3 => {
            let i = rng.random_range(0..n);
            for k in 0..rng.random_range(1..=8) {
                if i + k < b.len() {
                    b[i + k] = rng.random();
                }
            }
        }
        // A record's length field.
        4 if !recs.is_empty() => {
            let r = pick(rng);
            let was = (r.body.1 - r.body.0) as u64;
            put_u64(&mut b, r.at + 1, hostile(rng, was));
        }
        // A chunk's header sizes (uncompressed size, compressed size).
        5 if recs.iter().any(|r| r.op == CHUNK) => {
            let chunks: Vec<&Rec> = recs.iter().filter(|r| r.op == CHUNK).collect();
            let r = chunks[rng.random_range(0..chunks.len())];
            let body = r.body.0;
            let name_len =
                u32::from_le_bytes(b[body + 28..body + 32].try_into().expect("4 bytes")) as usize;
            let field = match rng.random_range(0..3) {
                0 => body + 16,
                1 => body + 32 + name_len,
                _ => body,
            };
            let was = u64::from_le_bytes(b[field..field + 8].try_into().expect("8 bytes"));
            put_u64(&mut b, field, hostile(rng, was));
        }
        // A record's opcode.
        6 if !recs.is_empty() => {
            let r = pick(rng);
            b[r.at] = rng.random();
        }
        // A chunk's compression name.
        7 if recs.iter().any(|r| r.op == CHUNK) => {
            let r = *recs.iter().find(|r| r.op == CHUNK).expect("a chunk");
            let i = r.body.0 + 32;
            let names: [&[u8]; 4] = [b"lz4\0", b"\0\0\0\0", b"xxxx", b"zstD"];
            let name = names[rng.random_range(0..names.len())];
            if i + 4 <= b.len() {
                b[i..i + 4].copy_from_slice(name);
            }
        }
        // A record copied over another, or repeated.
        8 if recs.len() >= 2 => {
            let (x, y) = (pick(rng), pick(rng));
            let copy = b[x.at..x.body.1].to_vec();
            let tail = b.split_off(y.at);
            b.extend_from_slice(&copy);
            b.extend_from_slice(&tail);
        }
        // Inside a chunk: damage its records, recompress, fix sizes and CRC.
        9 | 10 if recs.iter().any(|r| r.op == CHUNK) => {
            let chunks: Vec<Rec> = recs.iter().filter(|r| r.op == CHUNK).copied().collect();
            let r = chunks[rng.random_range(0..chunks.len())];
            if let Some(new) = mutate_inside_chunk(&b[r.body.0..r.body.1], rng) {
                let mut out = b[..r.at].to_vec();
                out.push(CHUNK);
                out.extend_from_slice(&(new.len() as u64).to_le_bytes());
                out.extend_from_slice(&new);
                out.extend_from_slice(&b[r.body.1..]);
                b = out;
            }
        }
        // An attachment's data (the safetensors weights) with its CRC fixed.
        _ => {
            if let Some(r) = recs.iter().find(|r| r.op == ATTACHMENT).copied() {
                mutate_attachment(&mut b, r, rng);
            } else {
                b.truncate(rng.random_range(0..n));
            }
        }
    }
    b
}

/// A chunk body with its records damaged and its sizes and CRC consistent.
fn mutate_inside_chunk(body: &[u8], rng: &mut ChaCha8Rng) -> Option<Vec<u8>> {
    let name_len = u32::from_le_bytes(body.get(28..32)?.try_into().ok()?) as usize;
    let name = body.get(32..32 + name_len)?;
    let cstart = 32 + name_len + 8;
    let compressed = body.get(cstart..)?;
    let mut inner = match name {
        b"zstd" => zstd::bulk::decompress(
            compressed,
            super::recording::reader::MAX_CHUNK_BYTES as usize,
        )
        .ok()?,
        b"" => compressed.to_vec(),
        _ => return None,
    };
    let recs = records(&inner, 0);
    if recs.is_empty() {
        return None;
    }
    let r = recs[rng.random_range(0..recs.len())];
    match rng.random_range(0..5) {
        // A message's payload (after channel id, sequence, two times).
        0 | 1 => {
            let start = (r.body.0 + 22).min(r.body.1);
            let span = r.body.1 - start;
            if span > 0 {
                for _ in 0..rng.random_range(1..=8) {
                    let i = start + rng.random_range(0..span);
                    inner[i] = match rng.random_range(0..3) {
                        0 => rng.random(),
                        1 => inner[i] ^ (1 << rng.random_range(0..8)),
                        _ => 0xff,
                    };
                }
            }
        }
        // An inner record's length.
        2 => {
            let was = (r.body.1 - r.body.0) as u64;
            let v = hostile(rng, was);
            put_u64(&mut inner, r.at + 1, v);
        }
        // A message cut short inside the chunk.
        3 => {
            let cut = rng.random_range(r.body.0..r.body.1.max(r.body.0 + 1));
            inner.drain(cut.min(inner.len())..r.body.1.min(inner.len()));
            let new_len = (cut.min(r.body.1) - r.body.0) as u64;
            put_u64(&mut inner, r.at + 1, new_len);
        }
        // An inner opcode or channel id.
        _ => {
            let i = match rng.random_bool(0.5) {
                true => r.at,
                false => (r.body.0 + rng.random_range(0..2)).min(inner.len() - 1),
            };
            inner[i] = rng.random();
        }
    }
    let data = match name {
        b"zstd" => zstd::bulk::compress(&inner, 1).ok()?,
        _ => inner.clone(),
    };
    let mut out = body[..cstart - 8].to_vec();
    out[16..24].copy_from_slice(&(inner.len() as u64).to_le_bytes());
    out[24..28].copy_from_slice(&crc32fast::hash(&inner).to_le_bytes());
    out.extend_from_slice(&(data.len() as u64).to_le_bytes());
    out.extend_from_slice(&data);
    Some(out)
}

/// Damages an attachment's data and recomputes its CRC, so that the
/// safetensors parser sees the damage.
fn mutate_attachment(b: &mut [u8], r: Rec, rng: &mut ChaCha8Rng) {
    // log time, create time, name (u32 + bytes), media type (u32 + bytes),
    // data (u64 + bytes), crc.
    let mut i = r.body.0 + 16;
    let skip_str = |i: &mut usize| -> Option<()> {
        let n = u32::from_le_bytes(b.get(*i..*i + 4)?.try_into().ok()?) as usize;
        *i += 4 + n;
        Some(())
    };
    if skip_str(&mut i).is_none() || skip_str(&mut i).is_none() {
        return;
    }
    let Some(len) = b
        .get(i..i + 8)
        .map(|s| u64::from_le_bytes(s.try_into().expect("8")))
    else {
        return;
    };
    let data = i + 8;
    let end = data.saturating_add(len as usize);
    if end + 4 > r.body.1 || len == 0 {
        return;
    }
    for _ in 0..rng.random_range(1..=8) {
        // The safetensors header (its length and JSON) most of the time.
        let span = if rng.random_bool(0.7) {
            (len as usize).min(256)
        } else {
            len as usize
        };
        let k = data + rng.random_range(0..span);
        b[k] = rng.random();
    }
    let crc = crc32fast::hash(&b[r.body.0..end]);
    b[end..end + 4].copy_from_slice(&crc.to_le_bytes());
}

/// One damaged copy of a TOML config.
pub fn mutate_toml(seed: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut b = seed.to_vec();
    let n = b.len().max(1);
    const PIECES: [&str; 12] = [
        "=",
        "[",
        "]",
        "\"",
        "\n",
        "1e999",
        "-0",
        "nan",
        "[[x]]",
        "{a=1}",
        "9999999999999999999999",
        "\u{0}",
    ];
    for _ in 0..rng.random_range(1..=4) {
        let i = rng.random_range(0..n).min(b.len());
        match rng.random_range(0..4) {
            0 => b.truncate(i),
            1 if i < b.len() => b[i] = rng.random(),
            2 => {
                let p = PIECES[rng.random_range(0..PIECES.len())].as_bytes();
                b.splice(i..i, p.iter().copied());
            }
            _ => {
                let j = rng.random_range(i..=b.len());
                b.drain(i..j.min(i + 16));
            }
        }
    }
    b
}

/// The rng of input `index` of a run seeded `seed`: every input can be
/// made again from the two numbers.
pub fn rng_for(seed: u64, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

/// What a seed file is, by its extension: which mutator and readers take it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A recording (or a result card).
    Mcap,
    /// A config file.
    Toml,
    /// One episode of a Minari dataset (`crate::minari`).
    Arrow,
}

impl Kind {
    pub fn of(path: &Path) -> Option<Kind> {
        match path.extension()?.to_str()? {
            "mcap" => Some(Kind::Mcap),
            "toml" => Some(Kind::Toml),
            "arrow" => Some(Kind::Arrow),
            _ => None,
        }
    }

    pub fn extension(self) -> &'static str {
        match self {
            Kind::Mcap => "mcap",
            Kind::Toml => "toml",
            Kind::Arrow => "arrow",
        }
    }
}

/// Blind damage to a binary file of no structure the mutator knows (an
/// Arrow IPC file): one to four of truncation, flipped bits, overwritten
/// runs, and a hostile 32- or 64-bit value at an aligned offset (where
/// the flatbuffers' offsets and the blocks' lengths lie).
pub fn mutate_bytes(seed: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        if b.is_empty() {
            break;
        }
        let n = b.len();
        match rng.random_range(0..5) {
            0 => b.truncate(rng.random_range(0..n)),
            1 => {
                let i = rng.random_range(0..n);
                b[i] ^= 1 << rng.random_range(0..8);
            }
            2 => {
                let i = rng.random_range(0..n);
                let len = rng.random_range(1..=16).min(n - i);
                rng.fill_bytes(&mut b[i..i + len]);
            }
            3 if n >= 4 => {
                let i = rng.random_range(0..n / 4) * 4;
                let v = hostile(rng, 0) as u32;
                b[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
            _ if n >= 8 => {
                let i = rng.random_range(0..n / 8) * 8;
                put_u64(&mut b, i, hostile(rng, 0));
            }
            _ => {}
        }
    }
    b
}

/// What [`exercise`] keeps from one input to the next: the seed recording a
/// damaged copy is diffed against, and one in-memory Rerun stream (made
/// once: a stream starts threads), drained after each input.
pub struct Context {
    pub against: Option<crate::recording::Recording>,
    stream: rerun::RecordingStream,
    storage: rerun::sink::MemorySinkStorage,
}

impl Context {
    pub fn new(against: Option<crate::recording::Recording>) -> anyhow::Result<Context> {
        let (stream, storage) = rerun::RecordingStreamBuilder::new("rsvac-fuzz").memory()?;
        Ok(Context {
            against,
            stream,
            storage,
        })
    }
}

/// Runs, on one input, what the commands read from a file of its kind.
/// Errors are the expected outcome of most inputs; the point is that
/// nothing panics, hangs or allocates without bound. `view` (the Rerun
/// sink, nine tenths of the time of an input) runs when `with_view`.
///
/// Returns the message of a panic that a reader caught and turned into an
/// error (arrow's IPC reader, `crate::minari`): the user got one line, but
/// the fuzzer counts it apart from the answers.
pub fn exercise(bytes: &[u8], kind: Kind, with_view: bool, cx: &Context) -> Option<String> {
    if kind == Kind::Arrow {
        return crate::minari::exercise(bytes);
    }
    exercise_file(bytes, kind == Kind::Toml, with_view, cx);
    None
}

fn exercise_file(bytes: &[u8], is_toml: bool, with_view: bool, cx: &Context) {
    if is_toml {
        let text = String::from_utf8_lossy(bytes);
        if let Ok(c) = crate::config::Config::from_user(Some(&text), &[]) {
            let _ = c.validate();
        }
        let _ = crate::config::Config::from_recorded_toml(&text);
        return;
    }
    let Ok(rec) = crate::recording::Recording::from_bytes(Path::new("input.mcap"), bytes.to_vec())
    else {
        return;
    };
    // info
    let _ = crate::cli::info::render(&rec);
    let _ = crate::cli::info::render_evals(&rec);
    let _ = crate::cli::info::render_fields(&rec);
    let _ = crate::cli::info::render_metrics(&rec, 500);
    let _ = crate::cli::info::render_rewards(&rec, 200);
    // diff
    if let Some(other) = &cx.against {
        let _ = crate::cli::diff::render(&rec, other);
        let _ = crate::cli::diff::render(other, &rec);
    }
    // view: every event through the Rerun sink, into memory.
    if with_view && let Ok(events) = rec.all_events() {
        let mut sink = crate::view::RerunSink::from_stream(cx.stream.clone(), false);
        for e in &events {
            if crate::sink::Sink::event(&mut sink, e).is_err() {
                break;
            }
        }
        let _ = crate::sink::Sink::finish(&mut sink);
        cx.stream.flush_blocking().ok();
        drop(cx.storage.take());
    }
    // replay's and resume's reading: the recorded config (and whether it is
    // in this version's format), the end message, the transitions, the weights.
    let _ = rec.require_intact();
    if let Ok(cfg) = crate::config::Config::from_recorded_toml(&rec.header.config_toml) {
        let _ = cfg.validate();
        let _ = cfg.to_toml() == rec.header.config_toml;
    }
    let _ = rec.end();
    let _ = rec.transitions();
    let _ = rec.host();
    let _ = crate::recording::weights::final_weights(&rec);
    // resume's: the snapshots, each read, checked and restored into a
    // trainer, last first. Only under the seed's own config: a damaged one
    // may ask for networks of any size, which building a trainer allocates.
    if let Some(seed) = &cx.against
        && seed.header.config_toml == rec.header.config_toml
        && let Ok(cfg) = crate::config::Config::from_recorded_toml(&rec.header.config_toml)
        && cfg.validate().is_ok()
    {
        let live = || -> anyhow::Result<Box<dyn crate::source::Source>> {
            let env = crate::env::make(
                &cfg,
                crate::rng::Stream::new(cfg.seed, crate::rng::StreamName::Env),
            )?;
            Ok(Box::new(crate::source::Live { env }))
        };
        let _ = crate::cli::resume::restore_snapshot(&rec, &cfg, &live);
    }
}
