//! `rsvac info`: what a recording holds.

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;

use crate::event::{self, Event};
use crate::recording::Recording;

#[derive(Debug, Args)]
pub struct InfoArgs {
    pub file: PathBuf,
    /// Also list every evaluation (the data of the paper's Fig. 5).
    #[arg(long)]
    pub evals: bool,
    /// Also summarise every dynamics field: how far q_d moves the expected next
    /// state from p_d's, towards the side walls and downwards (App. D.1).
    #[arg(long)]
    pub fields: bool,
    /// Also list training metrics averaged over windows of this many updates.
    #[arg(long, value_name = "UPDATES")]
    pub metrics: Option<usize>,
    /// Also check the final reward models (the weights attachment) against
    /// the rewards of the last 10,000 recorded transitions, by exit region.
    #[arg(long)]
    pub rewards: bool,
}

pub fn run(a: InfoArgs) -> anyhow::Result<u8> {
    let rec = Recording::open(&a.file)?;
    print!("{}", render(&rec)?);
    if a.evals {
        print!("{}", render_evals(&rec)?);
    }
    if a.fields {
        print!("{}", render_fields(&rec)?);
    }
    if let Some(w) = a.metrics {
        print!("{}", render_metrics(&rec, w.max(1))?);
    }
    if a.rewards {
        print!("{}", render_rewards(&rec, REWARD_CHECK_STEPS)?);
    }
    Ok(0)
}

/// How many of the last transitions `--rewards` checks.
pub const REWARD_CHECK_STEPS: usize = 10_000;

/// The final p_r against the recorded rewards of the last `last` transitions,
/// grouped by how the step ended: the prior's mean error |μ_p − r| and bias
/// μ_p − r, its σ_p, and how far q_r's mean sits from p_r's (q_r as the run
/// used it: its network, or Lemma 4's closed form), at the recording's β.
pub fn render_rewards(rec: &Recording, last: usize) -> anyhow::Result<String> {
    use candle_core::{Device, Tensor};
    if crate::tabular::experiments::is_tabular(&rec.header.env) {
        anyhow::bail!(
            "{}: a tabular recording ({}) has exact models, no learned reward models to check",
            rec.path.display(),
            rec.header.env
        );
    }
    let cfg = crate::config::Config::from_recorded_toml(&rec.header.config_toml)?;
    let Some((name, tensors)) = crate::recording::weights::final_weights(rec)? else {
        anyhow::bail!(
            "{}: no weights attachment (the run did not finish), so no reward models to check",
            rec.path.display()
        );
    };
    let all = rec.transitions()?;
    let rows = &all[all.len().saturating_sub(last)..];
    let Some(first) = rows.first() else {
        anyhow::bail!(
            "{}: no transitions to check the reward models on",
            rec.path.display()
        );
    };
    let (ds, da) = (first.obs.len(), first.action.len());
    let dev = Device::Cpu;
    let mut init = crate::rng::Stream::new(0, crate::rng::StreamName::Init);
    let models = crate::model::Models::new(ds, da, &cfg.model, &mut init, &dev)?
        .with_closed_form_q_r(cfg.diagnostics.closed_form_q_r);
    crate::recording::weights::load_into(
        rec,
        &name,
        &tensors,
        &[&models.p_r.net, &models.q_r.net],
    )?;
    let n = rows.len();
    let flat = |f: &dyn Fn(&crate::pb::Transition) -> Vec<f32>, w: usize| {
        Tensor::from_vec(rows.iter().flat_map(f).collect::<Vec<f32>>(), (n, w), &dev)
    };
    let obs = flat(&|t| t.obs.iter().map(|&v| v as f32).collect(), ds)?;
    let action = flat(&|t| t.action.clone(), da)?;
    let next = flat(&|t| t.next_obs.iter().map(|&v| v as f32).collect(), ds)?;
    let done = flat(&|t| vec![f32::from(u8::from(t.terminated))], 1)?;
    let sas = models.reward_input(&obs, &action, &next, Some(&done))?;
    let (mu_p, ls_p) = models.p_r.dist_frozen(&sas)?;
    let beta = final_beta(rec, &cfg)?;
    let (mu_q, _) = models.variational_reward(&sas, beta)?;
    let host = |t: Tensor| t.flatten_all().and_then(|t| t.to_vec1::<f32>());
    let (mu_p, ls_p, mu_q) = (host(mu_p)?, host(ls_p)?, host(mu_q)?);
    let two_d = rows.iter().any(|t| {
        t.info
            .as_ref()
            .is_some_and(|i| i.exit_region != crate::pb::ExitRegion::None as i32)
    });
    // (n, Σ|μ_p − r|, Σ(μ_p − r), Σσ_p, Σ(μ_q − μ_p)) per group, in table order.
    let mut groups: Vec<(String, [f64; 5])> = Vec::new();
    for (i, t) in rows.iter().enumerate() {
        let key = if !t.terminated {
            if t.truncated {
                "truncated"
            } else {
                "not terminal"
            }
            .to_string()
        } else if two_d {
            let r = t.info.as_ref().map_or(0, |i| i.exit_region);
            crate::pb::ExitRegion::try_from(r)
                .map(|r| format!("exit {}", region_name(r)))
                .unwrap_or_else(|_| "exit ?".into())
        } else {
            "terminated".into()
        };
        let at = match groups.iter().position(|(k, _)| *k == key) {
            Some(at) => at,
            None => {
                groups.push((key, [0.0; 5]));
                groups.len() - 1
            }
        };
        let g = &mut groups[at].1;
        let err = mu_p[i] as f64 - t.reward;
        g[0] += 1.0;
        g[1] += err.abs();
        g[2] += err;
        g[3] += (ls_p[i] as f64).exp();
        g[4] += (mu_q[i] - mu_p[i]) as f64;
    }
    let order = |k: &str| {
        [
            "not terminal",
            "truncated",
            "exit low",
            "exit medium",
            "exit high",
            "exit wall",
            "exit top",
        ]
        .iter()
        .position(|o| *o == k)
        .unwrap_or(usize::MAX)
    };
    groups.sort_by_key(|(k, _)| order(k));
    let started = match cfg.dual_beta.enabled {
        true => format!(" (dual β, from {})", rec.header.beta),
        false => String::new(),
    };
    let mut s = format!(
        "reward models ({name}) on the last {n} transitions, at β = {beta}{started}:\n  {:<14} {:>6} {:>10} {:>10} {:>8} {:>11}\n",
        "step", "n", "|μ_p − r|", "μ_p − r", "σ_p", "μ_q − μ_p"
    );
    for (k, g) in &groups {
        let c = g[0];
        writeln!(
            s,
            "  {:<14} {:>6} {:>10.3} {:>10.3} {:>8.3} {:>11.3}",
            k,
            c as u64,
            g[1] / c,
            g[2] / c,
            g[3] / c,
            g[4] / c
        )?;
    }
    Ok(s)
}

/// The β the run ended with: the header's, or with dual β (Eq. 27, 30) the
/// last update's, as its metrics recorded it (to f32).
pub fn final_beta(rec: &Recording, cfg: &crate::config::Config) -> anyhow::Result<f64> {
    if !cfg.dual_beta.enabled {
        return Ok(rec.header.beta);
    }
    let last = rec
        .events(event::METRICS)?
        .into_iter()
        .rev()
        .find_map(|e| match e {
            Event::Metrics(m) => Some(m.beta as f64),
            _ => None,
        });
    Ok(last.unwrap_or(rec.header.beta))
}

fn region_name(r: crate::pb::ExitRegion) -> &'static str {
    use crate::pb::ExitRegion as E;
    match r {
        E::None => "none",
        E::Low => "low",
        E::Medium => "medium",
        E::High => "high",
        E::Wall => "wall",
        E::Top => "top",
    }
}

/// Training metrics, averaged over windows of `window` updates.
pub fn render_metrics(rec: &Recording, window: usize) -> anyhow::Result<String> {
    let rows: Vec<crate::pb::Metrics> = rec
        .events(event::METRICS)?
        .into_iter()
        .filter_map(|e| match e {
            Event::Metrics(m) => Some(m),
            _ => None,
        })
        .collect();
    // `model.trust_region`'s two columns, where a run has them.
    let trust = rows.iter().any(|m| m.trust_eta != 0.0 || m.trust_kl != 0.0);
    let mut s = String::from(
        "metrics (window means):\n     step  nll_p_d  nll_p_r  loss_q_d  loss_q_r   kl_d    kl_r   critic    actor    value  entropy   q_mean  r_model  done   beta",
    );
    s.push_str(if trust {
        "  trust_kl  trust_eta\n"
    } else {
        "\n"
    });
    for w in rows.chunks(window) {
        let n = w.len() as f32;
        let m = |f: fn(&crate::pb::Metrics) -> f32| w.iter().map(f).sum::<f32>() / n;
        write!(
            s,
            "  {:>7} {:>8.3} {:>8.3} {:>9.3} {:>9.3} {:>6.3} {:>7.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>5.2} {:>6.2}",
            w[w.len() - 1].step + 1,
            m(|x| x.prior_dynamics_nll),
            m(|x| x.prior_reward_nll),
            m(|x| x.variational_dynamics_loss),
            m(|x| x.variational_reward_loss),
            m(|x| x.kl_dynamics),
            m(|x| x.kl_reward),
            m(|x| x.critic_loss),
            m(|x| x.actor_loss),
            m(|x| x.value_loss),
            m(|x| x.entropy),
            m(|x| x.q_mean),
            m(|x| x.rollout_reward_mean),
            m(|x| x.rollout_done_fraction),
            m(|x| x.beta)
        )?;
        match trust {
            true => writeln!(
                s,
                " {:>9.5} {:>10.3}",
                m(|x| x.trust_kl),
                m(|x| x.trust_eta)
            )?,
            false => writeln!(s)?,
        }
    }
    Ok(s)
}

/// One line per evaluation: steps, return, and where the episodes ended: the
/// exit-region fractions in the 2D world (Fig. 5), the fraction of steps in
/// the risky region and of episodes that terminated on MuJoCo (§6.3).
pub fn render_evals(rec: &Recording) -> anyhow::Result<String> {
    let mujoco = crate::config::MUJOCO_ENVS.contains(&rec.header.env.as_str());
    let mut s = String::from(match mujoco {
        true => "evaluations:\n     steps   return    std  risky  terminated  timeout\n",
        false => {
            "evaluations:\n     steps   return    std   low  medium  high  wall   top  timeout\n"
        }
    });
    let evals: Vec<crate::pb::Evaluation> = rec
        .events(event::EVAL)?
        .into_iter()
        .filter_map(|e| match e {
            Event::Eval(e) => Some(e),
            _ => None,
        })
        .collect();
    for e in &evals {
        {
            match mujoco {
                true => writeln!(
                    s,
                    "  {:>8} {:>8.2} {:>6.2} {:>6.3} {:>11.2} {:>8.2}",
                    e.step + 1,
                    e.mean_return,
                    e.std_return,
                    e.risky_fraction,
                    e.terminated,
                    e.timeout
                )?,
                false => writeln!(
                    s,
                    "  {:>8} {:>8.2} {:>6.2} {:>5.2} {:>7.2} {:>5.2} {:>5.2} {:>5.2} {:>8.2}",
                    e.step + 1,
                    e.mean_return,
                    e.std_return,
                    e.low,
                    e.medium,
                    e.high,
                    e.wall,
                    e.top,
                    e.timeout
                )?,
            }
        }
    }
    if let (false, Some(c)) = (mujoco, Churn::of(&evals, CHURN_FROM)) {
        let shares: Vec<String> = Churn::REGIONS
            .iter()
            .zip(c.last_ten)
            .map(|(r, x)| format!("{r} {:.1}%", 100.0 * x))
            .collect();
        writeln!(
            s,
            "churn after {CHURN_FROM} steps: mean ½Σ|Δ| between successive evaluations {:.3} over {} pairs, {} of them ≥ 0.5; wall + top at most {:.0}% (at {} steps)\nlast ten: {} ({} first)",
            c.mean,
            c.pairs,
            c.flips,
            100.0 * c.worst_wall_top.0,
            c.worst_wall_top.1,
            shares.join(", "),
            c.first()
        )?;
    }
    Ok(s)
}

/// The step after which [`Churn`] counts the 2D world's evaluations: the
/// end of the first command's early learning (issue-level criterion in
/// docs/results-2d.md, "How often the policy changes its mind").
pub const CHURN_FROM: u64 = 20_000;

/// How much a 2D run's deterministic policy changes between successive
/// evaluations, from their exit shares p_k over low, medium, high, wall, top
/// and timeout: the total variation ½ Σ |p_{k+1} − p_k| of each successive
/// pair, 0 when two evaluations end alike and 1 when they share no exit.
#[derive(Debug, Clone, PartialEq)]
pub struct Churn {
    /// Pairs of successive evaluations, both after `from` steps.
    pub pairs: usize,
    /// Their mean total variation.
    pub mean: f64,
    /// Pairs whose total variation is at least ½: the majority of the
    /// episodes changed their exit.
    pub flips: usize,
    /// The largest wall + top share of an evaluation after `from`, and its step.
    pub worst_wall_top: (f64, u64),
    /// The last ten evaluations' mean shares, in [`Churn::REGIONS`]' order.
    pub last_ten: [f64; 6],
}

impl Churn {
    pub const REGIONS: [&'static str; 6] = ["low", "medium", "high", "wall", "top", "timeout"];

    /// The churn of `evals` (in step order) after `from` steps; `None` with
    /// fewer than two evaluations there.
    pub fn of(evals: &[crate::pb::Evaluation], from: u64) -> Option<Churn> {
        let shares =
            |e: &crate::pb::Evaluation| [e.low, e.medium, e.high, e.wall, e.top, e.timeout];
        let after: Vec<&crate::pb::Evaluation> =
            evals.iter().filter(|e| e.step + 1 > from).collect();
        if after.len() < 2 {
            return None;
        }
        let tv: Vec<f64> = after
            .windows(2)
            .map(|w| {
                let (a, b) = (shares(w[0]), shares(w[1]));
                0.5 * a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>()
            })
            .collect();
        let worst = after
            .iter()
            .map(|e| (e.wall + e.top, e.step + 1))
            .fold((f64::NEG_INFINITY, 0), |m, x| if x.0 > m.0 { x } else { m });
        let tail = &evals[evals.len().saturating_sub(10)..];
        let mut last_ten = [0.0; 6];
        for e in tail {
            for (t, x) in last_ten.iter_mut().zip(shares(e)) {
                *t += x / tail.len() as f64;
            }
        }
        Some(Churn {
            pairs: tv.len(),
            mean: tv.iter().sum::<f64>() / tv.len() as f64,
            flips: tv.iter().filter(|&&t| t >= 0.5).count(),
            worst_wall_top: worst,
            last_ten,
        })
    }

    /// The region the last ten evaluations exit most often.
    pub fn first(&self) -> &'static str {
        let mut best = 0;
        for (i, x) in self.last_ten.iter().enumerate() {
            if *x > self.last_ten[best] {
                best = i;
            }
        }
        Self::REGIONS[best]
    }
}

/// The report, as text (pure: testable without a terminal).
pub fn render(rec: &Recording) -> anyhow::Result<String> {
    let h = &rec.header;
    let mut s = String::new();
    writeln!(s, "file:       {}", rec.path.display())?;
    writeln!(s, "sha256:     {}", rec.sha256)?;
    if crate::card::is_card(rec) {
        let c = crate::card::check(rec)?;
        writeln!(
            s,
            "card:       the card of a recording of {} bytes (sha256 {}), its {} checked messages digested ({}), {} checkpoints; its own messages are the ones it was made with",
            c.source_bytes,
            c.source_sha256,
            c.messages,
            c.digest,
            c.checkpoints.len()
        )?;
    }
    match &rec.truncated {
        None => writeln!(s, "integrity:  intact (summary present)")?,
        Some(reason) => writeln!(
            s,
            "integrity:  TRUNCATED after step {} ({reason}); every complete chunk was read",
            rec.last_step()
        )?,
    }
    if let Some(end) = rec.end()? {
        match end.stop() {
            crate::pb::Stop::Completed => {}
            crate::pb::Stop::Interrupted => writeln!(
                s,
                "stopped:    {}; `rsvac resume {}` finishes it",
                end.reason,
                rec.path.display()
            )?,
            crate::pb::Stop::Diverged => writeln!(
                s,
                "stopped:    {}; the last good weights are attached as {}",
                end.reason, end.weights_attachment
            )?,
        }
    }
    // The baselines' risk parameter is their own (λ, expTD's β), not `beta`.
    let risk = crate::config::Config::from_recorded_toml(&h.config_toml)
        .ok()
        .filter(|c| c.agent.baseline())
        .and_then(|c| c.risk_label())
        .unwrap_or_else(|| format!("beta {}", h.beta));
    writeln!(
        s,
        "run:        env {}, agent {}, {risk}, seed {}, {} steps",
        h.env, h.agent, h.seed, h.total_steps
    )?;
    writeln!(
        s,
        "built by:   rsvac {} (commit {}), format v{}",
        h.crate_version, h.git_commit, h.format_version
    )?;
    if let Some(p) = &h.source {
        let what = if p.minari_dataset.is_empty() {
            String::new()
        } else {
            format!("Minari dataset {} at ", p.minari_dataset)
        };
        writeln!(
            s,
            "source:     offline retraining of {what}{} (sha256 {})",
            p.path, p.sha256
        )?;
        writeln!(s, "overrides:  {}", p.overrides.join(" "))?;
    }
    if let Some(f) = &h.fork {
        writeln!(
            s,
            "fork:       of {} (sha256 {}) at its snapshot after step {}",
            f.path, f.sha256, f.step
        )?;
        writeln!(s, "overrides:  {}", f.overrides.join(" "))?;
    }
    if h.rollout_every > 1 {
        writeln!(
            s,
            "thinned:    one rollout batch recorded every {} training steps",
            h.rollout_every
        )?;
    }
    if let Ok(cfg) = crate::config::Config::from_recorded_toml(&h.config_toml) {
        for d in cfg.diagnostics_in_use() {
            writeln!(s, "diagnostic: {d}")?;
        }
    }
    if let Some(host) = rec.host()? {
        writeln!(
            s,
            "host:       {} ({} {}, cpu [{}], {} gemm threads)",
            host.hostname, host.os, host.arch, host.cpu_features, host.threads
        )?;
        if !host.cpu.is_empty() {
            writeln!(s, "cpu:        {}", host.cpu)?;
        }
        if !host.gemm_kernels.is_empty() {
            writeln!(s, "kernels:    gemm {}", host.gemm_kernels)?;
        }
        if host.wall_secs > 0.0 {
            writeln!(
                s,
                "wall time:  {:.1} s ({:.0} steps/s)",
                host.wall_secs, host.steps_per_sec
            )?;
        }
    }
    let snaps: Vec<String> = rec
        .events(event::SNAPSHOT)?
        .into_iter()
        .filter_map(|e| match e {
            Event::Snapshot(sn, _) => Some((sn.step + 1).to_string()),
            _ => None,
        })
        .collect();
    if !snaps.is_empty() {
        writeln!(
            s,
            "snapshots:  after steps {} (`rsvac resume` goes on from the last, `rsvac fork --at STEP` from any)",
            snaps.join(", ")
        )?;
    }
    writeln!(s, "channels:")?;
    for c in event::CHANNELS.iter().filter(|&&c| rec.count(c) > 0) {
        writeln!(s, "  {:<26} {:>9}  {}", c.topic, rec.count(*c), c.schema)?;
    }
    for t in &rec.unknown_topics {
        writeln!(s, "  {t:<24} (unknown to this version)")?;
    }
    let atts = rec.attachments();
    if !atts.is_empty() {
        writeln!(s, "attachments:")?;
        for (name, size) in atts {
            writeln!(s, "  {name} ({size} bytes)")?;
        }
    }
    if let Some(Event::Eval(e)) = rec.events(event::EVAL)?.into_iter().last() {
        writeln!(
            s,
            "final eval: step {}, {} episodes: return {:.2} ± {:.2}, length {:.1}; {}",
            e.step + 1,
            e.episodes,
            e.mean_return,
            e.std_return,
            e.mean_length,
            e.exits()
        )?;
    } else {
        writeln!(s, "final eval: none recorded")?;
    }
    Ok(s)
}

/// How q_d bends the dynamics relative to p_d, averaged over grid states
/// strictly inside the square and over the probe actions (2D fields).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldShift {
    /// Mean of (q − p)·sign(x) in x: > 0 pushes towards the nearest side wall.
    pub outward: f64,
    /// Mean of −(q − p) in y: > 0 pushes towards the bottom edge.
    pub down: f64,
    /// Mean ‖q − p‖.
    pub magnitude: f64,
}

pub fn field_shift(f: &crate::pb::DynamicsField, half_width: f32) -> Option<FieldShift> {
    let (ns, na) = (f.n_states as usize, f.n_actions as usize);
    let means = 2 * ns * na;
    if f.states.len() != 2 * ns || f.prior_mean.len() != means || f.variational_mean.len() != means
    {
        return None;
    }
    let (mut out, mut down, mut mag, mut n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for i in 0..ns {
        let (x, y) = (f.states[2 * i], f.states[2 * i + 1]);
        if x.abs() >= half_width || y.abs() >= half_width || x == 0.0 {
            continue;
        }
        for j in 0..na {
            let k = 2 * (i * na + j);
            let dx = (f.variational_mean[k] - f.prior_mean[k]) as f64;
            let dy = (f.variational_mean[k + 1] - f.prior_mean[k + 1]) as f64;
            out += dx * x.signum() as f64;
            down -= dy;
            mag += (dx * dx + dy * dy).sqrt();
            n += 1;
        }
    }
    (n > 0).then(|| FieldShift {
        outward: out / n as f64,
        down: down / n as f64,
        magnitude: mag / n as f64,
    })
}

/// A reward field (`pb::RewardField`) summed up inside and outside the
/// risky region: count-weighted means over its bins, each bin's transitions
/// split by the fraction of them in the region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardFieldSummary {
    /// Transitions inside / outside the region.
    pub risky_n: f64,
    pub safe_n: f64,
    /// Mean μ_q − μ_p inside / outside.
    pub risky_shift: f64,
    pub safe_shift: f64,
    /// Mean σ²_p/β inside (Lemma 4's shift).
    pub risky_closed_form: f64,
    /// Mean σ_p inside / outside.
    pub risky_sigma: f64,
    pub safe_sigma: f64,
}

pub fn reward_field_summary(f: &crate::pb::RewardField) -> Option<RewardFieldSummary> {
    let b = f.count.len();
    if [
        f.risky.len(),
        f.mean_shift.len(),
        f.closed_form_shift.len(),
        f.sigma_prior.len(),
    ]
    .iter()
    .any(|&l| l != b)
    {
        return None;
    }
    let (mut w_in, mut w_out) = (0.0f64, 0.0f64);
    let mut acc = [0.0f64; 5];
    for i in 0..b {
        let c = f64::from(f.count[i]);
        if c == 0.0 {
            continue;
        }
        let r = f64::from(f.risky[i]);
        let (a, o) = (c * r, c * (1.0 - r));
        w_in += a;
        w_out += o;
        acc[0] += a * f64::from(f.mean_shift[i]);
        acc[1] += o * f64::from(f.mean_shift[i]);
        acc[2] += a * f64::from(f.closed_form_shift[i]);
        acc[3] += a * f64::from(f.sigma_prior[i]);
        acc[4] += o * f64::from(f.sigma_prior[i]);
    }
    let div = |v: f64, w: f64| if w > 0.0 { v / w } else { f64::NAN };
    (w_in + w_out > 0.0).then(|| RewardFieldSummary {
        risky_n: w_in,
        safe_n: w_out,
        risky_shift: div(acc[0], w_in),
        safe_shift: div(acc[1], w_out),
        risky_closed_form: div(acc[2], w_in),
        risky_sigma: div(acc[3], w_in),
        safe_sigma: div(acc[4], w_out),
    })
}

/// One line per dynamics field with its [`FieldShift`].
pub fn render_fields(rec: &Recording) -> anyhow::Result<String> {
    let cfg =
        crate::config::Config::from_recorded_toml(&rec.header.config_toml).unwrap_or_default();
    let h = cfg.env.stochastic2d.half_width as f32;
    let mut s = String::new();
    let fields = rec.events(event::FIELD)?;
    if !fields.is_empty() {
        s += "dynamics fields (q_d − p_d, mean over interior grid states and actions):\n     steps  outward     down  |shift|\n";
    }
    for e in fields {
        if let Event::Field(f) = e
            && let Some(d) = field_shift(&f, h)
        {
            writeln!(
                s,
                "  {:>8} {:>8.3} {:>8.3} {:>8.3}",
                f.step + 1,
                d.outward,
                d.down,
                d.magnitude
            )?;
        }
    }
    let rewards: Vec<_> = rec
        .events(event::REWARD_FIELD)?
        .into_iter()
        .filter_map(|e| match e {
            Event::RewardField(f) => reward_field_summary(&f).map(|r| (f.step, r)),
            _ => None,
        })
        .collect();
    if !rewards.is_empty() {
        s += "reward fields (over each evaluation's transitions, inside | outside the risky region):\n     steps  in-region  μ_q−μ_p  σ_p²/β     σ_p | μ_q−μ_p     σ_p\n";
        for (step, r) in rewards {
            writeln!(
                s,
                "  {:>8} {:>9.1}% {:>8.3} {:>7.3} {:>7.3} | {:>7.3} {:>7.3}",
                step + 1,
                100.0 * r.risky_n / (r.risky_n + r.safe_n),
                r.risky_shift,
                r.risky_closed_form,
                r.risky_sigma,
                r.safe_shift,
                r.safe_sigma
            )?;
        }
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval(step: u64, low: f64, medium: f64, wall: f64, top: f64) -> crate::pb::Evaluation {
        crate::pb::Evaluation {
            step: step - 1,
            low,
            medium,
            wall,
            top,
            timeout: 1.0 - low - medium - wall - top,
            ..Default::default()
        }
    }

    /// Churn counts only pairs after `from`, each pair's total variation by
    /// hand: low 1 → medium 1 is 1; medium 1 → medium 0.5 + wall 0.5 is 0.5;
    /// that → medium 0.5 + top 0.5 is 0.5; → low 0.75 + top 0.25 is 0.75.
    #[test]
    fn churn_is_the_mean_total_variation_of_successive_evaluations_after_a_step() {
        let evals = [
            eval(19_000, 0.0, 0.0, 1.0, 0.0),
            eval(20_000, 0.0, 0.0, 1.0, 0.0),
            eval(21_000, 1.0, 0.0, 0.0, 0.0),
            eval(22_000, 0.0, 1.0, 0.0, 0.0),
            eval(23_000, 0.0, 0.5, 0.5, 0.0),
            eval(24_000, 0.0, 0.5, 0.0, 0.5),
            eval(25_000, 0.75, 0.0, 0.0, 0.25),
        ];
        let c = Churn::of(&evals, 20_000).unwrap();
        assert_eq!(c.pairs, 4);
        assert!(
            (c.mean - (1.0 + 0.5 + 0.5 + 0.75) / 4.0).abs() < 1e-12,
            "{c:?}"
        );
        assert_eq!(c.flips, 4);
        assert_eq!(c.worst_wall_top, (0.5, 23_000));
        // The last ten are all seven here, the two before 20k too.
        assert!((c.last_ten[0] - 1.75 / 7.0).abs() < 1e-12, "{c:?}");
        assert!((c.last_ten[3] - 2.5 / 7.0).abs() < 1e-12, "{c:?}");
        assert_eq!(c.first(), "wall");
        // A policy that never changes has no churn.
        let still: Vec<_> = (21..30)
            .map(|k| eval(k * 1000, 1.0, 0.0, 0.0, 0.0))
            .collect();
        let c = Churn::of(&still, 20_000).unwrap();
        assert_eq!((c.mean, c.flips, c.worst_wall_top.0), (0.0, 0, 0.0));
        assert!(Churn::of(&evals[..3], 20_000).is_none());
    }

    fn field(prior: usize, variational: usize) -> crate::pb::DynamicsField {
        crate::pb::DynamicsField {
            n_states: 2,
            n_actions: 1,
            states: vec![1.0, 1.0, -2.0, 0.5],
            actions: vec![0.0],
            prior_mean: vec![0.0; prior],
            variational_mean: vec![0.5; variational],
            ..Default::default()
        }
    }

    /// A field whose arrays do not match its counts (a malformed or foreign
    /// message) has no shift; it never indexes out of bounds.
    #[test]
    fn a_malformed_field_has_no_shift_and_does_not_panic() {
        assert!(field_shift(&field(4, 4), 7.0).is_some());
        for (p, q) in [(4, 3), (4, 0), (3, 4), (0, 0), (4, 5)] {
            assert!(field_shift(&field(p, q), 7.0).is_none(), "{p} {q}");
        }
    }
}
