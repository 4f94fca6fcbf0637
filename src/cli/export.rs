//! `rsvac export`: a recording in another tool's format. `minari` writes
//! its training episodes as a Minari dataset (`crate::minari`).

use std::path::PathBuf;

use clap::{Args, Subcommand};

use crate::recording::Recording;

#[derive(Debug, Args)]
pub struct ExportArgs {
    #[command(subcommand)]
    pub command: ExportCommand,
}

#[derive(Debug, Subcommand)]
pub enum ExportCommand {
    /// A recording's complete training episodes (MuJoCo or 2D world) as a Minari dataset
    /// (arrow storage, Minari 0.5), which `minari.load_dataset(ID)` opens
    /// with MINARI_DATASETS_PATH set to --out.
    Minari {
        /// The recording.
        file: PathBuf,
        /// The Minari datasets root: the dataset goes to OUT/ID/data/
        /// (default: $MINARI_DATASETS_PATH, else ~/.minari/datasets).
        #[arg(long)]
        out: Option<PathBuf>,
        /// The dataset id, (namespace/)name-vN (default:
        /// rsvac/ENV-AGENT[-betaB]-seedS-v0).
        #[arg(long)]
        id: Option<String>,
        /// Only the training episodes numbered A..B (end exclusive; either
        /// side may be left out).
        #[arg(long, value_name = "A..B", value_parser = parse_range)]
        episodes: Option<std::ops::Range<u64>>,
    },
}

fn parse_range(s: &str) -> Result<std::ops::Range<u64>, String> {
    let bad = || format!("{s:?} is not a range of episodes A..B (e.g. 0..100, 50.., ..10)");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let num = |t: &str, or: u64| {
        if t.is_empty() {
            Ok(or)
        } else {
            t.parse::<u64>().map_err(|_| bad())
        }
    };
    let (a, b) = (num(a, 0)?, num(b, u64::MAX)?);
    if a >= b {
        return Err(format!("{s:?} selects no episode"));
    }
    Ok(a..b)
}

pub fn run(a: ExportArgs) -> anyhow::Result<u8> {
    match a.command {
        ExportCommand::Minari {
            file,
            out,
            id,
            episodes,
        } => {
            let rec = Recording::open(&file)?;
            let root = match out {
                Some(o) => o,
                None => default_root()?,
            };
            let id = id.unwrap_or_else(|| crate::minari::default_id(&rec.header));
            let e = crate::minari::export(&rec, &root, &id, episodes)?;
            println!(
                "exported {} episodes, {} steps of {} as Minari dataset {id} into {}{}",
                e.episodes,
                e.steps,
                file.display(),
                e.data.display(),
                if e.unfinished > 0 {
                    " (the run's last, unfinished episode left out)"
                } else {
                    ""
                }
            );
            Ok(0)
        }
    }
}

/// Where `minari` looks for local datasets: $MINARI_DATASETS_PATH, else
/// ~/.minari/datasets.
fn default_root() -> anyhow::Result<PathBuf> {
    if let Some(p) = std::env::var_os("MINARI_DATASETS_PATH") {
        return Ok(PathBuf::from(p));
    }
    match std::env::var_os("HOME") {
        Some(h) => Ok(PathBuf::from(h).join(".minari").join("datasets")),
        None => anyhow::bail!("no --out, MINARI_DATASETS_PATH or HOME to put the dataset under"),
    }
}
