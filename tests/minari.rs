//! `rsvac export minari`: a shipped MuJoCo recording exported and opened by
//! the `minari` package itself, every transition checked to the bit
//! (tests/minari_check.py); the Gymnasium table against MuJoCo's models;
//! bad input as one line.
//!
//! Needs `scripts/setup` (the README's test command runs it first): it
//! installs minari[arrow] beside MuJoCo and Gymnasium into .tools/gym.

#![cfg(feature = "mujoco")]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use rsvac::recording::Recording;
use serde_json::json;

use common::{ok, rsvac, text};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `rsvac export minari FILE --out DATASETS EXTRA…` in `dir`, which must
/// succeed; its stdout.
fn export(file: &Path, datasets: &Path, extra: &[&str], dir: &Path) -> String {
    let mut args = vec![
        "export",
        "minari",
        file.to_str().unwrap(),
        "--out",
        datasets.to_str().unwrap(),
    ];
    args.extend(extra);
    ok(&rsvac(&args, dir)).0
}

fn python() -> PathBuf {
    let p = root().join(".tools/gym/bin/python");
    assert!(p.exists(), "{} is missing: run scripts/setup", p.display());
    p
}

/// What tests/minari_check.py compares the dataset with: the recording's
/// transitions as rsvac's reader has them (f32 actions written as the f64
/// of the same value, so nothing rounds on the way).
fn expected(rec: &Recording, out: &Path) {
    let cfg = rsvac::config::Config::from_recorded_toml(&rec.header.config_toml).unwrap();
    let region = rsvac::minari::Region::of(&cfg).unwrap();
    let task = rsvac::minari::task(&rec.header.env).unwrap();
    let transitions: Vec<_> = rec
        .transitions()
        .unwrap()
        .iter()
        .map(|t| {
            let info = t.info.as_ref().unwrap();
            json!({
                "episode": t.episode,
                "obs": t.obs,
                "action": t.action.iter().map(|&a| f64::from(a)).collect::<Vec<_>>(),
                "reward": t.reward,
                "next_obs": t.next_obs,
                "terminated": t.terminated,
                "truncated": t.truncated,
                "x_position": info.x_position,
                "in_risky_region": info.in_risky_region,
                "exit_region": rsvac::minari::exit_name(info.exit_region()),
            })
        })
        .collect();
    let (side, threshold) = match region {
        rsvac::minari::Region::Mujoco(r) => (
            match r.side {
                rsvac::config::RiskySide::Above => "above",
                rsvac::config::RiskySide::Below => "below",
            },
            r.threshold,
        ),
        rsvac::minari::Region::World2d { at_least } => ("abs_at_least", at_least),
    };
    let doc = json!({
        "transitions": transitions,
        "action_high": f64::from(task.action_high),
        "threshold": threshold,
        "side": side,
        "seed": rec.header.seed,
        "agent": rec.header.agent,
        "gymnasium_id": task.gym.map(|g| g.id),
        "exits": task.exits,
    });
    std::fs::write(out, serde_json::to_vec(&doc).unwrap()).unwrap();
}

#[test]
fn a_shipped_recording_exports_to_a_dataset_minari_reads_to_the_bit() {
    let tmp = tempfile::tempdir().unwrap();
    let file = root().join("datasets/inverted-pendulum_td3_seed1.mcap");
    let datasets = tmp.path().join("datasets");
    let id = "rsvac-test/inverted-pendulum-td3-seed1-v0";
    let out = export(&file, &datasets, &["--id", id], tmp.path());
    assert!(
        out.contains("exported 1311 episodes, 49612 steps")
            && out.contains("last, unfinished episode left out"),
        "{out}"
    );
    check_with_minari(
        &file,
        &datasets,
        id,
        tmp.path(),
        "ok 1311 episodes, 49612 steps",
    );

    // A selection of episodes, by the recording's numbering.
    let out = export(
        &file,
        &datasets,
        &["--id", "part-v0", "--episodes", "10..20"],
        tmp.path(),
    );
    assert!(out.contains("exported 10 episodes"), "{out}");
}

/// tests/minari_check.py on dataset `id` under `datasets`, the export of
/// `file`: every transition against rsvac's reading of the recording.
fn check_with_minari(file: &Path, datasets: &Path, id: &str, tmp: &Path, says: &str) {
    let rec = Recording::open(file).unwrap();
    let want = tmp.join("expected.json");
    expected(&rec, &want);
    let run = Command::new(python())
        .arg(root().join("tests/minari_check.py"))
        .arg(datasets)
        .arg(id)
        .arg(file)
        .arg(&want)
        .current_dir(tmp)
        .output()
        .expect("python runs");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr),
    );
    assert!(
        run.status.success() && stdout.contains(says),
        "minari_check.py: {stdout}\n{stderr}"
    );
}

/// The 2D world's recordings export too (no Gymnasium counterpart: the
/// spaces, and the exit regions in the infos), read by minari to the bit,
/// and retrain offline.
#[test]
fn a_2d_recording_exports_with_its_exit_regions_and_retrains_offline() {
    let tmp = tempfile::tempdir().unwrap();
    let file = root().join("datasets/stochastic2d_beta-1_seed2.mcap");
    let datasets = tmp.path().join("datasets");
    let out = export(&file, &datasets, &[], tmp.path());
    let id = "rsvac/stochastic2d-rsvac-sac-beta-1-seed2-v0";
    assert!(out.contains(id), "{out}");
    let rec = Recording::open(&file).unwrap();
    let t = rec.transitions().unwrap();
    let ends = t.iter().filter(|t| t.terminated || t.truncated).count();
    check_with_minari(
        &file,
        &datasets,
        id,
        tmp.path(),
        &format!("ok {ends} episodes"),
    );
    let data = rsvac::minari::Dataset::read(&datasets.join(id)).unwrap();
    assert_eq!(data.env, "stochastic2d");
    // Read back, the transitions are the recording's (its complete episodes).
    let back = data.transitions(&rsvac::minari::Region::World2d { at_least: 5.6 });
    assert_eq!(
        back.len(),
        t.iter().rposition(|t| t.terminated || t.truncated).unwrap() + 1
    );
    for (a, b) in back.iter().zip(&t) {
        assert_eq!(
            (&a.obs, &a.action, a.reward, &a.next_obs),
            (&b.obs, &b.action, b.reward, &b.next_obs)
        );
        assert_eq!(
            (a.terminated, a.truncated, a.info, a.episode, a.t),
            (b.terminated, b.truncated, b.info, b.episode, b.t)
        );
    }
    let (o, _) = ok(&rsvac(
        &[
            "replay",
            datasets.join(id).to_str().unwrap(),
            "--steps",
            "1200",
            "--set",
            "schedule.start_steps=500",
            "--set",
            "eval.every=600",
            "--set",
            "eval.episodes=2",
            "--out",
            "off.mcap",
            "-q",
        ],
        tmp.path(),
    ));
    assert!(
        o.contains("retrained offline: 1200 steps from Minari dataset"),
        "{o}"
    );
}

#[test]
fn the_gymnasium_table_has_mujocos_sizes_and_action_bounds() {
    for name in rsvac::config::MUJOCO_ENVS {
        let g = rsvac::minari::gymnasium(name).unwrap();
        let env = rsvac::env::mujoco::MujocoEnv::new(
            name,
            &rsvac::env::mujoco::assets_dir(""),
            *rsvac::config::MujocoConfig::default().risky(name).unwrap(),
            1000,
            rsvac::rng::Stream::new(0, rsvac::rng::StreamName::Env),
        )
        .unwrap();
        assert!(
            env.action_high().iter().all(|&h| h == g.action_high),
            "{name}: {:?} against {}",
            env.action_high(),
            g.action_high
        );
        use rsvac::env::Env as _;
        assert_eq!(
            (env.obs_dim(), env.action_dim()),
            (g.obs_dim, g.action_dim),
            "{name}"
        );
    }
}

#[test]
fn bad_exports_are_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let ip = root().join("datasets/inverted-pendulum_td3_seed1.mcap");
    // A card holds no transitions.
    let card = root().join("datasets/results/fig6-swimmer-100k/swimmer/mg/seed=1.card");
    let junk = tmp.path().join("junk.mcap");
    std::fs::write(&junk, b"not a recording").unwrap();
    let out = tmp.path().join("d");
    let o = out.to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![card.to_str().unwrap(), "--out", o],
            "no complete training episode",
        ),
        (vec![junk.to_str().unwrap(), "--out", o], "junk.mcap"),
        (
            vec![ip.to_str().unwrap(), "--out", o, "--id", "no version"],
            "is not a Minari dataset id",
        ),
        (
            vec![
                ip.to_str().unwrap(),
                "--out",
                o,
                "--id",
                "a/b-v1",
                "--episodes",
                "5000..",
            ],
            "no complete training episode",
        ),
    ];
    for (args, want) in cases {
        let mut all = vec!["export", "minari"];
        all.extend(args.iter());
        let r = rsvac(&all, tmp.path());
        let (_, err) = text(&r);
        assert_eq!(r.status.code(), Some(1), "{all:?}: {err}");
        assert!(
            err.lines().count() == 1 && err.contains(want),
            "{all:?}: {err}"
        );
    }
    // A dataset that exists is not overwritten.
    let args = [
        "export",
        "minari",
        ip.to_str().unwrap(),
        "--out",
        o,
        "--id",
        "x-v0",
        "--episodes",
        "0..3",
    ];
    ok(&rsvac(&args, tmp.path()));
    let r = rsvac(&args, tmp.path());
    assert_eq!(r.status.code(), Some(1));
    assert!(text(&r).1.contains("a dataset is already there"));
}

/// Minari's own DataCollector makes a dataset of Gymnasium's plain
/// InvertedPendulum-v5; `rsvac replay DIR` retrains TD3 offline from it,
/// twice to the same bits, and the recording names the dataset.
#[test]
fn a_dataset_from_minaris_collector_retrains_offline_deterministically() {
    let tmp = tempfile::tempdir().unwrap();
    let datasets = tmp.path().join("datasets");
    let id = "collector/inverted-pendulum-random-v0";
    let run = Command::new(python())
        .arg(root().join("tests/minari_collect.py"))
        .arg(&datasets)
        .arg(id)
        .arg("150")
        .current_dir(tmp.path())
        .output()
        .expect("python runs");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success() && stdout.contains("collected 150 episodes"),
        "minari_collect.py: {stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let dir = datasets.join(id);
    let data = rsvac::minari::Dataset::read(&dir).unwrap();
    assert_eq!(
        (data.env.as_str(), data.episodes.len()),
        ("inverted-pendulum", 150)
    );
    let steps: usize = data.episodes.iter().map(|e| e.rewards.len()).sum();
    assert!(steps >= 600, "{steps} steps");
    let retrain = |out: &str| {
        let (o, _) = ok(&rsvac(
            &[
                "replay",
                dir.to_str().unwrap(),
                "--set",
                "agent=\"td3\"",
                "--steps",
                "600",
                "--set",
                "schedule.start_steps=200",
                "--set",
                "eval.every=300",
                "--set",
                "eval.episodes=2",
                "--out",
                out,
                "-q",
            ],
            tmp.path(),
        ));
        assert!(
            o.contains("retrained offline: 600 steps from Minari dataset collector/inverted-pendulum-random-v0"),
            "{o}"
        );
    };
    retrain("a.mcap");
    retrain("b.mcap");
    let (o, _) = ok(&rsvac(&["diff", "a.mcap", "b.mcap"], tmp.path()));
    assert!(o.contains("no difference"), "{o}");
    let rec = Recording::open(&tmp.path().join("a.mcap")).unwrap();
    let p = rec.header.source.as_ref().unwrap();
    assert_eq!(
        (p.minari_dataset.as_str(), p.sha256.as_str()),
        (id, data.sha256.as_str())
    );
    assert_eq!(rec.header.env, "inverted-pendulum");
    // Its first transitions are the dataset's first episode, the actions
    // in the agent's [−1, 1] (Gymnasium's box is ±3).
    let t = rec.transitions().unwrap();
    let e = &data.episodes[0];
    assert_eq!(t[0].obs, e.observations[..4].to_vec());
    assert_eq!(t[0].action, vec![e.actions[0] / 3.0]);
    assert_eq!(t[0].reward, e.rewards[0]);
    // The retraining's own recording replays.
    ok(&rsvac(&["replay", "a.mcap", "-q"], tmp.path()));
}

/// Datasets that are not what rsvac reads are one line, exit 1.
#[test]
fn bad_datasets_are_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let ip = root().join("datasets/inverted-pendulum_td3_seed1.mcap");
    let datasets = tmp.path().join("d");
    // Recording episode 7 alone: its file is the fuzzer's seed.
    export(
        &ip,
        &datasets,
        &["--id", "good-v0", "--episodes", "7..8"],
        tmp.path(),
    );
    let good = datasets.join("good-v0");
    let episode = good.join("data/0/part-0.arrow");
    assert_eq!(
        std::fs::read(&episode).unwrap(),
        std::fs::read(root().join("tests/fuzz/seed-minari-episode.arrow")).unwrap(),
        "the exporter writes other bytes now: copy this episode to tests/fuzz/seed-minari-episode.arrow"
    );
    let variant = |name: &str, edit: &dyn Fn(&Path)| {
        let dir = tmp.path().join(name);
        copy_dir(&good, &dir);
        edit(&dir);
        dir
    };
    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let cases: Vec<(PathBuf, &str)> = vec![
        (empty, "not a Minari dataset"),
        (
            variant("hdf5", &|d| {
                edit_meta(d, |t| t.replace("\"arrow\"", "\"hdf5\""))
            }),
            "rsvac reads Minari's arrow storage only",
        ),
        (
            variant("shape", &|d| {
                edit_meta(d, |t| t.replace("\\\"shape\\\": [4]", "\\\"shape\\\": [5]"))
            }),
            "needs a Box of shape [4]",
        ),
        (
            variant("env", &|d| {
                edit_meta(d, |t| t.replace("InvertedPendulum-v5", "CartPole-v1"))
            }),
            "rsvac's tasks are",
        ),
        (
            variant("cut", &|d| {
                let p = d.join("data/0/part-0.arrow");
                let b = std::fs::read(&p).unwrap();
                std::fs::write(&p, &b[..b.len() / 2]).unwrap();
            }),
            "not an Arrow IPC file (or cut short)",
        ),
        (
            // The fuzzer's input 19877 of that seed: one byte that makes
            // arrow's reader panic, caught as an error.
            variant("panic", &|d| {
                let p = d.join("data/0/part-0.arrow");
                let mut b = std::fs::read(&p).unwrap();
                b[887] = 16;
                std::fs::write(&p, &b).unwrap();
            }),
            rsvac::minari::CAUGHT,
        ),
    ];
    for (dir, want) in cases {
        let r = rsvac(
            &["replay", dir.to_str().unwrap(), "--set", "agent=\"td3\""],
            tmp.path(),
        );
        let (_, err) = text(&r);
        assert_eq!(r.status.code(), Some(1), "{}: {err}", dir.display());
        assert!(
            err.lines().count() == 1 && err.contains(want),
            "{}: {err}",
            dir.display()
        );
    }
}

fn edit_meta(dir: &Path, f: impl Fn(String) -> String) {
    let p = dir.join("data/metadata.json");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, f(text)).unwrap();
}

fn copy_dir(from: &Path, to: &Path) {
    for e in walkdir::WalkDir::new(from) {
        let e = e.unwrap();
        let dst = to.join(e.path().strip_prefix(from).unwrap());
        if e.file_type().is_dir() {
            std::fs::create_dir_all(&dst).unwrap();
        } else {
            std::fs::copy(e.path(), &dst).unwrap();
        }
    }
}

/// The shipped Minari datasets (datasets/minari/inverted-pendulum.tar.gz)
/// are the exports of the shipped InvertedPendulum recordings, file for
/// file: what `rsvac export minari` makes of them today.
#[test]
fn the_shipped_minari_datasets_are_the_exports_of_the_shipped_recordings() {
    let tmp = tempfile::tempdir().unwrap();
    let shipped = tmp.path().join("shipped");
    std::fs::create_dir(&shipped).unwrap();
    let untar = Command::new("tar")
        .arg("xzf")
        .arg(root().join("datasets/minari/inverted-pendulum.tar.gz"))
        .arg("-C")
        .arg(&shipped)
        .status()
        .unwrap();
    assert!(untar.success());
    let fresh = tmp.path().join("fresh");
    for r in [
        "datasets/inverted-pendulum_td3_seed1.mcap",
        "datasets/inverted-pendulum_rsvac-td3_beta-8_seed1.mcap",
    ] {
        // From the repository's root, as the shipped ones were made: the
        // metadata names the source as given.
        ok(&rsvac(
            &["export", "minari", r, "--out", fresh.to_str().unwrap()],
            &root(),
        ));
    }
    let files = |dir: &Path| -> Vec<(PathBuf, Vec<u8>)> {
        let mut v: Vec<_> = walkdir::WalkDir::new(dir)
            .into_iter()
            .map(Result::unwrap)
            .filter(|e| e.file_type().is_file())
            .map(|e| {
                let rel = e.path().strip_prefix(dir).unwrap().to_path_buf();
                (rel, std::fs::read(e.path()).unwrap())
            })
            .collect();
        v.sort();
        v
    };
    let (a, b) = (files(&shipped), files(&fresh));
    assert_eq!(a.len(), b.len(), "file counts");
    assert_eq!(a.len(), 2 * (1311 + 2014) + 2 + 1);
    for ((pa, ba), (pb, bb)) in a.iter().zip(&b) {
        assert_eq!(pa, pb);
        assert!(ba == bb, "{} differs from a fresh export", pa.display());
    }
}
