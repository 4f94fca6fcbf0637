//! The risky MuJoCo environments (feature `mujoco`): conformance with
//! Gymnasium's own Python environments, the risky reward noise, and a short
//! recorded rsVAC run per environment that `rsvac replay` verifies.
//!
//! Needs `scripts/setup` (the README's test command runs it first): it
//! installs MuJoCo 3.17.0 and Gymnasium 1.4.0 into .tools/gym.

#![cfg(feature = "mujoco")]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use rsvac::config::{MUJOCO_ENVS, MujocoConfig, RiskyConfig, RiskySide};
use rsvac::env::Env;
use rsvac::env::mujoco::{MujocoEnv, assets_dir};
use rsvac::rng::{Stream, StreamName};
use serde::Deserialize;

use common::{ok, rsvac};
use rsvac::event;
use rsvac::recording::Recording;
use rsvac::view::rrd::summarise;

#[derive(Deserialize)]
struct Trace {
    env: String,
    episodes: Vec<Episode>,
}

#[derive(Deserialize)]
struct Episode {
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    obs: Vec<f64>,
    steps: Vec<Step>,
}

#[derive(Deserialize)]
struct Step {
    action: Vec<f32>,
    obs: Vec<f64>,
    reward: f64,
    terminated: bool,
    truncated: bool,
    x_position: Option<f64>,
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Gymnasium's trace of `env` (tests/gym_reference.py).
fn reference(env: &str, steps: usize, kick: f64) -> Trace {
    let python = root().join(".tools/gym/bin/python");
    assert!(
        python.exists(),
        "{} is missing: run scripts/setup",
        python.display()
    );
    let out = Command::new(&python)
        .arg(root().join("tests/gym_reference.py"))
        .args([env, "--steps", &steps.to_string(), "--seed", "7"])
        .args(["--kick", &kick.to_string()])
        // MuJoCo's Python bindings append warnings to ./MUJOCO_LOG.TXT.
        .current_dir(std::env::temp_dir())
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "gym_reference.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the trace is JSON")
}

/// The plain Gymnasium environment: no risky noise.
fn plain(name: &str, seed: u64) -> MujocoEnv {
    let mut risky = *MujocoConfig::default().risky(name).unwrap();
    risky.noise_std = 0.0;
    MujocoEnv::new(
        name,
        &assets_dir(""),
        risky,
        1000,
        Stream::new(seed, StreamName::Env),
    )
    .unwrap()
}

/// Largest |a − b| / max(|a|, |b|) over two vectors (0 where both are 0).
fn rel(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let m = x.abs().max(y.abs());
            if m == 0.0 { 0.0 } else { (x - y).abs() / m }
        })
        .fold(0.0, f64::max)
}

/// Runs Gymnasium and rsvac from the same states on the same actions; returns
/// (steps compared, terminations seen, largest relative difference).
fn conform(name: &str, steps: usize, kick: f64) -> (usize, usize, f64) {
    let trace = reference(name, steps, kick);
    let mut env = plain(name, 0);
    let (mut n, mut ends, mut worst) = (0, 0, 0.0f64);
    for (e, ep) in trace.episodes.iter().enumerate() {
        env.reset();
        let obs = env.set_state(&ep.qpos, &ep.qvel);
        assert_eq!(obs.len(), ep.obs.len(), "{}: observation size", trace.env);
        worst = worst.max(rel(&obs, &ep.obs));
        for (t, s) in ep.steps.iter().enumerate() {
            let r = env.step(&s.action);
            let here = format!("{} episode {e} step {t}", trace.env);
            worst = worst.max(rel(&r.next_obs, &s.obs));
            worst = worst.max(rel(&[r.reward], &[s.reward]));
            assert!(
                rel(&r.next_obs, &s.obs) <= 1e-9,
                "{here}: observations differ\n rsvac {:?}\n gymnasium {:?}",
                r.next_obs,
                s.obs
            );
            assert!(
                rel(&[r.reward], &[s.reward]) <= 1e-9,
                "{here}: reward {} vs Gymnasium's {}",
                r.reward,
                s.reward
            );
            assert_eq!(r.terminated, s.terminated, "{here}: termination");
            assert_eq!(r.truncated, s.truncated, "{here}: truncation");
            if let Some(x) = s.x_position {
                assert_eq!(r.info.x_position, x, "{here}: x_position");
            }
            n += 1;
            ends += s.terminated as usize;
        }
    }
    eprintln!(
        "{}: {n} steps, {ends} terminations, largest relative difference {worst:e}",
        trace.env
    );
    (n, ends, worst)
}

// Gymnasium and rsvac run the same libmujoco.so.3.17.0 on the same XML, so
// the physics agree exactly; the rewards do too, because rsvac computes the
// float32 control cost in NumPy's order. The tests therefore demand exact
// agreement of everything (relative difference 0); the 1e-9 bound above only
// shapes the failure message.

#[test]
fn inverted_pendulum_matches_gymnasium() {
    let (n, ends, worst) = conform("inverted-pendulum", 600, 0.0);
    assert!(n >= 600 && ends >= 20, "{n} steps, {ends} terminations");
    assert_eq!(worst, 0.0);
}

#[test]
fn half_cheetah_matches_gymnasium() {
    let (n, _, worst) = conform("half-cheetah", 600, 0.0);
    assert_eq!(n, 600);
    assert_eq!(worst, 0.0);
}

#[test]
fn swimmer_matches_gymnasium() {
    let (n, _, worst) = conform("swimmer", 600, 0.0);
    assert_eq!(n, 600);
    assert_eq!(worst, 0.0);
}

#[test]
fn ant_matches_gymnasium_through_terminations() {
    // Every other episode starts with an upward launch of 4 m/s: it ends above
    // healthy z, so the trace passes through terminations.
    let (n, ends, worst) = conform("ant", 600, 4.0);
    assert!(n >= 600 && ends >= 2, "{n} steps, {ends} terminations");
    assert_eq!(worst, 0.0);
}

/// Steps a risky and a plain Swimmer from the same state on the same actions
/// and returns, per step, (in the region, risky reward − plain reward).
fn risky_noise(seed: u64, steps: usize) -> Vec<(bool, f64)> {
    // A region around the start, so that many steps fall on either side.
    let region = RiskyConfig {
        threshold: 0.0,
        side: RiskySide::Above,
        noise_std: 10.0,
    };
    let assets = assets_dir("");
    let mut risky = MujocoEnv::new(
        "swimmer",
        &assets,
        region,
        1000,
        Stream::new(seed, StreamName::Env),
    )
    .unwrap();
    let mut plain = plain("swimmer", seed);
    let mut actions = Stream::new(seed, StreamName::Policy);
    let mut out = Vec::with_capacity(steps);
    risky.reset();
    plain.reset();
    for _ in 0..steps {
        let a = [actions.uniform(-1.0, 1.0), actions.uniform(-1.0, 1.0)];
        let r = risky.step(&a);
        let p = plain.step(&a);
        assert_eq!(r.next_obs, p.next_obs, "the noise is in the reward only");
        assert_eq!(r.info.in_risky_region, r.info.x_position > 0.0);
        out.push((r.info.in_risky_region, r.reward - p.reward));
        if r.truncated {
            // The risky env's stream also drew the noise: start the plain
            // one from the risky one's new state.
            let obs = risky.reset();
            plain.reset();
            let (qpos, qvel) = (risky.sim().qpos().to_vec(), risky.sim().qvel().to_vec());
            assert_eq!(plain.set_state(&qpos, &qvel), obs);
        }
    }
    out
}

#[test]
fn risky_noise_is_n_0_100_inside_and_zero_outside() {
    let steps = risky_noise(3, 6000);
    let inside: Vec<f64> = steps.iter().filter(|s| s.0).map(|s| s.1).collect();
    let outside: Vec<f64> = steps.iter().filter(|s| !s.0).map(|s| s.1).collect();
    assert!(
        inside.len() > 1000 && outside.len() > 1000,
        "{} inside, {} outside",
        inside.len(),
        outside.len()
    );
    assert!(
        outside.iter().all(|&d| d == 0.0),
        "no noise outside the region"
    );
    let n = inside.len() as f64;
    let mean = inside.iter().sum::<f64>() / n;
    let sd = (inside.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    eprintln!("inside: {} steps, mean {mean:.3}, sd {sd:.3}", inside.len());
    // Four standard errors: 10/√n for the mean, about 10/√(2n) for the sd.
    assert!(mean.abs() < 4.0 * 10.0 / n.sqrt(), "mean {mean}");
    assert!((sd - 10.0).abs() < 4.0 * 10.0 / (2.0 * n).sqrt(), "sd {sd}");
    // Seeded: the same seed gives the same noise, another seed other noise.
    assert_eq!(risky_noise(3, 500), steps[..500].to_vec());
    assert_ne!(risky_noise(4, 500), steps[..500].to_vec());
}

#[test]
fn the_halfcheetah_region_defaults_to_the_authors_side() {
    let c = MujocoConfig::default();
    assert!(c.half_cheetah.contains(-4.0) && !c.half_cheetah.contains(-2.0));
    assert!(
        !c.half_cheetah.contains(0.0),
        "the cheetah starts outside it"
    );
    // The paper's text, x > −3, is the other side.
    let paper = RiskyConfig {
        side: RiskySide::Above,
        ..c.half_cheetah
    };
    assert!(paper.contains(-2.0) && !paper.contains(-4.0));
}

/// A tiny run on `env`: 200 steps, training from step 100.
const TINY: &str = r#"
steps = 200
[schedule]
start_steps = 100
rollouts = 32
[model]
hidden = [32, 32]
batch_size = 32
model_buffer = 32
[sac]
hidden = [32, 32]
batch_size = 32
[td3]
hidden = [32, 32]
batch_size = 32
[eval]
every = 100
episodes = 2
[recording]
checkpoint_every = 100
"#;

fn record_and_replay(env: &str, agent: &str, dir: &Path) {
    std::fs::write(dir.join("tiny.toml"), TINY).unwrap();
    let (file, rrd) = (format!("{env}-{agent}.mcap"), format!("{env}-{agent}.rrd"));
    let mut args = vec![
        "record",
        "--env",
        env,
        "--agent",
        agent,
        "--config",
        "tiny.toml",
        "--out",
        &file,
        "-q",
        "--rrd",
        &rrd,
    ];
    // MG is on-policy: no warm-up, and small batches of episodes.
    if agent == "mg" {
        args.extend([
            "--set",
            "schedule.start_steps=0",
            "--set",
            "mg.hidden=[32, 32]",
            "--set",
            "mg.episodes_per_update=3",
        ]);
    }
    ok(&rsvac(&args, dir));
    let (out, _) = ok(&rsvac(&["replay", &file], dir));
    assert!(
        out.contains("reproduced: 200 steps"),
        "{env} {agent}: {out}"
    );
    let (info, _) = ok(&rsvac(&["info", &file], dir));
    assert!(info.contains("intact"), "{env}: {info}");
    let (evals, _) = ok(&rsvac(&["info", &file, "--evals"], dir));
    let table: Vec<&str> = evals
        .lines()
        .skip_while(|l| !l.starts_with("evaluations:"))
        .collect();
    assert!(table[1].contains("risky  terminated"), "{env}: {evals}");
    assert_eq!(table.len(), 2 + 2, "{env}: {evals}");

    // Every transition is recorded with its x-position and risky flag, as
    // the environment reported them.
    let rec = Recording::open(&dir.join(&file)).unwrap();
    let transitions = rec.transitions().unwrap();
    assert_eq!(transitions.len(), 200);
    let region = *MujocoConfig::default().risky(env).unwrap();
    for t in &transitions {
        let i = t.info.as_ref().expect("every transition carries its info");
        assert_eq!(
            i.in_risky_region,
            region.contains(i.x_position),
            "{env} step {}",
            t.step
        );
        // Every observation here starts with x = qpos[0].
        assert_eq!(i.x_position, t.next_obs[0], "{env} step {}", t.step);
    }
    let risky = transitions
        .iter()
        .filter(|t| t.info.as_ref().unwrap().in_risky_region)
        .count();
    let episodes = rec.count(event::EPISODE);

    // Evaluations: every episode either terminated or timed out (no exit
    // regions here); the untrained pendulum always falls.
    for e in rec.events(event::EVAL).unwrap() {
        let rsvac::event::Event::Eval(e) = e else {
            unreachable!("the eval channel holds evaluations")
        };
        assert!(
            (e.terminated + e.timeout - 1.0).abs() < 1e-12,
            "{env}: {e:?}"
        );
        assert!((0.0..=1.0).contains(&e.risky_fraction), "{env}: {e:?}");
        if env == "inverted-pendulum" {
            assert_eq!(e.terminated, 1.0, "{env}: {e:?}");
        }
    }

    // The Rerun view: x over time, its risky steps, the bound per episode.
    let s = summarise(&dir.join(&rrd)).unwrap();
    assert_eq!(s.rows("/env/x/position"), 200, "{env}");
    assert_eq!(s.rows("/env/x/risky"), risky, "{env}");
    assert!(s.rows("/env/x/threshold") >= episodes, "{env}");
    assert_eq!(
        s.rows("/eval/risky_fraction"),
        rec.count(event::EVAL),
        "{env}"
    );
    assert!(s.blueprint_activations >= 1);
    // The body: one pose per step, the floor (where the model has one) and
    // the region's slab static; the first episode of every evaluation, one
    // pose per step of it (its reset state first).
    assert_eq!(s.rows("/body/capsules"), 200, "{env}");
    assert!(s.entities["/body/risky_region"].static_rows >= 1, "{env}");
    if env != "inverted-pendulum" {
        assert!(s.entities["/body/floor"].static_rows >= 1, "{env}");
    }
    let obs_dim = rec.header.obs_dim as usize;
    let mut eval_poses = 0;
    for e in rec.events(event::EVAL).unwrap() {
        let rsvac::event::Event::Eval(e) = e else {
            unreachable!("the eval channel holds evaluations")
        };
        assert_eq!(e.paths.len(), 1, "{env}: one episode's path per evaluation");
        eval_poses += e.paths[0].obs.len() / obs_dim;
    }
    assert!(eval_poses > 0, "{env}");
    assert_eq!(s.rows("/eval/body/capsules"), eval_poses, "{env}");
    // The reward field of every evaluation, for the agents with a reward model.
    let model = agent.starts_with("rsvac");
    assert_eq!(
        rec.count(event::REWARD_FIELD),
        model as usize * rec.count(event::EVAL),
        "{env} {agent}"
    );
    assert_eq!(
        s.rows("/reward_field/shift/variational"),
        rec.count(event::REWARD_FIELD),
        "{env} {agent}"
    );
    // The metrics the agent has, and only those.
    // One per training step after the warm-up; MG's one per batch of three
    // episodes.
    let updates = rec.count(event::METRICS);
    let episodes = rec.count(event::EPISODE);
    let want = if agent == "mg" { episodes / 3 } else { 100 };
    assert_eq!(updates, want, "{env} {agent}");
    assert_eq!(s.rows("/train/loss/critic"), updates, "{env} {agent}");
    // The baselines' risk parameter beside their metrics, and nobody else's.
    for (who, path) in [
        ("mvpi-td3", "/train/mvpi/lambda"),
        ("exptd-td3", "/train/exptd/beta"),
        ("mg", "/train/mg/lambda"),
    ] {
        let want = if agent == who { updates } else { 0 };
        assert_eq!(s.rows(path), want, "{env} {agent}: {path}");
    }
    let entropy = agent.ends_with("sac");
    assert_eq!(
        s.rows("/train/alpha"),
        entropy as usize * updates,
        "{env} {agent}"
    );
    assert_eq!(
        s.rows("/train/kl/dynamics"),
        model as usize * updates,
        "{env} {agent}"
    );
    // One rollout batch in `recording.rollout_every` is recorded, as `info` says.
    let thin = rsvac::config::Config::from_recorded_toml(&rec.header.config_toml)
        .unwrap()
        .recording
        .rollout_every as usize;
    assert_eq!(thin, rec.header.rollout_every as usize);
    assert_eq!(
        rec.count(event::ROLLOUT),
        model as usize * updates.div_ceil(thin),
        "{env} {agent}"
    );
}

#[test]
fn missing_model_files_are_one_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = rsvac(
        &[
            "record",
            "--env",
            "swimmer",
            "--steps",
            "5",
            "-q",
            "--set",
            "env.mujoco.assets=/nonexistent",
        ],
        dir.path(),
    );
    let (_, err) = common::text(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("/nonexistent/swimmer.xml") && err.contains("scripts/setup"),
        "{err}"
    );
}

#[test]
fn a_short_run_of_every_agent_on_each_environment_records_and_replays() {
    let dir = tempfile::tempdir().unwrap();
    for env in MUJOCO_ENVS {
        for agent in rsvac::config::AgentKind::ALL {
            record_and_replay(env, agent.as_str(), dir.path());
        }
    }
    // The figure of all of them: one curve per task and agent, one seed
    // each, whose CSV rows are the recordings' own evaluations.
    let (out, _) = ok(&rsvac(
        &["figure", "mujoco", ".", "--out", "fig/all", "-q"],
        dir.path(),
    ));
    let n = MUJOCO_ENVS.len() * rsvac::config::AgentKind::ALL.len();
    assert!(
        out.contains(&format!("drew {n} curves from {n} recordings")),
        "{out}"
    );
    // Fig. 5's exits exist in the 2D world only: refused in one line.
    let o = rsvac(&["figure", "exits", ".", "--out", "fig/exits"], dir.path());
    let (_, err) = common::text(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("is not the 2D world") && err.trim().lines().count() == 1,
        "{err}"
    );
    let csv = std::fs::read_to_string(dir.path().join("fig/all.csv")).unwrap();
    let svg = std::fs::read_to_string(dir.path().join("fig/all.svg")).unwrap();
    assert!(svg.contains("half-cheetah: return") && svg.contains("rsvac-td3 β="));
    let mut rows = 0;
    for env in MUJOCO_ENVS {
        for agent in rsvac::config::AgentKind::ALL {
            let path = dir.path().join(format!("{env}-{}.mcap", agent.as_str()));
            let rec = rsvac::recording::Recording::open(&path).unwrap();
            for e in rec.events(rsvac::event::EVAL).unwrap() {
                let rsvac::event::Event::Eval(e) = e else {
                    unreachable!()
                };
                // The agent's risk parameter: β, λ, expTD's β; none for TD3, SAC.
                let cfg =
                    rsvac::config::Config::from_recorded_toml(&rec.header.config_toml).unwrap();
                let beta = cfg.risk().map(|r| r.to_string()).unwrap_or_default();
                let row = format!("{env},{},{beta},false,", agent.as_str());
                let tail = format!(
                    ",{},1,{},0,{},0\n",
                    e.step + 1,
                    e.mean_return,
                    100.0 * e.risky_fraction
                );
                assert!(
                    csv.lines()
                        .any(|l| l.starts_with(&row) && format!("{l}\n").ends_with(&tail)),
                    "{row}…{tail} not in\n{csv}"
                );
                rows += 1;
            }
        }
    }
    assert_eq!(csv.lines().count(), rows + 1, "{csv}");
}

/// The moves s' − s of every recorded rollout batch, and the mean of their
/// log q/p_θ, (r − r̂)/β, which Eq. 11's log-ratio term puts in r̂.
fn rollout_moves(path: &Path, beta: f32) -> (Vec<f32>, f64) {
    let rec = Recording::open(path).unwrap();
    let (mut moves, mut ratio, mut n) = (Vec::new(), 0.0f64, 0usize);
    for e in rec.all_events().unwrap() {
        if let event::Event::Rollout(b) = e {
            moves.extend(b.next_obs.iter().zip(&b.obs).map(|(s1, s0)| s1 - s0));
            for (r, aug) in b.reward.iter().zip(&b.augmented_reward) {
                ratio += ((r - aug) / beta) as f64;
                n += 1;
            }
        }
    }
    assert!(n > 0, "{}: no rollouts", path.display());
    (moves, ratio / n as f64)
}

/// The resampled E-step (`model.next_state.draw = resampled`, half the candidates from
/// q_φ) on every MuJoCo task, where no reward function is known and the
/// tilt reads p_r's soft reward: the rollouts' moves differ from those of
/// the same seed's run with the Gaussian q_φ, their mean log q*/p_θ is
/// positive, and the run replays bit for bit.
#[test]
fn the_resampled_e_step_records_and_replays_on_each_environment() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("tiny.toml"), TINY).unwrap();
    let record = |env: &str, file: &str, extra: &[&str]| {
        let base = [
            "record",
            "--env",
            env,
            "--config",
            "tiny.toml",
            "--beta",
            "-2",
        ];
        let out = [
            "--out",
            file,
            "-q",
            "--set",
            "model.log_ratio=all",
            "--set",
            "model.next_state.draw=gaussian",
            // Every batch: the mean log-ratio below is over all 100.
            "--set",
            "recording.rollout_every=1",
        ];
        ok(&rsvac(&[&base[..], &out[..], extra].concat(), dir.path()));
        rollout_moves(&dir.path().join(file), -2.0)
    };
    for env in MUJOCO_ENVS {
        let file = format!("{env}_resampled.mcap");
        let (gaussian, _) = record(env, &format!("{env}_gaussian.mcap"), &[]);
        let resampled_e_step = [
            "--set",
            "model.next_state.draw=resampled",
            "--set",
            "model.next_state.candidates=4",
            "--set",
            "model.next_state.proposal=mixture",
        ];
        let (resampled, ratio) = record(env, &file, &resampled_e_step);
        let (out, _) = ok(&rsvac(&["replay", &file, "-q"], dir.path()));
        assert_eq!(
            out.trim(),
            "reproduced: 200 steps, 2 checkpoints identical",
            "{env}"
        );
        assert_eq!(gaussian.len(), resampled.len(), "{env}");
        assert_ne!(gaussian, resampled, "{env}: the resampled moves are q*'s");
        // A KL estimate, so positive on average (measured 0.07 to 0.70).
        assert!(
            ratio > 0.0 && ratio.is_finite(),
            "{env}: mean log q*/p {ratio}"
        );
    }
}

/// A committed result card re-checks on this machine: the MG cell of Fig. 6's
/// InvertedPendulum panel re-runs whole to its card's digests, and the
/// panel's first cell (TD3) re-runs its first 10,000 steps to the card's
/// checkpoint and evaluations within them; the same card with one
/// evaluation edited is refused (tests/cards.rs has the other edits).
#[test]
fn a_committed_card_re_runs_to_its_digest_and_an_edited_copy_is_refused() {
    let repo = root();
    let mg = "datasets/results/fig6-inverted-pendulum-50k/inverted-pendulum/mg/seed=1.card";
    let (out, _) = ok(&rsvac(&["card", "verify", mg, "-q"], &repo));
    assert!(
        out.contains(": match: ") && out.contains("checkpoints"),
        "{out}"
    );
    let (out, _) = ok(&rsvac(
        &[
            "sweep",
            "verify",
            "datasets/sweeps/fig6-inverted-pendulum-50k.toml",
            "--cells",
            "1",
            "--until",
            "10000",
            "-q",
        ],
        &repo,
    ));
    assert!(
        out.contains("the first 10000 steps match: the digests at 1 checkpoint (to step 9999)"),
        "{out}"
    );
    assert!(out.contains("1 match, 0 differ"), "{out}");
    let d = tempfile::tempdir().unwrap();
    let mut c = rsvac::card::Card::open(&repo.join(mg)).unwrap();
    let i = c
        .messages
        .iter()
        .position(|m| m.channel == event::EVAL)
        .unwrap();
    let mut e = <rsvac::pb::Evaluation as prost::Message>::decode(&c.messages[i].data[..]).unwrap();
    e.mean_return += 1.0;
    c.messages[i].data = prost::Message::encode_to_vec(&e);
    let edited = d.path().join("edited.card");
    c.write(&edited).unwrap();
    let o = rsvac(&["card", "verify", edited.to_str().unwrap(), "-q"], &repo);
    let (out, err) = common::text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}{err}");
    assert!(
        err.contains("the card was edited or damaged): refused"),
        "{err}"
    );
}

/// §6.3's question asked of one run: "what if this InvertedPendulum policy
/// had turned risk-averse at β = −8 after 200 of its steps at β = −1?". The
/// fork is recorded from the run's snapshot, its header names the parent
/// (path, SHA-256, step) and its overrides, it replays bit for bit from
/// itself alone (the parent's steps under the parent's config, its own
/// under β = −8), and its evaluations after the fork are not the parent's.
/// A fork that changes a network size is one line and exit 1.
#[test]
fn a_fork_at_beta_minus_8_of_a_beta_minus_1_run_records_replays_and_names_its_parent() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("tiny.toml"), TINY).unwrap();
    let base = [
        "--config",
        "tiny.toml",
        "--set",
        "steps=400",
        "--set",
        "recording.snapshot_every=200",
        "-q",
    ];
    let mut args = vec![
        "record",
        "--env",
        "inverted-pendulum",
        "--agent",
        "rsvac-td3",
        "--beta",
        "-1",
        "--out",
        "parent.mcap",
    ];
    args.extend(base);
    ok(&rsvac(&args, d));
    let parent = Recording::open(&d.join("parent.mcap")).unwrap();
    let (out, _) = ok(&rsvac(
        &[
            "fork",
            "parent.mcap",
            "--at",
            "200",
            "--beta",
            "-8",
            "--out",
            "fork.mcap",
            "-q",
        ],
        d,
    ));
    assert!(
        out.contains("forked parent.mcap") && out.contains("after step 200 with beta=-8.0"),
        "{out}"
    );
    let fork = Recording::open(&d.join("fork.mcap")).unwrap();
    let f = fork.header.fork.clone().expect("the fork's provenance");
    assert_eq!(
        (
            f.path.as_str(),
            f.sha256.as_str(),
            f.step,
            f.overrides.clone()
        ),
        (
            "parent.mcap",
            parent.sha256.as_str(),
            200,
            vec!["beta=-8.0".to_string()]
        )
    );
    assert_eq!((fork.header.beta, parent.header.beta), (-8.0, -1.0));
    let (info, _) = ok(&rsvac(&["info", "fork.mcap"], d));
    assert!(
        info.contains(&format!(
            "fork:       of parent.mcap (sha256 {}) at its snapshot after step 200",
            parent.sha256
        )),
        "{info}"
    );
    let (out, _) = ok(&rsvac(&["replay", "fork.mcap", "-q"], d));
    assert!(out.contains("reproduced: 400 steps"), "{out}");
    let evals = |r: &Recording| -> Vec<(u64, Vec<u8>)> {
        r.messages
            .iter()
            .filter(|m| m.channel == event::EVAL)
            .map(|m| (rsvac::recording::step_of(m.log_time), m.data.clone()))
            .collect()
    };
    let (a, b) = (evals(&parent), evals(&fork));
    assert_eq!(a.len(), 4);
    assert_eq!(a[..2], b[..2], "the evaluations before the fork are copied");
    assert_ne!(a[2..], b[2..], "β = −8 changed nothing after the fork");

    let o = rsvac(
        &[
            "fork",
            "parent.mcap",
            "--at",
            "200",
            "--set",
            "td3.hidden=[64, 64]",
            "--out",
            "wider.mcap",
        ],
        d,
    );
    let (stdout, stderr) = common::text(&o);
    assert_eq!(o.status.code(), Some(1), "{stdout}{stderr}");
    assert_eq!(
        stderr,
        "rsvac: cannot fork parent.mcap: td3.hidden = [64, 64] asked, [32, 32] in the snapshot: a fork keeps its parent's network sizes\n"
    );
    assert!(!d.join("wider.mcap").exists());
}
