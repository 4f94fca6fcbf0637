//! What the subcommands share: the config overrides and their reading, the
//! host's facts, Rerun's flags, signals, exit statuses, and the one way a run
//! goes into a recording file ([`train_to_file`]).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize};
use std::sync::{Arc, OnceLock};

use clap::Args;

use crate::config::Config;

/// Overrides shared by `record` and `replay`.
#[derive(Debug, Clone, Default, Args)]
pub struct Overrides {
    /// Risk parameter β (> 0 risk-seeking, < 0 risk-averse, never 0).
    #[arg(long, allow_hyphen_values = true)]
    pub beta: Option<f64>,
    /// Run seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Total environment steps (warm-up included).
    #[arg(long, allow_hyphen_values = true)]
    pub steps: Option<i64>,
    /// Any config field, as KEY=VALUE with a dotted key (repeatable):
    /// `--set sac.lr=1e-3 --set dual_beta.enabled=true`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl Overrides {
    /// The overrides as `key=value` lines, flags first.
    pub fn lines(&self) -> Result<Vec<String>, String> {
        let mut v = Vec::new();
        if let Some(b) = self.beta {
            v.push(format!("beta={b:?}"));
        }
        if let Some(s) = self.seed {
            v.push(format!("seed={s}"));
        }
        if let Some(n) = self.steps {
            if n <= 0 {
                return Err(format!("--steps must be at least 1 (got {n})"));
            }
            v.push(format!("steps={n}"));
        }
        v.extend(self.set.iter().cloned());
        Ok(v)
    }

    pub fn is_empty(&self) -> bool {
        self.beta.is_none() && self.seed.is_none() && self.steps.is_none() && self.set.is_empty()
    }
}

/// Reads `--config`, applies the overrides and validates: the run spec.
pub fn build_config(
    file: Option<&PathBuf>,
    base: Option<Config>,
    extra: &[String],
) -> anyhow::Result<Config> {
    // A new run starts from its environment's defaults (Config::for_env); a
    // base (a recorded config) is complete.
    let cfg = match (file, base) {
        (Some(p), _) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| anyhow::anyhow!("cannot read config {}: {e}", p.display()))?;
            Config::from_user(Some(&text), extra)
                .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?
        }
        (None, Some(c)) => c.with_overrides(extra)?,
        (None, None) => Config::from_user(None, extra)?,
    };
    cfg.validate()?;
    Ok(cfg)
}

/// Facts about this host for the `/rsvac/host` channel, for a run on `kernels`.
pub fn host_info(kernels: crate::config::Kernels) -> crate::pb::Host {
    let hostname = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    crate::pb::Host {
        hostname,
        cpu_features: cpu_features(),
        threads: candle_core::utils::get_num_threads() as u32,
        unix_time_secs: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0),
        wall_secs: 0.0,
        steps_per_sec: 0.0,
        os: std::env::consts::OS.into(),
        arch: std::env::consts::ARCH.into(),
        gemm_kernels: crate::nn::gemm::kernel_name(kernels),
        cpu: cpu_name(),
    }
}

/// The CPU as its CPUID brand string names it, with its family and model
/// (CPUID leaf 1, extended fields included), e.g. "AMD EPYC (family 25,
/// model 17)": what tells two machines with the same SIMD features apart
/// when their timings are compared. Empty where CPUID does not say.
fn cpu_name() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        let id = raw_cpuid::CpuId::new();
        let brand = id
            .get_processor_brand_string()
            .map(|b| b.as_str().trim().to_string())
            .unwrap_or_default();
        let Some(f) = id.get_feature_info() else {
            return brand;
        };
        let fm = format!("family {}, model {}", f.family_id(), f.model_id());
        if brand.is_empty() {
            fm
        } else {
            format!("{brand} ({fm})")
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        String::new()
    }
}

/// The SIMD features gemm dispatches on; recordings made on hosts that differ
/// here may differ in the last bits.
pub fn cpu_features() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        let mut f = Vec::new();
        if std::arch::is_x86_feature_detected!("avx512f") {
            f.push("avx512f");
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            f.push("avx2");
        }
        if std::arch::is_x86_feature_detected!("fma") {
            f.push("fma");
        }
        if std::arch::is_x86_feature_detected!("sse4.2") {
            f.push("sse4.2");
        }
        f.join(",")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH.to_string()
    }
}

/// `recordings/<base>.mcap`, or `recordings/<base>-N.mcap` with the first N
/// that names no existing file: a new run never overwrites an old one.
pub fn fresh_recording_path(base: &str) -> PathBuf {
    let dir = PathBuf::from("recordings");
    let mut p = dir.join(format!("{base}.mcap"));
    let mut i = 1;
    while p.exists() {
        p = dir.join(format!("{base}-{i}.mcap"));
        i += 1;
    }
    p
}

/// Where `record` and offline `replay` also stream to Rerun.
#[derive(Debug, Clone, Default, Args)]
pub struct RerunArgs {
    /// Stream live to a Rerun viewer over gRPC (default: the viewer's standard
    /// local address, rerun+http://127.0.0.1:9876/proxy; `host:port` works too).
    /// If none listens, training goes on with a warning.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::view::DEFAULT_VIEWER)]
    pub rerun: Option<String>,
    /// Save the same Rerun stream to an .rrd file.
    #[arg(long, value_name = "FILE")]
    pub rrd: Option<PathBuf>,
}

impl RerunArgs {
    /// The Rerun targets; an unreachable viewer is dropped with a one-line warning.
    pub fn targets(&self) -> anyhow::Result<crate::view::Targets> {
        let mut t = crate::view::Targets {
            connect: None,
            rrd: self.rrd.clone(),
        };
        if let Some(addr) = &self.rerun {
            let url = crate::view::viewer_url(addr)?;
            match crate::view::viewer_listening(&url) {
                Ok(()) => t.connect = Some(url),
                Err(why) => eprintln!(
                    "rsvac: warning: no Rerun viewer at {url} ({why}); training goes on without the live view"
                ),
            }
        }
        Ok(t)
    }
}

/// The flag a run's trainer watches ([`crate::trainer::Trainer::interrupt_on`]):
/// the first SIGINT or SIGTERM stores its number there, and the run ends
/// after its current step with a closed, resumable recording; a second one
/// ends the process at once (exit 128 + its number), as `kill -9` would,
/// losing at most the open chunk. Installed once per process.
pub fn interrupts() -> anyhow::Result<Arc<AtomicUsize>> {
    static FLAG: OnceLock<Arc<AtomicUsize>> = OnceLock::new();
    if let Some(f) = FLAG.get() {
        return Ok(f.clone());
    }
    let flag = Arc::new(AtomicUsize::new(0));
    let seen = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // Handlers run in the order registered: the shutdown sees `seen` as
        // it was before this signal.
        let installed =
            signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, seen.clone())
                .and_then(|_| signal_hook::flag::register(sig, seen.clone()))
                .and_then(|_| signal_hook::flag::register_usize(sig, flag.clone(), sig as usize));
        installed
            .map_err(|e| anyhow::anyhow!("cannot install the handler of signal {sig}: {e}"))?;
    }
    Ok(FLAG.get_or_init(|| flag).clone())
}

/// The exit status of a run that stopped as `stop` (0, 4, 128 + signal),
/// after a line on stderr saying why it stopped early and how to go on.
pub fn stop_status(stop: &crate::trainer::Stop, out: &std::path::Path) -> u8 {
    use crate::trainer::Stop;
    match stop {
        Stop::Completed => 0,
        Stop::Interrupted { signal } => {
            eprintln!(
                "rsvac: {} ended the run; {} is complete up to there: `rsvac resume {}` finishes it",
                crate::trainer::signal_name(*signal),
                out.display(),
                out.display()
            );
            (128 + signal).clamp(0, 255) as u8
        }
        Stop::Diverged { reason } => {
            eprintln!(
                "rsvac: {reason}; {} ends there, with the last good weights attached",
                out.display()
            );
            4
        }
    }
}

/// The line `record` and `fork` end with: the last evaluation's return and exits.
pub fn final_evaluation(e: &crate::pb::Evaluation) -> String {
    format!(
        "final evaluation ({} episodes): return {:.1} ± {:.1}; {}",
        e.episodes,
        e.mean_return,
        e.std_return,
        e.exits()
    )
}

/// Where [`train_to_file`] writes, and what else watches the run.
pub struct ToFile<'a> {
    pub out: &'a std::path::Path,
    /// No progress bar.
    pub quiet: bool,
    pub viz: &'a crate::view::Targets,
    /// Write to this file first and rename it to `out` once it holds this
    /// many messages on the checked channels (`rsvac resume`: the file it
    /// continues stays until the new one has all it had).
    pub staged: Option<(PathBuf, usize)>,
    /// A sink that sees every event before the file does (resume's check of
    /// the recorded prefix).
    pub check: Option<&'a mut dyn crate::sink::Sink>,
    /// Writes what the file holds before the trainer's first event (a
    /// resume from a snapshot: the old file's messages up to it) into the
    /// sink it is given; `check` does not see it.
    pub prefix: Option<Prefix<'a>>,
}

/// See [`ToFile::prefix`].
pub type Prefix<'a> = &'a mut dyn FnMut(&mut dyn crate::sink::Sink) -> anyhow::Result<()>;

impl<'a> ToFile<'a> {
    pub fn new(out: &'a std::path::Path, quiet: bool, viz: &'a crate::view::Targets) -> Self {
        ToFile {
            out,
            quiet,
            viz,
            staged: None,
            check: None,
            prefix: None,
        }
    }
}

/// Runs `trainer` on `source` into a new MCAP file at `to.out`, with a progress
/// bar and the host channel (start facts, then wall time and speed), and to
/// Rerun when `to.viz` names a target. SIGINT and SIGTERM end the run after
/// its current step ([`interrupts`]).
pub fn train_to_file(
    trainer: &mut dyn crate::trainer::Run,
    source: &mut dyn crate::source::Source,
    header: crate::pb::RunHeader,
    cfg: &Config,
    to: ToFile<'_>,
) -> anyhow::Result<crate::trainer::RunSummary> {
    use crate::event::Event;
    use crate::sink::{Background, Fanout, Progress, Sink as _};
    use anyhow::Context as _;
    let ToFile {
        out,
        quiet,
        viz,
        staged,
        check,
        prefix,
    } = to;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let path = staged.as_ref().map_or(out, |s| s.0.as_path());
    let file =
        std::fs::File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    let mut mcap =
        crate::recording::McapSink::new(std::io::BufWriter::new(file), &cfg.recording)?.at(out);
    if let Some((tmp, after)) = &staged {
        mcap = mcap.promote_after(*after, tmp, out);
    }
    // A few steps' worth of events may wait for the recorder thread; a crash
    // loses them along with the open chunk.
    let mut mcap = Background::new(mcap, 256);
    let mut progress = Progress::new(cfg.steps, quiet);
    let mut rerun = match viz.is_empty() {
        true => None,
        false => Some(Background::new(
            crate::view::RerunSink::new(viz, &header)?,
            256,
        )),
    };
    trainer.interrupt_on(interrupts()?);
    let mut host = host_info(cfg.schedule.kernels);
    mcap.event(&Event::Host(host.clone()))?;
    if let Some(copy) = prefix {
        let mut sinks: Vec<&mut dyn crate::sink::Sink> = vec![&mut mcap, &mut progress];
        if let Some(r) = rerun.as_mut() {
            sinks.push(r);
        }
        copy(&mut Fanout(sinks))?;
    }
    let summary = {
        let mut sinks: Vec<&mut dyn crate::sink::Sink> = Vec::new();
        let mut check = check;
        if let Some(c) = check.as_mut() {
            sinks.push(&mut **c);
        }
        sinks.push(&mut mcap);
        sinks.push(&mut progress);
        if let Some(r) = rerun.as_mut() {
            sinks.push(r);
        }
        let mut fan = Fanout(sinks);
        let summary = trainer.run(source, &mut fan, header)?;
        if let Some(c) = check.as_mut() {
            c.finish()?;
        }
        summary
    };
    progress.finish()?;
    if let Some(r) = rerun.as_mut() {
        r.finish()?;
    }
    host.wall_secs = progress.elapsed_secs();
    host.steps_per_sec = summary.steps as f64 / host.wall_secs.max(1e-9);
    mcap.event(&Event::Host(host))?;
    mcap.finish()?;
    Ok(summary)
}
