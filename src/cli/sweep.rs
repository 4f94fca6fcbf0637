//! `rsvac sweep SPEC.toml`: runs a sweep's cells (`crate::sweep`) as local
//! processes, at most `--jobs` at once, skipping every cell whose recording
//! is complete; `rsvac sweep status NAME` reads a sweep's state back.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use clap::{Args, Subcommand};

use crate::sweep::{Cell, Manifest, ManifestCell, Spec, State, last_line, state_on_disk};

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepArgs {
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    /// The sweep spec (TOML; see docs/sweeps.md).
    #[arg(required = true)]
    pub spec: Option<PathBuf>,
    /// Cells run at once (default: the cores over each run's threads).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Print every cell's command and state, and run nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Debug, Subcommand)]
pub enum SweepCommand {
    /// A sweep's cells and their states, from its manifest and recordings.
    Status {
        /// The sweep's name (its spec's `name`).
        name: String,
        /// The directory its spec's `out` names.
        #[arg(long, default_value = "recordings/sweeps")]
        out: PathBuf,
    },
}

pub fn run(a: SweepArgs) -> anyhow::Result<u8> {
    match (a.command, a.spec) {
        (Some(SweepCommand::Status { name, out }), _) => status(&out.join(name)),
        (None, Some(spec)) => run_spec(&spec, a.jobs, a.dry_run, a.quiet),
        (None, None) => anyhow::bail!("rsvac sweep needs a spec file or `status NAME`"),
    }
}

fn run_spec(
    spec_path: &Path,
    jobs: Option<usize>,
    dry_run: bool,
    quiet: bool,
) -> anyhow::Result<u8> {
    let spec = Spec::read(spec_path)?;
    let cells = spec.cells()?;
    let dir = spec.dir();
    let states: Vec<State> = cells
        .iter()
        .map(|c| state_on_disk(&c.path, spec.steps))
        .collect();
    if dry_run {
        for (c, s) in cells.iter().zip(&states) {
            println!("{:<10} {}", s.name(), c.command());
        }
        return Ok(0);
    }
    if jobs == Some(0) {
        anyhow::bail!("--jobs must be at least 1");
    }
    std::fs::create_dir_all(&dir)
        .map_err(|e| anyhow::anyhow!("cannot create sweep directory {}: {e}", dir.display()))?;
    // One sweep at a time writes a directory: an advisory lock the OS drops
    // when this process ends, however it ends.
    let lock_path = dir.join(".lock");
    let lock = std::fs::File::create(&lock_path)
        .map_err(|e| anyhow::anyhow!("cannot write in {}: {e}", dir.display()))?;
    if lock.try_lock().is_err() {
        anyhow::bail!(
            "another sweep is writing {} (its lock {} is held)",
            dir.display(),
            lock_path.display()
        );
    }
    let mut manifest = Manifest {
        name: spec.name.clone(),
        steps: spec.steps,
        backend: "local".into(),
        cell: cells
            .iter()
            .zip(&states)
            .map(|(c, s)| ManifestCell {
                path: c.path.clone(),
                command: c.command(),
                state: *s,
                error: String::new(),
            })
            .collect(),
    };
    manifest.write(&dir)?;
    let todo: Vec<usize> = (0..cells.len())
        .filter(|&i| states[i] != State::Complete)
        .collect();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = jobs.unwrap_or_else(|| (cores / cells[0].threads.max(1)).max(1));
    let bar = match quiet {
        true => indicatif::ProgressBar::hidden(),
        false => indicatif::ProgressBar::new(todo.len() as u64),
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} cells {msg}")
            .expect("a valid template"),
    );
    let exe = std::env::current_exe()
        .map_err(|e| anyhow::anyhow!("cannot find the rsvac binary: {e}"))?;
    let mut queue = todo.iter().copied();
    let mut running: Vec<(usize, Child)> = Vec::new();
    loop {
        while running.len() < jobs {
            let Some(i) = queue.next() else { break };
            running.push((i, start(&exe, &cells[i])?));
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
        let mut k = 0;
        while k < running.len() {
            let done = running[k].1.try_wait()?;
            let Some(status) = done else {
                k += 1;
                continue;
            };
            let (i, _) = running.swap_remove(k);
            let m = &mut manifest.cell[i];
            m.state = match status.success() {
                true => state_on_disk(&cells[i].path, spec.steps),
                false => State::Failed,
            };
            m.error = match m.state {
                State::Complete => String::new(),
                _ => last_line(&cells[i].log_path()),
            };
            manifest.write(&dir)?;
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let failed: Vec<&ManifestCell> = manifest
        .cell
        .iter()
        .filter(|c| c.state != State::Complete)
        .collect();
    println!(
        "sweep {}: {} cells, {} run now, {} complete already, {} not complete; manifest {}",
        spec.name,
        cells.len(),
        todo.len(),
        cells.len() - todo.len(),
        failed.len(),
        Manifest::path(&dir).display()
    );
    for c in &failed {
        eprintln!(
            "rsvac: cell {} {}: {} (command: {})",
            c.path.display(),
            c.state.name(),
            c.error,
            c.command
        );
    }
    Ok(if failed.is_empty() { 0 } else { 1 })
}

/// Starts one cell: a truncated recording is removed first (no resumption
/// yet); stdout and stderr go to its log.
fn start(exe: &Path, cell: &Cell) -> anyhow::Result<Child> {
    if let Some(p) = cell.path.parent() {
        std::fs::create_dir_all(p)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", p.display()))?;
    }
    if cell.path.exists() {
        std::fs::remove_file(&cell.path)
            .map_err(|e| anyhow::anyhow!("cannot remove {}: {e}", cell.path.display()))?;
    }
    let log = std::fs::File::create(cell.log_path())
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", cell.log_path().display()))?;
    let err = log.try_clone()?;
    Command::new(exe)
        .args(cell.record_args())
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        .spawn()
        .map_err(|e| anyhow::anyhow!("cannot start {}: {e}", exe.display()))
}

fn status(dir: &Path) -> anyhow::Result<u8> {
    let mut m = Manifest::read(dir)?;
    for c in &mut m.cell {
        let now = state_on_disk(&c.path, m.steps);
        // A failed cell stays failed until a recording completes it.
        if now == State::Complete || c.state != State::Failed {
            c.state = now;
        }
    }
    let counts = m.counts();
    let summary: Vec<String> = counts.iter().map(|(k, n)| format!("{n} {k}")).collect();
    println!(
        "sweep {} ({} backend, {} steps a cell): {} cells: {}",
        m.name,
        m.backend,
        m.steps,
        m.cell.len(),
        summary.join(", ")
    );
    for c in m.cell.iter().filter(|c| c.state != State::Complete) {
        let why = match c.error.is_empty() {
            true => String::new(),
            false => format!(": {}", c.error),
        };
        println!("  {:<9} {}{why}", c.state.name(), c.path.display());
    }
    Ok(0)
}
