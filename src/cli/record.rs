//! `rsvac record`: train on a live environment, record to MCAP.

use std::path::{Path, PathBuf};

use clap::Args;

use super::common::{Overrides, build_config};
use crate::config::{AgentKind, Config};
use crate::rng::{Stream, StreamName};
use crate::source::Live;
use crate::trainer::Trainer;

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Environment (valid: stochastic2d; with the `mujoco` feature also
    /// inverted-pendulum, half-cheetah, swimmer, ant).
    #[arg(long)]
    pub env: Option<String>,
    /// The agent: rsVAC on SAC, or a risk-neutral baseline.
    #[arg(long, value_enum)]
    pub agent: Option<crate::config::AgentKind>,
    #[command(flatten)]
    pub overrides: Overrides,
    /// A TOML config file (every field optional; see --print-config).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output file (default: recordings/<env>_<agent>_beta<β>_seed<seed>.mcap).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the resolved config as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// If --out holds a killed or interrupted recording of this same run,
    /// finish it as `rsvac resume` does (nothing, if it is complete); record
    /// anew if it holds another run or its prefix does not verify. What a
    /// scheduler runs again after a pre-emption.
    #[arg(long, requires = "out")]
    pub resume: bool,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    /// Once the run is complete, also write its result card here
    /// (`rsvac card make`; what a sweep commits).
    #[arg(long, value_name = "FILE.card")]
    pub card: Option<PathBuf>,
    #[command(flatten)]
    pub viz: super::common::RerunArgs,
}

pub fn run(a: RecordArgs) -> anyhow::Result<u8> {
    let card = a.card.clone();
    let (status, out) = record_run(a)?;
    if let (0, Some(card), Some(out)) = (status, card, out) {
        crate::card::make(&out, &card)?;
        println!("  card:     {}", card.display());
    }
    Ok(status)
}

/// The run `a` asks for: its exit status and the recording it wrote.
fn record_run(a: RecordArgs) -> anyhow::Result<(u8, Option<PathBuf>)> {
    let mut lines = Vec::new();
    if let Some(e) = &a.env {
        lines.push(format!("env.name={e:?}"));
    }
    if let Some(g) = &a.agent {
        lines.push(format!("agent={:?}", g.as_str()));
    }
    lines.extend(a.overrides.lines().map_err(anyhow::Error::msg)?);
    let cfg = build_config(a.config.as_ref(), None, &lines)?;
    if a.print_config {
        print!("{}", cfg.to_toml());
        return Ok((0, None));
    }
    let out = match a.out {
        Some(p) => p,
        None => default_path(&cfg)?,
    };
    let viz = a.viz.targets()?;
    if a.resume
        && out.exists()
        && let Some(status) = resume_existing(&cfg, &out, a.quiet, &viz)?
    {
        return Ok((status, Some(out)));
    }
    let summary = record(&cfg, &out, a.quiet, &viz)?;
    println!(
        "recorded {} steps, {} episodes, {} updates to {}",
        summary.steps,
        summary.episodes,
        summary.updates,
        out.display()
    );
    let status = super::common::stop_status(&summary.stop, &out);
    if status != 0 {
        return Ok((status, Some(out)));
    }
    if let Some(e) = &summary.last_eval {
        println!("{}", super::common::final_evaluation(e));
    }
    println!("  inspect:  rsvac info {}", out.display());
    println!("  verify:   rsvac replay {}", out.display());
    println!(
        "  view:     rsvac view {}   (draws it in a running Rerun viewer; --rrd OUT.rrd for a file)",
        out.display()
    );
    println!(
        "  open:     rerun {}   (Rerun ≥ 0.36 plots its protobuf channels; Foxglove opens it too)",
        out.display()
    );
    if let Some(rrd) = &viz.rrd {
        println!("  rerun:    rerun {}", rrd.display());
    }
    Ok((0, Some(out)))
}

/// `record --resume` on an existing `out`: the exit status if it was
/// finished (or was complete), `None` to record anew, with a line saying why.
fn resume_existing(
    cfg: &Config,
    out: &Path,
    quiet: bool,
    viz: &crate::view::Targets,
) -> anyhow::Result<Option<u8>> {
    let anew = |why: String| {
        eprintln!("rsvac: {}: {why}: recording it anew", out.display());
        Ok(None)
    };
    let rec = match crate::recording::Recording::open(out) {
        Ok(r) => r,
        Err(e) => return anew(format!("cannot resume it ({e})")),
    };
    // The same run at another snapshot cadence goes on at its own.
    let mut same = cfg.clone();
    if let Ok(c) = Config::from_recorded_toml(&rec.header.config_toml) {
        same.recording.snapshot_every = c.recording.snapshot_every;
    }
    if rec.header.config_toml != same.to_toml()
        || rec.header.source.is_some()
        || rec.header.fork.is_some()
    {
        return anew("it holds a run of other settings".into());
    }
    if let Ok(Some(e)) = rec.end()
        && e.stop() == crate::pb::Stop::Diverged
    {
        eprintln!(
            "rsvac: {}: the run {} (recorded before)",
            out.display(),
            e.reason
        );
        return Ok(Some(4));
    }
    match super::resume::resume(&rec, out, false, quiet, viz) {
        Ok(outcome) => Ok(Some(super::resume::report(&rec, out, outcome))),
        Err(e) if crate::source::is_divergence(&e) => {
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            anew(chain.join(": "))
        }
        Err(e) => Err(e),
    }
}

/// Records one live run of `cfg` into `out`.
pub fn record(
    cfg: &Config,
    out: &Path,
    quiet: bool,
    viz: &crate::view::Targets,
) -> anyhow::Result<crate::trainer::RunSummary> {
    let mut trainer = Trainer::new(cfg, true)?;
    let header = trainer.header(None);
    let mut live = Live {
        env: crate::env::make(cfg, Stream::new(cfg.seed, StreamName::Env))?,
    };
    let to = super::common::ToFile::new(out, quiet, viz);
    super::common::train_to_file(&mut trainer, &mut live, header, cfg, to)
}

fn default_path(cfg: &Config) -> anyhow::Result<PathBuf> {
    // The risk parameter names the file only where the agent reads it.
    let risk = match cfg.agent {
        AgentKind::MvpiTd3 => format!("_lambda{}", cfg.mvpi.lambda),
        AgentKind::Mg => format!("_lambda{}", cfg.mg.lambda),
        AgentKind::ExptdTd3 => format!("_beta{}", cfg.exptd.beta()),
        a if a.risk_sensitive() => format!("_beta{}", cfg.beta),
        _ => String::new(),
    };
    let base = format!("{}_{}{risk}_seed{}", cfg.env.name, cfg.agent, cfg.seed);
    Ok(super::common::fresh_recording_path(&base))
}
