//! The Rerun sink: the event stream drawn for the Rerun viewer (live over
//! gRPC, or saved as `.rrd`). A live run, a replay and `rsvac view FILE.mcap`
//! feed the same events through this same sink, so all three look alike.
//!
//! | entity | archetype | one row per |
//! |---|---|---|
//! | `world/square`, `world/regions` | LineStrips2D (static) | — |
//! | `world/agent` | Points2D | environment step |
//! | `world/episode` | LineStrips2D: the current episode so far | environment step |
//! | `world/rollouts` | Arrows2D s → s′ of the latest model rollouts | rollout batch |
//! | `world/eval` | LineStrips2D: evaluation episodes (Fig. 4) | evaluation |
//! | `field/variational/arrows`, `field/prior/arrows` | Arrows2D s → E[s′], coloured per action (Fig. 7) | field event |
//! | `train/...` | Scalars: losses, β, KL, α, entropy | update |
//! | `env/episode_return` | Scalars | episode |
//! | `eval/return`, `eval/exits/<region>` | Scalars (Fig. 5) | evaluation |
//! | `env/x/position`, `env/x/risky`, `env/x/threshold` | Scalars: MuJoCo tasks' x-position, its risky steps, the region's bound (§6.3) | transition |
//! | `eval/risky_fraction`, `eval/exits/terminated` | Scalars: MuJoCo tasks' evaluation | evaluation |
//! | `body/*`, `eval/body/*` | Capsules3D, Ellipsoids3D, …: the MuJoCo body posed from each observation's qpos (`view::body`, feature `mujoco`) | transition; evaluation step on `eval_t` |
//! | `reward_field/shift/*`, `reward_field/sigma/*`, `reward_field/risky`, `reward_field/dx/*` | BarChart over bins of x: the reward models against x (`pb::RewardField`) | evaluation |
//! | `log` | TextLog: run, evaluations, checkpoints, end | — |
//!
//! Timelines: `step` (environment step) on everything, `update` on metrics.

#[cfg(feature = "mujoco")]
mod body;
mod layout;
mod risky;
pub mod rrd;
mod tabular;
mod world;

use std::time::Duration;

use anyhow::Context as _;

use crate::event::Event;
use crate::pb;
use crate::sink::Sink;

pub use layout::blueprint;
use world::World;

/// The viewer's standard local address (`rerun` listens there by default).
pub const DEFAULT_VIEWER: &str = "rerun+http://127.0.0.1:9876/proxy";

/// How long `finish` waits for a live viewer to take the last data.
const LIVE_FLUSH_TIMEOUT: Duration = Duration::from_secs(30);

/// Where the Rerun stream goes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Targets {
    /// A viewer's gRPC proxy address (`rerun+http://host:port/proxy`).
    pub connect: Option<String>,
    /// An `.rrd` file.
    pub rrd: Option<std::path::PathBuf>,
}

impl Targets {
    pub fn is_empty(&self) -> bool {
        self.connect.is_none() && self.rrd.is_none()
    }
}

/// `host:port`, `http://host:port` or a full `rerun+http://host:port/proxy`
/// address, as the full address.
pub fn viewer_url(addr: &str) -> anyhow::Result<String> {
    let rest = addr
        .strip_prefix("rerun+http://")
        .or_else(|| addr.strip_prefix("http://"))
        .unwrap_or(addr);
    let hostport = rest.strip_suffix("/proxy").unwrap_or(rest);
    let (host, port) = hostport
        .rsplit_once(':')
        .with_context(|| format!("viewer address {addr:?} has no port (expected host:port)"))?;
    let port: u16 = port
        .parse()
        .map_err(|_| anyhow::anyhow!("viewer address {addr:?}: {port:?} is not a port"))?;
    if host.is_empty() {
        anyhow::bail!("viewer address {addr:?} has no host");
    }
    Ok(format!("rerun+http://{host}:{port}/proxy"))
}

/// Whether something accepts TCP connections at the viewer address; the gRPC
/// sink itself connects lazily and would hold data for a viewer that never comes.
pub fn viewer_listening(url: &str) -> Result<(), String> {
    use std::net::ToSocketAddrs as _;
    let hostport = url
        .trim_start_matches("rerun+http://")
        .trim_end_matches("/proxy");
    let addrs: Vec<_> = hostport
        .to_socket_addrs()
        .map_err(|e| format!("cannot resolve {hostport}: {e}"))?
        .collect();
    let mut last = String::from("no address");
    for a in addrs {
        match std::net::TcpStream::connect_timeout(&a, Duration::from_secs(2)) {
            Ok(_) => return Ok(()),
            Err(e) => last = e.to_string(),
        }
    }
    Err(last)
}

/// Draws events into a Rerun recording stream.
pub struct RerunSink {
    rec: rerun::RecordingStream,
    live: bool,
    world: Option<World>,
    /// The x-position track of a MuJoCo task.
    risky: Option<risky::RiskyTrack>,
    /// The body of a MuJoCo task in 3D (a build with the `mujoco` feature).
    #[cfg(feature = "mujoco")]
    body: Option<body::BodyTrack>,
    /// The current episode's visited states (for `world/episode`).
    episode_path: Vec<[f32; 2]>,
    obs_dim: usize,
    /// The run's agent, whose metrics are plotted (rsVAC's until a header
    /// says otherwise).
    agent: crate::config::AgentKind,
}

impl RerunSink {
    /// A sink writing to `targets`; `header` names the run (the Rerun
    /// recording id is derived from it, so a live run and `view` of its file
    /// carry the same id).
    pub fn new(targets: &Targets, header: &pb::RunHeader) -> anyhow::Result<RerunSink> {
        let builder = rerun::RecordingStreamBuilder::new("rsvac")
            .recording_id(recording_id(header))
            .recording_name(recording_name(header))
            .with_blueprint(layout::blueprint_for(&header.env, &header.config_toml));
        let rec = match (&targets.connect, &targets.rrd) {
            (Some(url), Some(path)) => {
                let uri: rerun::external::re_uri::ProxyUri = url
                    .parse()
                    .with_context(|| format!("bad viewer address {url}"))?;
                builder.set_sinks((
                    rerun::sink::GrpcSink::new(uri),
                    rerun::sink::FileSink::new(path)
                        .with_context(|| format!("cannot create {}", path.display()))?,
                ))?
            }
            (Some(url), None) => builder.connect_grpc_opts(url.clone())?,
            (None, Some(path)) => builder
                .save(path)
                .with_context(|| format!("cannot create {}", path.display()))?,
            (None, None) => anyhow::bail!("the Rerun sink needs a viewer address or an .rrd file"),
        };
        Ok(Self::from_stream(rec, targets.connect.is_some()))
    }

    /// A sink on an existing stream (tests use a memory stream).
    pub fn from_stream(rec: rerun::RecordingStream, live: bool) -> RerunSink {
        RerunSink {
            rec,
            live,
            world: None,
            risky: None,
            #[cfg(feature = "mujoco")]
            body: None,
            episode_path: Vec::new(),
            obs_dim: 0,
            agent: crate::config::AgentKind::default(),
        }
    }

    fn at_step(&self, step: u64) {
        self.rec.set_time_sequence("step", step as i64);
    }

    fn scalar(&self, path: &str, v: f64) -> anyhow::Result<()> {
        if v.is_finite() {
            self.rec.log(path, &rerun::Scalars::single(v))?;
        }
        Ok(())
    }

    fn text(&self, level: &str, s: String) -> anyhow::Result<()> {
        self.rec
            .log("log", &rerun::TextLog::new(s).with_level(level))?;
        Ok(())
    }

    fn header(&mut self, h: &pb::RunHeader) -> anyhow::Result<()> {
        self.obs_dim = h.obs_dim as usize;
        self.agent = crate::config::AgentKind::from_name(&h.agent).unwrap_or_default();
        let cfg = crate::config::Config::from_recorded_toml(&h.config_toml).ok();
        self.world = cfg.as_ref().and_then(World::for_run);
        if let Some(w) = &self.world {
            w.log_static(&self.rec)?;
        }
        self.risky = cfg.as_ref().and_then(risky::RiskyTrack::for_run);
        if let Some(r) = &self.risky {
            r.log_static(&self.rec)?;
        }
        #[cfg(feature = "mujoco")]
        {
            self.body = match cfg.as_ref().map(body::BodyTrack::for_run).transpose() {
                Ok(b) => b.flatten(),
                Err(e) => {
                    // The run is drawn without its body, not abandoned.
                    eprintln!("rsvac: warning: the body is not drawn: {e}");
                    None
                }
            };
            if let Some(b) = self.body.as_mut() {
                b.log_static(&self.rec)?;
            }
        }
        layout::log_series_styles(&self.rec)?;
        self.at_step(0);
        let mut line = format!(
            "{} on {}, β = {}, seed {}, {} steps (rsvac {} {})",
            h.agent, h.env, h.beta, h.seed, h.total_steps, h.crate_version, h.git_commit
        );
        if let Some(src) = &h.source {
            line += &format!("; retrained offline from {} ({})", src.path, src.sha256);
        }
        if let Some(f) = &h.fork {
            line += &format!(
                "; forked from {} ({}) after step {}: {}",
                f.path,
                f.sha256,
                f.step,
                f.overrides.join(" ")
            );
        }
        self.text("INFO", line)
    }

    fn transition(&mut self, t: &pb::Transition) -> anyhow::Result<()> {
        self.at_step(t.step);
        if let Some(r) = &self.risky {
            r.transition(&self.rec, t)?;
        }
        #[cfg(feature = "mujoco")]
        if let Some(b) = self.body.as_mut() {
            b.pose(&self.rec, "body", &t.next_obs)?;
        }
        let Some(w) = &self.world else {
            return Ok(());
        };
        if t.t == 0 || self.episode_path.is_empty() {
            self.episode_path.clear();
            self.episode_path.push(w.point(&t.obs));
        }
        let p = w.point(&t.next_obs);
        self.episode_path.push(p);
        self.rec.log(
            "world/agent",
            &rerun::Points2D::new([p])
                .with_radii([0.15])
                .with_colors([rerun::Color::from_rgb(20, 20, 20)]),
        )?;
        self.rec.log(
            "world/episode",
            &rerun::LineStrips2D::new([self.episode_path.clone()])
                .with_radii([0.04])
                .with_colors([rerun::Color::from_rgb(60, 110, 220)]),
        )?;
        if t.terminated || t.truncated {
            self.episode_path.clear();
        }
        Ok(())
    }

    fn rollout(&mut self, r: &pb::RolloutBatch) -> anyhow::Result<()> {
        self.at_step(r.step);
        let (Some(w), d) = (&self.world, self.obs_dim) else {
            return Ok(());
        };
        let n = r.n as usize;
        if d == 0 || r.obs.len() < n * d || r.next_obs.len() < n * d {
            return Ok(());
        }
        let mut origins = Vec::with_capacity(n);
        let mut vectors = Vec::with_capacity(n);
        for i in 0..n {
            let s = w.point_f32(&r.obs[i * d..(i + 1) * d]);
            let s2 = w.point_f32(&r.next_obs[i * d..(i + 1) * d]);
            origins.push(s);
            vectors.push([s2[0] - s[0], s2[1] - s[1]]);
        }
        self.rec.log(
            "world/rollouts",
            &rerun::Arrows2D::from_vectors(vectors)
                .with_origins(origins)
                .with_radii([0.02])
                .with_colors([rerun::Color::from_unmultiplied_rgba(200, 60, 160, 150)]),
        )?;
        Ok(())
    }

    fn field(&mut self, f: &pb::DynamicsField) -> anyhow::Result<()> {
        self.at_step(f.step);
        let d = self.obs_dim;
        if d < 2 {
            return Ok(());
        }
        let (n_s, n_a) = (f.n_states as usize, f.n_actions as usize);
        for (path, means) in [
            ("field/variational/arrows", &f.variational_mean),
            ("field/prior/arrows", &f.prior_mean),
        ] {
            if means.len() < n_s * n_a * d || f.states.len() < n_s * d {
                continue;
            }
            let mut origins = Vec::with_capacity(n_s * n_a);
            let mut vectors = Vec::with_capacity(n_s * n_a);
            let mut colors = Vec::with_capacity(n_s * n_a);
            for i in 0..n_s {
                let s = world::screen(f.states[i * d], f.states[i * d + 1]);
                for j in 0..n_a {
                    let k = (i * n_a + j) * d;
                    let m = world::screen(means[k], means[k + 1]);
                    origins.push(s);
                    vectors.push([m[0] - s[0], m[1] - s[1]]);
                    colors.push(layout::action_color(j));
                }
            }
            self.rec.log(
                path,
                &rerun::Arrows2D::from_vectors(vectors)
                    .with_origins(origins)
                    .with_colors(colors)
                    .with_radii([0.03]),
            )?;
        }
        Ok(())
    }

    fn metrics(&mut self, m: &pb::Metrics) -> anyhow::Result<()> {
        self.at_step(m.step);
        self.rec.set_time_sequence("update", m.update as i64);
        // What the agent has: every agent a critic, an actor and Q; rsVAC its
        // models, β, KLs, rollouts and V_ψ; the SACs α and entropy.
        let (model, entropy) = (self.agent.learns_model(), self.agent.has_entropy());
        let (mvpi, exptd, mg) = (
            self.agent == crate::config::AgentKind::MvpiTd3,
            self.agent == crate::config::AgentKind::ExptdTd3,
            self.agent == crate::config::AgentKind::Mg,
        );
        for (has, path, v) in [
            (model, "train/loss/prior_dynamics_nll", m.prior_dynamics_nll),
            (model, "train/loss/prior_reward_nll", m.prior_reward_nll),
            (
                model,
                "train/loss/variational_dynamics",
                m.variational_dynamics_loss,
            ),
            (
                model,
                "train/loss/variational_reward",
                m.variational_reward_loss,
            ),
            (true, "train/loss/critic", m.critic_loss),
            (true, "train/loss/actor", m.actor_loss),
            (model, "train/loss/value", m.value_loss),
            (model, "train/beta", m.beta),
            (mvpi, "train/mvpi/lambda", m.risk),
            (mvpi, "train/mvpi/y", m.mvpi_y),
            (exptd, "train/exptd/beta", m.risk),
            (exptd, "train/exptd/clipped_fraction", m.exptd_clipped),
            (mg, "train/mg/lambda", m.risk),
            (mg, "train/mg/gini_deviation", m.mg_gini_deviation),
            (mg, "train/mg/mean_return", m.mg_mean_return),
            (mg, "train/entropy", m.entropy),
            (model, "train/kl/dynamics", m.kl_dynamics),
            (model, "train/kl/reward", m.kl_reward),
            (entropy, "train/alpha", m.alpha),
            (entropy, "train/entropy", m.entropy),
            (true, "train/q_mean", m.q_mean),
            (model, "train/rollout/reward_mean", m.rollout_reward_mean),
            (
                model,
                "train/rollout/done_fraction",
                m.rollout_done_fraction,
            ),
        ] {
            if has {
                self.scalar(path, v as f64)?;
            }
        }
        self.rec.disable_timeline("update");
        Ok(())
    }

    fn eval(&mut self, e: &pb::Evaluation) -> anyhow::Result<()> {
        self.at_step(e.step);
        self.scalar("eval/return", e.mean_return)?;
        if self.risky.is_some() {
            self.scalar("eval/risky_fraction", e.risky_fraction)?;
            self.scalar("eval/exits/terminated", e.terminated)?;
        }
        for (region, v) in [
            ("low", e.low),
            ("medium", e.medium),
            ("high", e.high),
            ("wall", e.wall),
            ("top", e.top),
            ("timeout", e.timeout),
        ] {
            self.scalar(&format!("eval/exits/{region}"), v)?;
        }
        if let Some(w) = &self.world {
            w.log_eval_paths(&self.rec, e, self.obs_dim)?;
        }
        #[cfg(feature = "mujoco")]
        if let Some(b) = self.body.as_mut() {
            b.eval(&self.rec, e, self.obs_dim)?;
        }
        self.text(
            "INFO",
            format!(
                "eval at step {}: return {:.1} ± {:.1}; {}",
                e.step + 1,
                e.mean_return,
                e.std_return,
                e.exits()
            ),
        )
    }
}

impl Sink for RerunSink {
    fn event(&mut self, event: &Event) -> anyhow::Result<()> {
        match event {
            Event::Header(h) => self.header(h),
            Event::Host(_) => Ok(()),
            Event::Transition(t) => self.transition(t),
            Event::Episode(e) => {
                self.at_step(e.step);
                self.scalar("env/episode_return", e.episode_return)
            }
            Event::Rollout(r) => self.rollout(r),
            Event::Field(f) => self.field(f),
            Event::RewardField(f) => {
                self.at_step(f.step);
                risky::reward_field(&self.rec, f)
            }
            Event::Metrics(m) => self.metrics(m),
            Event::Eval(e) => self.eval(e),
            Event::Checkpoint(c, _) => {
                self.at_step(c.step);
                self.text(
                    "DEBUG",
                    format!(
                        "checkpoint at step {}: {} networks",
                        c.step,
                        c.networks.len()
                    ),
                )
            }
            Event::Snapshot(snap, _) => {
                self.at_step(snap.step);
                self.text(
                    "DEBUG",
                    format!(
                        "snapshot after step {}: {} KB",
                        snap.step,
                        snap.size / 1024
                    ),
                )
            }
            Event::SoftQ(m) => tabular::soft_q(&self.rec, m),
            Event::Switch(m) => self.text(
                "INFO",
                format!(
                    "optimal action changes from {} to {} at β = {:.6} (certainty equivalent {:.6})",
                    m.from, m.to, m.beta, m.certainty_equivalent
                ),
            ),
            Event::Iteration(m) => tabular::iteration(&self.rec, m),
            Event::Visits(m) => tabular::visits(&self.rec, m),
            // A card's digests have nothing to draw.
            Event::Card(_) => Ok(()),
            Event::End(end, _) => {
                self.at_step(end.steps);
                let (level, how) = match end.stop() {
                    pb::Stop::Completed => ("INFO", "run finished".to_string()),
                    pb::Stop::Interrupted => ("WARN", end.reason.clone()),
                    pb::Stop::Diverged => ("ERROR", end.reason.clone()),
                };
                self.text(
                    level,
                    format!(
                        "{how}: {} steps, {} episodes, {} updates",
                        end.steps, end.episodes, end.updates
                    ),
                )
            }
        }
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        if self.live {
            // A viewer that went away must not fail a finished training run.
            if let Err(e) = self.rec.flush_with_timeout(LIVE_FLUSH_TIMEOUT) {
                eprintln!("rsvac: warning: the Rerun viewer did not take all data: {e}");
            }
        } else {
            self.rec
                .flush_blocking()
                .context("cannot write the Rerun stream")?;
        }
        Ok(())
    }
}

/// "stochastic2d rsvac-sac β=8 seed 0": how the run is listed in the viewer.
pub fn recording_name(h: &pb::RunHeader) -> String {
    let offline = if h.source.is_some() { " (offline)" } else { "" };
    format!(
        "{} {} β={} seed {}{offline}",
        h.env, h.agent, h.beta, h.seed
    )
}

/// A stable Rerun recording id: the first 16 bytes of the header's sha256.
pub fn recording_id(h: &pb::RunHeader) -> String {
    use prost::Message as _;
    use sha2::Digest as _;
    let digest = sha2::Sha256::digest(h.encode_to_vec());
    format!("rsvac-{}", hex::encode(&digest[..16]))
}
