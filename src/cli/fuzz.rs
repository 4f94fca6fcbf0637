//! `rsvac fuzz SEED...`: damaged copies of the seed files (recordings, config
//! TOML) through every reader (`crate::fuzz`), counting what crashes, hangs
//! or allocates more than 1 GiB (docs/fuzzing.md).
//!
//! The work runs in worker processes (this binary, `--worker`): a worker
//! takes inputs `i = k, k + jobs, …`, each made from the seed and `i` alone,
//! and prints `i` before each and `ok`/`panic` after. A panic is caught and
//! reported; an abort (an allocation over the limit, which the allocator
//! guard refuses) or a hang (no line for `--timeout` seconds, the worker
//! killed) is seen by the parent, which saves the input to `--out`, notes
//! it, and starts the worker again after it.

use std::io::{BufRead as _, BufReader, Write as _};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use clap::Args;

use crate::fuzz::Kind;

#[derive(Debug, Args)]
pub struct FuzzArgs {
    /// Seed files: recordings (.mcap), config files (.toml) and Minari
    /// episode files (.arrow).
    #[arg(required = true)]
    pub seeds: Vec<PathBuf>,
    /// Inputs to try, over all workers.
    #[arg(long, default_value_t = 10_000)]
    pub inputs: u64,
    /// Stop after this many seconds, even short of --inputs.
    #[arg(long)]
    pub seconds: Option<u64>,
    /// The run's seed: input i of seed s is the same in every run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker processes.
    #[arg(long, default_value_t = 2)]
    pub jobs: u64,
    /// A worker that prints nothing for this many seconds hangs.
    #[arg(long, default_value_t = 10)]
    pub timeout: u64,
    /// Where inputs that crash or hang are saved.
    #[arg(long, default_value = "recordings/fuzz")]
    pub out: PathBuf,
    /// Write input I (of this run seed) to --out and run nothing: the input
    /// a finding names, made again.
    #[arg(long, value_name = "I")]
    pub emit: Option<u64>,
    /// Internal: run as one of JOBS workers, from input START (see `owner`).
    #[arg(long, hide = true, num_args = 2, value_names = ["START", "JOBS"])]
    pub worker: Option<Vec<u64>>,
}

/// One input in this many also goes through `view`'s Rerun sink, which
/// takes nine tenths of an input's time.
pub const VIEW_EVERY: u64 = 16;

/// The most one allocation may ask for in a worker (the allocator guard).
pub const ALLOC_LIMIT: usize = 1 << 30;

struct Seed {
    path: PathBuf,
    bytes: Vec<u8>,
    kind: Kind,
}

fn seeds(paths: &[PathBuf]) -> anyhow::Result<Vec<Seed>> {
    let files = {
        let mut v = Vec::new();
        for p in paths {
            if p.is_dir() {
                let mut here: Vec<PathBuf> = std::fs::read_dir(p)
                    .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", p.display()))?
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|f| Kind::of(f).is_some())
                    // The list of inputs kept as regression tests is not a config.
                    .filter(|f| f.file_name().is_none_or(|n| n != "regressions.toml"))
                    .collect();
                here.sort();
                v.extend(here);
            } else {
                v.push(p.clone());
            }
        }
        v
    };
    files
        .into_iter()
        .map(|path| {
            let bytes = std::fs::read(&path)
                .map_err(|e| anyhow::anyhow!("cannot read seed {}: {e}", path.display()))?;
            let kind = Kind::of(&path).ok_or_else(|| {
                anyhow::anyhow!(
                    "seed {}: not a recording (.mcap), a config (.toml) or a Minari episode (.arrow)",
                    path.display()
                )
            })?;
            Ok(Seed { path, bytes, kind })
        })
        .collect()
}

/// Input `i`: which seed, and its damaged bytes.
fn input(seeds: &[Seed], run: u64, i: u64) -> (usize, Vec<u8>) {
    let k = (i % seeds.len() as u64) as usize;
    let mut rng = crate::fuzz::rng_for(run, i);
    let s = &seeds[k];
    let bytes = match s.kind {
        Kind::Toml => crate::fuzz::mutate_toml(&s.bytes, &mut rng),
        Kind::Mcap => crate::fuzz::mutate_mcap(&s.bytes, &mut rng),
        Kind::Arrow => crate::fuzz::mutate_bytes(&s.bytes, &mut rng),
    };
    (k, bytes)
}

pub fn run(a: FuzzArgs) -> anyhow::Result<u8> {
    let seeds = seeds(&a.seeds)?;
    if seeds.is_empty() {
        anyhow::bail!("no seed files (.mcap, .toml, .arrow) in the paths given");
    }
    if let Some(w) = &a.worker {
        return worker(&a, &seeds, w[0], w[1]);
    }
    if a.jobs == 0 {
        anyhow::bail!("--jobs must be at least 1");
    }
    std::fs::create_dir_all(&a.out)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", a.out.display()))?;
    if let Some(i) = a.emit {
        println!("{}", save(&a, &seeds, i, "input", "written")?);
        return Ok(0);
    }
    let exe = std::env::current_exe()?;
    let t0 = Instant::now();
    let deadline = a.seconds.map(|s| t0 + Duration::from_secs(s));
    let (tx, rx) = mpsc::channel::<(u64, Line)>();
    let mut workers: Vec<Worker> = (0..a.jobs)
        .map(|j| Worker::start(&exe, &a, j, j * seeds.len() as u64, tx.clone()))
        .collect::<anyhow::Result<_>>()?;
    let mut tally = Tally::default();
    let (mut crashes, mut hangs) = (0u64, 0u64);
    let mut findings: Vec<String> = Vec::new();
    loop {
        let all_done = workers.iter().all(|w| w.done);
        if all_done || deadline.is_some_and(|d| Instant::now() >= d) {
            break;
        }
        match rx.recv_timeout(Duration::from_millis(200)) {
            Ok((j, line)) => take(
                &mut workers[j as usize],
                line,
                &mut tally,
                &mut findings,
                &a,
                &seeds,
            )?,
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        for j in 0..workers.len() {
            let w = &mut workers[j];
            if w.done {
                continue;
            }
            let hung = w.current.is_some() && w.last.elapsed() > Duration::from_secs(a.timeout);
            let exited = w.child.try_wait()?.is_some();
            if !hung && !exited {
                continue;
            }
            // Lines still in the pipe come first.
            if exited && !hung {
                std::thread::sleep(Duration::from_millis(100));
                while let Ok((k, line)) = rx.try_recv() {
                    take(
                        &mut workers[k as usize],
                        line,
                        &mut tally,
                        &mut findings,
                        &a,
                        &seeds,
                    )?;
                }
            }
            let w = &mut workers[j];
            if w.done {
                continue;
            }
            let Some(i) = w.current else {
                anyhow::bail!("fuzz worker {j} exited between inputs");
            };
            tally.tried += 1;
            if hung {
                hangs += 1;
                let _ = w.child.kill();
                let _ = w.child.wait();
                findings.push(save(&a, &seeds, i, "hang", "no answer")?);
            } else {
                crashes += 1;
                let status = w.child.wait()?;
                findings.push(save(&a, &seeds, i, "crash", &format!("worker {status}"))?);
            }
            *w = Worker::start(&exe, &a, j as u64, i + 1, tx.clone())?;
        }
    }
    for w in &mut workers {
        let _ = w.child.kill();
        let _ = w.child.wait();
    }
    let Tally {
        tried,
        panics,
        caught,
        slowest,
    } = tally;
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "fuzzed {tried} inputs from {} seeds in {secs:.0} s ({:.0}/s, run seed {}): {panics} panics, {crashes} crashes (aborts or allocations over {} MiB), {hangs} hangs (> {} s); slowest input {:.2} s{}",
        seeds.len(),
        tried as f64 / secs.max(1e-9),
        a.seed,
        ALLOC_LIMIT >> 20,
        a.timeout,
        slowest.as_secs_f64(),
        if caught > 0 {
            format!("; {caught} panics inside arrow's IPC reader caught as one-line errors")
        } else {
            String::new()
        }
    );
    for f in &findings {
        println!("  {f}");
    }
    Ok(if findings.is_empty() { 0 } else { 1 })
}

/// Inputs answered so far, the panics among them, those a reader caught
/// (arrow's IPC reader: one line for the user), and the slowest.
#[derive(Default)]
struct Tally {
    tried: u64,
    panics: u64,
    caught: u64,
    slowest: Duration,
}

/// One line from worker `w`: its input started, answered or panicked, or
/// its inputs ended.
fn take(
    w: &mut Worker,
    line: Line,
    tally: &mut Tally,
    findings: &mut Vec<String>,
    a: &FuzzArgs,
    seeds: &[Seed],
) -> anyhow::Result<()> {
    w.last = Instant::now();
    match line {
        Line::Start(i) => {
            w.current = Some(i);
            w.started = Instant::now();
        }
        Line::Ok | Line::Caught => {
            tally.tried += 1;
            tally.caught += u64::from(matches!(line, Line::Caught));
            tally.slowest = tally.slowest.max(w.started.elapsed());
            w.current = None;
        }
        Line::Panic(i, msg) => {
            tally.tried += 1;
            tally.panics += 1;
            w.current = None;
            findings.push(save(a, seeds, i, "panic", &msg)?);
        }
        Line::End => w.done = true,
    }
    Ok(())
}

/// Saves input `i` and says how to run it again.
fn save(a: &FuzzArgs, seeds: &[Seed], i: u64, what: &str, msg: &str) -> anyhow::Result<String> {
    let (k, bytes) = input(seeds, a.seed, i);
    let ext = seeds[k].kind.extension();
    let path = a.out.join(format!("{what}-seed{}-input{i}.{ext}", a.seed));
    std::fs::write(&path, bytes)
        .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    let first = msg.lines().next().unwrap_or("");
    Ok(format!(
        "{what} on input {i} (from {}): {first}; saved as {}",
        seeds[k].path.display(),
        path.display()
    ))
}

enum Line {
    Start(u64),
    Ok,
    /// Answered, a reader having caught a panic of its library's.
    Caught,
    Panic(u64, String),
    End,
}

struct Worker {
    child: Child,
    current: Option<u64>,
    started: Instant,
    last: Instant,
    done: bool,
}

impl Worker {
    fn start(
        exe: &Path,
        a: &FuzzArgs,
        j: u64,
        from: u64,
        tx: mpsc::Sender<(u64, Line)>,
    ) -> anyhow::Result<Worker> {
        let mut cmd = Command::new(exe);
        cmd.arg("fuzz");
        cmd.args(&a.seeds);
        cmd.args([
            "--inputs".into(),
            a.inputs.to_string(),
            "--seed".into(),
            a.seed.to_string(),
            "--worker".into(),
            from.to_string(),
            a.jobs.to_string(),
        ]);
        let mut child = cmd
            .env("RSVAC_ALLOC_LIMIT", ALLOC_LIMIT.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|e| anyhow::anyhow!("cannot start a fuzz worker: {e}"))?;
        let out = child.stdout.take().expect("piped stdout");
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines() {
                let Ok(line) = line else { break };
                let mut parts = line.splitn(3, ' ');
                let (tag, i, rest) = (parts.next(), parts.next(), parts.next());
                let i = i.and_then(|i| i.parse().ok()).unwrap_or(0);
                let msg = match tag {
                    Some("start") => Line::Start(i),
                    Some("ok") => Line::Ok,
                    Some("caught") => Line::Caught,
                    Some("panic") => Line::Panic(i, rest.unwrap_or("").to_string()),
                    Some("end") => Line::End,
                    _ => continue,
                };
                if tx.send((j, msg)).is_err() {
                    break;
                }
            }
        });
        Ok(Worker {
            child,
            current: None,
            started: Instant::now(),
            last: Instant::now(),
            done: false,
        })
    }
}

/// Which of `jobs` workers takes input `i`: runs of one input per seed in
/// turn, so that every worker damages every seed (input i is made from seed
/// i mod n), the recordings' slow inputs and the configs' fast ones alike.
fn owner(i: u64, seeds: usize, jobs: u64) -> u64 {
    (i / seeds as u64) % jobs
}

/// Runs the inputs from `start` on that [`owner`] gives this worker (the
/// owner of `start`).
fn worker(a: &FuzzArgs, seeds: &[Seed], start: u64, jobs: u64) -> anyhow::Result<u8> {
    // The seed recordings, for `diff` against each damaged copy.
    let contexts: Vec<crate::fuzz::Context> = seeds
        .iter()
        .map(|s| {
            crate::fuzz::Context::new(match s.kind {
                Kind::Mcap => {
                    crate::recording::Recording::from_bytes(&s.path, s.bytes.clone()).ok()
                }
                Kind::Toml | Kind::Arrow => None,
            })
        })
        .collect::<anyhow::Result<_>>()?;
    std::panic::set_hook(Box::new(|_| {}));
    let mut out = std::io::stdout().lock();
    let me = owner(start, seeds.len(), jobs);
    let mut i = start;
    while i < a.inputs {
        if owner(i, seeds.len(), jobs) != me {
            i += 1;
            continue;
        }
        let (k, bytes) = input(seeds, a.seed, i);
        writeln!(out, "start {i}")?;
        out.flush()?;
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            crate::fuzz::exercise(
                &bytes,
                seeds[k].kind,
                // Every 16th input of each seed (input i is from seed i mod n).
                (i / seeds.len() as u64).is_multiple_of(VIEW_EVERY),
                &contexts[k],
            )
        }));
        match r {
            Ok(None) => writeln!(out, "ok {i}")?,
            Ok(Some(caught)) => writeln!(out, "caught {i} {}", caught.replace('\n', " "))?,
            Err(p) => {
                let msg = p
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_else(|| "(no message)".into());
                writeln!(out, "panic {i} {}", msg.replace('\n', " "))?;
            }
        }
        i += 1;
    }
    writeln!(out, "end 0")?;
    out.flush()?;
    Ok(0)
}
