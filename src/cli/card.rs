//! `rsvac card`: result cards (`crate::card`). `make` writes the card of a
//! complete recording; `verify` re-runs a card's config (or reads a
//! recording of it) and checks it against the card's digests: exit 0 when
//! it matches, 3 with the first difference when not.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};

use crate::card::{self, Card, Outcome};

#[derive(Debug, Args)]
pub struct CardArgs {
    #[command(subcommand)]
    pub command: CardCommand,
}

#[derive(Debug, Subcommand)]
pub enum CardCommand {
    /// Write the card of each complete recording: FILE.card beside it, or
    /// --out for one.
    Make {
        #[arg(required = true)]
        recordings: Vec<PathBuf>,
        /// The card's path (one recording only).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Re-run each card's config and check the run against the card.
    Verify {
        #[arg(required = true)]
        cards: Vec<PathBuf>,
        /// Re-run and check only the first STEPS steps (against the card's
        /// checkpoints within them and its kept messages before them).
        #[arg(long, value_name = "STEPS")]
        until: Option<u64>,
        /// Check this recording of the card's run instead of re-running it.
        #[arg(long, value_name = "FILE.mcap")]
        against: Option<PathBuf>,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
}

pub fn run(a: CardArgs) -> anyhow::Result<u8> {
    match a.command {
        CardCommand::Make { recordings, out } => {
            if out.is_some() && recordings.len() > 1 {
                anyhow::bail!("--out names one card: give one recording with it");
            }
            for r in &recordings {
                let path = out
                    .clone()
                    .unwrap_or_else(|| r.with_extension(card::EXTENSION));
                let c = card::make(r, &path)?;
                let size = std::fs::metadata(&path).map_or(0, |m| m.len());
                println!(
                    "{}: {} kept messages, {} checkpoints, digest {}… of {} messages ({} bytes, from {} bytes)",
                    path.display(),
                    c.messages.len(),
                    c.card.checkpoints.len(),
                    &c.card.digest[..12],
                    c.card.messages,
                    size,
                    c.card.source_bytes
                );
            }
            Ok(0)
        }
        CardCommand::Verify {
            cards,
            until,
            against,
            quiet,
        } => {
            if against.is_some() && cards.len() > 1 {
                anyhow::bail!("--against is one recording: give one card with it");
            }
            if until == Some(0) {
                anyhow::bail!("--until must be at least 1");
            }
            let mut code = 0;
            for c in &cards {
                let card = Card::open(c)?;
                let outcome = verify(&card, until, against.as_deref(), quiet)?;
                if !report(c, &outcome) {
                    code = 3;
                }
            }
            Ok(code)
        }
    }
}

/// Checks `card` against a re-run of its config (or the recording
/// `against`), the first `until` steps or all of them.
pub fn verify(
    card: &Card,
    until: Option<u64>,
    against: Option<&Path>,
    quiet: bool,
) -> anyhow::Result<Outcome> {
    let other = match against {
        Some(p) => {
            let rec = crate::recording::Recording::open(p)?;
            let mut d = card::Digests::default();
            for m in &rec.messages {
                d.add(m.channel, m.log_time, &m.data);
            }
            d.card(p, None)?
        }
        None => card::rerun(&card.config()?, until, quiet)?,
    };
    Ok(card::compare(card, &other, until))
}

/// Prints the outcome for `path`; whether it matched.
pub fn report(path: &Path, outcome: &Outcome) -> bool {
    match outcome {
        Outcome::Match(what) => {
            println!("{}: match: {what}", path.display());
            true
        }
        Outcome::Differs(what) => {
            println!("{}: differs: {what}", path.display());
            false
        }
    }
}
