//! How an environment's state space is drawn. The stochastic 2D world is a
//! square whose bottom edge is split into the exit regions of Fig. 5.
//!
//! Rerun's 2D views point y down (image convention); every state is drawn
//! as (x, −y) so the square appears as in the paper, bottom edge below.

use crate::config::Config;
use crate::env::stochastic2d::{LOW_FRACTION, MEDIUM_FRACTION};
use crate::pb;

use super::layout::region_color;

/// Paper coordinates (y up) to Rerun's 2D view coordinates (y down).
pub fn screen(x: f32, y: f32) -> [f32; 2] {
    [x, -y]
}

/// A planar state space: the stochastic 2D world.
pub struct World {
    half_width: f32,
}

impl World {
    /// The drawing for the run's environment, if it has a planar one.
    pub fn for_run(cfg: &Config) -> Option<World> {
        match cfg.env.name.as_str() {
            "stochastic2d" => Some(World {
                half_width: cfg.env.stochastic2d.half_width as f32,
            }),
            _ => None,
        }
    }

    /// Where a state is drawn.
    pub fn point(&self, obs: &[f64]) -> [f32; 2] {
        screen(
            obs.first().copied().unwrap_or(0.0) as f32,
            obs.get(1).copied().unwrap_or(0.0) as f32,
        )
    }

    pub fn point_f32(&self, obs: &[f32]) -> [f32; 2] {
        screen(
            obs.first().copied().unwrap_or(0.0),
            obs.get(1).copied().unwrap_or(0.0),
        )
    }

    fn outline(&self) -> Vec<[f32; 2]> {
        let w = self.half_width;
        [[-w, -w], [w, -w], [w, w], [-w, w], [-w, -w]]
            .map(|[x, y]| screen(x, y))
            .to_vec()
    }

    /// The square and its exit regions, under `world/` and beside each field.
    pub fn log_static(&self, rec: &rerun::RecordingStream) -> anyhow::Result<()> {
        let w = self.half_width;
        let (lo, me) = (w * LOW_FRACTION as f32, w * MEDIUM_FRACTION as f32);
        let mut strips: Vec<Vec<[f32; 2]>> = Vec::new();
        let mut colors = Vec::new();
        let mut labels = Vec::new();
        let mut add = |strip: Vec<[f32; 2]>, region: pb::ExitRegion, label: &str| {
            strips.push(strip.into_iter().map(|[x, y]| screen(x, y)).collect());
            colors.push(region_color(region));
            labels.push(label.to_string());
        };
        add(vec![[-lo, -w], [lo, -w]], pb::ExitRegion::Low, "low");
        add(vec![[lo, -w], [me, -w]], pb::ExitRegion::Medium, "medium");
        add(vec![[-me, -w], [-lo, -w]], pb::ExitRegion::Medium, "medium");
        add(vec![[me, -w], [w, -w]], pb::ExitRegion::High, "high");
        add(vec![[-w, -w], [-me, -w]], pb::ExitRegion::High, "high");
        add(vec![[-w, -w], [-w, w]], pb::ExitRegion::Wall, "wall");
        add(vec![[w, -w], [w, w]], pb::ExitRegion::Wall, "wall");
        add(vec![[-w, w], [w, w]], pb::ExitRegion::Top, "top");
        let regions = rerun::LineStrips2D::new(strips)
            .with_colors(colors)
            .with_labels(labels)
            .with_radii([0.12]);
        rec.log_static("world/regions", &regions)?;
        let outline = rerun::LineStrips2D::new([self.outline()])
            .with_colors([rerun::Color::from_rgb(120, 120, 120)])
            .with_radii([0.03]);
        for root in ["world", "field/variational", "field/prior"] {
            rec.log_static(format!("{root}/square"), &outline)?;
        }
        Ok(())
    }

    /// The evaluation episodes' paths, coloured by where they left (Fig. 4).
    pub fn log_eval_paths(
        &self,
        rec: &rerun::RecordingStream,
        e: &pb::Evaluation,
        obs_dim: usize,
    ) -> anyhow::Result<()> {
        if obs_dim < 2 || e.paths.is_empty() {
            return Ok(());
        }
        let strips: Vec<Vec<[f32; 2]>> = e
            .paths
            .iter()
            .map(|p| {
                p.obs
                    .chunks_exact(obs_dim)
                    .map(|o| self.point_f32(o))
                    .collect()
            })
            .collect();
        let colors: Vec<_> = e
            .paths
            .iter()
            .map(|p| {
                if p.truncated {
                    rerun::Color::from_rgb(90, 90, 90)
                } else {
                    region_color(p.exit_region())
                }
            })
            .collect();
        rec.log(
            "world/eval",
            &rerun::LineStrips2D::new(strips)
                .with_colors(colors)
                .with_radii([0.05]),
        )?;
        Ok(())
    }
}
