//! The MuJoCo body in 3D (cargo feature `mujoco`): every geom of the task's
//! model as a Rerun primitive — capsules, spheres, cylinders, ellipsoids,
//! boxes, the floor — posed by MuJoCo's forward kinematics from each recorded
//! observation's qpos (`env::mujoco::Kinematics`), with the risky region as a
//! translucent slab and the body drawn red while its x is inside it.
//!
//! | entity | archetype | one row per |
//! |---|---|---|
//! | `body/floor`, `body/risky_region` | Boxes3D (static) | — |
//! | `body/capsules`, `body/spheres`, … | the geoms of each shape, posed | environment step |
//! | `eval/body/capsules`, … | the same for the recorded evaluation episode, on the `eval_t` timeline (its step), at the evaluation's `step` | evaluation step |

use crate::config::{Config, MUJOCO_ENVS, RiskyConfig, RiskySide};
use crate::env::mujoco::{Geom, Kinematics, Pose, Shape};
use crate::pb;

/// How far the floor and the slab of the risky region reach (from the
/// origin, from the bound): the viewer frames the scene's bounds, so farther
/// would shrink the body to a dot.
const REACH: f64 = 8.0;

/// The red of a body inside the risky region (the 2D world's high-risk red).
fn risky_color() -> rerun::Color {
    crate::view::layout::region_color(pb::ExitRegion::High)
}

pub struct BodyTrack {
    kin: Kinematics,
    region: RiskyConfig,
}

impl BodyTrack {
    /// The body of a run on a MuJoCo environment. `Ok(None)` elsewhere; an
    /// error where the task's model cannot be loaded (no `scripts/setup`).
    pub fn for_run(cfg: &Config) -> anyhow::Result<Option<BodyTrack>> {
        let name = cfg.env.name.as_str();
        let Some(region) = MUJOCO_ENVS
            .contains(&name)
            .then(|| cfg.env.mujoco.risky(name).copied())
            .flatten()
        else {
            return Ok(None);
        };
        let assets = crate::env::mujoco::assets_dir(&cfg.env.mujoco.assets);
        let kin = Kinematics::new(name, &assets)?;
        Ok(Some(BodyTrack { kin, region }))
    }

    /// The floor and the risky region's slab.
    pub fn log_static(&mut self, rec: &rerun::RecordingStream) -> anyhow::Result<()> {
        let poses = self.kin.pose(&[]);
        let (mut centres, mut halves) = (Vec::new(), Vec::new());
        for (g, p) in self.kin.geoms().iter().zip(&poses) {
            if let Shape::Plane { half } = g.shape {
                // MuJoCo's 0 is an infinite plane; every plane is drawn as
                // far as REACH along x and 3 across.
                let h = |v: f64, cap: f64| if v > 0.0 { v.min(cap) } else { cap };
                centres.push(f32x3(p.pos));
                halves.push([h(half[0], REACH) as f32, h(half[1], 3.0) as f32, 0.005]);
            }
        }
        let has_floor = !centres.is_empty();
        if has_floor {
            rec.log_static(
                "body/floor",
                &rerun::Boxes3D::from_centers_and_half_sizes(centres, halves)
                    .with_colors([rerun::Color::from_unmultiplied_rgba(90, 100, 110, 255)])
                    .with_fill_mode(rerun::FillMode::Solid),
            )?;
        }
        // A model without a floor (InvertedPendulum: a cart on a 2 m rail)
        // gets a slab of its own size.
        let reach = if has_floor { REACH } else { 2.0 };
        let t = self.region.threshold;
        let (lo, hi) = match self.region.side {
            RiskySide::Above => (t, t + reach),
            RiskySide::Below => (t - reach, t),
        };
        let red = risky_color();
        let [r, g, b, _] = red.to_array();
        rec.log_static(
            "body/risky_region",
            &rerun::Boxes3D::from_centers_and_half_sizes(
                [[((lo + hi) / 2.0) as f32, 0.0, 1.0]],
                [[((hi - lo) / 2.0) as f32, 3.0, 1.0]],
            )
            .with_colors([rerun::Color::from_unmultiplied_rgba(r, g, b, 40)])
            .with_fill_mode(rerun::FillMode::Solid),
        )?;
        Ok(())
    }

    /// Poses the body at observation `obs` (qpos first) under `root`
    /// (`body` or `eval/body`); the caller has set the time.
    pub fn pose(
        &mut self,
        rec: &rerun::RecordingStream,
        root: &str,
        obs: &[f64],
    ) -> anyhow::Result<()> {
        let risky = obs.first().is_some_and(|&x| self.region.contains(x));
        let poses = self.kin.pose(obs);
        let shapes = Shapes::of(self.kin.geoms(), &poses, risky);
        shapes.log(rec, root)
    }

    /// The first recorded evaluation episode (observations `obs_dim` wide),
    /// one pose per step on the `eval_t` timeline.
    pub fn eval(
        &mut self,
        rec: &rerun::RecordingStream,
        e: &pb::Evaluation,
        obs_dim: usize,
    ) -> anyhow::Result<()> {
        let Some(path) = e.paths.first() else {
            return Ok(());
        };
        if obs_dim < self.kin.nq() {
            return Ok(());
        }
        for (t, obs) in path.obs.chunks_exact(obs_dim).enumerate() {
            rec.set_time_sequence("eval_t", t as i64);
            let obs: Vec<f64> = obs.iter().map(|&v| f64::from(v)).collect();
            self.pose(rec, "eval/body", &obs)?;
        }
        rec.disable_timeline("eval_t");
        Ok(())
    }
}

fn f32x3(v: [f64; 3]) -> [f32; 3] {
    [v[0] as f32, v[1] as f32, v[2] as f32]
}

/// MuJoCo's row-major rotation matrix as a unit quaternion (x, y, z, w).
pub fn quaternion(m: &[f64; 9]) -> [f32; 4] {
    let (m00, m01, m02) = (m[0], m[1], m[2]);
    let (m10, m11, m12) = (m[3], m[4], m[5]);
    let (m20, m21, m22) = (m[6], m[7], m[8]);
    let trace = m00 + m11 + m22;
    let (x, y, z, w) = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    } else if m00 > m11 && m00 > m22 {
        let s = (1.0 + m00 - m11 - m22).sqrt() * 2.0;
        (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    } else if m11 > m22 {
        let s = (1.0 + m11 - m00 - m22).sqrt() * 2.0;
        ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    } else {
        let s = (1.0 + m22 - m00 - m11).sqrt() * 2.0;
        ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)
    };
    [x as f32, y as f32, z as f32, w as f32]
}

/// The posed geoms, grouped by Rerun archetype.
#[derive(Default)]
struct Shapes {
    capsules: Group,
    spheres: Group,
    cylinders: Group,
    ellipsoids: Group,
    boxes: Group,
}

#[derive(Default)]
struct Group {
    centres: Vec<[f32; 3]>,
    quats: Vec<rerun::Quaternion>,
    /// (radius, length) for capsules and cylinders; half sizes otherwise.
    sizes: Vec<[f32; 3]>,
    colors: Vec<rerun::Color>,
}

impl Group {
    fn push(&mut self, centre: [f64; 3], p: &Pose, size: [f64; 3], color: rerun::Color) {
        self.centres.push(f32x3(centre));
        self.quats
            .push(rerun::Quaternion::from_xyzw(quaternion(&p.mat)));
        self.sizes.push(f32x3(size));
        self.colors.push(color);
    }
}

impl Shapes {
    fn of(geoms: &[Geom], poses: &[Pose], risky: bool) -> Shapes {
        let mut s = Shapes::default();
        for (g, p) in geoms.iter().zip(poses) {
            let color = match risky {
                true => risky_color(),
                false => {
                    let c = g.rgba.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
                    rerun::Color::from_unmultiplied_rgba(c[0], c[1], c[2], c[3])
                }
            };
            match g.shape {
                Shape::Plane { .. } => {}
                Shape::Capsule {
                    radius,
                    half_length,
                } => {
                    // Rerun's capsule runs from its origin along +z: start
                    // at the geom's −z end.
                    let start = [
                        p.pos[0] - p.mat[2] * half_length,
                        p.pos[1] - p.mat[5] * half_length,
                        p.pos[2] - p.mat[8] * half_length,
                    ];
                    s.capsules
                        .push(start, p, [radius, 2.0 * half_length, 0.0], color);
                }
                Shape::Cylinder {
                    radius,
                    half_length,
                } => s
                    .cylinders
                    .push(p.pos, p, [radius, 2.0 * half_length, 0.0], color),
                Shape::Sphere { radius } => {
                    s.spheres.push(p.pos, p, [radius; 3], color);
                }
                Shape::Ellipsoid { half } => s.ellipsoids.push(p.pos, p, half, color),
                Shape::Box { half } => s.boxes.push(p.pos, p, half, color),
            }
        }
        s
    }

    fn log(self, rec: &rerun::RecordingStream, root: &str) -> anyhow::Result<()> {
        let solid = rerun::FillMode::Solid;
        let c = self.capsules;
        if !c.centres.is_empty() {
            rec.log(
                format!("{root}/capsules"),
                &rerun::Capsules3D::from_lengths_and_radii(
                    c.sizes.iter().map(|s| s[1]),
                    c.sizes.iter().map(|s| s[0]),
                )
                .with_translations(c.centres)
                .with_quaternions(c.quats)
                .with_colors(c.colors),
            )?;
        }
        let c = self.cylinders;
        if !c.centres.is_empty() {
            rec.log(
                format!("{root}/cylinders"),
                &rerun::Cylinders3D::from_lengths_and_radii(
                    c.sizes.iter().map(|s| s[1]),
                    c.sizes.iter().map(|s| s[0]),
                )
                .with_centers(c.centres)
                .with_quaternions(c.quats)
                .with_colors(c.colors)
                .with_fill_mode(solid),
            )?;
        }
        for (name, c) in [("spheres", self.spheres), ("ellipsoids", self.ellipsoids)] {
            if !c.centres.is_empty() {
                rec.log(
                    format!("{root}/{name}"),
                    &rerun::Ellipsoids3D::from_centers_and_half_sizes(c.centres, c.sizes)
                        .with_quaternions(c.quats)
                        .with_colors(c.colors)
                        .with_fill_mode(solid),
                )?;
            }
        }
        let c = self.boxes;
        if !c.centres.is_empty() {
            rec.log(
                format!("{root}/boxes"),
                &rerun::Boxes3D::from_centers_and_half_sizes(c.centres, c.sizes)
                    .with_quaternions(c.quats)
                    .with_colors(c.colors)
                    .with_fill_mode(solid),
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::quaternion;

    /// The quaternion rotates as the matrix does, on every branch of the
    /// conversion (trace > 0, and each diagonal element the largest).
    #[test]
    fn quaternions_rotate_as_their_matrices() {
        let rot = |q: [f32; 4], v: [f64; 3]| {
            let [x, y, z, w] = q.map(f64::from);
            // v' = v + 2w(u × v) + 2u × (u × v), u = (x, y, z)
            let cross = |a: [f64; 3], b: [f64; 3]| {
                [
                    a[1] * b[2] - a[2] * b[1],
                    a[2] * b[0] - a[0] * b[2],
                    a[0] * b[1] - a[1] * b[0],
                ]
            };
            let u = [x, y, z];
            let c1 = cross(u, v);
            let c2 = cross(u, c1);
            [0, 1, 2].map(|i| v[i] + 2.0 * w * c1[i] + 2.0 * c2[i])
        };
        let axis_angle = |axis: [f64; 3], a: f64| {
            let n = (axis[0].powi(2) + axis[1].powi(2) + axis[2].powi(2)).sqrt();
            let [x, y, z] = axis.map(|v| v / n);
            let (c, s) = (a.cos(), a.sin());
            let t = 1.0 - c;
            [
                t * x * x + c,
                t * x * y - s * z,
                t * x * z + s * y,
                t * x * y + s * z,
                t * y * y + c,
                t * y * z - s * x,
                t * x * z - s * y,
                t * y * z + s * x,
                t * z * z + c,
            ]
        };
        for (axis, angle) in [
            ([0.0, 0.0, 1.0], 0.3),
            ([1.0, 0.0, 0.0], 3.0),
            ([0.0, 1.0, 0.0], 3.1),
            ([0.0, 0.0, 1.0], -3.0),
            ([1.0, 2.0, -0.5], 1.7),
        ] {
            let m = axis_angle(axis, angle);
            let q = quaternion(&m);
            let norm: f32 = q.iter().map(|v| v * v).sum();
            assert!((norm - 1.0).abs() < 1e-5, "{q:?}");
            for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, -0.2, 0.9]] {
                let want = [0, 1, 2].map(|i| (0..3).map(|j| m[i * 3 + j] * v[j]).sum::<f64>());
                let got = rot(q, v);
                for i in 0..3 {
                    assert!(
                        (got[i] - want[i]).abs() < 1e-5,
                        "{axis:?} {angle}: {got:?} vs {want:?}"
                    );
                }
            }
        }
    }
}
