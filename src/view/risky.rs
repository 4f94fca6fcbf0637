//! The MuJoCo tasks in the viewer: the x-position over time with the risky
//! region marked (§6.3). `env/x/position` is every step's post-step x;
//! `env/x/risky` repeats it, as red points, on the steps inside the region;
//! `env/x/threshold` is the region's bound, drawn across each episode.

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
