//! The recordings shipped in `datasets/` (catalogue: datasets/README.md):
//! each replays bit for bit, and each shows the paper's behaviour (Fig. 5,
//! App. D.1). Also one live run, as long as CI allows.

use std::path::{Path, PathBuf};
use std::process::Command;

use rsvac::cli::info::field_shift;
use rsvac::event::{self, Event};
use rsvac::pb;
use rsvac::recording::Recording;

const AVERSE: &str = "datasets/stochastic2d_beta-3_seed2.mcap";
const SEEKING: &str = "datasets/stochastic2d_beta8_seed2.mcap";
/// β = 4 with the environment's reward in the rollouts and the score-function
/// tilt (`diagnostics.known_reward`, `model.tilt.gradient=score_function`, 8 samples).
const SEEKING_KNOWN: &str = "datasets/stochastic2d_beta4_seed1_known_reward.mcap";
/// One setting at both signs of β: the resampled E-step with the mixture
/// proposal, the environment's reward and Eq. 11's log-ratio
/// (`model.next_state.draw=resampled`, 16 candidates, `proposal=mixture`,
/// `diagnostics.known_reward`, `model.log_ratio=all`).
const AVERSE_RESAMPLED: &str = "datasets/stochastic2d_beta-3_seed1_resampled.mcap";
const SEEKING_RESAMPLED: &str = "datasets/stochastic2d_beta8_seed1_resampled.mcap";
/// Fig. 5 at the authors' β = ±1 with the defaults, nothing set but β, the
/// seed and the recording's own options (docs/results-2d.md, "Fig. 5 at the
/// authors' β = ±1"): at β = −1 with the trust region on q_d's steps that the
/// defaults take at β < 0, at β = +1 without (as the defaults there).
const DEFAULTS_MINUS_1: &str = "datasets/stochastic2d_beta-1_seed0.mcap";
const DEFAULTS_PLUS_1: &str = "datasets/stochastic2d_beta1_seed1.mcap";
/// β = −1 with the defaults before the trust region (`model.trust_region.kl = 0`).
const NO_TRUST_MINUS_1: &str = "datasets/stochastic2d_beta-1_seed2.mcap";
/// Fig. 6's risky InvertedPendulum pair: TD3 and rsVAC-TD3 (β = −8, the
/// critic on real next states with q_r's reward), the same seed, 50,000 steps.
const IP_TD3: &str = "datasets/inverted-pendulum_td3_seed1.mcap";
const IP_RSVAC_TD3: &str = "datasets/inverted-pendulum_rsvac-td3_beta-8_seed1.mcap";
const SHIPPED: [&str; 10] = [
    AVERSE,
    SEEKING,
    DEFAULTS_MINUS_1,
    NO_TRUST_MINUS_1,
    DEFAULTS_PLUS_1,
    SEEKING_KNOWN,
    AVERSE_RESAMPLED,
    SEEKING_RESAMPLED,
    IP_TD3,
    IP_RSVAC_TD3,
];

fn path(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn evals(rec: &Recording) -> Vec<pb::Evaluation> {
    rec.events(event::EVAL)
        .unwrap()
        .into_iter()
        .filter_map(|e| match e {
            Event::Eval(e) => Some(e),
            _ => None,
        })
        .collect()
}

/// The recording's host record (machine, CPU features, gemm kernels).
fn host(rec: &Recording) -> pb::Host {
    rec.host().unwrap().expect("the recording names its host")
}

/// Exit-region fractions averaged over the last `k` evaluations (20 episodes each).
fn last_fractions(rec: &Recording, k: usize) -> [f64; 5] {
    let e = evals(rec);
    let tail = &e[e.len().saturating_sub(k)..];
    let n = tail.len() as f64;
    let mean = |f: fn(&pb::Evaluation) -> f64| tail.iter().map(f).sum::<f64>() / n;
    [
        mean(|e| e.low),
        mean(|e| e.medium),
        mean(|e| e.high),
        mean(|e| e.wall),
        mean(|e| e.top),
    ]
}

/// The mean shift of q_d against p_d over the last five dynamics fields.
fn last_field_shift(rec: &Recording) -> rsvac::cli::info::FieldShift {
    let shifts: Vec<_> = rec
        .events(event::FIELD)
        .unwrap()
        .into_iter()
        .filter_map(|e| match e {
            Event::Field(f) => field_shift(&f, 7.0),
            _ => None,
        })
        .collect();
    let tail = &shifts[shifts.len().saturating_sub(5)..];
    assert!(!tail.is_empty(), "the recording holds dynamics fields");
    let n = tail.len() as f64;
    rsvac::cli::info::FieldShift {
        outward: tail.iter().map(|s| s.outward).sum::<f64>() / n,
        down: tail.iter().map(|s| s.down).sum::<f64>() / n,
        magnitude: tail.iter().map(|s| s.magnitude).sum::<f64>() / n,
    }
}

/// How much of a shipped recording the default suite replays: through the
/// first evaluation after the warm-up (`schedule.start_steps`). That prefix
/// covers training: its 1,000 updates of every network, each update's losses
/// (the metrics), the rollout batches, the dynamics field (p_d's and q_d's
/// means on the grid) and the evaluation of the trained policy are all
/// compared bit for bit, as are the evaluations of the warm-up. The
/// checkpoints' parameter hashes (every 10,000 steps) are compared by the
/// full replay, in the ignored tests below
/// (`cargo test --release --locked --features mujoco -- --ignored`).
///
/// On MuJoCo, which records no dynamics field and evaluates every 5,000
/// steps, the prefix is the warm-up with its evaluations (and their reward
/// fields) and the first 1,000 updates with their metrics and rollout batches.
fn training_prefix(rec: &Recording) -> u64 {
    let cfg = rsvac::config::Config::from_recorded_toml(&rec.header.config_toml).unwrap();
    if cfg.recording.field_every == 0 {
        return cfg.schedule.start_steps + 1000;
    }
    let every = cfg.eval.every;
    let until = (cfg.schedule.start_steps / every + 1) * every;
    assert!(
        until.is_multiple_of(cfg.recording.field_every),
        "the prefix ends with a dynamics field"
    );
    until
}

/// Replays `rel` (its first `until` steps, or all) and expects every message
/// reproduced, where this host runs the gemm kernels the recording ran on. The
/// shipped recordings ran gemm's AVX2+FMA kernels by name
/// (`schedule.kernels=portable`, src/nn/gemm.rs), which every x86-64 CPU with
/// AVX2 and FMA runs, so on such a host (an AVX-512 Xeon and an AVX2 EPYC
/// alike) they replay bit for bit. On a CPU without them the last bits differ
/// by design; there the test checks only that replay warns up front and ends
/// with a verdict, not a crash. (tests/cli.rs records and replays on every
/// host, with both kernel choices.)
fn replays(rel: &str, whole: bool) {
    replays_on(rel, whole, true)
}

/// [`replays`] on the sequential schedule (one core: the suite runs two
/// tests at a time) or on the parallel one (the E-step's and the critics'
/// workers, the products' rows split over both threads).
fn replays_on(rel: &str, whole: bool, sequential: bool) {
    let rec = Recording::open(&path(rel)).unwrap();
    let cfg = rsvac::config::Config::from_recorded_toml(&rec.header.config_toml).unwrap();
    let (then, now) = (
        rsvac::nn::gemm::recorded_kernels(&host(&rec)),
        rsvac::nn::gemm::kernel_name(cfg.schedule.kernels),
    );
    let until = training_prefix(&rec);
    assert!(
        until < rec.header.total_steps,
        "{rel}: the prefix is shorter"
    );
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_rsvac"));
    cmd.args(["replay", path(rel).to_str().unwrap(), "-q"]);
    if sequential {
        cmd.arg("--sequential");
    }
    if !whole {
        cmd.args(["--until", &until.to_string()]);
    }
    let o = cmd.output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    if then != now {
        // The replay runs, warns up front, and reports where the bits part.
        eprintln!("{rel}: recorded on gemm kernels {then}, this host runs {now}: not bit for bit");
        assert!(
            err.contains(&format!(
                "recorded on gemm kernels {then}, replaying on {now}"
            )),
            "{rel}: {err}"
        );
        assert!(matches!(o.status.code(), Some(0 | 3)), "{rel}: {out}{err}");
        return;
    }
    assert!(o.status.success(), "{rel}: {out}{err}");
    let checkpoints = |before: u64| {
        rec.events(event::CHECKPOINT)
            .unwrap()
            .iter()
            .filter(|e| e.step() < before)
            .count()
    };
    let want = match whole {
        true => format!(
            "reproduced: {} steps, {} checkpoints identical",
            rec.header.total_steps,
            checkpoints(u64::MAX)
        ),
        false => format!(
            "reproduced: first {until} of {} steps, {} checkpoints identical",
            rec.header.total_steps,
            checkpoints(until)
        ),
    };
    assert_eq!(out.trim(), want);
}

// Each shipped recording replays bit for bit through its training prefix in
// the default suite, and whole in the ignored tests: run those before a
// dataset is shipped or replaced, with
// `cargo test --release --features mujoco -- --ignored`.

#[test]
fn risk_averse_dataset_replays_through_training() {
    replays(AVERSE, false);
}

#[test]
#[ignore = "the full replay of a dataset: run with -- --ignored before shipping one"]
fn risk_averse_dataset_replays_whole() {
    replays(AVERSE, true);
}

#[test]
fn risk_seeking_dataset_replays_through_training() {
    replays(SEEKING, false);
}

#[test]
#[ignore = "the full replay of a dataset: run with -- --ignored before shipping one"]
fn risk_seeking_dataset_replays_whole() {
    replays(SEEKING, true);
}

#[test]
fn risk_seeking_with_the_known_reward_dataset_replays_through_training() {
    replays(SEEKING_KNOWN, false);
}

#[test]
#[ignore = "the full replay of a dataset: run with -- --ignored before shipping one"]
fn risk_seeking_with_the_known_reward_dataset_replays_whole() {
    replays(SEEKING_KNOWN, true);
}

#[test]
fn risk_averse_resampled_dataset_replays_through_training() {
    replays(AVERSE_RESAMPLED, false);
}

#[test]
#[ignore = "the full replay of a dataset: run with -- --ignored before shipping one"]
fn risk_averse_resampled_dataset_replays_whole() {
    replays(AVERSE_RESAMPLED, true);
}

#[test]
fn risk_seeking_resampled_dataset_replays_through_training() {
    replays(SEEKING_RESAMPLED, false);
}

#[test]
#[ignore = "the full replay of a dataset: run with -- --ignored before shipping one"]
fn risk_seeking_resampled_dataset_replays_whole() {
    replays(SEEKING_RESAMPLED, true);
}

#[test]
fn defaults_at_beta_minus_1_dataset_replays_through_training() {
    replays(DEFAULTS_MINUS_1, false);
}

#[test]
#[ignore = "the full replay of a dataset: run with -- --ignored before shipping one"]
fn defaults_at_beta_minus_1_dataset_replays_whole() {
    replays(DEFAULTS_MINUS_1, true);
}

#[test]
fn no_trust_at_beta_minus_1_dataset_replays_through_training() {
    replays(NO_TRUST_MINUS_1, false);
}

#[test]
#[ignore = "the full replay of a dataset: run with -- --ignored before shipping one"]
fn no_trust_at_beta_minus_1_dataset_replays_whole() {
    replays(NO_TRUST_MINUS_1, true);
}

#[test]
fn defaults_at_beta_plus_1_dataset_replays_through_training() {
    replays(DEFAULTS_PLUS_1, false);
}

#[test]
#[ignore = "the full replay of a dataset: run with -- --ignored before shipping one"]
fn defaults_at_beta_plus_1_dataset_replays_whole() {
    replays(DEFAULTS_PLUS_1, true);
}

#[test]
fn inverted_pendulum_td3_dataset_replays_through_training() {
    replays(IP_TD3, false);
}

#[test]
#[ignore = "the full replay of a dataset: run with -- --ignored before shipping one"]
fn inverted_pendulum_td3_dataset_replays_whole() {
    replays(IP_TD3, true);
}

#[test]
fn inverted_pendulum_rsvac_td3_dataset_replays_through_training() {
    replays(IP_RSVAC_TD3, false);
}

/// The TD3 datasets through their training prefix on the parallel schedule:
/// TD3's second critic on its own worker, rsVAC-TD3's on the E-step's, and
/// the large products' rows split over both threads, give the recorded bits.
#[test]
fn inverted_pendulum_td3_datasets_replay_on_the_parallel_schedule() {
    replays_on(IP_TD3, false, false);
    replays_on(IP_RSVAC_TD3, false, false);
}

#[test]
#[ignore = "the full replay of a dataset: run with -- --ignored before shipping one"]
fn inverted_pendulum_rsvac_td3_dataset_replays_whole() {
    replays(IP_RSVAC_TD3, true);
}

/// Every shipped recording ran the portable kernels, so that CI replays it
/// bit for bit on whichever kind of x86-64 host it gets.
#[test]
fn shipped_datasets_ran_the_portable_kernels() {
    for rel in SHIPPED {
        let rec = Recording::open(&path(rel)).unwrap();
        let cfg = rsvac::config::Config::from_recorded_toml(&rec.header.config_toml).unwrap();
        assert_eq!(
            cfg.schedule.kernels,
            rsvac::config::Kernels::Portable,
            "{rel}"
        );
        let kernels = rsvac::nn::gemm::recorded_kernels(&host(&rec));
        assert_eq!(kernels, "x86_64 avx2+fma", "{rel}");
    }
}

/// Fig. 5: negative β ends its evaluation episodes mostly in the low-risk
/// region (last ten evaluations, 20 episodes each).
#[test]
fn risk_averse_policy_exits_mostly_in_the_low_risk_region() {
    let rec = Recording::open(&path(AVERSE)).unwrap();
    assert!(rec.header.beta < 0.0);
    let [low, medium, high, wall, top] = last_fractions(&rec, 10);
    assert!(
        low >= 0.8,
        "low {low}, medium {medium}, high {high}, wall {wall}, top {top}"
    );
    assert!(
        high + wall <= 0.05,
        "low {low}, medium {medium}, high {high}, wall {wall}, top {top}"
    );
}

/// Fig. 4b, 5: small positive β aims for the high-reward corners, ignoring the
/// side walls next to them. Over the last ten evaluations the high-risk region
/// is the most frequent exit, and the corners' neighbourhood (high-risk region
/// or the walls beside it) takes most episodes.
#[test]
fn risk_seeking_policy_exits_mostly_in_the_high_risk_region() {
    let rec = Recording::open(&path(SEEKING)).unwrap();
    assert!(rec.header.beta > 0.0);
    let [low, medium, high, wall, top] = last_fractions(&rec, 10);
    let msg = format!("low {low}, medium {medium}, high {high}, wall {wall}, top {top}");
    assert!(high > medium && high > low && high > wall, "{msg}");
    assert!(high + wall >= 0.5 && low <= 0.15, "{msg}");
}

/// Fig. 5 with the authors' analytic reward in the rollouts and Eq. 15 by the
/// score function: small positive β ends most evaluation episodes in the
/// high-risk region (last ten evaluations), the rest mostly at the walls
/// beside it, and q_d pushes towards the bottom.
#[test]
fn risk_seeking_policy_with_the_known_reward_exits_mostly_high() {
    let rec = Recording::open(&path(SEEKING_KNOWN)).unwrap();
    let cfg = rsvac::config::Config::from_recorded_toml(&rec.header.config_toml).unwrap();
    assert!(
        rec.header.beta > 0.0
            && cfg.diagnostics.known_reward
            && cfg.model.tilt == rsvac::config::Tilt::ScoreFunction { samples: 8 }
    );
    let [low, medium, high, wall, top] = last_fractions(&rec, 10);
    let msg = format!("low {low}, medium {medium}, high {high}, wall {wall}, top {top}");
    assert!(high > 0.5, "{msg}");
    assert!(high + wall >= 0.8 && low <= 0.05, "{msg}");
    let field = last_field_shift(&rec);
    assert!(field.down > 0.1, "{field:?}");
}

/// Fig. 5 at both signs of β from one setting, which differs between the two
/// recordings in β alone: the resampled E-step (Theorem 2's q* with the
/// learned p_θ and V_ψ, candidates from p_θ and q_φ), the environment's
/// reward, and Eq. 11's log-ratio. Over the last ten evaluations β = −3 ends
/// mostly in the low-risk region and never near the walls; β = 8 mostly in
/// the high-risk region and the rest mostly at the walls beside it (the
/// optimum of the same objective: 98% low; 55–69% high, 24–40% wall).
#[test]
fn one_resampled_e_step_setting_is_risk_averse_and_risk_seeking_by_betas_sign() {
    let averse = Recording::open(&path(AVERSE_RESAMPLED)).unwrap();
    let seeking = Recording::open(&path(SEEKING_RESAMPLED)).unwrap();
    let config = |rec: &Recording| {
        rsvac::config::Config::from_recorded_toml(&rec.header.config_toml).unwrap()
    };
    let (a, mut b) = (config(&averse), config(&seeking));
    assert_eq!(
        a.model.next_state.resampled(),
        Some((16, rsvac::config::ResampledProposal::Mixture))
    );
    assert!(a.model.log_ratio == rsvac::config::LogRatio::All && a.diagnostics.known_reward);
    assert!(averse.header.beta < 0.0 && seeking.header.beta > 0.0);
    b.beta = a.beta;
    assert_eq!(a, b, "the two recordings differ in β alone");
    let [low, medium, high, wall, top] = last_fractions(&averse, 10);
    let msg = format!("β < 0: low {low}, medium {medium}, high {high}, wall {wall}, top {top}");
    assert!(low >= 0.8 && high + wall <= 0.05, "{msg}");
    let [low, medium, high, wall, top] = last_fractions(&seeking, 10);
    let msg = format!("β > 0: low {low}, medium {medium}, high {high}, wall {wall}, top {top}");
    assert!(high > 0.5, "{msg}");
    assert!(high + wall >= 0.8 && low <= 0.05, "{msg}");
    // q_φ, which still trains on Eq. 15 and is what the fields show, leans as
    // App. D.1 says: outward and up for β < 0, down for β > 0.
    let (fa, fs) = (last_field_shift(&averse), last_field_shift(&seeking));
    assert!(fa.outward > 0.3 && fa.down < -0.1, "β < 0: {fa:?}");
    assert!(fs.down > 0.05, "β > 0: {fs:?}");
}

/// App. D.1: for β < 0 the variational dynamics push towards the side walls
/// (and away from the rewarding bottom); for β > 0 towards the bottom, where
/// the high-reward corners are.
#[test]
fn variational_field_is_pessimistic_for_negative_and_optimistic_for_positive_beta() {
    let averse = last_field_shift(&Recording::open(&path(AVERSE)).unwrap());
    let seeking = last_field_shift(&Recording::open(&path(SEEKING)).unwrap());
    assert!(
        averse.outward > 0.3 && averse.down < -0.1,
        "β < 0: {averse:?}"
    );
    assert!(seeking.down > 0.05, "β > 0: {seeking:?}");
    assert!(
        seeking.down > averse.down + 0.3,
        "{averse:?} vs {seeking:?}"
    );
    assert!(
        averse.outward > seeking.outward + 0.5,
        "{averse:?} vs {seeking:?}"
    );
}

/// `rsvac info --rewards` checks the final reward models against the last
/// 10,000 recorded transitions: one row per way a step ended, whose counts
/// add up to those transitions, with the exits the evaluations report.
#[test]
fn info_checks_the_reward_models_against_the_recorded_rewards() {
    let o = Command::new(env!("CARGO_BIN_EXE_rsvac"))
        .args(["info", path(SEEKING).to_str().unwrap(), "--rewards"])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let table: Vec<&str> = out
        .lines()
        .skip_while(|l| !l.starts_with("reward models"))
        .skip(2)
        .collect();
    let rows: Vec<(String, u64, Vec<f64>)> = table
        .iter()
        .map(|l| {
            let (name, rest) = l.trim().split_at(14);
            let mut f = rest.split_whitespace();
            let n = f.next().unwrap().parse().unwrap();
            (
                name.trim().to_string(),
                n,
                f.map(|v| v.parse().unwrap()).collect(),
            )
        })
        .collect();
    let names: Vec<&str> = rows.iter().map(|r| r.0.as_str()).collect();
    assert!(
        names.starts_with(&["not terminal"])
            && names.contains(&"exit high")
            && names.contains(&"exit wall"),
        "{out}"
    );
    assert_eq!(rows.iter().map(|r| r.1).sum::<u64>(), 10_000, "{out}");
    for (name, _, v) in &rows {
        assert_eq!(v.len(), 4, "{out}");
        assert!(v[0] >= v[1].abs() && v[2] > 0.0, "{name}: {out}");
    }
}

/// A live risk-averse run with a fixed seed and the plain learner
/// (`docs/stochastic2d-plain.toml`: the paper's settings without the
/// authors' silent choices) but a shorter warm-up (6,000 steps, 3,000 of them
/// training after 3,000 random ones), on the portable kernels, so that it is
/// the same run on every x86-64 host with AVX2+FMA: its last three
/// evaluations (4k–6k steps) exit mostly low and never at the wall, the top
/// or the high-risk region. Measured on the same run continued to 8,000
/// steps: every evaluation from 4k steps on is 80–100% low. (With today's
/// defaults the same seed is 100% low at 4k steps and then times out in most
/// episodes, docs/results-2d.md.)
#[test]
fn live_risk_averse_run_learns_to_exit_low() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("live.mcap");
    let o = Command::new(env!("CARGO_BIN_EXE_rsvac"))
        .args([
            "record", "--beta", "-3", "--seed", "1", "--steps", "6000", "--out",
        ])
        .arg(&out)
        .arg("--config")
        .arg(path("docs/stochastic2d-plain.toml"))
        .args([
            "--set",
            "schedule.start_steps=3000",
            "--set",
            "recording.rollout_every=100",
            "--set",
            "eval.every=1000",
            "--set",
            "schedule.kernels=portable",
            // The suite runs two tests at a time on two cores: one core each.
            "--set",
            "schedule.parallel=false",
            "-q",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rec = Recording::open(&out).unwrap();
    let [low, medium, high, wall, top] = last_fractions(&rec, 3);
    let msg = format!("low {low}, medium {medium}, high {high}, wall {wall}, top {top}");
    assert!(low >= 0.8, "{msg}");
    assert!(high + wall + top == 0.0, "{msg}");
}

fn config(rec: &Recording) -> rsvac::config::Config {
    rsvac::config::Config::from_recorded_toml(&rec.header.config_toml).unwrap()
}

/// Fig. 6, risky InvertedPendulum (reward noise N(0, 10²) where x > 0.01):
/// TD3 and rsVAC-TD3 (β = −8) of the same seed both learn to hold the pole
/// for the whole episode, and while they learn rsVAC-TD3 keeps out of the
/// risky region that TD3 balances in. Recorded: TD3 spends 84–99% of its
/// evaluation steps in the region at 15k–30k steps and 56–98% at 40k–45k;
/// rsVAC-TD3 11–13% at 15k–20k and ≤ 0.4% from 25k on, where it holds the
/// pole (return ≥ 990) in every evaluation.
#[test]
fn risky_inverted_pendulum_rsvac_td3_keeps_out_of_the_region_that_td3_balances_in() {
    let (td3, rs) = (
        Recording::open(&path(IP_TD3)).unwrap(),
        Recording::open(&path(IP_RSVAC_TD3)).unwrap(),
    );
    let (c_td3, mut c_rs) = (config(&td3), config(&rs));
    assert_eq!(c_td3.agent, rsvac::config::AgentKind::Td3);
    assert_eq!(c_rs.agent, rsvac::config::AgentKind::RsvacTd3);
    assert_eq!(rs.header.beta, -8.0);
    assert_eq!(c_rs.model.next_state, rsvac::config::NextState::Real {});
    assert_eq!(
        (td3.header.seed, td3.header.env.as_str()),
        (rs.header.seed, "inverted-pendulum")
    );
    // The same run settings but the agent and its β.
    c_rs.agent = c_td3.agent;
    c_rs.beta = c_td3.beta;
    assert_eq!(c_rs, c_td3);
    let (e_td3, e_rs) = (evals(&td3), evals(&rs));
    assert_eq!(e_td3.len(), 10);
    assert_eq!(e_rs.len(), 10);
    // Both hold the pole at the end (Fig. 6: a high return for both).
    for e in [e_td3.last().unwrap(), e_rs.last().unwrap()] {
        assert!(e.mean_return >= 900.0 && e.timeout == 1.0, "{e:?}");
    }
    // While they learn (the evaluations after 10,000 and before 50,000 steps).
    let learning = |e: &[pb::Evaluation]| -> f64 {
        let w: Vec<f64> = e
            .iter()
            .filter(|e| (10_000..49_999).contains(&e.step))
            .map(|e| e.risky_fraction)
            .collect();
        w.iter().sum::<f64>() / w.len() as f64
    };
    let (r_td3, r_rs) = (learning(&e_td3), learning(&e_rs));
    assert!(r_td3 >= 0.5, "TD3 {r_td3}");
    assert!(
        r_rs <= 0.1 && r_rs * 5.0 < r_td3,
        "rsVAC-TD3 {r_rs}, TD3 {r_td3}"
    );
    // Once rsVAC-TD3 holds the pole, it keeps holding it.
    let first = e_rs.iter().position(|e| e.mean_return >= 900.0).unwrap();
    assert!(
        e_rs[first..].iter().all(|e| e.mean_return >= 900.0),
        "{e_rs:?}"
    );
}

/// The reward field of the shipped rsVAC-TD3 run (β = −8): where the reward
/// noise is (x > 0.01), p_r's σ is larger than outside, and q_r's mean sits
/// below p_r's, lower than outside and between 0 and Lemma 4's optimum
/// σ_p²/β (Eq. 20; q_r starts at p_r and moves towards it). Recorded from
/// 10k steps on: σ_p 1.2–2.7 inside (the log σ bound e¹ caps it below the
/// noise's 10) against 0.01–0.8 outside, the shift −0.19 to −0.82 inside
/// against −0.10 to +0.004 outside.
#[test]
fn the_reward_field_is_most_negative_where_the_reward_noise_is() {
    let rec = Recording::open(&path(IP_RSVAC_TD3)).unwrap();
    assert!(rec.header.beta < 0.0);
    let start = config(&rec).schedule.start_steps;
    let fields: Vec<_> = rec
        .events(event::REWARD_FIELD)
        .unwrap()
        .into_iter()
        .filter_map(|e| match e {
            Event::RewardField(f) => Some(f),
            _ => None,
        })
        .collect();
    assert_eq!(fields.len(), evals(&rec).len(), "one field per evaluation");
    let trained: Vec<_> = fields.iter().filter(|f| f.step >= start).collect();
    assert_eq!(trained.len(), 9);
    for f in trained {
        let s = rsvac::cli::info::reward_field_summary(f).unwrap();
        assert!(s.risky_n >= 1.0, "step {}: {s:?}", f.step);
        assert!(s.risky_sigma > s.safe_sigma, "step {}: {s:?}", f.step);
        assert!(
            s.risky_shift < 0.0 && s.risky_shift < s.safe_shift,
            "step {}: {s:?}",
            f.step
        );
        assert!(
            s.risky_closed_form <= s.risky_shift,
            "step {}: {s:?}",
            f.step
        );
    }
}

/// The `--beta`, `--seed`, `--steps` and `--set`s that every 2D dataset's
/// command in datasets/README.md shares, for the recording whose config is
/// `recorded`.
fn dataset_command_sets(recorded: &rsvac::config::Config) -> Vec<String> {
    let mut sets = vec![
        format!("beta={}", recorded.beta),
        format!("seed={}", recorded.seed),
        "steps=30000".into(),
        "recording.rollout_every=100".into(),
        "schedule.parallel=false".into(),
        "schedule.kernels=portable".into(),
    ];
    // Recorded while HalfCheetah's risky region defaulted to the paper's
    // text (x > −3); the default is now the authors' side. A 2D run never
    // reads env.mujoco, so this changes no number. (Every 2D dataset but
    // the trust region's β = −1.)
    if recorded.env.mujoco.half_cheetah.side
        != rsvac::config::Config::default()
            .env
            .mujoco
            .half_cheetah
            .side
    {
        sets.push("env.mujoco.half_cheetah.side=above".into());
    }
    sets
}

/// The 2D datasets recorded before the defaults took the authors' silent
/// choices (datasets/README.md) are reproduced by their commands with
/// `--config docs/stochastic2d-plain.toml`: the config that command resolves
/// to is the whole config each recording holds.
#[test]
fn the_plain_config_resolves_to_the_older_2d_datasets_configs() {
    let plain = std::fs::read_to_string(path("docs/stochastic2d-plain.toml")).unwrap();
    for (rel, extra) in [
        (
            AVERSE,
            &[
                "sac.log_std_bound=clamp",
                "env.stochastic2d.heading_density=line",
            ][..],
        ),
        (
            SEEKING,
            &[
                "sac.log_std_bound=clamp",
                "env.stochastic2d.heading_density=line",
            ][..],
        ),
        (
            AVERSE_RESAMPLED,
            &[
                "diagnostics.known_reward=true",
                "model.next_state.draw=resampled",
                "model.next_state.candidates=16",
                "model.log_ratio=all",
                "model.next_state.proposal=mixture",
            ][..],
        ),
    ] {
        let recorded = config(&Recording::open(&path(rel)).unwrap());
        let mut sets = dataset_command_sets(&recorded);
        sets.extend(extra.iter().map(|s| s.to_string()));
        let now = rsvac::config::Config::from_user(Some(&plain), &sets).unwrap();
        assert_eq!(now, recorded, "{rel}");
        let defaults = rsvac::config::Config::from_user(None, &sets).unwrap();
        assert_ne!(defaults, recorded, "{rel}: the defaults have moved on");
    }
}

/// The two recordings of Fig. 5 at the authors' β = ±1 are the defaults of
/// their time: the command in datasets/README.md, with nothing but β, the
/// seed and the recording's options set, resolves to the config each holds;
/// at β = −1 with `model.tilt.gradient=reparameterised` (the defaults before
/// the weighted fit to q*), the one made before the trust region with
/// `model.trust_region.kl=0` as well.
#[test]
fn the_beta_plus_minus_1_datasets_ran_the_defaults_of_their_time() {
    let before_fit = "model.tilt.gradient=reparameterised";
    for (rel, extra) in [
        (DEFAULTS_MINUS_1, &[before_fit][..]),
        (DEFAULTS_PLUS_1, &[][..]),
        (
            NO_TRUST_MINUS_1,
            &["model.trust_region.kl=0", before_fit][..],
        ),
    ] {
        let recorded = config(&Recording::open(&path(rel)).unwrap());
        let mut sets = dataset_command_sets(&recorded);
        let defaults = rsvac::config::Config::from_user(None, &sets).unwrap();
        sets.extend(extra.iter().map(|s| s.to_string()));
        assert_eq!(
            rsvac::config::Config::from_user(None, &sets).unwrap(),
            recorded,
            "{rel}"
        );
        // The weighted fit to q* came after the β = −1 recordings.
        assert_eq!(defaults == recorded, extra.is_empty(), "{rel}");
        assert_eq!(recorded.beta.abs(), 1.0, "{rel}");
        let trust = recorded.model.trust_region.kl;
        assert_eq!(
            trust > 0.0,
            rel == DEFAULTS_MINUS_1,
            "{rel}: trust region {trust}"
        );
    }
}

/// The last ten evaluations' exit fractions of a recording made at `beta`,
/// with the time-outs: [low, medium, high, wall, top, timeout], and the index
/// of the most frequent.
fn exits_at(rel: &str, beta: f64) -> ([f64; 6], usize) {
    let rec = Recording::open(&path(rel)).unwrap();
    assert_eq!(rec.header.beta, beta, "{rel}");
    let [low, medium, high, wall, top] = last_fractions(&rec, 10);
    let f = [
        low,
        medium,
        high,
        wall,
        top,
        1.0 - (low + medium + high + wall + top),
    ];
    let first = (0..6).max_by(|&i, &j| f[i].total_cmp(&f[j])).unwrap();
    (f, first)
}

/// Fig. 5 at β = +1 with the defaults: over the last ten evaluations the
/// high-risk region is the most frequent exit and the low-risk region takes
/// at most 10% of episodes (recorded: high 62%, medium 27%, wall 11%, low 0).
#[test]
fn defaults_at_beta_plus_1_exit_mostly_high_and_seldom_low() {
    let (f, first) = exits_at(DEFAULTS_PLUS_1, 1.0);
    let [low, _, high, ..] = f;
    assert!(
        first == 2 && f.iter().filter(|&&x| x == high).count() == 1,
        "{f:?}"
    );
    assert!(low <= 0.10, "{f:?}");
}

/// Fig. 5 at β = −1 with the defaults (the trust region on q_d's steps):
/// Fig. 5's goal, low first with wall + top ≤ 10% over the last ten
/// evaluations (recorded: 100% low), and a policy that keeps its mind:
/// after 20k steps no evaluation has an episode at a wall or the top and
/// successive evaluations' exits move by at most 5% of their episodes
/// (recorded: churn 0, every evaluation 100% low).
#[test]
fn defaults_at_beta_minus_1_meet_the_goal_and_keep_to_it() {
    let (f, first) = exits_at(DEFAULTS_MINUS_1, -1.0);
    let [_, _, _, wall, top, _] = f;
    assert!(
        first == 0 && f.iter().filter(|&&x| x == f[0]).count() == 1,
        "{f:?}"
    );
    assert!(wall + top <= 0.10, "{f:?}");
    let rec = Recording::open(&path(DEFAULTS_MINUS_1)).unwrap();
    let churn = rsvac::cli::info::Churn::of(&evals(&rec), 20_000).unwrap();
    assert!(churn.pairs >= 9, "{churn:?}");
    assert!(churn.mean <= 0.05 && churn.flips == 0, "{churn:?}");
    assert_eq!(churn.worst_wall_top.0, 0.0, "{churn:?}");
}

/// β = −1 with the defaults before the trust region: over the last ten
/// evaluations the low-risk region is the most frequent exit and the side
/// walls and the high-risk region take none (recorded: low 50%, top 30%,
/// timeout 20%). The top exits and time-outs are the gap to the goal that
/// docs/results-2d.md measures (q_d 6–7 nats from p_d at β = −1), and its
/// evaluations after 20k steps move more (churn 0.33, three of nine
/// successive pairs moving half their episodes, against 0).
#[test]
fn no_trust_at_beta_minus_1_exit_mostly_low_and_never_at_the_walls() {
    let (f, first) = exits_at(NO_TRUST_MINUS_1, -1.0);
    let [low, _, high, wall, ..] = f;
    assert!(
        first == 0 && f.iter().filter(|&&x| x == low).count() == 1,
        "{f:?}"
    );
    assert!(wall + high <= 0.05, "{f:?}");
}
