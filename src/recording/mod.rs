//! The MCAP recording contract (docs/architecture.md, "The recording"): protobuf messages whose schema
//! records carry the FileDescriptorSet, chunked and zstd-compressed, with
//! simulated time only.

pub mod config;
mod format;
pub mod reader;
pub mod weights;
pub mod writer;

pub use config::RecordingConfig;
pub use format::{
    CONFIG_METADATA, DESCRIPTOR_SET, DESCRIPTOR_SET_COMPACT, FORMAT_VERSION, sim_time_ns, step_of,
};
pub use reader::{Recording, RecordingError};
pub use writer::McapSink;

use std::path::{Path, PathBuf};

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
