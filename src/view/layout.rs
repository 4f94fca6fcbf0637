//! The viewer layout (a blueprint sent from Rust) and the colours shared by
//! every view.

use rerun::blueprint::components::PanelState;
use rerun::blueprint::{
    BarChartView, Blueprint, BlueprintPanel, Grid, Horizontal, SelectionPanel, Spatial2DView,
    Spatial3DView, TensorView, TextLogView, TimePanel, TimeSeriesView, Vertical,
};

use crate::pb::ExitRegion;

/// Fig. 5's regions: low green, medium amber, high red; walls dark, top grey.
pub fn region_color(r: ExitRegion) -> rerun::Color {
    match r {
        ExitRegion::Low => rerun::Color::from_rgb(46, 160, 67),
        ExitRegion::Medium => rerun::Color::from_rgb(230, 160, 20),
        ExitRegion::High => rerun::Color::from_rgb(215, 40, 40),
        ExitRegion::Wall => rerun::Color::from_rgb(60, 60, 60),
        ExitRegion::Top => rerun::Color::from_rgb(150, 150, 150),
        ExitRegion::None => rerun::Color::from_rgb(90, 90, 90),
    }
}

/// One colour per probe action of the field (up, right, down, left), as Fig. 7.
pub fn action_color(j: usize) -> rerun::Color {
    const C: [(u8, u8, u8); 4] = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40)];
    let (r, g, b) = C[j % C.len()];
    rerun::Color::from_rgb(r, g, b)
}

/// Names and colours of the time series, logged once as static data.
pub fn log_series_styles(rec: &rerun::RecordingStream) -> anyhow::Result<()> {
    for (path, name, color) in [
        ("eval/exits/low", "low", region_color(ExitRegion::Low)),
        (
            "eval/exits/medium",
            "medium",
            region_color(ExitRegion::Medium),
        ),
        ("eval/exits/high", "high", region_color(ExitRegion::High)),
        ("eval/exits/wall", "wall", region_color(ExitRegion::Wall)),
        ("eval/exits/top", "top", region_color(ExitRegion::Top)),
        (
            "eval/exits/timeout",
            "timeout",
            rerun::Color::from_rgb(120, 80, 200),
        ),
    ] {
        rec.log_static(
            path,
            &rerun::SeriesLines::new()
                .with_names([name])
                .with_colors([color]),
        )?;
    }
    for (path, name) in [
        ("train/beta", "β"),
        ("train/kl/dynamics", "KL(q_d‖p_d)"),
        ("train/kl/reward", "KL(q_r‖p_r)"),
        ("train/alpha", "α"),
        ("env/episode_return", "episode return"),
        ("eval/return", "evaluation return"),
    ] {
        rec.log_static(path, &rerun::SeriesLines::new().with_names([name]))?;
    }
    Ok(())
}

/// The cliff grid: one heatmap per policy's visits and per rsVAC β's
/// values (a tensor view shows one tensor), then the curves.
fn cliff_blueprint(config_toml: &str) -> Blueprint {
    let cfg =
        crate::tabular::experiments::TabularConfig::from_toml(config_toml).unwrap_or_default();
    let mut visits: Vec<rerun::blueprint::ContainerLike> = vec![
        TensorView::new("visits: Q-learning (Fig. 2b)")
            .with_origin("/visits/q-learning")
            .into(),
    ];
    let mut values: Vec<rerun::blueprint::ContainerLike> = Vec::new();
    for b in &cfg.rsvac.betas {
        visits.push(
            TensorView::new(format!("visits: rsVAC β = {b} (Fig. 2c, d)"))
                .with_origin(format!("/visits/rsvac_beta{b}"))
                .into(),
        );
        values.push(
            TensorView::new(format!("β·V_0, rsVAC β = {b}"))
                .with_origin(format!("/grid/rsvac_beta{b}/value"))
                .into(),
        );
        values.push(
            TensorView::new(format!("KL(q_d‖p), rsVAC β = {b}"))
                .with_origin(format!("/grid/rsvac_beta{b}/kl"))
                .into(),
        );
    }
    Blueprint::new(Vertical::new([
        Horizontal::new(visits).into(),
        Horizontal::new(values).into(),
        Horizontal::new([
            TimeSeriesView::new("expected return (Fig. 3a)")
                .with_origin("/curves/expected_return")
                .into(),
            TimeSeriesView::new("β under dual optimisation (Fig. 3b, c)")
                .with_origin("/curves/beta")
                .into(),
            TimeSeriesView::new("KL per transition")
                .with_origin("/curves/kl")
                .into(),
            TextLogView::new("log").with_origin("/log").into(),
        ])
        .into(),
    ]))
    .with_time_panel(TimePanel::new().with_timeline("iteration"))
    .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed))
}

/// The layout for the run's environment (its config, for the tabular runs).
pub fn blueprint_for(env: &str, config_toml: &str) -> Blueprint {
    match env {
        "three-arms" => Blueprint::new(Vertical::new([
            Horizontal::new([
                TimeSeriesView::new("β > 0: certainty equivalents β·Q_a (Fig. 1 middle)")
                    .with_contents([
                        "/three_arms/positive/left",
                        "/three_arms/positive/down",
                        "/three_arms/positive/right",
                    ])
                    .into(),
                TimeSeriesView::new("β < 0: certainty equivalents β·Q_a (Fig. 1 right)")
                    .with_contents([
                        "/three_arms/negative/left",
                        "/three_arms/negative/down",
                        "/three_arms/negative/right",
                    ])
                    .into(),
            ])
            .into(),
            Horizontal::new([
                TimeSeriesView::new("β of the sweep")
                    .with_contents(["/three_arms/*/beta"])
                    .into(),
                TextLogView::new("switch points").with_origin("/log").into(),
            ])
            .into(),
        ]))
        .with_time_panel(TimePanel::new().with_timeline("beta_index")),
        "cliff-grid" => cliff_blueprint(config_toml),
        e if crate::config::MUJOCO_ENVS.contains(&e) => mujoco_blueprint(e),
        _ => blueprint(),
    }
}

/// The views every continuous run has: losses, β and KL, α and entropy, returns.
fn training_series() -> [rerun::blueprint::ContainerLike; 4] {
    [
        TimeSeriesView::new("losses")
            .with_origin("/train/loss")
            .into(),
        TimeSeriesView::new("β and KL")
            .with_contents(["/train/beta", "/train/kl/**"])
            .into(),
        TimeSeriesView::new("α and entropy")
            .with_contents(["/train/alpha", "/train/entropy"])
            .into(),
        TimeSeriesView::new("returns")
            .with_contents(["/env/episode_return", "/eval/return"])
            .into(),
    ]
}

/// A MuJoCo task: the x-position with its risky region on top, then the
/// returns, the risky fraction of evaluation steps, and the training series.
fn mujoco_blueprint(env: &str) -> Blueprint {
    let [losses, beta_kl, alpha, returns] = training_series();
    let series = Grid::new([
        returns,
        TimeSeriesView::new("evaluation: steps in the risky region, terminations")
            .with_contents(["/eval/risky_fraction", "/eval/exits/terminated"])
            .into(),
        losses,
        beta_kl,
        alpha,
        TextLogView::new("log").with_origin("/log").into(),
    ])
    .with_grid_columns(3);
    // The reward field of the latest evaluation, each against bins of x.
    let reward = Horizontal::new([
        BarChartView::new("q_r's shift μ_q − μ_p against x (Lemma 4: σ_p²/β, grey)")
            .with_origin("/reward_field/shift")
            .into(),
        BarChartView::new("reward σ against x: p_r grey, q_r")
            .with_origin("/reward_field/sigma")
            .into(),
        BarChartView::new("fraction of the bin in the risky region")
            .with_origin("/reward_field/risky")
            .into(),
        BarChartView::new("predicted Δx: p_d grey, q_d")
            .with_origin("/reward_field/dx")
            .into(),
    ]);
    Blueprint::new(
        Vertical::new([
            Horizontal::new([
                Spatial3DView::new(format!("{env}: the body, red in the risky region"))
                    .with_origin("/body")
                    .into(),
                TimeSeriesView::new(format!("{env}: x-position, risky region in red"))
                    .with_origin("/env/x")
                    .into(),
                Spatial3DView::new("the last evaluation's first episode (timeline eval_t)")
                    .with_origin("/eval/body")
                    .into(),
            ])
            .into(),
            reward.into(),
            series.into(),
        ])
        .with_row_shares([1.0, 0.8, 1.5]),
    )
    .with_time_panel(TimePanel::new().with_timeline("step"))
    .with_blueprint_panel(BlueprintPanel::from_state(PanelState::Collapsed))
    .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed))
}

/// The layout a recording opens with: the world and the log on the left; the
/// variational field beside the prior field, and the time series, on the right.
pub fn blueprint() -> Blueprint {
    let world = Spatial2DView::new("2D world: episode, rollouts, evaluation").with_origin("/world");
    let fields = Horizontal::new([
        Spatial2DView::new("variational dynamics q_d (E[s′] per action)")
            .with_origin("/field/variational")
            .into(),
        Spatial2DView::new("prior dynamics p_d (E[s′] per action)")
            .with_origin("/field/prior")
            .into(),
    ]);
    let [losses, beta_kl, alpha, returns] = training_series();
    let series = Grid::new([
        losses,
        beta_kl,
        alpha,
        returns,
        TimeSeriesView::new("evaluation exit regions (Fig. 5)")
            .with_origin("/eval/exits")
            .into(),
        TimeSeriesView::new("rollouts and Q")
            .with_contents(["/train/q_mean", "/train/rollout/**"])
            .into(),
    ])
    .with_grid_columns(3);
    let left = Vertical::new([
        world.into(),
        TextLogView::new("log").with_origin("/log").into(),
    ])
    .with_row_shares([3.0, 1.0]);
    let right = Vertical::new([fields.into(), series.into()]).with_row_shares([1.2, 1.0]);
    Blueprint::new(Horizontal::new([left.into(), right.into()]).with_column_shares([1.0, 2.0]))
        .with_time_panel(TimePanel::new().with_timeline("step"))
        .with_blueprint_panel(BlueprintPanel::from_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::from_state(PanelState::Collapsed))
}
