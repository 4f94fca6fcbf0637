//! The MCAP recording contract (docs/architecture.md, "The recording"): protobuf messages whose schema
//! records carry the FileDescriptorSet, chunked and zstd-compressed, with
//! simulated time only.

pub mod reader;
pub mod weights;
pub mod writer;

pub use reader::{Recording, RecordingError};
pub use writer::McapSink;

use std::path::{Path, PathBuf};

/// The compiled FileDescriptorSet of `proto/`, stored in every schema record.
pub const DESCRIPTOR_SET: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/rsvac_descriptor.bin"));

/// [`DESCRIPTOR_SET`] less its comments: the schema records of result cards
/// (src/card.rs), which keep few messages and so would be mostly schemas.
pub const DESCRIPTOR_SET_COMPACT: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/rsvac_descriptor_compact.bin"));

/// Bumped when the meaning of a recorded field changes.
pub const FORMAT_VERSION: u32 = 1;

/// One environment step of simulated time, in nanoseconds.
const NS_PER_STEP: u64 = 1_000_000;

/// Simulated time: one environment step is one millisecond. MCAP log and
/// publish times are this, never the wall clock, so identical runs give
/// identical files.
pub fn sim_time_ns(step: u64) -> u64 {
    step.saturating_mul(NS_PER_STEP)
}

/// The step a simulated time belongs to: the inverse of [`sim_time_ns`].
pub fn step_of(log_time_ns: u64) -> u64 {
    log_time_ns / NS_PER_STEP
}

/// The files under `dir` (recursively, links followed) whose extension is one
/// of `extensions`, depth first with each directory's entries in name order,
/// so that every listing of one tree is the same. A directory that cannot be
/// read is an `Err` item; the walk goes on past it.
pub fn files_under<'a>(
    dir: &Path,
    extensions: &'a [&'a str],
) -> impl Iterator<Item = Result<PathBuf, walkdir::Error>> + 'a {
    walkdir::WalkDir::new(dir)
        .follow_links(true)
        .sort_by_file_name()
        .into_iter()
        .filter_map(move |entry| match entry {
            Err(e) => Some(Err(e)),
            Ok(e) if e.file_type().is_dir() => None,
            Ok(e) => e
                .path()
                .extension()
                .is_some_and(|x| extensions.iter().any(|want| x == *want))
                .then(|| Ok(e.into_path())),
        })
}

/// The name of the MCAP metadata record holding the config.
pub const CONFIG_METADATA: &str = "rsvac.config";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn files_under_lists_the_wanted_extensions_depth_first_in_name_order() {
        let root = tempfile::tempdir().unwrap();
        for f in [
            "b/y.mcap",
            "b/c/z.card",
            "a.card",
            "b.card",
            "b/notes.txt",
            "c/x.mcap",
        ] {
            let path = root.path().join(f);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(path, b"").unwrap();
        }
        let listed = |exts: &[&str]| -> Vec<String> {
            files_under(root.path(), exts)
                .map(|p| {
                    let p = p.unwrap();
                    p.strip_prefix(root.path()).unwrap().display().to_string()
                })
                .collect()
        };
        assert_eq!(
            listed(&["mcap", "card"]),
            ["a.card", "b/c/z.card", "b/y.mcap", "b.card", "c/x.mcap"]
        );
        assert_eq!(listed(&["card"]), ["a.card", "b/c/z.card", "b.card"]);
        // A directory that cannot be read is an error item, not an empty listing.
        let absent: Vec<_> = files_under(&root.path().join("absent"), &["card"]).collect();
        assert_eq!(absent.len(), 1);
        assert!(absent[0].is_err());
    }
}
