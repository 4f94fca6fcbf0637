//! The MuJoCo tasks in the viewer: the x-position over time with the risky
//! region marked (§6.3). `env/x/position` is every step's post-step x;
//! `env/x/risky` repeats it, as red points, on the steps inside the region;
//! `env/x/threshold` is the region's bound, drawn across each episode.
//! `reward_field/*` are bar charts over bins of x of each evaluation's reward
//! field (`pb::RewardField`): q_r's shift μ_q − μ_p beside Lemma 4's σ_p²/β,
//! σ_p, and the fraction of each bin's transitions in the region.

use crate::config::{Config, MUJOCO_ENVS, RiskyConfig, RiskySide};
use crate::pb;
use crate::view::layout::region_color;

pub struct RiskyTrack {
    region: RiskyConfig,
}

impl RiskyTrack {
    /// The track of a run on a MuJoCo environment, else `None`.
    pub fn for_run(cfg: &Config) -> Option<RiskyTrack> {
        MUJOCO_ENVS
            .contains(&cfg.env.name.as_str())
            .then(|| cfg.env.mujoco.risky(&cfg.env.name).copied())
            .flatten()
            .map(|region| RiskyTrack { region })
    }

    pub fn log_static(&self, rec: &rerun::RecordingStream) -> anyhow::Result<()> {
        let side = match self.region.side {
            RiskySide::Above => ">",
            RiskySide::Below => "<",
        };
        rec.log_static(
            "env/x/position",
            &rerun::SeriesLines::new()
                .with_names(["x-position"])
                .with_colors([rerun::Color::from_rgb(60, 110, 220)]),
        )?;
        rec.log_static(
            "env/x/risky",
            &rerun::SeriesPoints::new()
                .with_names([format!(
                    "in the risky region (x {side} {})",
                    self.region.threshold
                )])
                // Red, as the high-risk region of the 2D world.
                .with_colors([region_color(pb::ExitRegion::High)])
                .with_marker_sizes([2.0]),
        )?;
        rec.log_static(
            "env/x/threshold",
            &rerun::SeriesLines::new()
                .with_names(["risky-region bound"])
                .with_colors([rerun::Color::from_rgb(150, 150, 150)]),
        )?;
        for (path, name) in [
            (
                "eval/risky_fraction",
                "fraction of steps in the risky region",
            ),
            ("eval/exits/terminated", "terminated"),
        ] {
            rec.log_static(path, &rerun::SeriesLines::new().with_names([name]))?;
        }
        Ok(())
    }

    /// Draws one transition (the caller has set the step).
    pub fn transition(
        &self,
        rec: &rerun::RecordingStream,
        t: &pb::Transition,
    ) -> anyhow::Result<()> {
        let Some(info) = &t.info else {
            return Ok(());
        };
        let x = info.x_position;
        rec.log("env/x/position", &rerun::Scalars::single(x))?;
        if info.in_risky_region {
            rec.log("env/x/risky", &rerun::Scalars::single(x))?;
        }
        if t.t == 0 || t.terminated || t.truncated {
            rec.log(
                "env/x/threshold",
                &rerun::Scalars::single(self.region.threshold),
            )?;
        }
        Ok(())
    }
}

/// Draws a reward field (the caller has set the step): one bar per bin of x
/// that the evaluation visited, centred on the bin.
pub fn reward_field(rec: &rerun::RecordingStream, f: &pb::RewardField) -> anyhow::Result<()> {
    let b = f.count.len();
    if f.edges.len() != b + 1 {
        return Ok(());
    }
    let used: Vec<usize> = (0..b).filter(|&i| f.count[i] > 0).collect();
    let centres: Vec<f64> = used
        .iter()
        .map(|&i| 0.5 * (f.edges[i] + f.edges[i + 1]))
        .collect();
    let widths: Vec<f32> = used
        .iter()
        .map(|&i| (0.9 * (f.edges[i + 1] - f.edges[i])) as f32)
        .collect();
    let shift = rerun::Color::from_rgb(200, 60, 160);
    let prior = rerun::Color::from_rgb(150, 150, 150);
    for (path, values, color) in [
        ("reward_field/shift/variational", &f.mean_shift, shift),
        (
            "reward_field/shift/closed_form",
            &f.closed_form_shift,
            prior,
        ),
        ("reward_field/sigma/prior", &f.sigma_prior, prior),
        (
            "reward_field/sigma/variational",
            &f.sigma_variational,
            shift,
        ),
        (
            "reward_field/risky",
            &f.risky,
            region_color(pb::ExitRegion::High),
        ),
        ("reward_field/dx/prior", &f.dx_prior, prior),
        ("reward_field/dx/variational", &f.dx_variational, shift),
    ] {
        if values.len() != b {
            continue;
        }
        let v: Vec<f32> = used.iter().map(|&i| values[i]).collect();
        rec.log(
            path,
            &rerun::BarChart::new(v)
                .with_abscissa(centres.clone())
                .with_widths(widths.clone())
                .with_color(color),
        )?;
    }
    Ok(())
}
