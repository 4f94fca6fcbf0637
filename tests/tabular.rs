//! The tabular experiments end to end (issue 4): the commands, their
//! recordings (replayed bit for bit), their figures and their Rerun drawing.
//! The closed-form and behaviour checks are unit tests in src/tabular.

use std::process::Output;

mod common;
use common::rsvac;
use rsvac::event;

/// stdout of a run that must have succeeded.
fn ok(o: &Output) -> String {
    common::ok(o).0
}
use rsvac::recording::Recording;

#[test]
fn three_arms_reports_switch_points_records_replays_plots_and_draws() {
    let d = tempfile::tempdir().unwrap();
    let out = ok(&rsvac(&["tabular", "three-arms", "--out", "t"], d.path()));
    let switches: Vec<&str> = out.lines().filter(|l| l.contains("switch:")).collect();
    assert_eq!(switches.len(), 2, "{out}");
    assert!(switches[0].contains("right → left at β = 5.2568"), "{out}");
    assert!(switches[1].contains("left → down at β = -1.6410"), "{out}");
    let svg = std::fs::read_to_string(d.path().join("t/three_arms.svg")).unwrap();
    assert!(
        svg.contains("<svg") && svg.contains("polyline"),
        "an SVG with curves"
    );
    let rec = Recording::open(&d.path().join("t/three_arms.mcap")).unwrap();
    assert_eq!(rec.count(event::SOFT_Q), 800, "400 β per sign");
    assert_eq!(rec.count(event::SWITCH), 2);
    assert_eq!(rec.header.env, "three-arms");
    let r = ok(&rsvac(&["replay", "t/three_arms.mcap"], d.path()));
    assert!(r.starts_with("reproduced: 804 messages identical"), "{r}");
    ok(&rsvac(
        &["view", "t/three_arms.mcap", "--rrd", "t.rrd"],
        d.path(),
    ));
    let s = rsvac::view::rrd::summarise(&d.path().join("t.rrd")).unwrap();
    for a in ["left", "down", "right"] {
        assert_eq!(s.rows(&format!("/three_arms/positive/{a}")), 400);
        assert_eq!(s.rows(&format!("/three_arms/negative/{a}")), 400);
    }
}

const SMALL: [&str; 10] = [
    "--set",
    "seeds=2",
    "--set",
    "sampled.episodes=500",
    "--set",
    "qlearning.episodes=4000",
    "--set",
    "dual.iters=60",
    "--set",
    "visit_episodes=200",
];

#[test]
fn cliff_records_every_part_replays_bit_for_bit_and_is_deterministic() {
    let d = tempfile::tempdir().unwrap();
    let mut args = vec!["tabular", "cliff", "--out", "a"];
    args.extend(SMALL);
    let out = ok(&rsvac(&args, d.path()));
    assert!(
        out.contains("rsVAC β = 1") && out.contains("rsVAC β = -0.5"),
        "{out}"
    );
    for f in ["a/cliff.mcap", "a/cliff_visits.svg", "a/cliff_curves.svg"] {
        assert!(d.path().join(f).exists(), "{f}");
    }
    let rec = Recording::open(&d.path().join("a/cliff.mcap")).unwrap();
    assert_eq!(rec.count(event::VISITS), 3, "Q-learning, β = 1, β = −0.5");
    // Every visit episode's transitions, and the visit counts agree with them.
    let mut visits_total = 0u64;
    for e in rec.events(event::VISITS).unwrap() {
        if let rsvac::event::Event::Visits(v) = e {
            assert_eq!(v.episodes, 200);
            visits_total += v.counts.iter().sum::<u64>();
        }
    }
    let transitions = rec.count(event::TRANSITION) as u64;
    // Each episode counts its start cell once, then one cell per transition
    // (the absorbing end state after the goal is not a cell).
    let goal_ends: u64 = rec
        .events(event::VISITS)
        .unwrap()
        .iter()
        .map(|e| match e {
            rsvac::event::Event::Visits(v) => v.reached_goal as u64,
            _ => 0,
        })
        .sum();
    assert_eq!(visits_total, transitions + 600 - goal_ends);
    // Iterations: EM for each β, Q-learning curves per seed, dual β per start,
    // and q_d per state-action on each rsVAC run's last iteration.
    let its = rec.events(event::ITERATION).unwrap();
    let methods: std::collections::BTreeSet<String> = its
        .iter()
        .filter_map(|e| match e {
            rsvac::event::Event::Iteration(m) => Some(m.method.clone()),
            _ => None,
        })
        .collect();
    for m in [
        "rsvac_beta1",
        "rsvac_beta-0.5",
        "q-learning_seed0",
        "q-learning_seed1",
        "rsvac-dual_from0.3",
        "rsvac-dual_from-3",
    ] {
        assert!(methods.contains(m), "{m} missing: {methods:?}");
    }
    assert!(
        its.iter().any(
            |e| matches!(e, rsvac::event::Event::Iteration(m) if m.q_dynamics.len() == 96 * 4)
        )
    );
    // Replay re-runs the recorded config and compares every message: the
    // same config gives the same messages. Another seed differs.
    let r = ok(&rsvac(&["replay", "a/cliff.mcap"], d.path()));
    assert!(r.starts_with("reproduced:"), "{r}");
    let mut args = vec!["tabular", "cliff", "--out", "c", "--seed", "7"];
    args.extend(SMALL);
    ok(&rsvac(&args, d.path()));
    let o = rsvac(&["diff", "a/cliff.mcap", "c/cliff.mcap"], d.path());
    assert_eq!(o.status.code(), Some(3));
    // Rerun: one heatmap per policy and a curve per learner.
    ok(&rsvac(
        &["view", "a/cliff.mcap", "--rrd", "a.rrd"],
        d.path(),
    ));
    let s = rsvac::view::rrd::summarise(&d.path().join("a.rrd")).unwrap();
    assert_eq!(s.entities["/visits/rsvac_beta1"].static_rows, 1);
    assert_eq!(s.entities["/visits/q-learning"].static_rows, 1);
    assert!(s.rows("/curves/beta/rsvac-dual_from1") == 60);
    assert!(
        s.entities["/visits/rsvac_beta-0.5"]
            .components
            .keys()
            .any(|c| c.starts_with("Tensor"))
    );
}

#[test]
fn bad_tabular_input_gets_one_line() {
    let d = tempfile::tempdir().unwrap();
    for args in [
        vec!["tabular", "cliff", "--set", "grid.slip=2"],
        vec!["tabular", "cliff", "--set", "nope=1"],
        vec!["tabular", "cliff", "--set", "rsvac.betas=[0.0]"],
        vec!["tabular", "three-arms", "--set", "three_arms.points=1"],
        vec!["tabular", "cliff", "--set", "grid.layout=[\"S..\"]"],
    ] {
        let o = rsvac(&args, d.path());
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.starts_with("rsvac: "), "{err}");
    }
}
