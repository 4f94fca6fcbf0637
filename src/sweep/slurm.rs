//! The Slurm backend of `rsvac sweep`: the cells still to run become one
//! `sbatch` job array, one array task per cell, each task one `rsvac record`
//! that writes its cell's recording, log and exit file. What the queue holds
//! is read back with `squeue`; what has finished is read from the files the
//! tasks leave (Slurm's accounting database is not assumed: a one-node
//! cluster or a site without `sacct` access has none).
//!
//! A spec's `[slurm]` table sets the array's limits:
//!
//! ```toml
//! [slurm]
//! time = "02:00:00"        # --time of each task (default 24:00:00)
//! mem = "4G"               # --mem of each task (default 4G)
//! partition = "cpu"        # --partition (default: the cluster's default)
//! sbatch = ["--account=rl", "--qos=short"]   # any further sbatch options
//! requeue_before = 300     # seconds before the limit to requeue (0: never)
//! ```
//!
//! Every task may be requeued (`--requeue`): pre-empted, or asked to by its
//! own shell when Slurm warns it (`--signal=B:USR1@requeue_before`) that
//! its time limit is near. Slurm stops `rsvac` with SIGTERM (it ends after
//! its step, the file intact) and runs the task again, whose `record
//! --resume` goes on from the recording's last snapshot.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::Deserialize;

use super::cell::{Cell, State, shell_quote};

/// The `[slurm]` table of a spec.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SlurmOptions {
    /// Wall-clock limit of each task, in a form `sbatch --time` takes.
    #[serde(default = "default_time")]
    pub time: String,
    /// Memory of each task, as `sbatch --mem` takes it (a number and K/M/G/T).
    #[serde(default = "default_mem")]
    pub mem: String,
    /// The partition; the cluster's default when absent.
    #[serde(default)]
    pub partition: Option<String>,
    /// Further `sbatch` options, each `--name=value` or `--flag`.
    #[serde(default)]
    pub sbatch: Vec<String>,
    /// Seconds before its time limit at which a task asks to be requeued
    /// (0: it runs into the limit and stays stopped).
    #[serde(default = "default_requeue_before")]
    pub requeue_before: u64,
}

fn default_requeue_before() -> u64 {
    300
}

fn default_time() -> String {
    "24:00:00".into()
}

fn default_mem() -> String {
    "4G".into()
}

impl Default for SlurmOptions {
    fn default() -> Self {
        SlurmOptions {
            time: default_time(),
            mem: default_mem(),
            partition: None,
            sbatch: Vec::new(),
            requeue_before: default_requeue_before(),
        }
    }
}

impl SlurmOptions {
    /// Checks each option's form, so that a typo is one line here rather
    /// than a rejected submission.
    pub fn validate(&self) -> anyhow::Result<()> {
        if !is_slurm_time(&self.time) {
            anyhow::bail!(
                "slurm.time {:?} is not a Slurm time (MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM or D-HH:MM:SS)",
                self.time
            );
        }
        let digits = self.mem.trim_end_matches(['K', 'M', 'G', 'T']);
        if digits.is_empty()
            || !digits.chars().all(|c| c.is_ascii_digit())
            || self.mem.len() - digits.len() > 1
        {
            anyhow::bail!(
                "slurm.mem {:?} is not a Slurm memory size (a number, then K, M, G or T)",
                self.mem
            );
        }
        if let Some(p) = &self.partition
            && (p.is_empty()
                || !p
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.,".contains(c)))
        {
            anyhow::bail!("slurm.partition {p:?} is not a partition name");
        }
        // slurmctld checks limits every 30 s and warns a task at the first
        // check within requeue_before + 30 s of its limit: a task must have
        // time left to work after that, or every requeued task is warned as
        // it starts.
        let limit = slurm_time_secs(&self.time).unwrap_or(u64::MAX);
        if self.requeue_before > 0 && self.requeue_before.saturating_add(WARN_EARLY + 30) > limit {
            anyhow::bail!(
                "slurm.requeue_before = {} s: Slurm warns up to {WARN_EARLY} s before that, so slurm.time ({}, {limit} s) must be at least {} s longer, or requeue_before 0",
                self.requeue_before,
                self.time,
                WARN_EARLY + 30
            );
        }
        for o in &self.sbatch {
            if !o.starts_with("--") || o.len() < 3 || o.contains(['\n', '\r']) {
                anyhow::bail!("slurm.sbatch option {o:?} must be one `--name=value` or `--flag`");
            }
        }
        Ok(())
    }
}

/// How much earlier than `--signal`'s time Slurm may warn: its controller
/// checks time limits every 30 s and sends the warning at the first check
/// that finds the task within that time plus 30 s of its limit (measured on
/// 22.05: a requeued task of `time = 1 min`, `requeue_before = 30` was
/// warned within a second of starting).
pub const WARN_EARLY: u64 = 30;

/// `sbatch --time`'s forms: minutes, MM:SS, HH:MM:SS, D-HH, D-HH:MM, D-HH:MM:SS.
fn is_slurm_time(t: &str) -> bool {
    let num = |s: &str| !s.is_empty() && s.len() <= 6 && s.chars().all(|c| c.is_ascii_digit());
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (Some(d), r),
        None => (None, t),
    };
    let parts: Vec<&str> = rest.split(':').collect();
    if !parts.iter().all(|p| num(p)) || days.is_some_and(|d| !num(d)) {
        return false;
    }
    match days {
        None => parts.len() <= 3,
        Some(_) => (1..=3).contains(&parts.len()),
    }
}

/// The seconds a [`is_slurm_time`] time stands for.
fn slurm_time_secs(t: &str) -> Option<u64> {
    if !is_slurm_time(t) {
        return None;
    }
    let (days, rest) = match t.split_once('-') {
        Some((d, r)) => (Some(d.parse::<u64>().ok()?), r),
        None => (None, t),
    };
    let p: Vec<u64> = rest
        .split(':')
        .map(|x| x.parse().ok())
        .collect::<Option<_>>()?;
    let (h, m, sec) = match (days, p.as_slice()) {
        (None, [m]) => (0, *m, 0),
        (None, [m, s]) => (0, *m, *s),
        (_, [h, m, s]) => (*h, *m, *s),
        (Some(_), [h]) => (*h, 0, 0),
        (Some(_), [h, m]) => (*h, *m, 0),
        _ => return None,
    };
    Some(days.unwrap_or(0) * 86_400 + h * 3600 + m * 60 + sec)
}

/// Where the array's scripts and Slurm's own output files go.
pub fn slurm_dir(sweep_dir: &Path) -> PathBuf {
    sweep_dir.join("slurm")
}

/// The job array for `cells` (array task i runs `cells[i]`), run from `cwd`
/// (where the cells' relative paths start) by the binary `exe`.
pub fn script(
    sweep: &str,
    cells: &[&Cell],
    exe: &Path,
    cwd: &Path,
    sweep_dir: &Path,
    opts: &SlurmOptions,
    throttle: Option<usize>,
) -> String {
    let threads = cells.iter().map(|c| c.threads).max().unwrap_or(1);
    let array = match throttle {
        Some(n) => format!("0-{}%{n}", cells.len() - 1),
        None => format!("0-{}", cells.len() - 1),
    };
    let out = cwd.join(slurm_dir(sweep_dir));
    let mut s = String::new();
    s.push_str("#!/bin/bash\n");
    s.push_str(&format!(
        "# rsvac sweep {sweep}: {} cells as one Slurm job array, one `rsvac record` a task.\n",
        cells.len()
    ));
    s.push_str("# Written by rsvac (docs/sweeps.md); `rsvac sweep status` reads the state back.\n");
    s.push_str(&format!("#SBATCH --job-name=rsvac-{sweep}\n"));
    s.push_str(&format!("#SBATCH --array={array}\n"));
    s.push_str("#SBATCH --ntasks=1\n");
    s.push_str(&format!("#SBATCH --cpus-per-task={threads}\n"));
    s.push_str(&format!("#SBATCH --time={}\n", opts.time));
    s.push_str(&format!("#SBATCH --mem={}\n", opts.mem));
    if let Some(p) = &opts.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    s.push_str("#SBATCH --requeue\n");
    if opts.requeue_before > 0 {
        s.push_str(&format!(
            "#SBATCH --signal=B:USR1@{}\n",
            opts.requeue_before
        ));
    }
    for o in &opts.sbatch {
        s.push_str(&format!("#SBATCH {o}\n"));
    }
    s.push_str(&format!(
        "#SBATCH --chdir={}\n",
        shell_quote(&cwd.display().to_string())
    ));
    s.push_str(&format!(
        "#SBATCH --output={}\n",
        shell_quote(&out.join("%A_%a.out").display().to_string())
    ));
    s.push_str("set -u\n");
    s.push_str("case \"${SLURM_ARRAY_TASK_ID:-}\" in\n");
    for (i, c) in cells.iter().enumerate() {
        let args: Vec<String> = c.record_args().iter().map(|a| shell_quote(a)).collect();
        s.push_str(&format!(
            "  {i}) out={}; set -- {} ;;\n",
            shell_quote(&c.path.display().to_string()),
            args.join(" ")
        ));
    }
    s.push_str(
        "  *) echo \"rsvac sweep: no cell for array task ${SLURM_ARRAY_TASK_ID:-(none)}\" >&2; exit 1 ;;\n",
    );
    s.push_str("esac\n");
    s.push_str("# A truncated recording of an earlier try is resumed (record --resume).\n");
    s.push_str("mkdir -p \"$(dirname \"$out\")\"\n");
    s.push_str("rm -f -- \"${out%.mcap}.exit\"\n");
    s.push_str(
        "# Warned that the time limit is near (USR1), the task asks to be requeued:\n\
         # Slurm then stops rsvac with SIGTERM and runs the task again, which resumes\n\
         # the recording from its last snapshot. A warning after rsvac has ended\n\
         # (its run done) requeues nothing; one that races its end requeues a task\n\
         # that finds the recording complete and ends at once.\n",
    );
    s.push_str("trap 'kill -0 \"${pid:-0}\" 2>/dev/null && scontrol requeue \"${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}\"' USR1\n");
    s.push_str("# The log keeps every task's output, each after a line naming its try.\n");
    s.push_str(
        "echo \"== task ${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}, restart ${SLURM_RESTART_COUNT:-0}, on $(hostname) at $(date -u +%Y-%m-%dT%H:%M:%SZ)\" >> \"${out%.mcap}.log\"\n",
    );
    s.push_str(&format!(
        "{} \"$@\" >> \"${{out%.mcap}}.log\" 2>&1 &\n",
        shell_quote(&exe.display().to_string())
    ));
    s.push_str("pid=$!\n");
    s.push_str("# `wait` returns early when the trap runs: wait again until rsvac ends.\n");
    s.push_str("while :; do wait \"$pid\"; rc=$?; kill -0 \"$pid\" 2>/dev/null || break; done\n");
    s.push_str("echo \"$rc\" > \"${out%.mcap}.exit\"\n");
    s.push_str("exit \"$rc\"\n");
    s
}

/// Whether `program` is an executable file on PATH.
pub fn on_path(program: &str) -> bool {
    use std::os::unix::fs::PermissionsExt as _;
    std::env::var_os("PATH").is_some_and(|paths| {
        std::env::split_paths(&paths).any(|d| {
            std::fs::metadata(d.join(program))
                .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        })
    })
}

/// Submits `script_path` with `sbatch --parsable`; the job's id.
pub fn submit(script_path: &Path) -> anyhow::Result<String> {
    let o = Command::new("sbatch")
        .arg("--parsable")
        .arg(script_path)
        .output()
        .map_err(|e| anyhow::anyhow!("cannot run sbatch: {e}"))?;
    if !o.status.success() {
        anyhow::bail!(
            "sbatch refused {}: {}",
            script_path.display(),
            last_nonempty(&String::from_utf8_lossy(&o.stderr))
        );
    }
    let out = String::from_utf8_lossy(&o.stdout);
    // `--parsable` prints `jobid` or `jobid;cluster`.
    let id = out.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        anyhow::bail!("sbatch printed {:?}, not a job id", out.trim());
    }
    Ok(id)
}

fn last_nonempty(text: &str) -> String {
    text.lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("(no message)")
        .trim()
        .to_string()
}

/// The queued and running array tasks (`JOB_TASK`) of `jobs`, from
/// `squeue`; a job that has left the queue has none.
pub fn in_queue(jobs: &[String]) -> anyhow::Result<BTreeMap<String, State>> {
    let mut all = BTreeMap::new();
    for job in jobs {
        let o = Command::new("squeue")
            .args(["--noheader", "--array", "--jobs", job, "--format=%i|%T"])
            .output()
            .map_err(|e| anyhow::anyhow!("cannot run squeue: {e}"))?;
        let err = String::from_utf8_lossy(&o.stderr);
        if !o.status.success() {
            // A job that finished long enough ago is unknown to slurmctld.
            if err.contains("Invalid job id") {
                continue;
            }
            anyhow::bail!("squeue failed: {}", last_nonempty(&err));
        }
        all.extend(parse_squeue(&String::from_utf8_lossy(&o.stdout)));
    }
    Ok(all)
}

/// `squeue --array --format=%i|%T` lines as array task → state, keeping
/// the tasks that are still to run or running.
pub fn parse_squeue(text: &str) -> BTreeMap<String, State> {
    let mut m = BTreeMap::new();
    for line in text.lines() {
        let Some((id, state)) = line.trim().split_once('|') else {
            continue;
        };
        let s = match state.trim() {
            "PENDING" | "CONFIGURING" | "REQUEUED" | "REQUEUE_HOLD" | "REQUEUE_FED"
            | "RESV_DEL_HOLD" | "SUSPENDED" | "STOPPED" | "SIGNALING" => State::Queued,
            "RUNNING" | "COMPLETING" | "RESIZING" | "STAGE_OUT" => State::Running,
            _ => continue,
        };
        m.insert(id.trim().to_string(), s);
    }
    m
}

/// A finished task's exit code, from the exit file its script writes.
pub fn exit_code(cell_path: &Path) -> Option<i32> {
    std::fs::read_to_string(cell_path.with_extension("exit"))
        .ok()
        .and_then(|t| t.trim().parse().ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slurm_times_and_sizes_are_checked() {
        for t in ["30", "30:00", "02:00:00", "1-00", "1-12:00", "2-00:00:00"] {
            assert!(is_slurm_time(t), "{t}");
        }
        for t in ["", "2h", "1:2:3:4", "-1", "1-", "a-01", "01::00"] {
            assert!(!is_slurm_time(t), "{t}");
        }
        let ok = |mem: &str| {
            SlurmOptions {
                mem: mem.into(),
                ..SlurmOptions::default()
            }
            .validate()
            .is_ok()
        };
        assert!(ok("4G") && ok("512") && ok("800M"));
        assert!(!ok("4GB") && !ok("G") && !ok("-1G") && !ok(""));
        let bad = SlurmOptions {
            sbatch: vec!["account=rl".into()],
            ..SlurmOptions::default()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("--name"));
        for (t, secs) in [
            ("30", 1800),
            ("30:15", 1815),
            ("02:00:00", 7200),
            ("1-00", 86_400),
            ("1-12:30", 131_400),
            ("2-00:00:05", 172_805),
        ] {
            assert_eq!(slurm_time_secs(t), Some(secs), "{t}");
        }
        let early = |time: &str, before: u64| {
            SlurmOptions {
                time: time.into(),
                requeue_before: before,
                ..SlurmOptions::default()
            }
            .validate()
        };
        assert!(early("00:10:00", 300).is_ok() && early("5", 0).is_ok());
        assert!(early("00:02:00", 60).is_ok() && early("00:02:00", 30).is_ok());
        let e = early("5", 300).unwrap_err().to_string();
        assert!(e.contains("slurm.requeue_before = 300 s"), "{e}");
        let e = early("00:01:00", 30).unwrap_err().to_string();
        assert_eq!(
            e,
            "slurm.requeue_before = 30 s: Slurm warns up to 30 s before that, so slurm.time (00:01:00, 60 s) must be at least 60 s longer, or requeue_before 0"
        );
    }

    /// Array tasks still queued or running are kept; finished ones, and
    /// lines that are not a task, are not.
    #[test]
    fn squeue_lines_give_the_tasks_in_flight() {
        let m =
            parse_squeue("12_0|RUNNING\n12_1|PENDING\n12_2|COMPLETED\n\nnoise\n12_3|COMPLETING\n");
        assert_eq!(m.len(), 3);
        assert_eq!(m["12_0"], State::Running);
        assert_eq!(m["12_1"], State::Queued);
        assert_eq!(m["12_3"], State::Running);
    }

    /// One case per cell, its arguments quoted, the options as #SBATCH lines.
    #[test]
    fn the_script_runs_array_task_i_as_cell_i() {
        let cells = [
            Cell {
                path: "o/s/a b/seed=0.mcap".into(),
                card: "c/s/a b/seed=0.card".into(),
                overrides: vec!["steps=10".into(), "agent=\"td3\"".into()],
                threads: 1,
                config: crate::config::Config::default(),
            },
            Cell {
                path: "o/s/x/seed=1.mcap".into(),
                card: "c/s/x/seed=1.card".into(),
                overrides: vec!["steps=10".into()],
                threads: 2,
                config: crate::config::Config::default(),
            },
        ];
        let opts = SlurmOptions {
            partition: Some("cpu".into()),
            sbatch: vec!["--account=rl".into()],
            ..SlurmOptions::default()
        };
        let refs: Vec<&Cell> = cells.iter().collect();
        let s = script(
            "s",
            &refs,
            Path::new("/opt/rsvac"),
            Path::new("/home/me/work"),
            Path::new("o/s"),
            &opts,
            Some(3),
        );
        for line in [
            "#SBATCH --job-name=rsvac-s",
            "#SBATCH --array=0-1%3",
            "#SBATCH --cpus-per-task=2",
            "#SBATCH --time=24:00:00",
            "#SBATCH --mem=4G",
            "#SBATCH --partition=cpu",
            "#SBATCH --account=rl",
            "#SBATCH --chdir=/home/me/work",
            "#SBATCH --output=/home/me/work/o/s/slurm/%A_%a.out",
            "  0) out='o/s/a b/seed=0.mcap'; set -- record --set steps=10 --set 'agent=\"td3\"' --out 'o/s/a b/seed=0.mcap' --resume --card 'c/s/a b/seed=0.card' -q ;;",
            "  1) out=o/s/x/seed=1.mcap; set -- record --set steps=10 --out o/s/x/seed=1.mcap --resume --card c/s/x/seed=1.card -q ;;",
            "#SBATCH --requeue",
            "#SBATCH --signal=B:USR1@300",
            "rm -f -- \"${out%.mcap}.exit\"",
            "trap 'kill -0 \"${pid:-0}\" 2>/dev/null && scontrol requeue \"${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}\"' USR1",
            "echo \"== task ${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}, restart ${SLURM_RESTART_COUNT:-0}, on $(hostname) at $(date -u +%Y-%m-%dT%H:%M:%SZ)\" >> \"${out%.mcap}.log\"",
            "/opt/rsvac \"$@\" >> \"${out%.mcap}.log\" 2>&1 &",
        ] {
            assert!(s.lines().any(|l| l == line), "{line:?} not in\n{s}");
        }
    }
}
