//! The Rerun side (issue 3): `.rrd` files from `record --rrd` and from `view`,
//! live streaming into a real gRPC receiver (the `rerun` CLI that
//! `scripts/setup` installs), the no-viewer fallback, and Rerun's own MCAP
//! importer on our recordings.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{ok, rsvac};
use rsvac::recording::Recording;
use rsvac::view::rrd::{RrdSummary, summarise};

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
episodes = 4
[recording]
field_every = 100
checkpoint_every = 100
rollout_every = 7
flush_min_steps = 20
flush_max_steps = 50
eval_paths = 3
"#;

/// The `rerun` CLI installed by `scripts/setup` (the README's test command runs it).
fn rerun_cli() -> PathBuf {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(".tools/bin/rerun");
    assert!(
        p.exists(),
        "{} is missing: run scripts/setup first (the README's test command does)",
        p.display()
    );
    p
}

fn tiny_dir() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("tiny.toml"), TINY).unwrap();
    d
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// What the MCAP recording says the .rrd must hold.
fn check_against_recording(s: &RrdSummary, mcap: &Path) {
    use rsvac::event;
    let rec = Recording::open(mcap).unwrap();
    let transitions = rec.count(event::TRANSITION);
    assert_eq!(transitions, 300);
    assert_eq!(
        s.rows("/world/agent"),
        transitions,
        "one point per env step"
    );
    assert_eq!(
        s.rows("/world/episode"),
        transitions,
        "one strip per env step"
    );
    assert_eq!(s.rows("/world/rollouts"), rec.count(event::ROLLOUT));
    assert!(rec.count(event::ROLLOUT) > 0);
    let fields = rec.count(event::FIELD);
    assert!(fields >= 2, "{fields} field events");
    assert_eq!(s.rows("/field/variational/arrows"), fields);
    assert_eq!(s.rows("/field/prior/arrows"), fields);
    let metrics = rec.count(event::METRICS);
    assert_eq!(metrics, 200, "one update per step after the warm-up");
    for series in [
        "/train/beta",
        "/train/kl/dynamics",
        "/train/alpha",
        "/train/loss/critic",
    ] {
        assert_eq!(s.rows(series), metrics, "{series}");
        assert!(
            s.entities[series]
                .components
                .contains_key("Scalars:scalars"),
            "{series}: {:?}",
            s.entities[series].components
        );
    }
    assert_eq!(s.rows("/env/episode_return"), rec.count(event::EPISODE));
    let evals = rec.count(event::EVAL);
    assert!(evals >= 2);
    assert_eq!(s.rows("/eval/return"), evals);
    assert_eq!(s.rows("/eval/exits/low"), evals);
    assert_eq!(
        s.rows("/world/eval"),
        evals,
        "one set of eval paths per evaluation"
    );
    // Field arrows carry origins, vectors and per-action colours (Fig. 7).
    let arrows = &s.entities["/field/variational/arrows"].components;
    for c in ["Arrows2D:origins", "Arrows2D:vectors", "Arrows2D:colors"] {
        assert!(arrows.contains_key(c), "{arrows:?}");
    }
    // The square and exit regions are static; the layout is a blueprint.
    assert!(s.entities["/world/regions"].static_rows >= 1);
    assert!(s.entities["/field/prior/square"].static_rows >= 1);
    assert!(
        s.blueprint_entities > 5,
        "{} blueprint entities",
        s.blueprint_entities
    );
    assert!(s.blueprint_activations >= 1);
}

#[test]
fn record_rrd_and_view_rrd_hold_the_same_entities_and_rows() {
    let d = tiny_dir();
    let (out, _) = ok(&rsvac(
        &[
            "record",
            "--config",
            "tiny.toml",
            "--out",
            "run.mcap",
            "--rrd",
            "live.rrd",
            "-q",
        ],
        d.path(),
    ));
    assert!(out.contains("rerun live.rrd"), "{out}");
    let live = summarise(&d.path().join("live.rrd")).unwrap();
    check_against_recording(&live, &d.path().join("run.mcap"));

    let (out, _) = ok(&rsvac(&["view", "run.mcap", "--rrd", "view.rrd"], d.path()));
    assert!(out.contains("view.rrd"), "{out}");
    let viewed = summarise(&d.path().join("view.rrd")).unwrap();
    check_against_recording(&viewed, &d.path().join("run.mcap"));
    assert_eq!(live.entities, viewed.entities, "live and view draw alike");
    assert_eq!(live.recording_ids, viewed.recording_ids);
    assert_eq!(live.recording_ids.len(), 1);
}

#[test]
fn view_draws_a_truncated_recording_up_to_its_last_chunk() {
    let d = tiny_dir();
    ok(&rsvac(
        &["record", "--config", "tiny.toml", "--out", "run.mcap", "-q"],
        d.path(),
    ));
    // Cut the file inside its data (the final weights sit at the end).
    let bytes = std::fs::read(d.path().join("run.mcap")).unwrap();
    let cut = d.path().join("cut.mcap");
    let n = (1..10)
        .rev()
        .find_map(|tenths| {
            std::fs::write(&cut, &bytes[..bytes.len() * tenths / 10]).unwrap();
            let n = Recording::open(&cut)
                .unwrap()
                .count(rsvac::event::TRANSITION);
            (n > 0 && n < 300).then_some(n)
        })
        .expect("some cut loses transitions");
    let o = rsvac(&["view", "cut.mcap", "--rrd", "cut.rrd"], d.path());
    let (_, err) = ok(&o);
    assert!(err.contains("truncated"), "{err}");
    let s = summarise(&d.path().join("cut.rrd")).unwrap();
    assert_eq!(s.rows("/world/agent"), n);
}

#[test]
fn view_of_a_shipped_dataset_draws_its_fields_and_evaluations() {
    let d = tempfile::tempdir().unwrap();
    let ds = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/stochastic2d_beta-3_seed2.mcap");
    let ds = ds.to_str().unwrap();
    ok(&rsvac(&["view", ds, "--rrd", "ds.rrd"], d.path()));
    let s = summarise(&d.path().join("ds.rrd")).unwrap();
    let rec = Recording::open(Path::new(ds)).unwrap();
    assert_eq!(s.rows("/world/agent"), rec.count(rsvac::event::TRANSITION));
    assert_eq!(
        s.rows("/field/variational/arrows"),
        rec.count(rsvac::event::FIELD)
    );
    assert_eq!(s.rows("/eval/exits/low"), rec.count(rsvac::event::EVAL));
}

/// Starts `rerun` as a gRPC receiver on a free loopback port that saves what
/// arrives to `save`.
fn receiver(dir: &Path, save: &str) -> (std::process::Child, u16) {
    let port = free_port();
    let child = Command::new(rerun_cli())
        .args(["--bind", "127.0.0.1", "--port", &port.to_string()])
        .args(["--save", save])
        .current_dir(dir)
        .env("RERUN_ANALYTICS", "0")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("the rerun CLI starts");
    let t0 = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "rerun never listened on {port}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    (child, port)
}

#[test]
fn live_stream_reaches_a_grpc_receiver_and_matches_the_mcap() {
    let d = tiny_dir();
    let (mut child, port) = receiver(d.path(), "received.rrd");
    let addr = format!("127.0.0.1:{port}");
    let o = rsvac(
        &[
            "record",
            "--config",
            "tiny.toml",
            "--out",
            "run.mcap",
            "--rerun",
            &addr,
            "-q",
        ],
        d.path(),
    );
    let (_, err) = ok(&o);
    assert!(!err.contains("warning"), "{err}");
    // `record` flushed to the receiver before exiting; give the receiver's
    // file writer a moment to catch up with the last rows.
    let end_rows = |s: &RrdSummary| s.rows("/log");
    let expected_log = summarise_expected_log_rows(d.path());
    let t0 = Instant::now();
    let mut last = None;
    while t0.elapsed() < Duration::from_secs(60) {
        if let Ok(s) = summarise(&d.path().join("received.rrd"))
            && end_rows(&s) == expected_log
            && s.rows("/world/agent") == 300
        {
            last = Some(s);
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let _ = child.kill();
    let _ = child.wait();
    let s = last.unwrap_or_else(|| panic!("the receiver never got the whole run"));
    check_against_recording(&s, &d.path().join("run.mcap"));
}

/// Rows of the text log a complete run draws (from an .rrd of its MCAP).
fn summarise_expected_log_rows(dir: &Path) -> usize {
    ok(&rsvac(&["view", "run.mcap", "--rrd", "expected.rrd"], dir));
    summarise(&dir.join("expected.rrd")).unwrap().rows("/log")
}

#[test]
fn no_viewer_listening_warns_once_and_leaves_the_mcap_unchanged() {
    let d = tiny_dir();
    ok(&rsvac(
        &[
            "record",
            "--config",
            "tiny.toml",
            "--out",
            "plain.mcap",
            "-q",
        ],
        d.path(),
    ));
    let addr = format!("127.0.0.1:{}", free_port());
    let o = rsvac(
        &[
            "record",
            "--config",
            "tiny.toml",
            "--out",
            "with.mcap",
            "--rerun",
            &addr,
            "-q",
        ],
        d.path(),
    );
    let (_, err) = ok(&o);
    let warnings: Vec<&str> = err.lines().filter(|l| l.contains("warning")).collect();
    assert_eq!(warnings.len(), 1, "{err}");
    assert!(warnings[0].contains("no Rerun viewer"), "{err}");
    let o = rsvac(&["diff", "plain.mcap", "with.mcap"], d.path());
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{out}");
    // `view` with nowhere to draw is an error, in one line.
    let o = rsvac(&["view", "plain.mcap", "--connect", &addr], d.path());
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("no Rerun viewer"), "{err}");
}

#[test]
fn rerun_imports_the_mcap_through_its_protobuf_decoder() {
    use rsvac::event::CHANNELS;
    let d = tiny_dir();
    ok(&rsvac(
        &["record", "--config", "tiny.toml", "--out", "run.mcap", "-q"],
        d.path(),
    ));
    let rec = Recording::open(&d.path().join("run.mcap")).unwrap();
    let o = Command::new(rerun_cli())
        .args(["mcap", "convert", "run.mcap", "-o", "imported.rrd"])
        .current_dir(d.path())
        .env("RERUN_ANALYTICS", "0")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "rerun mcap convert failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let s = summarise(&d.path().join("imported.rrd")).unwrap();
    let used: Vec<_> = CHANNELS.iter().filter(|&&c| rec.count(c) > 0).collect();
    assert_eq!(used.len(), 10, "a continuous run uses its ten channels");
    for &c in used {
        let e = s.entities.get(c.topic).unwrap_or_else(|| {
            panic!(
                "{} missing from the import: {:?}",
                c.topic,
                s.entities.keys()
            )
        });
        let column = format!("{}:message", c.schema);
        assert_eq!(
            e.components.get(&column).copied(),
            Some(rec.count(c)),
            "{}: Rerun did not decode every message as protobuf {column}: {:?}",
            c.topic,
            e.components
        );
        assert!(
            !e.components.keys().any(|c| c.starts_with("McapMessage")),
            "{}: fell back to raw bytes",
            c.topic
        );
    }
}
