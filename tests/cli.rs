//! End-to-end tests: the real `rsvac` binary on tiny runs, one temp dir each.

use std::path::{Path, PathBuf};
use std::process::Command;

use prost::Message as _;

mod common;
use common::{rsvac, text};
mod reliability;

const TINY: &str = r#"
steps = 300
[schedule]
start_steps = 100
[model]
hidden = [32, 32]
[sac]
hidden = [32, 32]
[eval]
every = 100
episodes = 3
[recording]
field_every = 100
checkpoint_every = 100
flush_min_steps = 20
flush_max_steps = 50
"#;

struct Dir(tempfile::TempDir);

impl Dir {
    fn new() -> Dir {
        let d = Dir(tempfile::tempdir().expect("temp dir"));
        std::fs::write(d.path("tiny.toml"), TINY).unwrap();
        d
    }
    fn path(&self, name: &str) -> PathBuf {
        self.0.path().join(name)
    }
    fn root(&self) -> &Path {
        self.0.path()
    }
    /// Records the tiny run with extra args into `name`.
    fn record(&self, name: &str, extra: &[&str]) -> PathBuf {
        let mut args = vec!["record", "--config", "tiny.toml", "--out", name, "-q"];
        args.extend_from_slice(extra);
        let o = rsvac(&args, self.root());
        let (out, err) = text(&o);
        assert!(o.status.success(), "record failed: {out}\n{err}");
        self.path(name)
    }
}

#[test]
fn same_seed_gives_identical_recordings_and_another_seed_differs() {
    let d = Dir::new();
    d.record("a.mcap", &["--seed", "5"]);
    d.record("b.mcap", &["--seed", "5"]);
    d.record("c.mcap", &["--seed", "6"]);
    let o = rsvac(&["diff", "a.mcap", "b.mcap"], d.root());
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{err}");
    assert!(out.starts_with("no difference:"), "{out}");
    let o = rsvac(&["diff", "a.mcap", "c.mcap"], d.root());
    let (out, _) = text(&o);
    assert_eq!(o.status.code(), Some(3), "{out}");
    assert!(out.contains("first difference"), "{out}");
}

/// `rsvac figure mujoco` draws the MuJoCo tasks: a 2D recording, a missing
/// path or a directory without recordings is one line and exit 1, and no
/// figure is written.
#[test]
fn figure_refuses_what_it_cannot_draw_in_one_line() {
    let d = Dir::new();
    d.record("2d.mcap", &["--steps", "120"]);
    let r = d.root();
    one_line_error(
        &["figure", "mujoco", "2d.mcap", "--out", "f"],
        r,
        1,
        "is not a MuJoCo task",
    );
    one_line_error(
        &["figure", "mujoco", "nope.mcap", "--out", "f"],
        r,
        1,
        "no such file or directory",
    );
    std::fs::create_dir(d.path("empty")).unwrap();
    one_line_error(
        &["figure", "mujoco", "empty", "--out", "f"],
        r,
        1,
        "no recordings (.mcap) or cards (.card) in empty",
    );
    one_line_error(&["figure", "nope", "2d.mcap"], r, 2, "nope");
    assert!(!d.path("f.svg").exists() && !d.path("f.csv").exists());
}

#[test]
fn record_then_replay_verifies_every_step_and_checkpoint() {
    let d = Dir::new();
    d.record("run.mcap", &[]);
    let o = rsvac(&["replay", "run.mcap", "-q"], d.root());
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    // Checkpoints at steps 100, 200 and 300 (the last one with weights).
    assert_eq!(out.trim(), "reproduced: 300 steps, 3 checkpoints identical");
}

/// Copies a recording, letting `edit` rewrite any message's bytes.
fn rewrite(src: &Path, dst: &Path, edit: impl Fn(&str, u32, &[u8]) -> Option<Vec<u8>>) {
    common::copy_recording(src, dst, |m| {
        Some(edit(&m.channel.topic, m.sequence, &m.data).unwrap_or_else(|| m.data.to_vec()))
    });
}

#[test]
fn replay_names_the_step_of_an_altered_action_and_exits_3() {
    let d = Dir::new();
    let src = d.record("run.mcap", &[]);
    for step in [42u32, 150] {
        let (code, out, err) = replay(&d, &with_altered_action(&d, &src, step), &[]);
        assert_eq!(code, Some(3), "{out}{err}");
        assert!(
            err.contains(&format!("diverged at step {step}: action")),
            "{err}"
        );
        assert_eq!(err.lines().count(), 1, "{err}");
    }
}

/// Replays `file` with extra args: (exit code, stdout, stderr).
fn replay(d: &Dir, file: &Path, extra: &[&str]) -> (Option<i32>, String, String) {
    let mut args = vec!["replay", file.to_str().unwrap(), "-q"];
    args.extend_from_slice(extra);
    let o = rsvac(&args, d.root());
    let (out, err) = text(&o);
    (o.status.code(), out, err)
}

/// The training metrics a recording holds, in order.
fn metrics_of(rec: &rsvac::recording::Recording) -> Vec<rsvac::pb::Metrics> {
    rec.events(rsvac::event::METRICS)
        .unwrap()
        .into_iter()
        .filter_map(|e| match e {
            rsvac::event::Event::Metrics(m) => Some(m),
            _ => None,
        })
        .collect()
}

/// The evaluations a recording holds, in order.
fn evals_of(rec: &rsvac::recording::Recording) -> Vec<rsvac::pb::Evaluation> {
    rec.events(rsvac::event::EVAL)
        .unwrap()
        .into_iter()
        .filter_map(|e| match e {
            rsvac::event::Event::Eval(e) => Some(e),
            _ => None,
        })
        .collect()
}

/// The rollout batches a recording holds, in order.
fn rollout_batches(rec: &rsvac::recording::Recording) -> Vec<rsvac::pb::RolloutBatch> {
    rec.events(rsvac::event::ROLLOUT)
        .unwrap()
        .into_iter()
        .filter_map(|e| match e {
            rsvac::event::Event::Rollout(b) => Some(b),
            _ => None,
        })
        .collect()
}

/// A copy of `src` with one bit of the first action of step `step` flipped.
fn with_altered_action(d: &Dir, src: &Path, step: u32) -> PathBuf {
    let bad = d.path(&format!("bad-action{step}.mcap"));
    rewrite(src, &bad, |topic, seq, data| {
        (topic == "/rsvac/env/transition" && seq == step).then(|| {
            let mut t = rsvac::pb::Transition::decode(data).unwrap();
            t.action[0] = f32::from_bits(t.action[0].to_bits() ^ 1);
            t.encode_to_vec()
        })
    });
    bad
}

/// `--until N` verifies the first N steps, bit for bit, and says so; an
/// altered action inside the prefix is caught, one after it is not looked at.
#[test]
fn replay_until_verifies_a_prefix_and_catches_an_altered_action_inside_it() {
    let d = Dir::new();
    let src = d.record("run.mcap", &[]);
    let (code, out, err) = replay(&d, &src, &["--until", "150"]);
    assert_eq!(code, Some(0), "{out}{err}");
    // Checkpoints at 100, 200 and 300: the prefix holds the first.
    assert_eq!(
        out.trim(),
        "reproduced: first 150 of 300 steps, 1 checkpoints identical"
    );
    let (code, out, err) = replay(&d, &with_altered_action(&d, &src, 120), &["--until", "150"]);
    assert_eq!(code, Some(3), "{out}{err}");
    assert!(err.contains("diverged at step 120: action"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    let (code, out, err) = replay(&d, &with_altered_action(&d, &src, 250), &["--until", "150"]);
    assert_eq!(code, Some(0), "{out}{err}");
    // --until past the end verifies the whole run.
    let (code, out, err) = replay(&d, &src, &["--until", "1000"]);
    assert_eq!(code, Some(0), "{out}{err}");
    assert_eq!(out.trim(), "reproduced: 300 steps, 3 checkpoints identical");
    one_line_error(
        &["replay", "run.mcap", "--until", "0"],
        d.root(),
        1,
        "--until 0",
    );
    one_line_error(
        &["replay", "run.mcap", "--until", "10", "--steps", "200"],
        d.root(),
        1,
        "use --steps",
    );
}

/// Replay re-runs every evaluation on its own seeded environment and compares
/// it like every other message: one altered evaluation return is named, with
/// its step, and replay exits 3.
#[test]
fn replay_reruns_the_evaluations_and_names_an_altered_return() {
    let d = Dir::new();
    let src = d.record("run.mcap", &[]);
    let bad = d.path("bad-eval.mcap");
    // The second evaluation, after 200 steps (step index 199).
    rewrite(&src, &bad, |topic, seq, data| {
        (topic == "/rsvac/eval" && seq == 1).then(|| {
            let mut e = rsvac::pb::Evaluation::decode(data).unwrap();
            assert_eq!(e.step, 199);
            e.mean_return += 1.0;
            e.encode_to_vec()
        })
    });
    let (code, out, err) = replay(&d, &bad, &[]);
    assert_eq!(code, Some(3), "{out}{err}");
    assert!(
        err.contains("diverged at step 199: evaluation (/rsvac/eval) mean_return"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    // A prefix that ends before it does not reach it.
    let (code, out, err) = replay(&d, &bad, &["--until", "150"]);
    assert_eq!(code, Some(0), "{out}{err}");
}

/// Decodes every message with the `mcap` crate and the FileDescriptorSet in
/// each schema record alone, as Rerun's or Foxglove's importers do.
#[test]
fn every_channel_decodes_from_the_descriptors_stored_in_the_file() {
    use prost_reflect::{DescriptorPool, DynamicMessage};
    let d = Dir::new();
    let path = d.record("run.mcap", &[]);
    let bytes = std::fs::read(path).unwrap();
    let mut counts = std::collections::BTreeMap::<String, usize>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        assert_eq!(schema.encoding, "protobuf");
        assert_eq!(m.channel.message_encoding, "protobuf");
        let pool = DescriptorPool::decode(schema.data.as_ref()).expect("a FileDescriptorSet");
        let desc = pool
            .get_message_by_name(&schema.name)
            .expect("the schema names a message of its set");
        let msg = DynamicMessage::decode(desc, m.data.as_ref()).expect("the message decodes");
        if m.channel.topic == "/rsvac/env/transition" {
            let obs = msg.get_field_by_name("obs").unwrap();
            assert_eq!(obs.as_list().unwrap().len(), 2);
        }
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
    }
    let want = [
        ("/rsvac/run", 1),
        ("/rsvac/host", 2),
        ("/rsvac/env/transition", 300),
        ("/rsvac/model/rollout", 200),
        ("/rsvac/train/metrics", 200),
        ("/rsvac/model/field", 3),
        ("/rsvac/eval", 3),
        ("/rsvac/checkpoint", 3),
        ("/rsvac/run/end", 1),
    ];
    for (topic, n) in want {
        assert_eq!(counts.get(topic).copied(), Some(n), "{topic}: {counts:?}");
    }
    assert!(counts["/rsvac/env/episode"] > 0);
    // The config is also a metadata record, and the weights an attachment.
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(summary.metadata_indexes[0].name, "rsvac.config");
    assert!(summary.attachment_indexes[0].name.ends_with(".safetensors"));
}

fn one_line_error(args: &[&str], dir: &Path, code: i32, needle: &str) {
    let o = rsvac(args, dir);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(code), "{args:?}: {out}{err}");
    assert!(err.starts_with("rsvac: ") || code == 2, "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    if code != 2 {
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    }
    assert!(
        err.contains(needle),
        "{args:?}: expected {needle:?} in {err}"
    );
}

#[test]
fn bad_input_gets_one_clear_line_and_a_nonzero_exit() {
    let d = Dir::new();
    let r = d.root();
    one_line_error(&["record", "--beta", "0"], r, 1, "beta must be non-zero");
    one_line_error(&["record", "--env", "moon"], r, 1, "valid: stochastic2d");
    // An unknown agent is a usage error that lists the valid ones.
    one_line_error(
        &["record", "--agent", "dqn"],
        r,
        2,
        "[possible values: rsvac-sac, rsvac-td3, td3, sac, mvpi-td3, exptd-td3, mg]",
    );
    one_line_error(
        &["record", "--set", "agent=dqn"],
        r,
        1,
        "unknown variant `dqn`, expected one of `rsvac-sac`, `rsvac-td3`, `td3`, `sac`",
    );
    one_line_error(
        &[
            "record",
            "--agent",
            "td3",
            "--set",
            "dual_beta.enabled=true",
        ],
        r,
        1,
        "dual_beta.enabled is an option of rsVAC's models; agent td3 learns no model",
    );
    one_line_error(
        &["record", "--set", "sac.lr=nan"],
        r,
        1,
        "sac.lr must be a finite number",
    );
    one_line_error(
        &["record", "--steps", "0"],
        r,
        1,
        "--steps must be at least 1",
    );
    one_line_error(
        &["record", "--steps", "-5"],
        r,
        1,
        "--steps must be at least 1",
    );
    one_line_error(
        &["record", "--set", "sac.lrr=1"],
        r,
        1,
        "no such config field",
    );
    one_line_error(
        &["record", "--set", "schedule.kernels=fast"],
        r,
        1,
        "expected `portable` or `native`",
    );
    one_line_error(
        &[
            "record",
            "--set",
            "model.tilt.gradient=score_function",
            "--set",
            "model.tilt.samples=1",
        ],
        r,
        1,
        "model.tilt.samples must be at least 2",
    );
    one_line_error(
        &[
            "record",
            "--set",
            "model.next_state.draw=resampled",
            "--set",
            "model.next_state.candidates=1",
        ],
        r,
        1,
        "model.next_state.candidates must be at least 2",
    );
    one_line_error(
        &["record", "--set", "model.trust_region.kl=-0.1"],
        r,
        1,
        "model.trust_region.kl must be a finite KL ≥ 0",
    );
    one_line_error(
        &[
            "record",
            "--set",
            "model.trust_region.kl=0.01",
            "--set",
            "model.trust_region.tau=0",
        ],
        r,
        1,
        "model.trust_region.tau must lie in (0, 1], got 0",
    );
    one_line_error(
        &[
            "record",
            "--set",
            "model.next_state.draw=real",
            "--set",
            "model.trust_region.kl=0.01",
        ],
        r,
        1,
        "model.trust_region acts on the learned dynamics, which model.next_state.draw = real does not train",
    );
    // A draw given a setting it does not have, and an old spelling.
    one_line_error(
        &["record", "--set", "model.next_state.proposal=mixture"],
        r,
        1,
        "proposal",
    );
    one_line_error(
        &["record", "--set", "model.resampled_q_d=8"],
        r,
        1,
        "model.resampled_q_d was replaced by model.next_state.draw",
    );
    one_line_error(
        &["record", "--set", "model.next_state.draw=exact"],
        r,
        1,
        "model.next_state.draw = exact needs diagnostics.known_reward=true",
    );
    one_line_error(
        &[
            "record",
            "--set",
            "model.next_state.draw=exact",
            "--set",
            "diagnostics.known_reward=true",
            "--set",
            "dual_beta.enabled=true",
        ],
        r,
        1,
        "model.next_state.draw = exact needs a fixed β",
    );
    if cfg!(feature = "mujoco") {
        one_line_error(
            &[
                "record",
                "--env",
                "half-cheetah",
                "--set",
                "diagnostics.known_reward=true",
            ],
            r,
            1,
            "has no known reward function",
        );
    }
    one_line_error(
        &["record", "--config", "missing.toml"],
        r,
        1,
        "cannot read config",
    );
    one_line_error(&["record", "--nope"], r, 2, "--nope");
    one_line_error(
        &["replay", "missing.mcap"],
        r,
        1,
        "cannot read missing.mcap",
    );
    std::fs::write(d.path("text.mcap"), "hello").unwrap();
    one_line_error(&["info", "text.mcap"], r, 1, "not an MCAP file");
    one_line_error(&["replay", "text.mcap"], r, 1, "not an MCAP file");

    // A foreign MCAP file: valid, but not written by rsvac.
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(d.path("foreign.mcap")).unwrap(),
    ))
    .unwrap();
    let ch = w
        .add_channel(0, "/camera", "raw", &Default::default())
        .unwrap();
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: ch,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        },
        b"x",
    )
    .unwrap();
    w.finish().unwrap();
    drop(w);
    one_line_error(&["replay", "foreign.mcap"], r, 1, "not an rsvac recording");

    // A truncated recording: info reads it, replay refuses in one line.
    let full = std::fs::read(d.record("run.mcap", &[])).unwrap();
    std::fs::write(d.path("cut.mcap"), &full[..full.len() * 2 / 3]).unwrap();
    one_line_error(&["replay", "cut.mcap"], r, 1, "is truncated after step");
    let o = rsvac(&["info", "cut.mcap"], r);
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("TRUNCATED after step"), "{out}");
}

#[test]
fn a_run_killed_with_sigkill_leaves_a_file_info_reads() {
    let d = Dir::new();
    let mut child = Command::new(env!("CARGO_BIN_EXE_rsvac"))
        .args([
            "record",
            "--config",
            "tiny.toml",
            "--steps",
            "200000",
            "--out",
            "killed.mcap",
            "-q",
        ])
        .current_dir(d.root())
        .spawn()
        .unwrap();
    // Wait until a few chunks are on disk (flushes every ≤ 50 steps).
    let path = d.path("killed.mcap");
    let start = std::time::Instant::now();
    while std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0) < 200_000 {
        assert!(
            start.elapsed().as_secs() < 120,
            "the run wrote nothing in 2 minutes"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let o = rsvac(&["info", "killed.mcap"], d.root());
    let (out, err) = text(&o);
    assert!(o.status.success(), "{err}");
    assert!(out.contains("TRUNCATED after step"), "{out}");
    let n: usize = out
        .lines()
        .find(|l| l.trim_start().starts_with("/rsvac/env/transition"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|n| n.parse().ok())
        .unwrap();
    assert!(n >= 100, "{out}");
}

#[test]
fn offline_retraining_writes_a_recording_that_names_its_source() {
    let d = Dir::new();
    d.record("run.mcap", &[]);
    let o = rsvac(
        &[
            "replay", "run.mcap", "--beta", "2", "--out", "off.mcap", "-q",
        ],
        d.root(),
    );
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert!(out.contains("retrained offline: 300 steps"), "{out}");
    let o = rsvac(&["info", "off.mcap"], d.root());
    let (out, _) = text(&o);
    let sha = {
        use sha2::Digest as _;
        hex::encode(sha2::Sha256::digest(
            std::fs::read(d.path("run.mcap")).unwrap(),
        ))
    };
    assert!(out.contains(&format!("sha256 {sha}")), "{out}");
    assert!(out.contains("overrides:  beta=2.0"), "{out}");
    assert!(out.contains("beta 2,"), "{out}");
    // The offline run learnt from the recorded transitions: they are identical.
    let a = rsvac::recording::Recording::open(&d.path("run.mcap")).unwrap();
    let b = rsvac::recording::Recording::open(&d.path("off.mcap")).unwrap();
    assert_eq!(a.transitions().unwrap(), b.transitions().unwrap());
    // ...and the offline recording itself replays.
    let o = rsvac(&["replay", "off.mcap", "-q"], d.root());
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
}

#[test]
fn print_config_round_trips_as_a_config_file() {
    let d = Dir::new();
    let o = rsvac(
        &[
            "record",
            "--print-config",
            "--beta",
            "-3",
            "--set",
            "sac.alpha=0.1",
        ],
        d.root(),
    );
    let (out, _) = text(&o);
    assert!(o.status.success());
    let c = rsvac::config::Config::from_toml(&out).unwrap();
    assert_eq!((c.beta, c.sac.alpha), (-3.0, 0.1));
}

/// `model.log_ratio=dynamics` keeps only the dynamics' −β log q_d/p_d.
/// Both runs agree until q_φ first leaves p_θ (r̂ = r while q = p); in that
/// rollout batch they sample the same rewards, and the one-term r̂ differs
/// from both r and the two-term r̂.
#[test]
fn the_reward_log_ratio_term_can_be_left_out() {
    let d = Dir::new();
    let rollouts = |name: &str, extra: &[&str]| {
        rollout_batches(&rsvac::recording::Recording::open(&d.record(name, extra)).unwrap())
    };
    let both = rollouts("both.mcap", &["--set", "model.log_ratio=all"]);
    let dynamics = rollouts("dyn.mcap", &["--set", "model.log_ratio=dynamics"]);
    let i = both
        .iter()
        .position(|b| b.augmented_reward != b.reward)
        .expect("q_φ leaves p_θ");
    assert!(i > 0, "the first batch has q = p, so r̂ = r");
    for j in 0..i {
        assert_eq!(both[j], dynamics[j], "batch {j}: r̂ = r in both");
    }
    let (b, d) = (&both[i], &dynamics[i]);
    assert_eq!(b.reward, d.reward);
    assert_ne!(d.augmented_reward, d.reward);
    assert_ne!(d.augmented_reward, b.augmented_reward);
}

/// `model.log_ratio_estimate`: with `sample` each transition's term
/// (r − r̂)/β is its own log q_d/p_d, negative for some draws; with `kl` it is
/// the closed-form KL(q_d ‖ p_d) of its (s, a), never negative and not one
/// number for the batch; with `batch_mean` one number per rollout batch.
/// The batch-mean run replays bit for bit.
#[test]
fn the_log_ratio_is_estimated_per_draw_in_closed_form_or_per_batch() {
    let d = Dir::new();
    for estimate in ["sample", "kl", "batch_mean"] {
        let name = format!("{estimate}.mcap");
        let set = format!("model.log_ratio_estimate={estimate}");
        let path = d.record(
            &name,
            &[
                "--beta",
                "2",
                "--set",
                "model.log_ratio=dynamics",
                "--set",
                &set,
            ],
        );
        let (mut batches, mut negative, mut spread) = (0, false, 0.0f32);
        for b in rollout_batches(&rsvac::recording::Recording::open(&path).unwrap()) {
            let terms: Vec<f32> = (0..b.n as usize)
                .map(|i| (b.reward[i] - b.augmented_reward[i]) / 2.0)
                .collect();
            if terms.iter().all(|t| *t == 0.0) {
                continue; // q_φ = p_θ still
            }
            batches += 1;
            negative |= terms.iter().any(|t| *t < -1e-6);
            let (lo, hi) = terms
                .iter()
                .fold((f32::MAX, f32::MIN), |(lo, hi), t| (lo.min(*t), hi.max(*t)));
            spread = spread.max((hi - lo) / hi.abs().max(lo.abs()).max(1e-3));
        }
        assert!(
            batches >= 100,
            "{estimate}: {batches} batches with a log-ratio"
        );
        match estimate {
            "sample" => assert!(negative && spread > 0.5, "{estimate}: {negative} {spread}"),
            "kl" => assert!(!negative && spread > 0.1, "{estimate}: {negative} {spread}"),
            _ => assert!(spread < 1e-3, "{estimate}: spread {spread}"),
        }
    }
    let (code, out, err) = replay(&d, &d.path("batch_mean.mcap"), &[]);
    assert_eq!(code, Some(0), "{out}{err}");
    assert_eq!(out.trim(), "reproduced: 300 steps, 3 checkpoints identical");
}

/// The authors' 2D learner as options (box actions, exits on the next step,
/// the batch-mean log-ratio, the clipped target, the actor first) records
/// and replays bit for bit; its rollouts end exactly where they start
/// outside the square, whatever s' is, and its evaluation episodes end on a
/// step that starts outside.
#[test]
fn the_authors_2d_choices_record_and_replay() {
    let d = Dir::new();
    let sets = [
        "env.stochastic2d.action=box",
        "env.stochastic2d.exit=next_step",
        "model.log_ratio=dynamics",
        "model.log_ratio_estimate=batch_mean",
        "sac.target_clip=100",
        "sac.actor_first=true",
    ];
    let mut args = vec!["--beta", "-1"];
    for s in &sets {
        args.extend(["--set", s]);
    }
    let path = d.record("authors.mcap", &args);
    let rec = rsvac::recording::Recording::open(&path).unwrap();
    let (mut rows, mut outside) = (0, 0);
    for b in rollout_batches(&rec) {
        for i in 0..b.n as usize {
            let s = &b.obs[2 * i..2 * i + 2];
            let out = s[0].abs() > 7.0 || s[1].abs() > 7.0;
            assert_eq!(b.done[i], out, "row {i}: {s:?}");
            rows += 1;
            outside += out as usize;
        }
    }
    assert!(
        rows >= 200 * 128 && outside > 0,
        "{rows} rows, {outside} outside"
    );
    let mut ends = 0;
    for t in rec.transitions().unwrap() {
        let out = t.obs[0].abs() > 7.0 || t.obs[1].abs() > 7.0;
        assert_eq!(t.terminated, out, "{:?}", t.obs);
        assert!(t.action.iter().all(|a| a.abs() <= 1.0));
        ends += t.terminated as usize;
    }
    assert!(ends >= 5, "{ends} episodes ended");
    let (code, out, err) = replay(&d, &path, &[]);
    assert_eq!(code, Some(0), "{out}{err}");
    assert_eq!(out.trim(), "reproduced: 300 steps, 3 checkpoints identical");
}

/// `model.next_state.draw = exact`: the rollouts' moves come from the exact E-step's q*,
/// which at β = 2 pulls them down towards the bottom's payoff (the learned
/// q_φ starts as a copy of p_θ, which has no such pull), their log q*/p is
/// a KL estimate (≥ 0 on average), and the run replays bit for bit.
#[test]
fn the_exact_e_step_tilts_the_rollouts_and_replays() {
    let d = Dir::new();
    let path = record_tilted(&d, "exact.mcap", &["--set", "model.next_state.draw=exact"]);
    assert_tilted_down_and_replays(&d, &path);
}

/// `model.next_state.draw = resampled`: the rollouts' moves are resampled from p_θ's by
/// Theorem 2's tilt. At β = 2, with the environment's reward and V* in the
/// tilt (300 steps leave V_ψ nearly flat), it pulls them down towards the
/// bottom's payoff; their log q*/p_θ is a KL estimate (≥ 0 on average), and
/// the run replays bit for bit. The same with half the candidates from q_φ
/// (`model.next_state.proposal = mixture`), whose draws differ.
#[test]
fn the_resampled_e_step_tilts_the_rollouts_and_replays() {
    let d = Dir::new();
    let mut moves = Vec::new();
    for proposal in ["prior", "mixture"] {
        let name = format!("resampled-{proposal}.mcap");
        let proposal = format!("model.next_state.proposal={proposal}");
        let path = record_tilted(
            &d,
            &name,
            &[
                "--set",
                "model.next_state.draw=resampled",
                "--set",
                "model.next_state.candidates=32",
                "--set",
                &proposal,
                "--set",
                "diagnostics.exact_value=true",
            ],
        );
        assert_tilted_down_and_replays(&d, &path);
        let rec = rsvac::recording::Recording::open(&path).unwrap();
        let next: Vec<f32> = rec
            .all_events()
            .unwrap()
            .into_iter()
            .filter_map(|e| match e {
                rsvac::event::Event::Rollout(b) => Some(b.next_obs),
                _ => None,
            })
            .flatten()
            .collect();
        moves.push(next);
    }
    assert_eq!(moves[0].len(), moves[1].len());
    assert_ne!(moves[0], moves[1], "the mixture draws other candidates");
}

/// The exact optimum on a coarse grid: solved in a fraction of a second
/// (the default grid takes about 25 s), which the tilt's direction survives.
const COARSE_EXACT_GRID: [&str; 6] = [
    "--set",
    "diagnostics.exact_grid.nodes=41",
    "--set",
    "diagnostics.exact_grid.headings=24",
    "--set",
    "diagnostics.exact_grid.quadrature=5",
];

/// Records the tiny run at β = 2 with the environment's reward, Eq. 11's
/// log-ratio and the coarse exact grid, plus `extra`: the setting in which
/// a q* pulls the rollouts' moves towards the bottom.
fn record_tilted(d: &Dir, name: &str, extra: &[&str]) -> PathBuf {
    let common = [
        "--beta",
        "2",
        "--set",
        "diagnostics.known_reward=true",
        "--set",
        "model.log_ratio=all",
    ];
    d.record(name, &[&common[..], &COARSE_EXACT_GRID, extra].concat())
}

/// A β = 2 run of 300 steps whose rollouts' s' come from a q* (exact or
/// resampled, with the log-ratio): the moves' mean vertical noise
/// s' − s − a is below −0.1 (pulled down), the mean log q*/p above 0.1, and
/// the recording replays bit for bit.
fn assert_tilted_down_and_replays(d: &Dir, path: &Path) {
    let rec = rsvac::recording::Recording::open(path).unwrap();
    let (mut down, mut ratio, mut n) = (0.0f64, 0.0f64, 0usize);
    for e in rec.all_events().unwrap() {
        if let rsvac::event::Event::Rollout(b) = e {
            for i in 0..b.n as usize {
                // The move's noise: s' − s − a.
                down += (b.next_obs[2 * i + 1] - b.obs[2 * i + 1] - b.action[2 * i + 1]) as f64;
                ratio += ((b.reward[i] - b.augmented_reward[i]) / 2.0) as f64;
                n += 1;
            }
        }
    }
    assert!(n >= 200 * 128, "{n} rollouts");
    let (down, ratio) = (down / n as f64, ratio / n as f64);
    assert!(down < -0.1, "mean vertical noise of the moves {down}");
    assert!(ratio > 0.1, "mean log q*/p {ratio}");
    let name = path.file_name().unwrap().to_str().unwrap();
    let o = rsvac(&["replay", name, "-q"], d.root());
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert_eq!(out.trim(), "reproduced: 300 steps, 3 checkpoints identical");
}

/// The E-step on its own thread, while the rollouts read the models it steps:
/// the same bits as one thread, with and without the log-ratio terms (which
/// make the rollouts read the priors as well), and with the resampled E-step
/// (whose rollouts read p_θ and V_ψ, which the other thread steps).
#[test]
fn the_parallel_e_step_gives_the_same_bits_as_the_sequential_one() {
    let d = Dir::new();
    for (log_ratio, lr) in [
        ("false", "model.log_ratio=none"),
        ("true", "model.log_ratio=all"),
        (
            "resampled",
            "model.next_state={draw = \"resampled\", candidates = 8}",
        ),
    ] {
        let (par, seq) = (
            format!("par-{log_ratio}.mcap"),
            format!("seq-{log_ratio}.mcap"),
        );
        d.record(&par, &["--set", "schedule.parallel=true", "--set", lr]);
        d.record(&seq, &["--set", "schedule.parallel=false", "--set", lr]);
        let a = rsvac::recording::Recording::open(&d.path(&par)).unwrap();
        let b = rsvac::recording::Recording::open(&d.path(&seq)).unwrap();
        let body = |r: &rsvac::recording::Recording| -> Vec<(u64, Vec<u8>)> {
            r.messages
                .iter()
                .filter(|m| m.channel.deterministic && m.channel.topic != "/rsvac/run")
                .map(|m| (m.log_time, m.data.clone()))
                .collect()
        };
        let (x, y) = (body(&a), body(&b));
        assert!(x.len() > 700, "{}", x.len());
        assert_eq!(x.len(), y.len());
        let first = x.iter().zip(&y).position(|(p, q)| p != q);
        assert!(
            first.is_none(),
            "log ratio {log_ratio}: parallel and sequential runs differ from message {first:?} at step {}",
            x[first.unwrap_or(0)].0 / 1_000_000
        );
        // So replay may run either schedule, whatever the recording ran.
        for (file, flag) in [(&seq, None), (&par, Some("--sequential"))] {
            let (code, out, err) = replay(&d, &d.path(file), flag.as_slice());
            assert_eq!(code, Some(0), "{file} {flag:?}: {out}{err}");
        }
    }
}

/// `schedule.kernels=portable` runs gemm's AVX2+FMA kernels (where the CPU
/// has them), says so in the host record, and replays bit for bit. On a CPU
/// without AVX-512 gemm's own dispatch picks those kernels too, so there the
/// two choices give the same bits.
#[test]
fn portable_kernels_are_named_in_the_recording_and_replay() {
    let d = Dir::new();
    d.record("portable.mcap", &["--set", "schedule.kernels=portable"]);
    d.record("native.mcap", &["--set", "schedule.kernels=native"]);
    let o = rsvac(&["replay", "portable.mcap", "-q"], d.root());
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    assert_eq!(out.trim(), "reproduced: 300 steps, 3 checkpoints identical");
    let host = |name: &str| -> rsvac::pb::Host {
        let r = rsvac::recording::Recording::open(&d.path(name)).unwrap();
        r.host().unwrap().expect("the recording names its host")
    };
    let (p, n) = (host("portable.mcap"), host("native.mcap"));
    let fma = p.cpu_features.contains("avx2") && p.cpu_features.contains("fma");
    if p.arch == "x86_64" && fma {
        assert_eq!(p.gemm_kernels, "x86_64 avx2+fma");
    }
    if p.arch == "x86_64" {
        // CPUID leaf 1 always gives a family and model on x86-64.
        assert!(
            p.cpu.contains("family ") && p.cpu.contains(", model "),
            "{p:?}"
        );
    }
    let o = rsvac(&["info", "portable.mcap"], d.root());
    let (out, _) = text(&o);
    assert!(
        out.contains(&format!("kernels:    gemm {}", p.gemm_kernels)),
        "{out}"
    );
    assert!(
        p.cpu.is_empty() || out.contains(&format!("cpu:        {}", p.cpu)),
        "{out}"
    );
    if p.gemm_kernels == n.gemm_kernels {
        let body = |name: &str| -> Vec<Vec<u8>> {
            let r = rsvac::recording::Recording::open(&d.path(name)).unwrap();
            r.messages
                .iter()
                .filter(|m| m.channel.deterministic && m.channel.topic != "/rsvac/run")
                .map(|m| m.data.clone())
                .collect()
        };
        assert!(body("portable.mcap") == body("native.mcap"));
    }
}

#[test]
fn dual_beta_moves_beta_logs_it_every_update_and_replays() {
    let d = Dir::new();
    d.record(
        "dual.mcap",
        &[
            "--beta",
            "-2",
            "--set",
            "dual_beta.enabled=true",
            "--set",
            "dual_beta.epsilon=0.01",
            "--set",
            "dual_beta.lr=0.05",
        ],
    );
    let rec = rsvac::recording::Recording::open(&d.path("dual.mcap")).unwrap();
    let metrics: Vec<rsvac::pb::Metrics> = rec
        .events(rsvac::event::METRICS)
        .unwrap()
        .into_iter()
        .filter_map(|e| match e {
            rsvac::event::Event::Metrics(m) => Some(m),
            _ => None,
        })
        .collect();
    // Every update's metrics carry V_ψ's loss, filled in after its step.
    assert!(metrics.iter().all(|m| m.value_loss > 0.0));
    let betas: Vec<f32> = metrics.iter().map(|m| m.beta).collect();
    assert_eq!(betas.len(), 200);
    assert!(betas.iter().all(|b| *b < 0.0), "the sign of β is kept");
    // The KL budget is tight, so |β| must grow to pull q back towards p.
    assert!(
        betas[199].abs() > betas[0].abs() * 1.5,
        "{} -> {}",
        betas[0],
        betas[199]
    );
    let o = rsvac(&["replay", "dual.mcap", "-q"], d.root());
    assert!(o.status.success(), "{:?}", text(&o));
    // `info --rewards` reads q_r at the β the run ended with, not the header's.
    let o = rsvac(&["info", "dual.mcap", "--rewards"], d.root());
    let (out, err) = text(&o);
    assert!(o.status.success(), "{out}{err}");
    let want = format!("at β = {} (dual β, from -2):", betas[199] as f64);
    assert!(out.contains(&want), "expected {want:?} in {out}");

    // The same dual step with TD3 as rsVAC's actor-critic, on real next
    // states (only q_r's KL is budgeted there).
    let args = [
        "--agent",
        "rsvac-td3",
        "--beta",
        "-2",
        "--set",
        "td3.hidden=[32, 32]",
        "--set",
        "model.next_state.draw=real",
        "--set",
        "dual_beta.enabled=true",
        "--set",
        "dual_beta.epsilon=0.001",
        "--set",
        "dual_beta.lr=0.05",
    ];
    d.record("dual-td3.mcap", &args);
    let rec = rsvac::recording::Recording::open(&d.path("dual-td3.mcap")).unwrap();
    let betas: Vec<f32> = rec
        .events(rsvac::event::METRICS)
        .unwrap()
        .into_iter()
        .filter_map(|e| match e {
            rsvac::event::Event::Metrics(m) => Some(m.beta),
            _ => None,
        })
        .collect();
    assert_eq!(betas.len(), 200);
    assert!(betas.iter().all(|b| *b < 0.0));
    assert!(
        betas[199].abs() > betas[0].abs() * 1.5,
        "{} -> {}",
        betas[0],
        betas[199]
    );
    let o = rsvac(&["replay", "dual-td3.mcap", "-q"], d.root());
    assert!(o.status.success(), "{:?}", text(&o));
}

/// TD3, SAC and the risk-sensitive baselines on TD3 (MVPI, expTD) run in
/// the same loop as rsVAC: each records every transition, its own metrics
/// (the TD3s no α or entropy; the baselines their risk parameter) and no
/// model channels, replays bit for bit, and retrains offline from its
/// recording with another seed.
#[test]
fn the_model_free_agents_record_replay_and_retrain_offline() {
    use rsvac::event as ev;
    let d = Dir::new();
    for agent in ["td3", "sac", "mvpi-td3", "exptd-td3"] {
        let on_td3 = agent.contains("td3");
        let name = format!("{agent}.mcap");
        let small = ["--set", "td3.hidden=[32, 32]", "--set", "td3.batch_size=64"];
        let mut extra = vec!["--agent", agent];
        extra.extend(small);
        let path = d.record(&name, &extra);
        let rec = rsvac::recording::Recording::open(&path).unwrap();
        assert_eq!(rec.header.agent, agent);
        assert_eq!(rec.count(ev::TRANSITION), 300, "{agent}");
        assert_eq!(rec.count(ev::ROLLOUT), 0, "{agent}");
        assert_eq!(rec.count(ev::FIELD), 0, "{agent}");
        assert_eq!(rec.count(ev::EVAL), 3, "{agent}");
        let metrics = metrics_of(&rec);
        assert_eq!(
            metrics.len(),
            200,
            "{agent}: one per step after the warm-up"
        );
        assert_eq!(metrics.last().unwrap().update, 200);
        for m in &metrics {
            assert!(
                m.critic_loss.is_finite() && m.critic_loss > 0.0,
                "{agent}: {m:?}"
            );
            assert_eq!(m.prior_dynamics_nll, 0.0, "{agent}: no model");
            assert_eq!(m.value_loss, 0.0, "{agent}: no V_ψ");
            match on_td3 {
                true => assert_eq!((m.alpha, m.entropy), (0.0, 0.0)),
                false => assert!(m.alpha == 0.2 && m.entropy != 0.0, "{m:?}"),
            }
            // The risk parameter each acts with: MVPI's λ and its y, the
            // mean of the latest training rewards; expTD's β = 1/exptd.risk.
            match agent {
                "mvpi-td3" => assert!(m.risk == 0.2 && m.mvpi_y < 0.0, "{m:?}"),
                "exptd-td3" => assert!(m.risk == -0.1 && m.mvpi_y == 0.0, "{m:?}"),
                _ => assert_eq!((m.risk, m.mvpi_y, m.exptd_clipped), (0.0, 0.0, 0.0)),
            }
        }
        // TD3's actor steps on every second update only: its loss holds between.
        if on_td3 {
            assert_eq!(metrics[0].actor_loss, 0.0, "no actor step at update 1");
            for w in metrics.windows(2) {
                let (a, b) = (&w[0], &w[1]);
                if b.update % 2 == 1 {
                    assert_eq!(a.actor_loss, b.actor_loss, "update {}", b.update);
                }
            }
            assert!(
                metrics
                    .windows(2)
                    .any(|w| w[1].update % 2 == 0 && w[0].actor_loss != w[1].actor_loss)
            );
        }
        let (code, out, err) = replay(&d, &path, &[]);
        assert_eq!(code, Some(0), "{agent}: {out}{err}");
        assert_eq!(out.trim(), "reproduced: 300 steps, 3 checkpoints identical");
        let o = rsvac(&["info", &name], d.root());
        let (out, _) = text(&o);
        let risk = match agent {
            "mvpi-td3" => "λ 0.2, seed",
            "exptd-td3" => "β -0.1 (exptd.risk -10, exp(G/risk)), seed",
            _ => "beta -3, seed",
        };
        assert!(out.contains(&format!("agent {agent}, {risk}")), "{out}");
        let off = format!("{agent}-seed9.mcap");
        let o = rsvac(
            &["replay", &name, "--seed", "9", "--out", &off, "-q"],
            d.root(),
        );
        let (out, err) = text(&o);
        assert!(o.status.success(), "{agent}: {out}{err}");
        let b = rsvac::recording::Recording::open(&d.path(&off)).unwrap();
        assert_eq!(rec.transitions().unwrap(), b.transitions().unwrap());
        assert_ne!(
            rec.events(ev::CHECKPOINT).unwrap(),
            b.events(ev::CHECKPOINT).unwrap()
        );
        let (code, out, err) = replay(&d, &d.path(&off), &[]);
        assert_eq!(code, Some(0), "{agent} offline: {out}{err}");
    }
}

/// MVPI with λ = 0 is TD3 (r̂ = r − 0·r² + 0·yr = r bit for bit): every
/// transition, evaluation, checkpoint hash and TD3 metric of its recording
/// is the same as `--agent td3`'s with the same seed; what differs is the
/// header's agent and MVPI's own y. With λ = 1 the critics' targets move.
#[test]
fn mvpi_with_lambda_zero_is_td3_bit_for_bit() {
    use rsvac::recording::Recording;
    let d = Dir::new();
    fn with<'a>(agent: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
        let mut a = vec![
            "--agent",
            agent,
            "--set",
            "td3.hidden=[32, 32]",
            "--set",
            "td3.batch_size=64",
        ];
        a.extend_from_slice(extra);
        a
    }
    d.record("td3.mcap", &with("td3", &[]));
    d.record("mvpi0.mcap", &with("mvpi-td3", &["--set", "mvpi.lambda=0"]));
    d.record("mvpi1.mcap", &with("mvpi-td3", &["--set", "mvpi.lambda=1"]));
    let (a, b, c) = (
        Recording::open(&d.path("td3.mcap")).unwrap(),
        Recording::open(&d.path("mvpi0.mcap")).unwrap(),
        Recording::open(&d.path("mvpi1.mcap")).unwrap(),
    );
    let body = |r: &Recording| -> Vec<rsvac::recording::reader::RecordedMessage> {
        r.messages
            .iter()
            .filter(|m| m.channel.deterministic && m.channel != rsvac::event::HEADER)
            .cloned()
            .collect()
    };
    let (ma, mb) = (body(&a), body(&b));
    assert_eq!(ma.len(), mb.len());
    let mut metrics = 0;
    for (x, y) in ma.iter().zip(&mb) {
        assert_eq!(x.channel, y.channel);
        if x.channel == rsvac::event::METRICS {
            use prost::Message as _;
            let p = rsvac::pb::Metrics::decode(x.data.as_slice()).unwrap();
            let mut q = rsvac::pb::Metrics::decode(y.data.as_slice()).unwrap();
            assert_eq!(q.risk, 0.0);
            assert!(q.mvpi_y != 0.0, "y is the reward mean");
            q.mvpi_y = 0.0;
            assert_eq!(p, q, "update {}", p.update);
            metrics += 1;
        } else {
            assert_eq!(x.data, y.data, "{} at {}", x.channel.topic, x.log_time);
        }
    }
    assert_eq!(metrics, 200);
    // `rsvac diff` names the header and then MVPI's y as what differs.
    let o = rsvac(&["diff", "td3.mcap", "mvpi0.mcap"], d.root());
    let (out, _) = text(&o);
    assert_eq!(o.status.code(), Some(3), "{out}");
    assert!(out.contains("agent") && out.contains("mvpi_y"), "{out}");
    // λ = 1 trains on another reward: the same transitions until the first
    // update, other weights after it.
    let cp = |r: &Recording| r.events(rsvac::event::CHECKPOINT).unwrap();
    assert_eq!(
        a.transitions().unwrap()[..101],
        c.transitions().unwrap()[..101]
    );
    assert_ne!(cp(&a), cp(&c));
}

/// MG learns on-policy from whole episodes: one metrics message per update,
/// after every `mg.episodes_per_update` episodes, whose Gini deviation and
/// mean are those of the returns the recording's episodes report; it
/// replays bit for bit, and a warm-up is refused in one line.
#[test]
fn mg_updates_after_each_batch_of_episodes_on_their_returns() {
    use rsvac::event::{self as ev, Event};
    let d = Dir::new();
    let args = [
        "--agent",
        "mg",
        "--set",
        "schedule.start_steps=0",
        "--set",
        "mg.hidden=[32, 32]",
        "--set",
        "mg.episodes_per_update=2",
        "--set",
        "mg.minibatch=16",
        "--set",
        "mg.epochs=2",
        "--set",
        "env.max_episode_steps=40",
    ];
    let path = d.record("mg.mcap", &args);
    let rec = rsvac::recording::Recording::open(&path).unwrap();
    let returns: Vec<f64> = rec
        .events(ev::EPISODE)
        .unwrap()
        .into_iter()
        .filter_map(|e| match e {
            Event::Episode(e) => Some(e.episode_return),
            _ => None,
        })
        .collect();
    let metrics = metrics_of(&rec);
    assert!(returns.len() >= 4, "{} episodes", returns.len());
    assert_eq!(
        metrics.len(),
        returns.len() / 2,
        "one update per two episodes"
    );
    let mut last_update = 0;
    for (k, m) in metrics.iter().enumerate() {
        let batch = &returns[2 * k..2 * k + 2];
        let d_hat = (batch[0] - batch[1]).abs() / 4.0;
        let mean = (batch[0] + batch[1]) / 2.0;
        assert!(
            (m.mg_gini_deviation as f64 - d_hat).abs() < 1e-3 * d_hat.max(1.0),
            "update {k}: {} vs {d_hat}",
            m.mg_gini_deviation
        );
        assert!((m.mg_mean_return as f64 - mean).abs() < 1e-3 * mean.abs().max(1.0));
        assert_eq!(m.risk, 1.0, "λ's default");
        assert!(m.update > last_update && m.critic_loss.is_finite() && m.entropy.is_finite());
        last_update = m.update;
    }
    let (code, out, err) = replay(&d, &path, &[]);
    assert_eq!(code, Some(0), "{out}{err}");
    // Offline retraining would feed PPO another policy's actions: refused.
    let (code, out, err) = replay(&d, &path, &["--seed", "9"]);
    assert_eq!(code, Some(1), "{out}{err}");
    assert!(
        err.contains("on-policy") && err.trim().lines().count() == 1,
        "{err}"
    );
    let o = rsvac(&["info", "mg.mcap"], d.root());
    assert!(text(&o).0.contains("agent mg, λ 1, seed"), "{:?}", text(&o));
    let o = rsvac(
        &[
            "record",
            "--config",
            "tiny.toml",
            "--agent",
            "mg",
            "--out",
            "w.mcap",
            "-q",
        ],
        d.root(),
    );
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("schedule.start_steps must be 0"), "{err}");
}

/// Bad risk parameters of the baselines are one line and exit 1, before
/// anything runs: λ < 0, expTD's risk 0, a clamp past f32's range.
#[test]
fn the_baselines_refuse_bad_risk_parameters_in_one_line() {
    let d = Dir::new();
    for (agent, set, says) in [
        ("mvpi-td3", "mvpi.lambda=-0.5", "mvpi.lambda must be ≥ 0"),
        (
            "mvpi-td3",
            "mvpi.window=0",
            "mvpi.window must be at least 1",
        ),
        ("exptd-td3", "exptd.risk=0", "exptd.risk must not be 0"),
        ("exptd-td3", "exptd.max_exponent=100", "exptd.max_exponent"),
        ("exptd-td3", "exptd.convention=\"log\"", "exptd.convention"),
        ("mg", "mg.lambda=-1", "mg.lambda must be ≥ 0"),
        (
            "mg",
            "mg.episodes_per_update=1",
            "mg.episodes_per_update must be at least 2",
        ),
    ] {
        let o = rsvac(
            &[
                "record",
                "--config",
                "tiny.toml",
                "--agent",
                agent,
                "--set",
                set,
                "--out",
                "x.mcap",
                "-q",
            ],
            d.root(),
        );
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(1), "{set}: {out}{err}");
        assert_eq!(err.trim().lines().count(), 1, "{set}: {err}");
        assert!(err.contains(says), "{set}: {err}");
        assert!(!d.path("x.mcap").exists(), "{set}");
    }
}

/// rsVAC on TD3 with real next states (`model.next_state.draw = real`, the MuJoCo
/// default): every rollout is a recorded transition (s, a, s') with a reward
/// drawn from q_r, the dynamics models never move, and the run replays; with
/// the learned variational dynamics it draws its own s' and replays too.
#[test]
fn rsvac_td3_relabels_real_transitions_or_rolls_out_the_learned_dynamics() {
    use rsvac::event::{self as ev, Event};
    let d = Dir::new();
    let small = [
        "--agent",
        "rsvac-td3",
        "--set",
        "td3.hidden=[32, 32]",
        "--set",
        "td3.batch_size=64",
    ];
    let key = |s: &[f64], a: &[f32], s2: &[f64]| -> Vec<u32> {
        let f = |x: &f64| (*x as f32).to_bits();
        s.iter()
            .map(f)
            .chain(a.iter().map(|x| x.to_bits()))
            .chain(s2.iter().map(f))
            .collect()
    };
    for next_state in ["real", "gaussian"] {
        let mut args = small.to_vec();
        let set = format!("model.next_state.draw={next_state}");
        args.extend(["--set", &set]);
        let name = format!("{next_state}.mcap");
        let path = d.record(&name, &args);
        let rec = rsvac::recording::Recording::open(&path).unwrap();
        assert_eq!(rec.header.agent, "rsvac-td3");
        let seen: std::collections::HashSet<Vec<u32>> = rec
            .transitions()
            .unwrap()
            .iter()
            .map(|t| key(&t.obs, &t.action, &t.next_obs))
            .collect();
        let (mut rows, mut real_rows) = (0, 0);
        for e in rec.events(ev::ROLLOUT).unwrap() {
            let Event::Rollout(b) = e else { unreachable!() };
            for i in 0..b.n as usize {
                let s: Vec<f64> = b.obs[2 * i..2 * i + 2].iter().map(|x| *x as f64).collect();
                let s2: Vec<f64> = b.next_obs[2 * i..2 * i + 2]
                    .iter()
                    .map(|x| *x as f64)
                    .collect();
                let k = key(&s, &b.action[2 * i..2 * i + 2], &s2);
                rows += 1;
                real_rows += seen.contains(&k) as usize;
                // App. E.1: no log-ratio in r̂ by default.
                assert_eq!(b.reward[i], b.augmented_reward[i]);
            }
        }
        assert_eq!(rows, 200 * 128, "{next_state}");
        let hashes = |net: &str| -> Vec<String> {
            rec.events(ev::CHECKPOINT)
                .unwrap()
                .into_iter()
                .map(|e| match e {
                    Event::Checkpoint(c, _) => {
                        c.networks
                            .into_iter()
                            .find(|n| n.name == net)
                            .unwrap()
                            .sha256
                    }
                    _ => unreachable!(),
                })
                .collect()
        };
        match next_state {
            "real" => {
                assert_eq!(real_rows, rows, "every rollout is a real transition");
                for net in ["p_d", "q_d"] {
                    let h = hashes(net);
                    assert!(h.windows(2).all(|w| w[0] == w[1]), "{net} moved: {h:?}");
                }
                assert_ne!(hashes("q_r")[0], hashes("q_r")[2], "q_r trains");
                assert_eq!(rec.count(ev::FIELD), 0, "no dynamics, no field");
            }
            _ => {
                assert!(real_rows < rows / 100, "{real_rows} of {rows}");
                assert_ne!(hashes("q_d")[0], hashes("q_d")[2], "q_d trains");
                assert_eq!(rec.count(ev::FIELD), 3);
            }
        }
        let (code, out, err) = replay(&d, &path, &[]);
        assert_eq!(code, Some(0), "{next_state}: {out}{err}");
        assert_eq!(out.trim(), "reproduced: 300 steps, 3 checkpoints identical");
    }
}

/// `rsvac sweep` runs a 2 × 2 grid (two β, two seeds) as local processes into
/// recordings named after their cells, each complete and replaying bit for
/// bit; run again it runs nothing; a truncated cell (a killed job) is run
/// again and no other; `status` reads the states back; a bad spec is one
/// line and exit 1 before anything runs.
#[test]
fn a_local_sweep_runs_each_cell_once_and_reruns_only_a_truncated_one() {
    let d = Dir::new();
    let spec = r#"
name = "grid"
steps = 200
out = "sw"
[grid]
beta = [-3.0, 8.0]
seed = [0, 1]
[set]
"schedule.start_steps" = 100
"model.hidden" = [32, 32]
"sac.hidden" = [32, 32]
"eval.every" = 100
"eval.episodes" = 2
"#;
    std::fs::write(d.path("grid.toml"), spec).unwrap();
    let (out, _) = common::ok(&rsvac(
        &["sweep", "grid.toml", "-q", "--jobs", "2"],
        d.root(),
    ));
    assert!(
        out.contains("4 cells, 4 run now, 0 complete already, 0 not complete"),
        "{out}"
    );
    let cells = [
        "sw/grid/stochastic2d/rsvac-sac/beta=-3/seed=0.mcap",
        "sw/grid/stochastic2d/rsvac-sac/beta=-3/seed=1.mcap",
        "sw/grid/stochastic2d/rsvac-sac/beta=8/seed=0.mcap",
        "sw/grid/stochastic2d/rsvac-sac/beta=8/seed=1.mcap",
    ];
    for (i, c) in cells.iter().enumerate() {
        let rec = rsvac::recording::Recording::open(&d.path(c)).unwrap();
        assert!(rec.truncated.is_none(), "{c}");
        assert_eq!(rec.header.beta, [-3.0, -3.0, 8.0, 8.0][i], "{c}");
        assert_eq!(rec.header.seed, (i % 2) as u64, "{c}");
        assert_eq!(rec.header.total_steps, 200, "{c}");
    }
    let (code, out, err) = replay(&d, &d.path(cells[3]), &[]);
    assert_eq!(code, Some(0), "{out}{err}");
    let manifest = std::fs::read_to_string(d.path("sw/grid/manifest.toml")).unwrap();
    assert_eq!(
        manifest.matches("state = \"complete\"").count(),
        4,
        "{manifest}"
    );

    // Again: nothing to run, no file touched.
    let before = std::fs::metadata(d.path(cells[0]))
        .unwrap()
        .modified()
        .unwrap();
    let (out, _) = common::ok(&rsvac(&["sweep", "grid.toml", "-q"], d.root()));
    assert!(out.contains("0 run now, 4 complete already"), "{out}");
    let after = std::fs::metadata(d.path(cells[0]))
        .unwrap()
        .modified()
        .unwrap();
    assert_eq!(before, after);

    // A killed job's file: cut short, it is truncated and resumed, alone. A
    // killed job writes no card (a card is written at the run's end), and a
    // cell with a card is done whatever its recording's state.
    let bytes = std::fs::read(d.path(cells[1])).unwrap();
    std::fs::write(d.path(cells[1]), &bytes[..bytes.len() / 2]).unwrap();
    let card = d.path("recordings/cards/grid/stochastic2d/rsvac-sac/beta=-3/seed=1.card");
    std::fs::remove_file(&card).unwrap();
    let (out, _) = common::ok(&rsvac(
        &["sweep", "status", "grid", "--out", "sw"],
        d.root(),
    ));
    assert!(
        out.contains("3 complete") && out.contains("1 truncated"),
        "{out}"
    );
    assert!(
        out.contains("truncated sw/grid/stochastic2d/rsvac-sac/beta=-3/seed=1.mcap"),
        "{out}"
    );
    // A figure of the partial sweep draws what exists and says what lacks.
    let (_, err) = common::ok(&rsvac(
        &["figure", "exits", "sw/grid", "--out", "fig/partial", "-q"],
        d.root(),
    ));
    assert!(
        err.contains("sweep grid is partial: 3 of 4 cells complete, 0 not recorded yet (not drawn), 1 truncated"),
        "{err}"
    );
    let (out, _) = common::ok(&rsvac(&["sweep", "grid.toml", "-q"], d.root()));
    assert!(
        out.contains("1 run now, 3 complete already, 0 not complete"),
        "{out}"
    );
    // Finished from where it was cut, not started again (`record --resume`).
    let log = std::fs::read_to_string(d.path(cells[1]).with_extension("log")).unwrap();
    assert!(log.contains("resumed sw/grid/"), "{log}");
    let rec = rsvac::recording::Recording::open(&d.path(cells[1])).unwrap();
    assert!(rec.truncated.is_none());
    let (out, _) = common::ok(&rsvac(
        &["sweep", "status", "grid", "--out", "sw"],
        d.root(),
    ));
    assert!(out.contains("4 cells: 4 complete"), "{out}");

    // Fig. 5 from the sweep: one curve per β over its two seeds, each row
    // the mean of the two recordings' evaluations.
    let (out, _) = common::ok(&rsvac(
        &["figure", "exits", "sw/grid", "--out", "fig/exits", "-q"],
        d.root(),
    ));
    assert!(out.contains("drew 2 curves from 4 recordings"), "{out}");
    let csv = std::fs::read_to_string(d.path("fig/exits.csv")).unwrap();
    let evals = |c: &str| evals_of(&rsvac::recording::Recording::open(&d.path(c)).unwrap());
    let (a, b) = (evals(cells[2]), evals(cells[3]));
    assert_eq!(a.len(), 2);
    for (x, y) in a.iter().zip(&b) {
        let low = 100.0 * (x.low + y.low) / 2.0;
        let row = format!(
            "stochastic2d,rsvac-sac,8,false,\"rsvac-sac β=8\",{},2,{low},",
            x.step + 1
        );
        assert!(
            csv.lines().any(|l| l.starts_with(&row)),
            "{row} not in\n{csv}"
        );
    }
    assert_eq!(csv.lines().count(), 1 + 4, "{csv}");
    assert!(
        std::fs::read_to_string(d.path("fig/exits.svg"))
            .unwrap()
            .contains("rsvac-sac β=-3 (2 seeds)")
    );
    // The same numbers in the .rrd: three series (mean, mean ± std) per
    // region and cell, one row per evaluation.
    let rrd = rsvac::view::rrd::summarise(&d.path("fig/exits.rrd")).unwrap();
    for region in rsvac::figure::EXITS {
        for s in ["mean", "upper", "lower"] {
            for beta in ["-3", "8"] {
                let e = format!("/figure/stochastic2d/rsvac-sac/risk_{beta}/exits/{region}/{s}");
                assert_eq!(rrd.rows(&e), 2, "{e} in {:?}", rrd.entities.keys());
            }
        }
    }

    // Fig. 4 from the sweep: each β's panel draws the last evaluation's
    // episodes, the first of each seed before the second, each state as
    // recorded.
    let (out, _) = common::ok(&rsvac(
        &[
            "figure",
            "paths",
            "sw/grid",
            "--out",
            "fig/paths",
            "--paths-per-panel",
            "3",
        ],
        d.root(),
    ));
    assert!(out.contains("drew 2 panels from 4 recordings"), "{out}");
    let csv = std::fs::read_to_string(d.path("fig/paths.csv")).unwrap();
    let last = |c: &str| {
        evals_of(&rsvac::recording::Recording::open(&d.path(c)).unwrap())
            .pop()
            .unwrap()
    };
    let (s0, s1) = (last(cells[2]), last(cells[3]));
    for (seed, k, e) in [(0, 0, &s0), (1, 0, &s1), (0, 1, &s0)] {
        let p = &e.paths[k];
        for (t, o) in p.obs.chunks_exact(2).enumerate() {
            let row = format!(
                ",{seed},{},{k},{},{t},{},{}\n",
                e.step + 1,
                match p.truncated {
                    true => "timeout",
                    false =>
                        ["timeout", "low", "medium", "high", "wall", "top"][p.exit_region as usize],
                },
                o[0] as f64,
                o[1] as f64
            );
            assert!(
                csv.contains(&format!("\"rsvac-sac β=8\"{row}")),
                "{row} not in the CSV"
            );
        }
    }
    let drawn_of_8 = csv.lines().filter(|l| l.contains("β=8")).count();
    let want: usize = [&s0.paths[0], &s1.paths[0], &s0.paths[1]]
        .iter()
        .map(|p| p.obs.len() / 2)
        .sum();
    assert_eq!(drawn_of_8, want);
    let rrd = rsvac::view::rrd::summarise(&d.path("fig/paths.rrd")).unwrap();
    assert_eq!(
        rrd.entities["/figure/stochastic2d/rsvac-sac/risk_8/paths"].static_rows,
        1
    );

    // --dry-run lists every command and runs nothing.
    let (out, _) = common::ok(&rsvac(&["sweep", "grid.toml", "--dry-run"], d.root()));
    assert_eq!(out.lines().count(), 4, "{out}");
    assert!(
        out.lines()
            .all(|l| l.starts_with("complete   rsvac record --set steps=200")),
        "{out}"
    );

    // The spec changed since: the cells made with the old settings are
    // stale, kept and not run over, each named with what differs (the card
    // first, as it decides a cell's state).
    std::fs::write(
        d.path("grid.toml"),
        spec.replace("\"eval.episodes\" = 2", "\"eval.episodes\" = 3"),
    )
    .unwrap();
    let o = rsvac(&["sweep", "grid.toml", "-q"], d.root());
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}{err}");
    assert!(
        out.contains("0 run now, 0 complete already, 4 not complete"),
        "{out}"
    );
    assert_eq!(
        err.matches("stale: its card recordings/cards/grid/stochastic2d/rsvac-sac/")
            .count(),
        4,
        "{err}"
    );
    assert_eq!(
        err.matches("with other settings (eval.episodes = 2 recorded, 3 in the spec)")
            .count(),
        4,
        "{err}"
    );
    assert_eq!(
        std::fs::metadata(d.path(cells[0]))
            .unwrap()
            .modified()
            .unwrap(),
        after
    );

    // Bad specs: one line, exit 1, no directory made.
    for (spec, says) in [
        (
            "name = \"b\"\nsteps = 10\nout = \"bad\"\n[grid]\nbeta = [0.0]\n",
            "beta",
        ),
        (
            "name = \"b\"\nsteps = 10\nout = \"bad\"\n[grid]\n",
            "the grid is empty",
        ),
        (
            "name = \"b\"\nsteps = 10\nout = \"bad\"\nnope = 1\n[grid]\nseed = [1]\n",
            "nope",
        ),
        (
            "name = \"b\"\nsteps = 10\nout = \"bad\"\n[grid]\n\"sac.nope\" = [1]\n",
            "sac.nope",
        ),
    ] {
        std::fs::write(d.path("bad.toml"), spec).unwrap();
        let o = rsvac(&["sweep", "bad.toml"], d.root());
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(1), "{spec}: {out}{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains(says), "{spec}: {err}");
        assert!(!d.path("bad").exists(), "{spec}");
    }
}

/// Whether a Slurm cluster is reachable (`SLURM_CONF` set, `sinfo` answers).
/// With `RSVAC_TEST_SLURM=require` (as `.ci/run` sets it, after
/// `scripts/slurm-local up`) a missing one fails the test; else the test
/// says it is skipped.
fn slurm_here() -> bool {
    let required = std::env::var("RSVAC_TEST_SLURM").is_ok_and(|v| v == "require");
    let answers = std::env::var_os("SLURM_CONF").is_some()
        && Command::new("sinfo")
            .arg("--noheader")
            .output()
            .is_ok_and(|o| o.status.success());
    if !answers {
        assert!(
            !required,
            "RSVAC_TEST_SLURM=require, but no Slurm answers: `eval \"$(scripts/slurm-local up)\"` starts one"
        );
        eprintln!(
            "skipped: no Slurm cluster (`eval \"$(scripts/slurm-local up)\"` starts a one-node one)"
        );
    }
    answers
}

/// The 2 × 2 sweep through a real slurmctld and slurmd (`sbatch` job array):
/// every recording complete and replaying; submitted again, nothing is; a
/// truncated cell is resubmitted alone; the figures draw from it; and the
/// local backend's recordings of the same sweep are the same on every
/// deterministic channel.
#[test]
fn a_slurm_sweep_runs_the_cells_the_local_one_does_to_the_same_recordings() {
    if !slurm_here() {
        return;
    }
    let d = Dir::new();
    let spec = |out: &str| {
        format!(
            r#"
name = "grid"
steps = 200
out = "{out}"
cards = "{out}-cards"
[grid]
beta = [-3.0, 8.0]
seed = [0, 1]
[set]
"schedule.start_steps" = 100
"schedule.parallel" = false
"model.hidden" = [32, 32]
"sac.hidden" = [32, 32]
"eval.every" = 100
"eval.episodes" = 2
[slurm]
time = "00:10:00"
mem = "1G"
"#
        )
    };
    // Each backend its own cards: with one place for both, the local sweep
    // would count the Slurm one's cells as done and record nothing.
    std::fs::write(d.path("slurm.toml"), spec("sl")).unwrap();
    std::fs::write(d.path("local.toml"), spec("lo")).unwrap();
    let cells = [
        "grid/stochastic2d/rsvac-sac/beta=-3/seed=0.mcap",
        "grid/stochastic2d/rsvac-sac/beta=-3/seed=1.mcap",
        "grid/stochastic2d/rsvac-sac/beta=8/seed=0.mcap",
        "grid/stochastic2d/rsvac-sac/beta=8/seed=1.mcap",
    ];
    let status = |args: &[&str]| common::ok(&rsvac(args, d.root())).0;
    let wait = || status(&["sweep", "status", "grid", "--out", "sl", "--wait"]);

    // --dry-run prints the job array and submits nothing.
    let (script, _) = common::ok(&rsvac(
        &["sweep", "slurm.toml", "--backend", "slurm", "--dry-run"],
        d.root(),
    ));
    assert!(script.starts_with("#!/bin/bash\n"), "{script}");
    assert!(script.contains("#SBATCH --array=0-3\n"), "{script}");
    assert!(script.contains("#SBATCH --cpus-per-task=1\n"), "{script}");
    assert!(!d.path("sl").exists());

    let (out, _) = common::ok(&rsvac(
        &["sweep", "slurm.toml", "--backend", "slurm"],
        d.root(),
    ));
    assert!(out.contains("4 cells, 4 submitted as Slurm job"), "{out}");
    let out = wait();
    assert!(out.contains("4 cells: 4 complete"), "{out}");
    for c in cells {
        let path = d.path(&format!("sl/{c}"));
        let rec = rsvac::recording::Recording::open(&path).unwrap();
        assert!(rec.truncated.is_none(), "{c}");
        let (code, out, err) = replay(&d, &path, &[]);
        assert_eq!(code, Some(0), "{c}: {out}{err}");
    }

    // Again: nothing is submitted.
    let (out, _) = common::ok(&rsvac(
        &["sweep", "slurm.toml", "--backend", "slurm"],
        d.root(),
    ));
    assert!(
        out.contains("4 cells, nothing submitted: 4 complete, 0 queued or running"),
        "{out}"
    );
    assert!(!d.path("sl/grid/slurm/array-2.sbatch").exists());

    // A pre-empted task's file: cut short, only its cell is resubmitted. A
    // pre-empted task writes no card (a card is written at the run's end).
    let victim = d.path(&format!("sl/{}", cells[2]));
    let bytes = std::fs::read(&victim).unwrap();
    std::fs::write(&victim, &bytes[..bytes.len() / 3]).unwrap();
    let card = d.path(&format!("sl-cards/{}", cells[2].replace(".mcap", ".card")));
    std::fs::remove_file(&card).unwrap();
    let (out, _) = common::ok(&rsvac(
        &["sweep", "slurm.toml", "--backend", "slurm"],
        d.root(),
    ));
    assert!(
        out.contains("1 submitted as Slurm job") && out.contains("3 complete already"),
        "{out}"
    );
    let script = std::fs::read_to_string(d.path("sl/grid/slurm/array-2.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-0\n"), "{script}");
    assert!(
        script.contains(&format!("out=sl/{};", cells[2])),
        "{script}"
    );
    assert!(wait().contains("4 cells: 4 complete"));

    // The local backend: the same recordings on the deterministic channels.
    common::ok(&rsvac(&["sweep", "local.toml", "-q"], d.root()));
    for c in cells {
        let (out, _) = common::ok(&rsvac(
            &["diff", &format!("sl/{c}"), &format!("lo/{c}")],
            d.root(),
        ));
        assert!(out.starts_with("no difference:"), "{c}: {out}");
    }

    // The figures from the Slurm sweep's recordings.
    let (out, _) = common::ok(&rsvac(
        &["figure", "exits", "sl/grid", "--out", "fig/exits", "-q"],
        d.root(),
    ));
    assert!(out.contains("drew 2 curves from 4 recordings"), "{out}");
    let (out, _) = common::ok(&rsvac(
        &["figure", "paths", "sl/grid", "--out", "fig/paths", "-q"],
        d.root(),
    ));
    assert!(out.contains("drew 2 panels from 4 recordings"), "{out}");
}

/// A cell longer than its Slurm time limit (`time = "00:02:00"`,
/// `requeue_before = 60`: Slurm sends its shell USR1 60–90 s before the limit,
/// the shell requeues its task, rsvac ends with a snapshot of its last
/// step) finishes across several tasks, each going on from the snapshot the
/// one before took, into the recording an uninterrupted local `record`
/// makes. The run is sized from two short calibration runs to about 130 s of
/// processor time here, so that any machine's first task is warned before
/// the run is done; the local run is recorded while Slurm runs the cell.
#[test]
fn a_slurm_cell_longer_than_its_time_limit_finishes_across_requeued_tasks() {
    if !slurm_here() {
        return;
    }
    let d = Dir::new();
    let mut set = vec![
        ("schedule.start_steps", "100".to_string()),
        ("schedule.parallel", "false".to_string()),
        ("model.hidden", "[32, 32]".to_string()),
        ("sac.hidden", "[32, 32]".to_string()),
        ("eval.every", "5000".to_string()),
        ("eval.episodes", "2".to_string()),
        ("recording.checkpoint_every", "1000".to_string()),
        ("recording.snapshot_every", "5000".to_string()),
        ("recording.flush_min_steps", "20".to_string()),
        ("recording.flush_max_steps", "50".to_string()),
    ];
    let record = |steps: u64, out: &str, set: &[(&str, String)]| -> Vec<String> {
        let mut args: Vec<String> = ["record", "--out", out, "-q", "--steps"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        args.push(steps.to_string());
        for (k, v) in set {
            args.extend(["--set".to_string(), format!("{k}={v}")]);
        }
        args
    };
    // The processor time a step takes here, from two runs' difference (so
    // that starting a process, the warm-up and the first steps, which cost
    // more, do not count), read from the runs' own resource usage: unlike
    // their wall time, it does not grow with what other tests run beside
    // them, so the cell takes at least its share of wall time however
    // busy the machine is then.
    let cpu = |n: u64| -> f64 {
        let args = record(n, &format!("calibration{n}.mcap"), &set);
        #[expect(
            clippy::zombie_processes,
            reason = "reaped by wait4 below, which also gives its resource usage"
        )]
        let child = Command::new(env!("CARGO_BIN_EXE_rsvac"))
            .args(&args)
            .current_dir(d.root())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let pid = child.id() as libc::pid_t;
        let mut status = 0;
        // SAFETY: rusage is plain data, all zeros a valid value.
        let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: waits for this test's own child, writing into the two
        // locals it is given.
        let waited = unsafe { libc::wait4(pid, &mut status, 0, &mut ru) };
        assert_eq!(waited, pid);
        assert!(libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0);
        let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        secs(ru.ru_utime) + secs(ru.ru_stime)
    };
    let per_step = ((cpu(10_000) - cpu(5000)) / 5000.0).max(1e-5);
    let steps = (((130.0 / per_step) as u64 / 5000) * 5000).clamp(20_000, 500_000);
    let table: String = set
        .iter()
        .map(|(k, v)| format!("\"{k}\" = {v}\n"))
        .collect();
    let spec = format!(
        "name = \"rq\"\nsteps = {steps}\nout = \"sl\"\ncards = \"sl-cards\"\n[grid]\nseed = [0]\n[set]\n{table}[slurm]\ntime = \"00:02:00\"\nrequeue_before = 60\nmem = \"1G\"\n"
    );
    std::fs::write(d.path("rq.toml"), spec).unwrap();
    let (out, _) = common::ok(&rsvac(
        &["sweep", "rq.toml", "--backend", "slurm"],
        d.root(),
    ));
    assert!(out.contains("1 cells, 1 submitted as Slurm job"), "{out}");
    set.push(("steps", steps.to_string()));
    let local_args = record(steps, "local.mcap", &[]);
    let root = d.root().to_path_buf();
    let local = std::thread::spawn(move || {
        let mut args = local_args;
        for (k, v) in &set {
            if *k != "steps" {
                args.extend(["--set".to_string(), format!("{k}={v}")]);
            }
        }
        let refs: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
        common::ok(&rsvac(&refs, &root));
    });
    let q = Command::new("squeue")
        .args(["--noheader", "--name=rsvac-rq", "--format=%i"])
        .output()
        .unwrap();
    // "J_[0]" while the array waits, "J_0" once its task runs.
    let listed = String::from_utf8_lossy(&q.stdout).trim().to_string();
    let job = listed.split('_').next().unwrap_or_default();
    assert!(!job.is_empty(), "squeue: {listed:?}");
    let task = format!("{job}_0");
    let (out, _) = common::ok(&rsvac(
        &["sweep", "status", "rq", "--out", "sl", "--wait"],
        d.root(),
    ));
    assert!(out.contains("1 cells: 1 complete"), "{out}");
    // A warning that raced the run's end requeued a task that finds the
    // recording complete and ends at once: wait for the job to leave the
    // queue, so that every task counted below has written its line.
    let gone = (0..300).any(|_| {
        let q = Command::new("squeue")
            .args(["--noheader", "--format=%i", "--jobs", job])
            .output()
            .unwrap();
        let listed = String::from_utf8_lossy(&q.stdout).trim().is_empty();
        if !listed {
            std::thread::sleep(std::time::Duration::from_secs(1));
        }
        listed
    });
    assert!(
        gone,
        "job {job} still queued 300 s after its cell completed"
    );
    let info = Command::new("scontrol")
        .args(["show", "job", &task])
        .output()
        .unwrap();
    let info = String::from_utf8_lossy(&info.stdout);
    let restarts: u32 = info
        .split_whitespace()
        .find_map(|w| w.strip_prefix("Restarts="))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{steps} steps, task {task:?}: {info}"));
    assert!(restarts >= 1, "{steps} steps, never requeued: {info}");
    let cell = "sl/rq/stochastic2d/rsvac-sac/seed=0";
    let log = std::fs::read_to_string(d.path(&format!("{cell}.log"))).unwrap();
    let resumed = log
        .matches(&format!(
            "resumed {cell}.mcap from its snapshot after step "
        ))
        .count();
    let tasks = log.matches("== task ").count();
    assert!(
        resumed >= 1 && tasks as u32 == restarts + 1,
        "{steps} steps, {restarts} restarts: {log}\n{info}"
    );
    local.join().unwrap();
    let (out, _) = common::ok(&rsvac(
        &["diff", &format!("{cell}.mcap"), "local.mcap"],
        d.root(),
    ));
    assert!(out.starts_with("no difference:"), "{out}");
    eprintln!("{steps} steps: {restarts} requeues, {resumed} resumes from a snapshot");
}

/// The fuzzing seeds and the inputs that once crashed a reader.
fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz")
}

/// Every input that once made a reader panic or abort (tests/fuzz/regressions.toml),
/// made again from its seeds and index, through `info`, `diff`, `view` and
/// `replay` with the fuzzer's 1 GiB ceiling on one allocation: an exit
/// code of 0, 1 or 3, and a failure in one line.
#[test]
fn inputs_that_once_crashed_a_reader_get_one_line() {
    let d = Dir::new();
    let list = std::fs::read_to_string(fuzz_dir().join("regressions.toml")).unwrap();
    let table: toml::Table = toml::from_str(&list).unwrap();
    let inputs = table["input"].as_array().unwrap();
    assert!(inputs.len() >= 3);
    for (n, inp) in inputs.iter().enumerate() {
        let seeds: Vec<String> = inp["seeds"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| fuzz_dir().join(s.as_str().unwrap()).display().to_string())
            .collect();
        let (seed, index) = (
            inp["seed"].as_integer().unwrap(),
            inp["index"].as_integer().unwrap(),
        );
        let out = format!("reg{n}");
        let mut args: Vec<String> = vec!["fuzz".into()];
        args.extend(seeds.iter().cloned());
        args.extend([
            "--seed".into(),
            seed.to_string(),
            "--emit".into(),
            index.to_string(),
            "--out".into(),
            out.clone(),
        ]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        common::ok(&rsvac(&args, d.root()));
        let file = format!("{out}/input-seed{seed}-input{index}.mcap");
        let bytes = std::fs::read(d.path(&file)).unwrap();
        use sha2::Digest as _;
        assert_eq!(
            hex::encode(sha2::Sha256::digest(&bytes)),
            inp["sha256"].as_str().unwrap(),
            "input {index}: the mutator makes other bytes now; re-emit the inputs and update tests/fuzz/regressions.toml"
        );
        let seed_file = &seeds[0];
        let rrd = format!("{out}/view.rrd");
        for cmd in [
            vec![
                "info",
                &file,
                "--evals",
                "--fields",
                "--metrics",
                "100",
                "--rewards",
            ],
            vec!["diff", &file, seed_file],
            vec!["view", &file, "--rrd", &rrd],
            vec!["replay", &file],
        ] {
            let o = Command::new(env!("CARGO_BIN_EXE_rsvac"))
                .args(&cmd)
                .current_dir(d.root())
                .env("RSVAC_ALLOC_LIMIT", (1u64 << 30).to_string())
                .output()
                .unwrap();
            let (stdout, err) = text(&o);
            let code = o.status.code();
            assert!(
                matches!(code, Some(0 | 1 | 3)),
                "{cmd:?} on input {index}: {:?}\n{stdout}{err}",
                o.status
            );
            if code == Some(1) {
                assert_eq!(err.trim().lines().count(), 1, "{cmd:?}: {err}");
                assert!(err.starts_with("rsvac: "), "{cmd:?}: {err}");
            }
        }
    }
}

/// A bounded fuzzing run (30 s, both cores) over the seeds finds no input
/// that panics, aborts, allocates over 1 GiB or hangs.
#[test]
fn a_bounded_fuzzing_run_finds_no_crash() {
    let d = Dir::new();
    let seeds = fuzz_dir().display().to_string();
    let (out, _) = common::ok(&rsvac(
        &[
            "fuzz",
            &seeds,
            "--seconds",
            "30",
            "--inputs",
            "100000000",
            "--jobs",
            "2",
            "--seed",
            "1",
            "--out",
            "found",
        ],
        d.root(),
    ));
    assert!(
        out.contains(": 0 panics, 0 crashes") && out.contains(", 0 hangs"),
        "{out}"
    );
}
