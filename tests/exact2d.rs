//! The exact optimum of the 2D world's objective (value iteration on a grid):
//! what the paper's claims about β (§6.2, Fig. 5) mean for the objective
//! itself, free of any learning error, and the `rsvac exact2d` command.
//!
//! A coarse grid (71 nodes, 36 headings, 5×5 noise points) keeps each solve
//! near a second; `rsvac exact2d` at its default resolution gives the same
//! ordering, with the figures quoted in docs/results-2d.md ("The exact optimum of the
//! 2D world").

use rsvac::config::Stochastic2dConfig;
use rsvac::exact2d::{Outcomes, Resolution, Solution, evaluate, solve};

mod common;
use common::{ok, rsvac, text};

const COARSE: Resolution = Resolution {
    nodes: 71,
    headings: 36,
    quadrature: 5,
};

fn optimum(beta: f64) -> (Solution, Outcomes) {
    let env = Stochastic2dConfig::default();
    let sol = solve(&env, 0.9, beta, COARSE, 1e-4, 500, 2).unwrap();
    assert!(
        sol.residual < 1e-4,
        "β {beta}: converged in {} sweeps",
        sol.sweeps
    );
    let o = evaluate(&sol, 600, 1000, 7);
    (sol, o)
}

/// Fig. 5 for the optimum: risk-averse β exits mostly low and never at the
/// wall; small positive β exits mostly high and pays with the wall; the
/// risk-neutral optimum seldom hits the wall; smaller positive β hits it more.
#[test]
fn the_optimum_moves_from_the_centre_to_the_corners_as_beta_goes_from_negative_to_small_positive() {
    let (averse, a) = optimum(-3.0);
    let (neutral, n) = optimum(f64::INFINITY);
    let (seeking, s) = optimum(8.0);
    let (very, v) = optimum(2.0);
    let msg = format!("β −3 {a:?}\nneutral {n:?}\nβ 8 {s:?}\nβ 2 {v:?}");
    assert!(a.low > 0.5 && a.wall == 0.0 && a.high == 0.0, "{msg}");
    assert!(n.wall < 0.1 && n.high > n.medium && n.low == 0.0, "{msg}");
    assert!(s.high > 0.5 && s.wall > n.wall + 0.1, "{msg}");
    assert!(v.wall > s.wall, "{msg}");
    // Where the bottom exits cross: inward for β < 0, outward for small β > 0.
    assert!(
        a.mean_bottom_x < 3.0 && s.mean_bottom_x > n.mean_bottom_x,
        "{msg}"
    );
    // The entropic value at the start orders with β (Jensen): smaller
    // positive β values the lottery more, negative β less than its mean.
    let v0 = |s: &Solution| s.value([0.0, 0.0]);
    assert!(
        v0(&very) > v0(&seeking) && v0(&seeking) > v0(&neutral) && v0(&neutral) > v0(&averse),
        "V(0,0): β 2 {}, β 8 {}, neutral {}, β −3 {}",
        v0(&very),
        v0(&seeking),
        v0(&neutral),
        v0(&averse)
    );
}

/// The command prints one row per β and, with `--against`, the recording's
/// learned policy (its evaluations and its final weights) beside the optimum
/// of the recording's own world and β.
#[test]
fn exact2d_prints_the_optimum_beside_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let data = root.join("datasets/stochastic2d_beta8_seed2.mcap");
    let args = [
        "exact2d",
        "--against",
        data.to_str().unwrap(),
        "--nodes",
        "41",
        "--headings",
        "24",
        "--quadrature",
        "3",
        "--episodes",
        "100",
        "--gaussian",
    ];
    let (out, _) = ok(&rsvac(&args, dir.path()));
    let rows: Vec<&str> = out.lines().collect();
    assert!(
        rows.iter().any(|l| l.trim_start().starts_with("8 ")),
        "{out}"
    );
    assert!(
        rows.iter().any(|l| l.trim_start().starts_with("learned")),
        "{out}"
    );
    // The final weights, loaded from the attachment: their own episodes and
    // their distance from the optimum's headings.
    assert!(
        rows.iter().any(|l| l.trim_start().starts_with("final")),
        "{out}"
    );
    assert!(out.contains("weights-000029999.safetensors"), "{out}");
    assert!(out.contains("mean |Δθ|"), "{out}");
    // The final policy's own value under β = 8 and risk-neutrally, by
    // policy evaluation: at β > 0 the entropic value is at least the mean
    // (Jensen), and both are finite.
    // The number after the first `key` in `text`, a part of `out`.
    let number_in = |text: &str, key: &str| -> f64 {
        let at = text
            .find(key)
            .unwrap_or_else(|| panic!("no {key:?} in {out}"))
            + key.len();
        text[at..]
            .trim_start()
            .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == '+'))
            .next()
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("no number after {key:?} in {out}"))
    };
    let number_after = |key: &str| number_in(&out, key);
    let (own, neutral) = (number_after("V^π(0,0)"), number_after("(risk-neutral:"));
    assert!(own.is_finite() && neutral.is_finite(), "{out}");
    assert!(own >= neutral - 1e-6, "{own} < {neutral}: {out}");
    assert!(number_after("V_ψ − V^π over the states its episodes visited: mean").is_finite());
    let kl = number_after("mean KL(q* ‖ p)");
    assert!(kl.is_nan() || kl >= 0.0, "{out}");
    // `--gaussian`: against the best Gaussian ally of each state, charged its
    // KL, the policy is worth at least its risk-neutral value (p is in the
    // family) and at most its entropic one (q* is the best of all q), up to
    // the two noise rules' discretisation.
    let g = number_after("charged its KL (Eq. 11's r̂) (");
    assert!(g >= 1.0, "rounds {g}: {out}");
    let at = out.find("charged its KL").unwrap();
    let v_g = number_in(&out[at..], "V_G(0,0)");
    assert!(
        v_g >= neutral - 1.0 && v_g <= own + 1.0,
        "V_G {v_g} outside [{neutral}, {own}]: {out}"
    );
    assert!(out.contains("uncharged (r̂ = r"), "{out}");
    assert!(
        number_after("against the learner's own V_ψ, at the visited states: KL(q_G ‖ p)") >= 0.0
    );
}

#[test]
fn exact2d_refuses_bad_input_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    for args in [
        &["exact2d", "--beta", "0"][..],
        &["exact2d", "--quadrature", "4"],
        &["exact2d", "--set", "sac.gamma=1.0"],
        &["exact2d", "--set", "env.name=half_cheetah"],
        &["exact2d", "--against", "no-such-file.mcap"],
    ] {
        let o = rsvac(args, dir.path());
        let (out, err) = text(&o);
        assert!(!o.status.success(), "{args:?}: {out}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    }
}
