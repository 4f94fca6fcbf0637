//! `rsvac sweep SPEC.toml`: runs a sweep's cells (`crate::sweep`) as local
//! processes, at most `--jobs` at once, or submits them to Slurm as one job
//! array (`--backend slurm`), skipping every cell whose recording is complete
//! or whose task is still queued or running; `rsvac sweep status NAME` reads
//! a sweep's state back.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use clap::{Args, Subcommand, ValueEnum};

use crate::sweep::slurm;
use crate::sweep::{Cell, Manifest, ManifestCell, Spec, State, last_line, state_on_disk};

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct SweepArgs {
    #[command(subcommand)]
    pub command: Option<SweepCommand>,
    /// The sweep spec (TOML; see docs/sweeps.md).
    #[arg(required = true)]
    pub spec: Option<PathBuf>,
    /// Where the cells run.
    #[arg(long, value_enum, default_value_t = Backend::Local)]
    pub backend: Backend,
    /// Cells run at once (local default: the cores over each run's threads;
    /// Slurm: the array's throttle, `--array=0-N%J`, none by default).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Print every cell's state and command (Slurm: the job script), and
    /// run or submit nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Backend {
    /// Processes on this machine.
    Local,
    /// One sbatch job array, one task per cell.
    Slurm,
}

#[derive(Debug, Subcommand)]
pub enum SweepCommand {
    /// A sweep's cells and their states, from its manifest, its recordings
    /// and Slurm's queue.
    Status {
        /// The sweep's name (its spec's `name`).
        name: String,
        /// The directory its spec's `out` names.
        #[arg(long, default_value = "recordings/sweeps")]
        out: PathBuf,
        /// Wait until no cell is queued or running; exit 0 if every cell
        /// is then complete, 1 if not.
        #[arg(long)]
        wait: bool,
    },
    /// Re-run the first cells that have result cards and check each run
    /// against its card: exit 0 if all match, 3 naming the first
    /// difference of each that does not.
    Verify {
        /// The sweep spec.
        spec: PathBuf,
        /// How many of the cells with cards, in the grid's order (default all).
        #[arg(long, value_name = "K")]
        cells: Option<usize>,
        /// Re-run and check only each cell's first STEPS steps.
        #[arg(long, value_name = "STEPS")]
        until: Option<u64>,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
}

pub fn run(a: SweepArgs) -> anyhow::Result<u8> {
    match (a.command, a.spec) {
        (Some(SweepCommand::Status { name, out, wait }), _) => status(&out.join(name), wait),
        (
            Some(SweepCommand::Verify {
                spec,
                cells,
                until,
                quiet,
            }),
            _,
        ) => verify(&spec, cells, until, quiet),
        (None, Some(spec)) => run_spec(&spec, a.backend, a.jobs, a.dry_run, a.quiet),
        (None, None) => anyhow::bail!("rsvac sweep needs a spec file or `status NAME`"),
    }
}

/// What Slurm's queue holds of a manifest's tasks; empty when it names
/// none. `None` when it names some and `squeue` is not on PATH.
fn queue_of(m: &Manifest) -> anyhow::Result<Option<BTreeMap<String, State>>> {
    let jobs = m.slurm_jobs();
    if jobs.is_empty() {
        return Ok(Some(BTreeMap::new()));
    }
    if !slurm::on_path("squeue") {
        return Ok(None);
    }
    slurm::in_queue(&jobs).map(Some)
}

fn run_spec(
    spec_path: &Path,
    backend: Backend,
    jobs: Option<usize>,
    dry_run: bool,
    quiet: bool,
) -> anyhow::Result<u8> {
    let spec = Spec::read(spec_path)?;
    let cells = spec.cells()?;
    let dir = spec.dir();
    if jobs == Some(0) {
        anyhow::bail!("--jobs must be at least 1");
    }
    if backend == Backend::Slurm {
        for p in ["sbatch", "squeue"] {
            if !slurm::on_path(p) {
                anyhow::bail!(
                    "the Slurm backend needs `{p}` on PATH (scripts/slurm-local starts a one-node cluster)"
                );
            }
        }
    }
    // The cells as the spec has them now, each with what an earlier run of
    // this sweep left: its Slurm task, its state.
    let earlier = Manifest::read(&dir).ok();
    let mut manifest = Manifest {
        name: spec.name.clone(),
        steps: spec.steps,
        backend: match backend {
            Backend::Local => "local".into(),
            Backend::Slurm => "slurm".into(),
        },
        cell: cells
            .iter()
            .map(|c| {
                let before = earlier
                    .as_ref()
                    .and_then(|m| m.cell.iter().find(|e| e.path == c.path));
                ManifestCell {
                    path: c.path.clone(),
                    card: c.card.clone(),
                    command: c.command(),
                    state: before.map_or(State::Pending, |e| e.state),
                    error: before.map_or(String::new(), |e| e.error.clone()),
                    slurm: before.map_or(String::new(), |e| e.slurm.clone()),
                }
            })
            .collect(),
    };
    let Some(queue) = queue_of(&manifest)? else {
        anyhow::bail!(
            "cells of sweep {} were submitted to Slurm (jobs {}) and squeue is not on PATH to say whether they still run",
            spec.name,
            manifest.slurm_jobs().join(", ")
        );
    };
    manifest.observe(&queue);
    adopt_cards(&spec, &cells, &mut manifest, !dry_run)?;
    // A complete recording made with other settings (the spec changed) is
    // neither kept as this cell's result nor overwritten; nor is a card.
    for (m, c) in manifest.cell.iter_mut().zip(&cells) {
        match crate::sweep::card_state(c) {
            Some((State::Stale, why)) => {
                m.state = State::Stale;
                m.error = why;
                continue;
            }
            Some((state, _)) => {
                m.state = state;
                m.error.clear();
                continue;
            }
            None => {}
        }
        if m.state == State::Complete {
            let d = crate::sweep::settings_differ(&c.path, c);
            if !d.is_empty() {
                m.state = State::Stale;
                m.error = format!(
                    "recorded with other settings ({}); remove it to run the cell again",
                    d.join("; ")
                );
            }
        }
    }
    let in_flight = manifest.cell.iter().filter(|c| c.state.in_flight()).count();
    // Cells neither complete nor queued or running.
    let todo: Vec<usize> = (0..cells.len())
        .filter(|&i| {
            let s = manifest.cell[i].state;
            !matches!(s, State::Complete | State::Stale | State::Diverged) && !s.in_flight()
        })
        .collect();
    let exe = std::env::current_exe()
        .map_err(|e| anyhow::anyhow!("cannot find the rsvac binary: {e}"))?;
    if dry_run {
        match backend {
            Backend::Local => {
                for c in &manifest.cell {
                    println!("{:<10} {}", c.state.name(), c.command);
                }
            }
            Backend::Slurm if todo.is_empty() => {
                eprintln!("sweep {}: nothing to submit", spec.name)
            }
            Backend::Slurm => {
                let cwd = std::env::current_dir()?;
                let refs: Vec<&Cell> = todo.iter().map(|&i| &cells[i]).collect();
                print!(
                    "{}",
                    slurm::script(&spec.name, &refs, &exe, &cwd, &dir, &spec.slurm, jobs)
                );
            }
        }
        return Ok(0);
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
    match backend {
        Backend::Local if in_flight > 0 => anyhow::bail!(
            "{in_flight} cells of sweep {} are queued or running under Slurm (jobs {}): wait for them (`rsvac sweep status {} --wait`) or scancel them",
            spec.name,
            manifest.slurm_jobs().join(", "),
            spec.name
        ),
        Backend::Local => run_local(&spec, &cells, manifest, &todo, (&dir, &exe), jobs, quiet),
        Backend::Slurm => submit_slurm(&spec, &cells, manifest, &todo, &dir, &exe, jobs),
    }
}

/// Gives cells their cards: a cell without one takes a card made elsewhere
/// with its settings (another sweep's, under the spec's `cards`), and a
/// complete recording without one gets its card made. `write` false (a dry
/// run) only reports what would be done.
fn adopt_cards(
    spec: &Spec,
    cells: &[Cell],
    manifest: &mut Manifest,
    write: bool,
) -> anyhow::Result<()> {
    let mut index: Option<Vec<(PathBuf, crate::config::Config)>> = None;
    for (m, c) in manifest.cell.iter_mut().zip(cells) {
        if c.card.exists() {
            continue;
        }
        let recorded = state_on_disk(&c.path, spec.steps) == State::Complete
            && crate::sweep::settings_differ(&c.path, c).is_empty();
        if recorded {
            if write {
                crate::card::make(&c.path, &c.card)?;
                eprintln!(
                    "rsvac: made the card {} of {}",
                    c.card.display(),
                    c.path.display()
                );
            }
            continue;
        }
        let index = index.get_or_insert_with(|| crate::sweep::cards_under(&spec.cards));
        if let Some((from, _)) = index
            .iter()
            .find(|(_, cfg)| crate::sweep::has_settings(cfg, c))
        {
            if write {
                if let Some(dir) = c.card.parent() {
                    std::fs::create_dir_all(dir)
                        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
                }
                std::fs::copy(from, &c.card).map_err(|e| {
                    anyhow::anyhow!(
                        "cannot copy {} to {}: {e}",
                        from.display(),
                        c.card.display()
                    )
                })?;
                eprintln!(
                    "rsvac: cell {} is done: the card {} has its settings (copied to {})",
                    c.path.display(),
                    from.display(),
                    c.card.display()
                );
            } else {
                m.state = State::Complete;
            }
        }
    }
    Ok(())
}

/// `sweep verify`: re-runs the first `k` cells with cards (or their first
/// `until` steps) and checks each against its card.
fn verify(
    spec_path: &Path,
    k: Option<usize>,
    until: Option<u64>,
    quiet: bool,
) -> anyhow::Result<u8> {
    let spec = Spec::read(spec_path)?;
    let cells = spec.cells()?;
    if k == Some(0) || until == Some(0) {
        anyhow::bail!("--cells and --until must be at least 1");
    }
    let mut with_cards = Vec::new();
    for c in &cells {
        match crate::sweep::card_state(c) {
            Some((State::Complete, _)) => with_cards.push(c),
            Some((_, why)) => anyhow::bail!("cell {}: {why}", c.path.display()),
            None => {}
        }
    }
    if with_cards.is_empty() {
        anyhow::bail!(
            "sweep {}: no cell has a card under {}",
            spec.name,
            spec.cards.join(&spec.name).display()
        );
    }
    let take = k.unwrap_or(with_cards.len()).min(with_cards.len());
    let mut differ = 0;
    for c in &with_cards[..take] {
        let card = crate::card::Card::open(&c.card)?;
        let outcome = super::card::verify(&card, until, None, quiet)?;
        if !super::card::report(&c.card, &outcome) {
            differ += 1;
        }
    }
    println!(
        "sweep {}: {take} of its {} cells with cards re-run{}: {} match, {differ} differ",
        spec.name,
        with_cards.len(),
        until.map_or(String::new(), |u| format!(" (the first {u} steps)")),
        take - differ
    );
    Ok(if differ == 0 { 0 } else { 3 })
}

/// Runs the cells `todo` as local processes of `exe`, at most `jobs` at
/// once, keeping the manifest in `dir`.
fn run_local(
    spec: &Spec,
    cells: &[Cell],
    mut manifest: Manifest,
    todo: &[usize],
    (dir, exe): (&Path, &Path),
    jobs: Option<usize>,
    quiet: bool,
) -> anyhow::Result<u8> {
    manifest.write(dir)?;
    let complete_before = manifest
        .cell
        .iter()
        .filter(|c| c.state == State::Complete)
        .count();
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
    let mut queue = todo.iter().copied();
    let mut running: Vec<(usize, Child)> = Vec::new();
    loop {
        while running.len() < jobs {
            let Some(i) = queue.next() else { break };
            manifest.cell[i].slurm.clear();
            running.push((i, start(exe, &cells[i])?));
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
            // A run that diverged (4) or was interrupted (130, 143) closed
            // its recording: the file says what it is.
            m.state = match status.code() {
                Some(0 | 4 | 130 | 143) => crate::sweep::state_on_disk(&cells[i].path, spec.steps),
                _ => State::Failed,
            };
            m.error = match m.state {
                State::Complete => String::new(),
                _ => last_line(&cells[i].log_path()),
            };
            manifest.write(dir)?;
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
        complete_before,
        failed.len(),
        Manifest::path(dir).display()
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

/// Submits the cells `todo` as one job array; `jobs` is its throttle.
fn submit_slurm(
    spec: &Spec,
    cells: &[Cell],
    mut manifest: Manifest,
    todo: &[usize],
    dir: &Path,
    exe: &Path,
    jobs: Option<usize>,
) -> anyhow::Result<u8> {
    let complete = manifest
        .cell
        .iter()
        .filter(|c| c.state == State::Complete)
        .count();
    let in_flight = manifest.cell.iter().filter(|c| c.state.in_flight()).count();
    let stale: Vec<&ManifestCell> = manifest
        .cell
        .iter()
        .filter(|c| c.state == State::Stale)
        .collect();
    for c in &stale {
        eprintln!("rsvac: cell {} stale: {}", c.path.display(), c.error);
    }
    let code = if stale.is_empty() { 0 } else { 1 };
    if todo.is_empty() {
        manifest.write(dir)?;
        println!(
            "sweep {}: {} cells, nothing submitted: {complete} complete, {in_flight} queued or running; manifest {}",
            spec.name,
            cells.len(),
            Manifest::path(dir).display()
        );
        return Ok(code);
    }
    let sdir = slurm::slurm_dir(dir);
    std::fs::create_dir_all(&sdir)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", sdir.display()))?;
    let cwd = std::env::current_dir()?;
    let refs: Vec<&Cell> = todo.iter().map(|&i| &cells[i]).collect();
    let text = slurm::script(&spec.name, &refs, exe, &cwd, dir, &spec.slurm, jobs);
    // One script per submission, numbered, kept beside Slurm's output.
    let n = (1..)
        .find(|k| !sdir.join(format!("array-{k}.sbatch")).exists())
        .expect("a free name");
    let script_path = sdir.join(format!("array-{n}.sbatch"));
    std::fs::write(&script_path, &text)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", script_path.display()))?;
    let job = slurm::submit(&script_path)?;
    for (task, &i) in todo.iter().enumerate() {
        let c = &mut manifest.cell[i];
        c.slurm = format!("{job}_{task}");
        c.state = State::Queued;
        c.error.clear();
        let _ = std::fs::remove_file(c.path.with_extension("exit"));
    }
    manifest.write(dir)?;
    println!(
        "sweep {}: {} cells, {} submitted as Slurm job {job} ({}), {complete} complete already, {in_flight} queued or running already; `rsvac sweep status {}` follows them",
        spec.name,
        cells.len(),
        todo.len(),
        script_path.display(),
        spec.name
    );
    Ok(code)
}

/// Starts one cell (a truncated recording of it is resumed: `record
/// --resume`); stdout and stderr go to its log.
fn start(exe: &Path, cell: &Cell) -> anyhow::Result<Child> {
    if let Some(p) = cell.path.parent() {
        std::fs::create_dir_all(p)
            .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", p.display()))?;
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

fn status(dir: &Path, wait: bool) -> anyhow::Result<u8> {
    let mut m = Manifest::read(dir)?;
    loop {
        let queue = queue_of(&m)?;
        if queue.is_none() {
            eprintln!(
                "rsvac: squeue is not on PATH: the states of Slurm jobs {} are read from their files only",
                m.slurm_jobs().join(", ")
            );
        }
        m.observe(&queue.unwrap_or_default());
        if !wait || !m.cell.iter().any(|c| c.state.in_flight()) {
            break;
        }
        std::thread::sleep(Duration::from_secs(2));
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
        let task = match c.slurm.is_empty() {
            true => String::new(),
            false => format!(" (Slurm task {})", c.slurm),
        };
        let why = match c.error.is_empty() {
            true => String::new(),
            false => format!(": {} (command: {})", c.error, c.command),
        };
        println!("  {:<9} {}{task}{why}", c.state.name(), c.path.display());
    }
    let complete = m.cell.iter().all(|c| c.state == State::Complete);
    Ok(if wait && !complete { 1 } else { 0 })
}
