//! How a run ends other than by completing (docs/architecture.md, "How a
//! run ends", "Resuming a run"): a non-finite value stops it with exit 4 and
//! a replay reproduces the stop; `kill -9`, SIGINT and SIGTERM leave a file
//! that `rsvac resume` finishes into the uninterrupted run's bits; a full
//! disk is one line and a readable file. Part of tests/cli.rs's binary.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use super::common::{ok, rsvac, text};
use rsvac::recording::Recording;

/// A 2D run long enough to be killed in its warm-up, its training, and
/// around its evaluations and checkpoints (about 2 s of one core alone).
const RUN: &str = r#"
steps = 1500
[schedule]
start_steps = 100
[model]
hidden = [32, 32]
[sac]
hidden = [32, 32]
[eval]
every = 250
episodes = 3
[recording]
field_every = 250
checkpoint_every = 500
flush_min_steps = 20
flush_max_steps = 50
"#;

fn dir(config: &str) -> tempfile::TempDir {
    let d = tempfile::tempdir().expect("temp dir");
    std::fs::write(d.path().join("run.toml"), config).unwrap();
    d
}

fn record_args<'a>(out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["record", "--config", "run.toml", "--out", out, "-q"];
    args.extend_from_slice(extra);
    args
}

fn spawn(args: &[&str], dir: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_rsvac"))
        .args(args)
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("rsvac starts")
}

/// Sends `signal` to `child` once `file` holds at least `bytes` bytes.
fn signal_at(child: &mut Child, file: &Path, bytes: u64, signal: i32) {
    let start = Instant::now();
    while std::fs::metadata(file).map(|m| m.len()).unwrap_or(0) < bytes {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before {} reached {bytes} bytes",
            file.display()
        );
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the run stalled"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    // SAFETY: `kill` on our own child's pid; it cannot touch our memory.
    assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
}

/// (exit code, stderr) of a child that has ended.
fn wait(child: Child) -> (Option<i32>, String) {
    let o = child.wait_with_output().unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn end_of(path: &Path) -> rsvac::pb::RunEnd {
    Recording::open(path)
        .unwrap()
        .end()
        .unwrap()
        .expect("an end message")
}

fn assert_same_run(d: &Path, a: &str, b: &str) {
    let (out, _) = ok(&rsvac(&["diff", a, b], d));
    assert!(out.starts_with("no difference:"), "{out}");
}

/// A run killed with SIGKILL at three points (in its warm-up, in its
/// training, and late, after evaluations and a checkpoint), each resumed,
/// is the run never killed: `rsvac diff` finds no difference. The third is
/// killed again while it is being resumed, after the resumed file has
/// taken the killed one's name, and resumed a second time.
#[test]
fn a_run_killed_at_any_point_resumes_to_the_bits_of_the_run_never_killed() {
    let d = dir(RUN);
    let r = d.path();
    // The first run has a long warm-up (1,400 random steps, written 50 to a
    // chunk), to be killed in it.
    let warm = ["--set", "schedule.start_steps=1400"];
    ok(&rsvac(&record_args("warm.mcap", &warm), r));
    ok(&rsvac(&record_args("full.mcap", &[]), r));
    let full = std::fs::metadata(r.join("full.mcap")).unwrap().len();
    let kills: [(&[&str], &str, u64); 3] = [
        (&warm, "warm.mcap", 20_000),
        (&[], "full.mcap", full * 2 / 5),
        (&[], "full.mcap", full * 7 / 10),
    ];
    for (i, (extra, reference, bytes)) in kills.into_iter().enumerate() {
        let name = format!("killed{i}.mcap");
        let path = r.join(&name);
        let mut child = spawn(&record_args(&name, extra), r);
        signal_at(&mut child, &path, bytes, libc::SIGKILL);
        assert_eq!(wait(child).0, None, "killed by a signal");
        let rec = Recording::open(&path).unwrap();
        assert!(rec.truncated.is_some(), "{name} is truncated");
        let steps = rec.last_step();
        assert!(steps < 1499, "{name}: killed after step {steps}");
        if i == 0 {
            assert!(
                steps < 1400,
                "the first kill lands in the warm-up ({steps})"
            );
        }
        if i == 2 {
            // Killed again during its resume, once the new file holds all
            // the old one had and has taken its name.
            let mut child = spawn(&["resume", &name, "-q"], r);
            let staged = r.join(format!("{name}.resuming"));
            let (start, mut seen) = (Instant::now(), false);
            while !seen || staged.exists() {
                seen |= staged.exists();
                assert!(
                    child.try_wait().unwrap().is_none(),
                    "the resume ended first"
                );
                assert!(start.elapsed() < Duration::from_secs(120));
                std::thread::sleep(Duration::from_millis(1));
            }
            std::thread::sleep(Duration::from_millis(100));
            child.kill().unwrap();
            assert_eq!(wait(child).0, None);
            let again = Recording::open(&path).unwrap();
            assert!(again.truncated.is_some());
            assert!(
                again.last_step() >= steps,
                "{} < {steps}",
                again.last_step()
            );
        }
        let (out, _) = ok(&rsvac(&["resume", &name, "-q"], r));
        assert!(
            out.starts_with(&format!("resumed {name} after its ")),
            "{out}"
        );
        assert!(!r.join(format!("{name}.resuming")).exists());
        assert_same_run(r, reference, &name);
    }
}

/// Where the attachment `name` of the recording at `path` ends (about: its
/// data's end, the record's CRC after it), and the file's length.
fn attachment_end(path: &Path, name: &str) -> (usize, usize) {
    let bytes = std::fs::read(path).unwrap();
    let at = bytes
        .windows(name.len())
        .position(|w| w == name.as_bytes())
        .unwrap_or_else(|| panic!("{name} in {}", path.display()));
    let size = Recording::open(path)
        .unwrap()
        .attachments()
        .into_iter()
        .find(|(n, _)| n == name)
        .unwrap()
        .1 as usize;
    (at + size, bytes.len())
}

/// A run recorded with snapshots and killed with SIGKILL after its second
/// resumes from that snapshot, not from step 0; killed again while it is
/// being resumed (once the new file has the old one's name) it resumes from
/// a snapshot again; `--verify-prefix` re-runs the prefix instead; both
/// files are the run never killed.
#[test]
fn a_killed_run_with_snapshots_resumes_from_its_last() {
    let d = dir(RUN);
    let r = d.path();
    let snaps = ["--set", "recording.snapshot_every=500"];
    ok(&rsvac(&record_args("full.mcap", &snaps), r));
    // Past the second snapshot's attachment (at step 1,000 of 1,500).
    let (end, len) = attachment_end(&r.join("full.mcap"), "snapshot-000000999.safetensors");
    let kill_at = (end + (len - end) / 3) as u64;
    let mut child = spawn(&record_args("killed.mcap", &snaps), r);
    signal_at(&mut child, &r.join("killed.mcap"), kill_at, libc::SIGKILL);
    assert_eq!(wait(child).0, None, "killed by a signal");
    let rec = Recording::open(&r.join("killed.mcap")).unwrap();
    assert!(rec.truncated.is_some());
    assert!(rec.last_step() >= 1000, "{}", rec.last_step());
    std::fs::copy(r.join("killed.mcap"), r.join("copy.mcap")).unwrap();
    let (out, _) = ok(&rsvac(
        &[
            "resume",
            "copy.mcap",
            "--verify-prefix",
            "--out",
            "verified.mcap",
            "-q",
        ],
        r,
    ));
    assert!(out.starts_with("resumed copy.mcap after its "), "{out}");
    assert_same_run(r, "full.mcap", "verified.mcap");
    // Killed while resumed, once the new file has taken the old one's name.
    let mut child = spawn(&["resume", "killed.mcap", "-q"], r);
    let staged = r.join("killed.mcap.resuming");
    let (start, mut seen) = (Instant::now(), false);
    while !seen || staged.exists() {
        seen |= staged.exists();
        assert!(
            child.try_wait().unwrap().is_none(),
            "the resume ended first"
        );
        assert!(start.elapsed() < Duration::from_secs(120));
        std::thread::sleep(Duration::from_millis(1));
    }
    child.kill().unwrap();
    assert_eq!(wait(child).0, None);
    let (out, _) = ok(&rsvac(&["resume", "killed.mcap", "-q"], r));
    assert!(
        out.starts_with("resumed killed.mcap from its snapshot after step 1000 of its "),
        "{out}"
    );
    assert_same_run(r, "full.mcap", "killed.mcap");
}

/// SIGTERM ends a run that takes snapshots with one after its last step:
/// the interrupted file replays, and resumed it goes on from that snapshot,
/// re-running nothing, into the run never interrupted.
#[test]
fn a_run_ended_by_sigterm_resumes_from_the_snapshot_it_took() {
    let d = dir(RUN);
    let r = d.path();
    let snaps = ["--set", "recording.snapshot_every=500"];
    ok(&rsvac(&record_args("full.mcap", &snaps), r));
    let full = std::fs::metadata(r.join("full.mcap")).unwrap().len();
    let path = r.join("term.mcap");
    let mut child = spawn(&record_args("term.mcap", &snaps), r);
    signal_at(&mut child, &path, full / 2, libc::SIGTERM);
    let (status, err) = wait(child);
    assert_eq!(status, Some(143), "{err}");
    let steps = end_of(&path).steps;
    assert!(steps < 1500, "{steps}");
    let (out, _) = ok(&rsvac(&["replay", "term.mcap", "-q"], r));
    assert!(
        out.starts_with(&format!("reproduced: {steps} of 1500 steps")),
        "{out}"
    );
    let (out, _) = ok(&rsvac(&["resume", "term.mcap", "-q"], r));
    assert!(
        out.starts_with(&format!(
            "resumed term.mcap from its snapshot after step {steps} of its {steps} recorded steps"
        )) && out.contains("the 0 after it re-run"),
        "{out}"
    );
    assert_same_run(r, "full.mcap", "term.mcap");
}

/// An offline retraining (`replay --set`) with snapshots, cut short past
/// its second, resumes from it (its source's transitions, its place in them
/// restored) into the retraining never cut.
#[test]
fn a_cut_offline_retraining_resumes_from_its_snapshot() {
    let d = dir(RUN);
    let r = d.path();
    ok(&rsvac(&record_args("run.mcap", &[]), r));
    let retrain = |out: &str| {
        let args = [
            "replay",
            "run.mcap",
            "--beta",
            "2",
            "--set",
            "recording.snapshot_every=500",
            "--out",
            out,
            "-q",
        ];
        ok(&rsvac(&args, r))
    };
    let (out, _) = retrain("off.mcap");
    assert!(out.contains("retrained offline: 1500 steps"), "{out}");
    let (end, len) = attachment_end(&r.join("off.mcap"), "snapshot-000000999.safetensors");
    let bytes = std::fs::read(r.join("off.mcap")).unwrap();
    std::fs::write(r.join("cut.mcap"), &bytes[..end + (len - end) / 2]).unwrap();
    let (out, _) = ok(&rsvac(&["resume", "cut.mcap", "-q"], r));
    assert!(
        out.starts_with("resumed cut.mcap from its snapshot after step 1000 of its "),
        "{out}"
    );
    assert_same_run(r, "off.mcap", "cut.mcap");
}

/// SIGTERM and SIGINT end the run after the step they arrive in: exit 143
/// or 130, an intact file whose end says so, a replay that reproduces it to
/// there, and a resume that finishes it into the uninterrupted run.
#[test]
fn sigint_and_sigterm_close_the_recording_and_the_run_resumes() {
    let d = dir(RUN);
    let r = d.path();
    ok(&rsvac(&record_args("full.mcap", &[]), r));
    let full = std::fs::metadata(r.join("full.mcap")).unwrap().len();
    for (signal, code, name) in [
        (libc::SIGTERM, 143, "SIGTERM"),
        (libc::SIGINT, 130, "SIGINT"),
    ] {
        let file = format!("{name}.mcap");
        let path = r.join(&file);
        let mut child = spawn(&record_args(&file, &[]), r);
        signal_at(&mut child, &path, full / 2, signal);
        let (status, err) = wait(child);
        assert_eq!(status, Some(code), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(&format!("{name} ended the run")), "{err}");
        let rec = Recording::open(&path).unwrap();
        assert!(
            rec.truncated.is_none(),
            "an interrupted run's file is intact"
        );
        let end = end_of(&path);
        assert_eq!(end.stop(), rsvac::pb::Stop::Interrupted);
        assert_eq!(end.signal, signal);
        assert_eq!(end.steps, rec.transitions().unwrap().len() as u64);
        assert_eq!(
            end.reason,
            format!("interrupted by {name} after {} of 1500 steps", end.steps)
        );
        let (info, _) = ok(&rsvac(&["info", &file], r));
        assert!(
            info.contains(&format!("stopped:    {}", end.reason)),
            "{info}"
        );
        let (out, _) = ok(&rsvac(&["replay", &file, "-q"], r));
        assert!(
            out.starts_with(&format!(
                "reproduced: {} of 1500 steps, to where {name} interrupted the run",
                end.steps
            )),
            "{out}"
        );
        // What a scheduler runs again: the same `record`, with --resume.
        match signal {
            libc::SIGTERM => ok(&rsvac(&["resume", &file, "-q"], r)),
            _ => ok(&rsvac(&record_args(&file, &["--resume"]), r)),
        };
        assert_same_run(r, "full.mcap", &file);
        let (out, _) = ok(&rsvac(&["resume", &file], r));
        assert_eq!(
            out.trim(),
            format!("{file} is complete (1500 of 1500 steps): nothing to resume")
        );
    }
}

/// `record --resume` on a file of other settings records anew, saying so.
#[test]
fn record_resume_records_anew_over_a_run_of_other_settings() {
    let d = dir(RUN);
    let r = d.path();
    ok(&rsvac(&record_args("a.mcap", &["--steps", "200"]), r));
    ok(&rsvac(
        &record_args("b.mcap", &["--steps", "200", "--seed", "3"]),
        r,
    ));
    let (_, err) = ok(&rsvac(
        &record_args("a.mcap", &["--steps", "200", "--seed", "3", "--resume"]),
        r,
    ));
    assert!(
        err.contains("a.mcap: it holds a run of other settings: recording it anew"),
        "{err}"
    );
    assert_same_run(r, "a.mcap", "b.mcap");
    let (out, _) = ok(&rsvac(
        &record_args("a.mcap", &["--steps", "200", "--seed", "3", "--resume"]),
        r,
    ));
    assert!(
        out.contains("a.mcap is complete (200 of 200 steps): nothing to resume"),
        "{out}"
    );
}

/// A resume interrupted before it has re-run all of its file's prefix
/// leaves that file as it was, and nothing else; resumed again, it finishes.
#[test]
fn a_resume_interrupted_in_its_prefix_leaves_the_file_as_it_was() {
    let d = dir(RUN);
    let r = d.path();
    ok(&rsvac(&record_args("full.mcap", &[]), r));
    let full = std::fs::metadata(r.join("full.mcap")).unwrap().len();
    let mut child = spawn(&record_args("run.mcap", &[]), r);
    signal_at(&mut child, &r.join("run.mcap"), full * 3 / 4, libc::SIGTERM);
    assert_eq!(wait(child).0, Some(143));
    let before = std::fs::read(r.join("run.mcap")).unwrap();
    let mut child = spawn(&["resume", "run.mcap", "-q"], r);
    signal_at(
        &mut child,
        &r.join("run.mcap.resuming"),
        full / 4,
        libc::SIGTERM,
    );
    let (status, err) = wait(child);
    assert_eq!(status, Some(143), "{err}");
    assert_eq!(std::fs::read(r.join("run.mcap")).unwrap(), before);
    assert!(!r.join("run.mcap.resuming").exists());
    ok(&rsvac(&["resume", "run.mcap", "-q"], r));
    assert_same_run(r, "full.mcap", "run.mcap");
}

/// A second signal does not wait for the step: the process ends at once
/// with 128 + its number, as a killed run, its file truncated and readable.
/// (Each step here evaluates 5,000 episodes, a tenth of a second or more, so
/// both signals land in one step.)
#[test]
fn a_second_signal_ends_the_run_at_once() {
    let d = dir(RUN);
    let r = d.path();
    let slow = ["--set", "eval.every=1", "--set", "eval.episodes=5000"];
    let mut child = spawn(&record_args("twice.mcap", &slow), r);
    // The first signal once the file opens (its header is on disk), so that
    // what the second leaves is a run's file however slowly the child starts.
    let start = Instant::now();
    while Recording::open(&r.join("twice.mcap")).is_err() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended early");
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "the run stalled"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    signal_at(&mut child, &r.join("twice.mcap"), 1, libc::SIGINT);
    // Two signals that reach a child before it runs again are one (POSIX
    // keeps one pending signal of a kind): on a loaded machine a single
    // second kill 5 ms on could merge with the first, so the second is sent
    // until the child is gone. The first one's graceful end needs the 5,000
    // evaluation episodes of the step it is in, far longer than these.
    while child.try_wait().unwrap().is_none() {
        std::thread::sleep(Duration::from_millis(5));
        // SAFETY: as in `signal_at`; a child that has just exited and not
        // been waited for is a zombie, whose pid is still ours.
        assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    }
    let (status, err) = wait(child);
    assert_eq!(status, Some(130), "{err}");
    let rec = Recording::open(&r.join("twice.mcap")).unwrap_or_else(|e| panic!("{e}"));
    assert!(
        rec.truncated.is_some(),
        "no end message: the file is a killed run's"
    );
    assert!(rec.end().unwrap().is_none());
}

/// A learning rate of 10⁶ makes the networks' values overflow within two
/// updates: the run stops at the update that produced the first non-finite
/// value, says where and what in one line and in its end message, attaches
/// the last good weights, exits 4; its replay reproduces the stop, exit 0;
/// it cannot be resumed.
#[test]
fn a_diverging_run_stops_at_its_update_with_exit_4_and_replays_to_the_same_stop() {
    let d = dir(RUN);
    let r = d.path();
    let every = "recording.checkpoint_every=100";
    let o = rsvac(
        &record_args("div.mcap", &["--set", "sac.lr=1e6", "--set", every]),
        r,
    );
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(4), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    let end = end_of(&r.join("div.mcap"));
    assert_eq!(end.stop(), rsvac::pb::Stop::Diverged);
    assert!(
        end.reason.starts_with("diverged at step 10") && end.reason.contains(", update "),
        "{}",
        end.reason
    );
    assert!(
        [" loss ", " gradient ", " parameter ", " action "]
            .iter()
            .any(|w| end.reason.contains(w)),
        "{}",
        end.reason
    );
    assert!(err.contains(&end.reason), "{err}");
    // Its checkpoint at step 99 (the warm-up's last step) is the last good one.
    assert_eq!(end.weights_attachment, "weights-000000099.safetensors");
    let rec = Recording::open(&r.join("div.mcap")).unwrap();
    let bytes = rec
        .attachment(&end.weights_attachment)
        .expect("the weights are attached");
    let tensors = candle_core::safetensors::load_buffer(&bytes, &candle_core::Device::Cpu).unwrap();
    let mut count = 0;
    for t in tensors.values() {
        let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!(v.iter().all(|x| x.is_finite()));
        count += v.len() as u64;
    }
    let checkpoints = rec.events(rsvac::event::CHECKPOINT).unwrap();
    let Some(rsvac::event::Event::Checkpoint(c, _)) = checkpoints.last() else {
        panic!("a checkpoint at step 99");
    };
    assert_eq!(c.step, 99);
    assert_eq!(count, c.networks.iter().map(|n| n.parameters).sum::<u64>());
    let (out, _) = ok(&rsvac(&["replay", "div.mcap", "-q"], r));
    assert!(
        out.starts_with(&format!("reproduced: the run {}, as recorded", end.reason)),
        "{out}"
    );
    let o = rsvac(&["resume", "div.mcap"], r);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("it would diverge at the same update"), "{err}");
}

/// Copies the recording `src` to `dst` as a killed run's would be (no end
/// message, nothing after step `last`), with `edit` rewriting any message.
fn cut(src: &Path, dst: &Path, last: u64, edit: impl Fn(&str, u64, &mut Vec<u8>)) {
    super::common::copy_recording(src, dst, |m| {
        let step = m.log_time / 1_000_000;
        if m.channel.topic == "/rsvac/run/end" || step > last {
            return None;
        }
        let mut data = m.data.to_vec();
        edit(&m.channel.topic, step, &mut data);
        Some(data)
    });
}

/// What resume cannot continue is one line and leaves the file as it was: a
/// prefix that does not verify (exit 3), a config in an older format
/// (exit 1).
#[test]
fn resume_refuses_a_prefix_that_does_not_verify_or_an_older_config() {
    use prost::Message as _;
    let d = dir(RUN);
    let r = d.path();
    ok(&rsvac(&record_args("full.mcap", &["--steps", "400"]), r));
    // One metric altered at step 300.
    cut(
        &r.join("full.mcap"),
        &r.join("cut.mcap"),
        350,
        |topic, step, data| {
            if topic == "/rsvac/train/metrics" && step == 300 {
                let mut x = rsvac::pb::Metrics::decode(&data[..]).unwrap();
                x.critic_loss += 1.0;
                *data = x.encode_to_vec();
            }
        },
    );
    // A field this version drops from recorded configs (RECORDED_REMOVED).
    cut(
        &r.join("full.mcap"),
        &r.join("old.mcap"),
        350,
        |topic, _, data| {
            if topic == "/rsvac/run" {
                let mut h = rsvac::pb::RunHeader::decode(&data[..]).unwrap();
                h.config_toml = h
                    .config_toml
                    .replace("[schedule]\n", "[schedule]\nepoch_steps = 1000\n");
                *data = h.encode_to_vec();
            }
        },
    );
    for (file, code, needle) in [
        (
            "cut.mcap",
            3,
            "its recorded prefix does not verify: diverged at step 300: /rsvac/train/metrics critic_loss",
        ),
        (
            "old.mcap",
            1,
            "in an older config format; resume continues recordings of this version's format only",
        ),
    ] {
        let before = std::fs::read(r.join(file)).unwrap();
        let o = rsvac(&["resume", file, "-q"], r);
        let (_, err) = text(&o);
        assert_eq!(o.status.code(), Some(code), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(needle), "{err}");
        assert_eq!(std::fs::read(r.join(file)).unwrap(), before);
        assert!(!r.join(format!("{file}.resuming")).exists());
    }
}

/// A tmpfs to fill (root only: `RSVAC_TEST_TMPFS=require`, which `.ci/run`
/// sets, fails the test where it cannot be mounted; elsewhere it is skipped
/// with a note).
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: PathBuf, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(&at).unwrap();
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&at)
            .output();
        match o {
            Ok(o) if o.status.success() => Some(Tmpfs(at)),
            other => {
                let why = match other {
                    Ok(o) => String::from_utf8_lossy(&o.stderr).trim().to_string(),
                    Err(e) => e.to_string(),
                };
                assert!(
                    std::env::var("RSVAC_TEST_TMPFS").as_deref() != Ok("require"),
                    "cannot mount a tmpfs: {why}"
                );
                eprintln!("note: the disk-full test is skipped: cannot mount a tmpfs ({why})");
                None
            }
        }
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// A full disk ends the run with one line naming the file, exit 1; the
/// file reads up to its last complete chunk, and a resume on the same full
/// disk fails the same way and leaves the file as it was.
#[test]
fn a_full_disk_is_one_line_and_a_readable_file() {
    let d = dir(RUN);
    let r = d.path();
    let Some(_tmpfs) = Tmpfs::mount(r.join("small"), "512k") else {
        return;
    };
    let o = rsvac(&record_args("small/run.mcap", &[]), r);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("rsvac: small/run.mcap: ") && err.contains("No space left on device"),
        "{err}"
    );
    let (info, _) = ok(&rsvac(&["info", "small/run.mcap"], r));
    assert!(info.contains("TRUNCATED after step"), "{info}");
    let rec = Recording::open(&r.join("small/run.mcap")).unwrap();
    assert!(
        rec.transitions().unwrap().len() > 100,
        "the complete chunks are read"
    );
    let before = std::fs::read(r.join("small/run.mcap")).unwrap();
    let o = rsvac(&["resume", "small/run.mcap", "-q"], r);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("No space left on device"), "{err}");
    assert_eq!(std::fs::read(r.join("small/run.mcap")).unwrap(), before);
    assert!(!r.join("small/run.mcap.resuming").exists());
}

/// The same on a MuJoCo task, InvertedPendulum with rsVAC on TD3: a
/// diverging run stops with exit 4 and replays to its stop, and a run killed
/// at three points resumes to the uninterrupted run's bits.
#[cfg(feature = "mujoco")]
#[test]
fn on_inverted_pendulum_a_run_diverges_cleanly_and_resumes_after_kill_9() {
    let config = r#"
env.name = "inverted-pendulum"
agent = "rsvac-td3"
steps = 1200
[schedule]
start_steps = 100
[model]
hidden = [32, 32]
[td3]
hidden = [32, 32]
batch_size = 64
[eval]
every = 300
episodes = 2
[recording]
checkpoint_every = 400
flush_min_steps = 20
flush_max_steps = 50
"#;
    let d = dir(config);
    let r = d.path();
    let o = rsvac(&record_args("div.mcap", &["--set", "td3.lr=1e6"]), r);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(4), "{err}");
    assert!(err.contains("diverged at step 10"), "{err}");
    let end = end_of(&r.join("div.mcap"));
    let (out, _) = ok(&rsvac(&["replay", "div.mcap", "-q"], r));
    assert!(
        out.starts_with(&format!("reproduced: the run {}, as recorded", end.reason)),
        "{out}"
    );
    ok(&rsvac(&record_args("full.mcap", &[]), r));
    let full = std::fs::metadata(r.join("full.mcap")).unwrap().len();
    for (i, fraction) in [0.03, 0.35, 0.7].into_iter().enumerate() {
        let name = format!("killed{i}.mcap");
        let mut child = spawn(&record_args(&name, &[]), r);
        signal_at(
            &mut child,
            &r.join(&name),
            (full as f64 * fraction) as u64,
            libc::SIGKILL,
        );
        assert_eq!(wait(child).0, None);
        assert!(Recording::open(&r.join(&name)).unwrap().truncated.is_some());
        ok(&rsvac(&["resume", &name, "-q"], r));
        assert_same_run(r, "full.mcap", &name);
    }
}
