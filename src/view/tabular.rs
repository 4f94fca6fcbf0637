//! The tabular experiments in Rerun: the three-arms certainty equivalents
//! over β (Fig. 1), grid heatmaps of values, KL and state visits (Fig. 2),
//! and learning curves and β under dual optimisation (Fig. 3).

use rerun::external::ndarray::Array2;

use crate::pb;

/// Fig. 1: β·Q_a per action, one series per sign of β, on the `beta_index`
/// timeline (the sweep position; β itself is logged beside it).
pub fn soft_q(rec: &rerun::RecordingStream, m: &pb::SoftQ) -> anyhow::Result<()> {
    rec.set_time_sequence("beta_index", m.step as i64);
    let side = if m.beta > 0.0 { "positive" } else { "negative" };
    for (a, ce) in m.actions.iter().zip(&m.certainty_equivalent) {
        rec.log(
            format!("three_arms/{side}/{a}"),
            &rerun::Scalars::single(*ce),
        )?;
    }
    rec.log(
        format!("three_arms/{side}/beta"),
        &rerun::Scalars::single(m.beta),
    )?;
    rec.log(
        format!("three_arms/{side}/best"),
        &rerun::Scalars::single(m.best as f64),
    )?;
    Ok(())
}

fn heat(rows: u32, cols: u32, v: impl Iterator<Item = f64>) -> anyhow::Result<rerun::Tensor> {
    let data: Vec<f64> = v.collect();
    let a = Array2::from_shape_vec((rows as usize, cols as usize), data)?;
    Ok(rerun::Tensor::try_from(a)?.with_dim_names(["row", "col"]))
}

/// One iteration of a grid learner: its value and KL maps, and scalars.
pub fn iteration(rec: &rerun::RecordingStream, m: &pb::TabularIteration) -> anyhow::Result<()> {
    rec.set_time_sequence("iteration", m.step as i64);
    let root = format!("grid/{}", m.method);
    let cells = (m.rows * m.cols) as usize;
    if m.value.len() >= cells {
        rec.log(
            format!("{root}/value"),
            &heat(m.rows, m.cols, m.value.iter().copied())?,
        )?;
    }
    if m.kl_state.len() >= cells {
        rec.log(
            format!("{root}/kl"),
            &heat(m.rows, m.cols, m.kl_state.iter().copied())?,
        )?;
    }
    for (name, v) in [
        ("expected_return", m.expected_return),
        ("bound", m.bound),
        ("kl", m.kl),
        ("beta", m.beta),
        ("policy_change", m.policy_change),
    ] {
        if v.is_finite() {
            rec.log(
                format!("curves/{name}/{}", m.method),
                &rerun::Scalars::single(v),
            )?;
        }
    }
    rec.disable_timeline("iteration");
    Ok(())
}

/// Fig. 2b–d: the visit histogram of one policy.
pub fn visits(rec: &rerun::RecordingStream, m: &pb::StateVisits) -> anyhow::Result<()> {
    let name = if m.method.starts_with("rsvac") {
        format!("{}_beta{}", m.method, m.beta)
    } else {
        m.method.clone()
    };
    // A final result: static, so it shows whatever the time cursor.
    rec.log_static(
        format!("visits/{name}"),
        &heat(m.rows, m.cols, m.counts.iter().map(|&c| c as f64))?,
    )?;
    rec.log(
        "log",
        &rerun::TextLog::new(format!(
            "{name}: {} episodes, {} cliff falls, goal reached {} times in {:.1} steps on average",
            m.episodes, m.cliff_falls, m.reached_goal, m.mean_steps_to_goal
        )),
    )?;
    Ok(())
}
