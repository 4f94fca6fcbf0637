//! Result cards (src/card.rs): made of recordings, read by `rsvac figure` as
//! recordings are, checked against re-runs of their config whole or in part,
//! refused when edited; sweeps that write them and count a cell with one as
//! done. Tiny 2D runs; the committed MuJoCo cards are re-run in
//! tests/mujoco.rs.

use std::path::{Path, PathBuf};

use prost::Message as _;

mod common;
use common::{ok, rsvac, text};

/// 300 steps, evaluations and checkpoints every 100.
const SET: &[&str] = &[
    "steps=300",
    "schedule.start_steps=100",
    "model.hidden=[32, 32]",
    "sac.hidden=[32, 32]",
    "eval.every=100",
    "eval.episodes=3",
    "recording.checkpoint_every=100",
];

fn record(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let mut args = vec!["record", "--out", name, "-q"];
    for s in SET {
        args.extend(["--set", s]);
    }
    args.extend_from_slice(extra);
    ok(&rsvac(&args, dir));
    dir.join(name)
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn a_card_draws_the_figure_of_its_recording_and_is_a_small_part_of_it() {
    let d = tempfile::tempdir().unwrap();
    let rec = record(d.path(), "run.mcap", &[]);
    let (out, _) = ok(&rsvac(&["card", "make", "run.mcap"], d.path()));
    assert!(out.contains("run.card: "), "{out}");
    let card = d.path().join("run.card");
    let (rb, cb) = (
        std::fs::metadata(&rec).unwrap().len(),
        std::fs::metadata(&card).unwrap().len(),
    );
    assert!(cb * 10 < rb, "card {cb} bytes, recording {rb}");
    ok(&rsvac(
        &["figure", "exits", "run.mcap", "--out", "a", "-q"],
        d.path(),
    ));
    ok(&rsvac(
        &["figure", "exits", "run.card", "--out", "b", "-q"],
        d.path(),
    ));
    assert_eq!(read(&d.path().join("a.csv")), read(&d.path().join("b.csv")));
    assert_eq!(read(&d.path().join("a.svg")), read(&d.path().join("b.svg")));
    // The card keeps the evaluations (less their paths), episodes and
    // checkpoints, and digests the rest.
    let c = rsvac::card::Card::open(&card).unwrap();
    let r = rsvac::recording::Recording::open(&rec).unwrap();
    for ch in [
        rsvac::event::EVAL,
        rsvac::event::EPISODE,
        rsvac::event::CHECKPOINT,
    ] {
        let n = c.messages.iter().filter(|m| m.channel == ch).count();
        assert_eq!(n, r.count(ch), "{}", ch.topic);
        assert!(n > 0, "{}", ch.topic);
    }
    assert!(
        !c.messages
            .iter()
            .any(|m| m.channel == rsvac::event::TRANSITION)
    );
    let eval = c
        .messages
        .iter()
        .find(|m| m.channel == rsvac::event::EVAL)
        .unwrap();
    assert!(
        rsvac::pb::Evaluation::decode(&eval.data[..])
            .unwrap()
            .paths
            .is_empty()
    );
    assert_eq!(c.card.checkpoints.len(), 3);
    assert_eq!(c.card.source_sha256, r.sha256);
    // `info` reads it, and says what it is.
    let (out, _) = ok(&rsvac(&["info", "run.card"], d.path()));
    assert!(out.contains("card of a recording of"), "{out}");
    // A truncated recording has no card.
    let cut = d.path().join("cut.mcap");
    let bytes = std::fs::read(&rec).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let o = rsvac(&["card", "make", "cut.mcap"], d.path());
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("truncated"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[test]
fn a_card_checks_a_rerun_whole_or_a_prefix_and_names_where_one_differs() {
    let d = tempfile::tempdir().unwrap();
    record(d.path(), "run.mcap", &["--card", "run.card"]);
    let (out, _) = ok(&rsvac(&["card", "verify", "run.card", "-q"], d.path()));
    assert!(out.contains("run.card: match: "), "{out}");
    assert!(out.contains("and its 3 checkpoints"), "{out}");
    let (out, _) = ok(&rsvac(
        &["card", "verify", "run.card", "--until", "150", "-q"],
        d.path(),
    ));
    assert!(
        out.contains("the first 150 steps match: the digests at 1 checkpoint (to step 99)"),
        "{out}"
    );
    let (out, _) = ok(&rsvac(
        &["card", "verify", "run.card", "--against", "run.mcap"],
        d.path(),
    ));
    assert!(out.contains("match"), "{out}");
    // Another seed: the header says so.
    record(d.path(), "other.mcap", &["--seed", "5"]);
    let o = rsvac(
        &["card", "verify", "run.card", "--against", "other.mcap"],
        d.path(),
    );
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(3), "{out}{err}");
    assert!(
        out.contains("differs: the run header differs: seed: card = 0, re-run = 5"),
        "{out}"
    );
    // The same run with one action altered at step 150: the digests name
    // the interval and the channel, the kept messages the field.
    let altered = d.path().join("altered.mcap");
    common::copy_recording(&d.path().join("run.mcap"), &altered, |m| {
        let mut data = m.data.to_vec();
        if m.channel.topic == "/rsvac/env/transition" {
            let mut t = rsvac::pb::Transition::decode(&data[..]).unwrap();
            if t.step == 150 {
                t.action[0] = -t.action[0];
                data = t.encode_to_vec();
            }
        }
        Some(data)
    });
    let o = rsvac(
        &["card", "verify", "run.card", "--against", "altered.mcap"],
        d.path(),
    );
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(3), "{out}{err}");
    assert!(
        out.contains(
            "differs: first difference after step 99, by the checkpoint at step 199: /rsvac/env/transition (as many messages, other bytes)"
        ),
        "{out}"
    );
}

#[test]
fn an_edited_card_is_refused_and_a_resealed_one_fails_its_rerun() {
    let d = tempfile::tempdir().unwrap();
    record(d.path(), "run.mcap", &["--card", "run.card"]);
    let card = d.path().join("run.card");
    let mut c = rsvac::card::Card::open(&card).unwrap();
    let i = c
        .messages
        .iter()
        .rposition(|m| m.channel == rsvac::event::EVAL)
        .unwrap();
    let mut e = rsvac::pb::Evaluation::decode(&c.messages[i].data[..]).unwrap();
    e.mean_return += 1.0;
    c.messages[i].data = e.encode_to_vec();
    // Edited: every reader refuses it in one line.
    c.write(&d.path().join("edited.card")).unwrap();
    for args in [
        &["figure", "exits", "edited.card", "--out", "f"][..],
        &["card", "verify", "edited.card", "-q"],
        &["info", "edited.card"],
    ] {
        let o = rsvac(args, d.path());
        let (out, err) = text(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {out}{err}");
        assert!(err.contains("edited or damaged"), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
    }
    // Edited and sealed again: it opens, and its re-run names the edit.
    c.seal();
    c.write(&d.path().join("resealed.card")).unwrap();
    let o = rsvac(&["card", "verify", "resealed.card", "-q"], d.path());
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(3), "{out}{err}");
    assert!(
        out.contains("the digests agree but a kept message does not: at step 299 on /rsvac/eval: field mean_return"),
        "{out}"
    );
    // Its digests edited instead: the re-run does not reach them.
    let mut c = rsvac::card::Card::open(&card).unwrap();
    c.card.checkpoints[1].digest = "0".repeat(64);
    c.write(&d.path().join("digest.card")).unwrap();
    let o = rsvac(&["card", "verify", "digest.card", "-q"], d.path());
    let (out, _) = text(&o);
    assert_eq!(o.status.code(), Some(3), "{out}");
    assert!(out.contains("by the checkpoint at step 199"), "{out}");
}

fn spec(name: &str, extra: &str) -> String {
    let mut s = format!(
        "name = \"{name}\"\nsteps = 300\nout = \"o\"\ncards = \"c\"\n[grid]\nseed = [0, 1]\n[set]\n"
    );
    for kv in &SET[1..] {
        let (k, v) = kv.split_once('=').unwrap();
        s += &format!("\"{k}\" = {v}\n");
    }
    s + extra
}

#[test]
fn a_sweep_writes_cards_and_counts_a_cell_with_one_as_done() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path();
    std::fs::write(root.join("t.toml"), spec("t", "")).unwrap();
    ok(&rsvac(&["sweep", "t.toml", "-q", "--jobs", "2"], root));
    let cards =
        ["seed=0.card", "seed=1.card"].map(|f| root.join("c/t/stochastic2d/rsvac-sac").join(f));
    for c in &cards {
        assert!(c.exists(), "{}", c.display());
    }
    let manifest = read(&root.join("o/t/manifest.toml"));
    assert!(
        manifest.contains("card = \"c/t/stochastic2d/rsvac-sac/seed=0.card\""),
        "{manifest}"
    );
    // The recordings gone, as on another machine: the cards make the cells done.
    std::fs::remove_dir_all(root.join("o")).unwrap();
    let (out, _) = ok(&rsvac(&["sweep", "t.toml", "-q"], root));
    assert!(
        out.contains("2 cells, 0 run now, 2 complete already"),
        "{out}"
    );
    let (out, _) = ok(&rsvac(&["sweep", "status", "t", "--out", "o"], root));
    assert!(out.contains("2 cells: 2 complete"), "{out}");
    // The first cell's first 150 steps re-run to its card.
    let (out, _) = ok(&rsvac(
        &[
            "sweep", "verify", "t.toml", "--cells", "1", "--until", "150", "-q",
        ],
        root,
    ));
    assert!(
        out.contains("1 of its 2 cells with cards re-run (the first 150 steps): 1 match, 0 differ"),
        "{out}"
    );
    // Another sweep with a cell of the same settings takes its card, also
    // where it snapshots at another interval (which only the snapshot
    // channel shows, and a card skips).
    std::fs::write(
        root.join("u.toml"),
        spec("u", "\"recording.snapshot_every\" = 200\n").replace("seed = [0, 1]", "seed = [1, 2]"),
    )
    .unwrap();
    let o = rsvac(&["sweep", "u.toml", "-q", "--dry-run"], root);
    let (out, _) = ok(&o);
    assert_eq!(
        out.lines().filter(|l| l.starts_with("complete")).count(),
        1,
        "{out}"
    );
    let (out, err) = ok(&rsvac(&["sweep", "u.toml", "-q"], root));
    assert!(
        out.contains("2 cells, 1 run now, 1 complete already"),
        "{out}"
    );
    assert!(
        err.contains("the card c/t/stochastic2d/rsvac-sac/seed=1.card has its settings"),
        "{err}"
    );
    assert!(root.join("c/u/stochastic2d/rsvac-sac/seed=1.card").exists());
    // A spec changed since its cards were made: stale, named, not run.
    std::fs::write(
        root.join("t.toml"),
        spec("t", "").replace("\"eval.episodes\" = 3", "\"eval.episodes\" = 2"),
    )
    .unwrap();
    let o = rsvac(&["sweep", "t.toml", "-q"], root);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}{err}");
    assert!(
        err.contains("eval.episodes = 3 recorded, 2 in the spec"),
        "{err}"
    );
    assert!(!root.join("o/t/stochastic2d/rsvac-sac/seed=0.mcap").exists());
}

/// Every sweep with committed cards (`datasets/results/<name>/`) has its
/// figure in docs (`docs/<name>.svg`, `.csv`), and the cards redraw it to the
/// byte.
#[test]
fn the_docs_figures_redraw_from_the_committed_cards() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let d = tempfile::tempdir().unwrap();
    let mut figures: Vec<String> = std::fs::read_dir(repo.join("datasets/results"))
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_dir())
        .map(|e| e.file_name().into_string().unwrap())
        .collect();
    figures.sort();
    assert!(
        figures.contains(&"fig6-inverted-pendulum-50k".to_string()),
        "{figures:?}"
    );
    for results in &figures {
        let doc = results;
        let out = d.path().join(doc);
        ok(&rsvac(
            &[
                "figure",
                "mujoco",
                repo.join("datasets/results")
                    .join(results)
                    .to_str()
                    .unwrap(),
                "--out",
                out.to_str().unwrap(),
                "-q",
            ],
            repo,
        ));
        for ext in ["csv", "svg"] {
            let a = read(&repo.join("docs").join(format!("{doc}.{ext}")));
            let b = read(&out.with_extension(ext));
            assert!(
                a == b,
                "docs/{doc}.{ext} is not what the cards under datasets/results/{results} draw"
            );
        }
    }
}

/// Every committed sweep spec expands to valid cells; the §6.3 ones record
/// with portable kernels and put their cards under datasets/results; and
/// every committed card is a cell of a committed spec, made with its
/// settings (so `rsvac sweep` counts it as done).
#[test]
fn the_committed_specs_expand_and_every_committed_card_is_one_of_their_cells() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut cards_of_specs = std::collections::BTreeSet::new();
    let mut specs: Vec<PathBuf> = std::fs::read_dir(repo.join("datasets/sweeps"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    specs.sort();
    // Cells' paths are relative to the repository, as the README runs them
    // (and cargo runs a test in the package's root).
    assert_eq!(std::env::current_dir().unwrap(), repo);
    for p in &specs {
        let spec = rsvac::sweep::Spec::read(p).unwrap();
        let cells = spec
            .cells()
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(!cells.is_empty(), "{}", p.display());
        if !spec.name.starts_with("fig6")
            && !spec.name.starts_with("fig8")
            && !spec.name.starts_with("fig9")
        {
            continue;
        }
        assert_eq!(spec.cards, Path::new("datasets/results"), "{}", p.display());
        for c in &cells {
            assert_eq!(
                c.config.schedule.kernels,
                rsvac::config::Kernels::Portable,
                "{}",
                p.display()
            );
            if let Some((state, why)) = rsvac::sweep::card_state(c) {
                assert_eq!(
                    state,
                    rsvac::sweep::State::Complete,
                    "{}: {why}",
                    c.card.display()
                );
            }
            cards_of_specs.insert(c.card.clone());
        }
    }
    let mut committed = Vec::new();
    let mut stack = vec![PathBuf::from("datasets/results")];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "card") {
                committed.push(p);
            }
        }
    }
    for c in &committed {
        assert!(
            cards_of_specs.contains(c),
            "{} is no cell of a spec under datasets/sweeps",
            c.display()
        );
    }
}
