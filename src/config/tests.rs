use super::translate::*;
use super::*;

/// The diagnostics `rsvac info` lists: none by default, each one set.
#[test]
fn diagnostic_switches_are_listed_only_when_set() {
    let mut c = Config::default();
    assert!(c.diagnostics_in_use().is_empty());
    c.diagnostics.known_reward = true;
    c.model.next_state = NextState::Exact { candidates: 16 };
    let d = c.diagnostics_in_use();
    assert_eq!(d.len(), 2, "{d:?}");
    assert!(
        d[0].starts_with("diagnostics.known_reward")
            && d[1].starts_with("model.next_state.draw = exact, 16 candidates"),
        "{d:?}"
    );
    c.validate().unwrap();
}

/// Each rollout draw is one tagged table that carries its own settings,
/// with defaults for the ones not given; a draw given settings it does not
/// have is rejected by name.
#[test]
fn the_rollout_draw_and_the_tilt_are_tagged_tables() {
    let c = Config::default();
    assert!(
        c.to_toml()
            .contains("[model.next_state]\ndraw = \"gaussian\"")
    );
    let set = |o: &[&str]| {
        Config::default().with_overrides(&o.iter().map(|s| s.to_string()).collect::<Vec<_>>())
    };
    let r = set(&["model.next_state.draw=resampled"]).unwrap();
    assert_eq!(
        r.model.next_state,
        NextState::Resampled {
            candidates: 16,
            proposal: ResampledProposal::Prior
        }
    );
    let r = set(&[
        "model.next_state.draw=resampled",
        "model.next_state.candidates=32",
        "model.next_state.proposal=mixture",
    ])
    .unwrap();
    assert_eq!(
        r.model.next_state.resampled(),
        Some((32, ResampledProposal::Mixture))
    );
    assert_eq!(Config::from_toml(&r.to_toml()).unwrap(), r);
    let r = set(&["model.next_state={draw = \"exact\"}"]).unwrap();
    assert_eq!(r.model.next_state.exact(), Some(64));
    // The Gaussian draw has no candidates, the exact one no proposal.
    let e = set(&["model.next_state.candidates=8"])
        .unwrap_err()
        .to_string();
    assert!(e.contains("candidates"), "{e}");
    let e = set(&[
        "model.next_state.draw=exact",
        "model.next_state.proposal=mixture",
    ])
    .unwrap_err()
    .to_string();
    assert!(e.contains("proposal"), "{e}");
    assert!(set(&["model.next_state.draw=variational"]).is_err());
    let t = set(&["model.tilt.gradient=score_function"]).unwrap();
    assert_eq!(t.model.tilt, Tilt::ScoreFunction { samples: 8 });
    assert!(set(&["model.tilt.samples=8"]).is_err());
    let t = set(&["model.tilt.gradient=weighted_fit"]).unwrap();
    assert_eq!(
        t.model.tilt,
        Tilt::WeightedFit {
            samples: 16,
            proposal: ResampledProposal::Mixture
        }
    );
    let one = set(&["model.tilt.gradient=weighted_fit", "model.tilt.samples=1"]).unwrap();
    assert!(one.validate().is_err());
    let one = set(&["model.tilt.gradient=score_function", "model.tilt.samples=1"]).unwrap();
    assert!(
        one.validate()
            .unwrap_err()
            .to_string()
            .contains("model.tilt.samples")
    );
    let one = set(&[
        "model.next_state.draw=resampled",
        "model.next_state.candidates=1",
    ])
    .unwrap();
    assert!(
        one.validate()
            .unwrap_err()
            .to_string()
            .contains("candidates")
    );
}

/// A user's config or override that spells a model switch the way
/// earlier versions did is told, in one line, what replaced it.
#[test]
fn replaced_switches_name_their_new_spelling() {
    for (set, now) in [
        ("model.resampled_q_d=16", "model.next_state.draw"),
        ("model.exact_q_d=64", "model.next_state.draw"),
        ("model.tilt_samples=8", "model.tilt.gradient"),
        ("model.known_reward=true", "diagnostics.known_reward"),
        ("model.log_ratio_in_reward=true", "model.log_ratio"),
        ("model.next_state=\"variational\"", "gaussian"),
    ] {
        let e = Config::default()
            .with_overrides(&[set.into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains(now) && !e.contains('\n'), "{set}: {e}");
    }
    let e = Config::from_toml("[model]\nclosed_form_q_r = true\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("diagnostics.closed_form_q_r"), "{e}");
}

/// A recording made before the switches were reshaped spells them flat:
/// each old combination reads as the draw, tilt, log-ratio terms and
/// diagnostics that compute the same thing.
#[test]
fn recorded_flat_switches_read_as_the_same_choices() {
    let old = |model: &str, extra: &str| {
        let base = Config::default().to_toml();
        let start = base.find("[model]\n").unwrap() + "[model]\n".len();
        // Today's spelling out of the tree: the model's tagged tables
        // and the diagnostics section.
        let mut text: String = base[..start].to_string();
        text.push_str(model);
        let rest = &base[start..];
        let mut skip = false;
        for line in rest.lines() {
            if line.starts_with('[') {
                skip = line.starts_with("[model.next_state]")
                    || line.starts_with("[model.tilt]")
                    || line.starts_with("[diagnostics");
            }
            if !skip && !line.starts_with("log_ratio") {
                text.push_str(line);
                text.push('\n');
            }
        }
        text.push_str(extra);
        Config::from_recorded_toml(&text).unwrap()
    };
    let c = old(
        "next_state = \"variational\"\ntilt_samples = 0\nlog_ratio_in_reward = false\nlog_ratio_reward_term = true\nknown_reward = false\nclosed_form_q_r = false\nexact_q_d = 0\nexact_value = false\nresampled_q_d = 0\nresampled_proposal = \"prior\"\n",
        "",
    );
    assert_eq!(c, Config::default());
    let c = old(
        "next_state = \"variational\"\nresampled_q_d = 16\nresampled_proposal = \"mixture\"\nexact_q_d = 0\nlog_ratio_in_reward = true\nknown_reward = true\n",
        "",
    );
    assert_eq!(
        c.model.next_state.resampled(),
        Some((16, ResampledProposal::Mixture))
    );
    assert_eq!(
        (c.model.log_ratio, c.diagnostics.known_reward),
        (LogRatio::All, true)
    );
    let c = old(
        "next_state = \"variational\"\nexact_q_d = 64\nknown_reward = true\nexact_value = true\ntilt_samples = 8\nlog_ratio_in_reward = true\nlog_ratio_reward_term = false\n",
        "[model.exact_grid]\nnodes = 41\nheadings = 24\nquadrature = 5\n",
    );
    assert_eq!(c.model.next_state, NextState::Exact { candidates: 64 });
    assert_eq!(c.model.tilt, Tilt::ScoreFunction { samples: 8 });
    assert_eq!(c.model.log_ratio, LogRatio::Dynamics);
    assert!(c.diagnostics.exact_value && c.diagnostics.known_reward);
    assert_eq!(c.diagnostics.exact_grid.nodes, 41);
    c.validate().unwrap();
    // With real next states the dynamics' term never existed.
    let c = old(
        "next_state = \"real\"\nlog_ratio_in_reward = true\nlog_ratio_reward_term = false\n",
        "",
    );
    assert_eq!(
        (c.model.next_state, c.model.log_ratio),
        (NextState::Real {}, LogRatio::None)
    );
    let c = old("next_state = \"real\"\nlog_ratio_in_reward = true\n", "");
    assert_eq!(c.model.log_ratio, LogRatio::All);
    // Older still: no next_state at all was the learned dynamics.
    assert_eq!(old("", "").model.next_state, NextState::Gaussian {});
    // Today's spelling reads back unchanged.
    let mut c = Config::default();
    c.model.next_state = NextState::Resampled {
        candidates: 8,
        proposal: ResampledProposal::Mixture,
    };
    c.model.log_ratio = LogRatio::Dynamics;
    c.diagnostics.known_reward = true;
    assert_eq!(Config::from_recorded_toml(&c.to_toml()).unwrap(), c);
}

#[test]
fn defaults_round_trip_through_toml() {
    let c = Config::default();
    assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c);
    c.validate().unwrap();
}

/// A recorded config without a field added later reads as the code that
/// wrote it ran; one that has the field keeps its value.
#[test]
fn recorded_configs_fill_later_fields_with_their_old_behaviour() {
    let mut c = Config::default();
    c.sac.log_std_bound = LogStdBound::Tanh;
    c.env.stochastic2d.heading_density = HeadingDensity::Wrapped;
    assert_eq!(Config::from_recorded_toml(&c.to_toml()).unwrap(), c);
    let old: String = c
        .to_toml()
        .lines()
        .filter(|l| {
            !RECORDED_BEFORE
                .iter()
                .any(|(_, key, _)| l.starts_with(&format!("{key} =")))
        })
        .map(|l| format!("{l}\n"))
        .collect();
    let r = Config::from_recorded_toml(&old).unwrap();
    assert_eq!(r.sac.log_std_bound, LogStdBound::Clamp);
    // Fields whose default changed since: the code before them clipped
    // no critic target, stepped the critic first and fed the reward
    // models [s, a, s'].
    assert_ne!(c.sac.target_clip, 0.0);
    assert!(c.sac.actor_first && c.model.reward_sees_done);
    assert_eq!(r.sac.target_clip, 0.0);
    assert!(!r.sac.actor_first && !r.model.reward_sees_done);
    // A field that was removed (read by nothing) is dropped from a
    // recording's config, and rejected in a user's.
    let with_epoch = c
        .to_toml()
        .replace("[schedule]\n", "[schedule]\nepoch_steps = 1000\n");
    assert!(with_epoch.contains("epoch_steps"));
    assert_eq!(Config::from_recorded_toml(&with_epoch).unwrap(), c);
    assert!(Config::from_toml(&with_epoch).is_err());
    assert_eq!(r.env.stochastic2d.heading_density, HeadingDensity::Line);
    assert_eq!(r.sac.lr, c.sac.lr);
}

/// A config in the spelling before keys moved to their readers' sections
/// ([`MOVED`]) reads as today's: a recording's, a user's file, an override;
/// naming a setting at both places is refused.
#[test]
fn moved_keys_read_at_their_new_place() {
    let mut c = Config::default();
    c.env.stochastic2d.heading_density = HeadingDensity::Line;
    c.model.value_tau = 0.25;
    c.env_buffer = 5000;
    let mut tree: toml::Table = toml::from_str(&c.to_toml()).unwrap();
    let mut old_tree = tree.clone();
    for (old, new) in MOVED {
        let (section, key) = new.rsplit_once('.').unwrap_or(("", new));
        let mut at = &mut old_tree;
        for seg in section.split('.').filter(|s| !s.is_empty()) {
            at = at.get_mut(seg).unwrap().as_table_mut().unwrap();
        }
        let value = at.remove(key).unwrap();
        let (section, key) = old.split_once('.').unwrap();
        let at = old_tree[section].as_table_mut().unwrap();
        at.insert(key.into(), value);
    }
    let old = toml::to_string(&old_tree).unwrap();
    assert!(old.contains("value_tau = 0.25") && old.contains("env_buffer = 5000"));
    assert_eq!(Config::from_recorded_toml(&old).unwrap(), c);
    assert_eq!(Config::from_toml(&old).unwrap(), c);
    let user = "[sac]\nvalue_tau = 0.5\n[model]\nenv_buffer = 7\n";
    let u = Config::from_user(Some(user), &[]).unwrap();
    assert_eq!((u.model.value_tau, u.env_buffer), (0.5, 7));
    let o = Config::default()
        .with_overrides(&[
            "sac.heading_density=line".into(),
            "model.env_buffer=9".into(),
        ])
        .unwrap();
    assert_eq!(o.env.stochastic2d.heading_density, HeadingDensity::Line);
    assert_eq!(o.env_buffer, 9);
    // Both places at once: two values for one setting.
    tree["sac"]
        .as_table_mut()
        .unwrap()
        .insert("value_tau".into(), toml::Value::Float(0.5));
    let both = toml::to_string(&tree).unwrap();
    let e = Config::from_toml(&both).unwrap_err().to_string();
    assert!(e.contains("sac.value_tau moved to model.value_tau"), "{e}");
}

#[test]
fn overrides_patch_nested_fields() {
    let c = Config::default()
        .with_overrides(&[
            "sac.lr=1".into(),
            "model.hidden=[64, 64]".into(),
            "env.name=stochastic2d".into(),
            "beta=2.5".into(),
        ])
        .unwrap();
    assert_eq!(c.sac.lr, 1.0);
    assert_eq!(c.model.hidden, vec![64, 64]);
    assert_eq!(c.beta, 2.5);
}

#[test]
fn unknown_fields_and_bad_values_are_rejected() {
    assert!(
        Config::default()
            .with_overrides(&["sac.lrr=1".into()])
            .is_err()
    );
    assert!(Config::default().with_overrides(&["sac=1".into()]).is_err());
    assert!(Config::default().with_overrides(&["nokey".into()]).is_err());
    assert!(
        Config::default()
            .with_overrides(&["steps=\"x\"".into()])
            .is_err()
    );
    assert!(Config::from_toml("[sac]\nlrr = 1.0\n").is_err());
    let mut c = Config {
        beta: 0.0,
        ..Default::default()
    };
    assert!(c.validate().is_err());
    c.beta = 1.0;
    c.env.name = "ant".into();
    match cfg!(feature = "mujoco") {
        true => c.validate().unwrap(),
        false => {
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("--features mujoco"), "{e}");
        }
    }
    c.env.mujoco.ant.noise_std = -1.0;
    assert!(c.validate().is_err());
    c.env.mujoco.ant.noise_std = 10.0;
    c.env.name = "nope".into();
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("stochastic2d"), "{e}");
    // Snapshots follow checkpoints.
    let mut c = Config::default();
    c.recording.checkpoint_every = 1000;
    c.recording.snapshot_every = 1500;
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("recording.snapshot_every = 1500"), "{e}");
    c.recording.snapshot_every = 3000;
    c.validate().unwrap();
}

/// A MuJoCo task starts from Table 2's settings, the 2D world from
/// Table 1's; what a file or an override sets wins either way.
#[test]
fn each_environment_starts_from_its_tables_defaults() {
    let c = Config::from_user(None, &["env.name=half-cheetah".into()]).unwrap();
    assert_eq!(
        (c.sac.gamma, c.sac.batch_size, c.schedule.rollouts),
        (0.99, 256, 256)
    );
    assert_eq!(
        (c.model.model_buffer, c.eval.every, c.sac.target_entropy),
        (256, 10_000, -6.0)
    );
    assert_eq!((c.model.next_state, c.beta), (NextState::Real {}, -1.0));
    let c = Config::from_user(
        None,
        &[
            "env.name=inverted-pendulum".into(),
            "agent=rsvac-td3".into(),
        ],
    )
    .unwrap();
    assert_eq!((c.model.next_state, c.beta), (NextState::Real {}, -8.0));
    // The 2D world's: Table 1's, and at its default β < 0 the trust region
    // and the weighted fit.
    let c = Config::from_user(None, &[]).unwrap();
    let mut table1 = Config::default();
    table1.model.trust_region.kl = RISK_AVERSE_TRUST_KL;
    table1.model.tilt = Tilt::weighted_fit();
    assert_eq!(c, table1);
    assert_eq!(c.model.next_state, NextState::Gaussian {});
    let c = Config::from_user(None, &["beta=1.0".into()]).unwrap();
    assert_eq!(c.differences(&Config::default()).len(), 1, "β alone");
    let file = "[env]\nname = \"inverted-pendulum\"\n[sac]\ngamma = 0.95\n";
    let c = Config::from_user(Some(file), &["eval.every=500".into()]).unwrap();
    assert_eq!(
        (c.sac.gamma, c.sac.batch_size, c.eval.every),
        (0.95, 256, 500)
    );
    assert_eq!(c.sac.target_entropy, -1.0);
    // An override naming the 2D world over a file naming a MuJoCo task.
    let c = Config::from_user(Some(file), &["env.name=stochastic2d".into()]).unwrap();
    assert_eq!((c.sac.gamma, c.sac.batch_size), (0.95, 128));
    assert!(Config::from_user(Some("[sac]\nlrr = 1\n"), &[]).is_err());
}

/// A NaN or infinite value anywhere in the tree is named and rejected.
#[test]
fn non_finite_values_are_rejected_by_their_key() {
    for (set, key) in [
        ("sac.lr=nan", "sac.lr"),
        ("td3.target_noise=inf", "td3.target_noise"),
        (
            "env.stochastic2d.noise_std=-inf",
            "env.stochastic2d.noise_std",
        ),
        ("beta=nan", "beta"),
    ] {
        let c = Config::default().with_overrides(&[set.into()]).unwrap();
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains(&format!("{key} must be a finite number")),
            "{set}: {e}"
        );
    }
}

/// The model-free agents take no option of rsVAC's models.
#[test]
fn model_free_agents_reject_the_models_options() {
    for agent in [AgentKind::Td3, AgentKind::SacNets] {
        let mut c = Config {
            agent,
            ..Default::default()
        };
        c.validate().unwrap();
        c.dual_beta.enabled = true;
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("dual_beta.enabled") && e.contains(agent.as_str()),
            "{e}"
        );
        c.dual_beta.enabled = false;
        c.diagnostics.known_reward = true;
        assert!(
            c.validate()
                .unwrap_err()
                .to_string()
                .contains("diagnostics.known_reward")
        );
        c.diagnostics.known_reward = false;
        c.model.next_state = NextState::Resampled {
            candidates: 4,
            proposal: ResampledProposal::Prior,
        };
        assert!(c.validate().unwrap_err().to_string().contains("resampled"));
    }
    let c = Config::from_toml("agent = \"dqn\"\n")
        .unwrap_err()
        .to_string();
    assert!(
        c.contains("rsvac-sac") && c.contains("td3") && c.contains("sac"),
        "{c}"
    );
}

/// The actor's log σ bounds: an unbounded σ would size the wrapped
/// normal's term table without bound (log σ = 20: ~6×10⁸ terms).
#[test]
fn the_actors_log_std_bounds_are_validated() {
    for (min, max) in [
        (-5.0, 20.0),
        (-5.0, SAC_LOG_STD_CAP + 0.01),
        (0.5, 0.5),
        (1.0, -1.0),
        (f64::NEG_INFINITY, 0.5),
        (-5.0, f64::NAN),
    ] {
        let mut c = Config::default();
        (c.sac.log_std_min, c.sac.log_std_max) = (min, max);
        let e = c.validate().unwrap_err().to_string();
        match min.is_finite() && max.is_finite() {
            true => assert!(e.contains("sac.log_std_min and sac.log_std_max"), "{e}"),
            false => assert!(e.contains("sac.log_std_m") && e.contains("finite"), "{e}"),
        }
    }
    let mut c = Config::default();
    (c.sac.log_std_min, c.sac.log_std_max) = (-20.0, SAC_LOG_STD_CAP);
    c.validate().unwrap();
}

/// A risk-averse rsVAC run in the 2D world bounds q_d's steps by default
/// (β < 0 from the defaults, a flag or a file); β > 0, the MuJoCo tasks, the
/// agents without models and a critic on real next states do not; a setting
/// the user gives wins; a recorded config without the table ran without it.
#[test]
fn the_trust_region_is_the_2d_defaults_at_negative_beta() {
    let kl = |text: Option<&str>, sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Config::from_user(text, &sets)
            .unwrap()
            .model
            .trust_region
            .kl
    };
    assert_eq!(Config::default().beta, -3.0);
    assert_eq!(kl(None, &[]), RISK_AVERSE_TRUST_KL);
    assert_eq!(kl(None, &["beta=-1.0"]), RISK_AVERSE_TRUST_KL);
    assert_eq!(kl(Some("beta = -1.0"), &[]), RISK_AVERSE_TRUST_KL);
    assert_eq!(kl(None, &["agent=\"rsvac-td3\""]), RISK_AVERSE_TRUST_KL);
    assert_eq!(kl(None, &["beta=8.0"]), 0.0);
    assert_eq!(kl(Some("beta = 1.0"), &["beta=-1.0"]), RISK_AVERSE_TRUST_KL);
    assert_eq!(kl(Some("beta = -1.0"), &["beta=1.0"]), 0.0);
    assert_eq!(kl(None, &["agent=\"sac\""]), 0.0);
    assert_eq!(kl(None, &["model.next_state.draw=real"]), 0.0);
    assert_eq!(kl(None, &["env.name=\"half-cheetah\""]), 0.0);
    assert_eq!(kl(None, &["model.trust_region.kl=0"]), 0.0);
    assert_eq!(kl(Some("[model.trust_region]\nkl = 0.0\n"), &[]), 0.0);
    assert_eq!(kl(None, &["model.trust_region.kl=0.01"]), 0.01);
    // A field of the table set alone keeps the default bound.
    let c = Config::from_user(None, &["model.trust_region.tau=0.01".into()]).unwrap();
    assert_eq!(c.model.trust_region.kl, RISK_AVERSE_TRUST_KL);
    assert_eq!(c.model.trust_region.tau, 0.01);
    // Turned off, the table is the type's default and the config's TOML
    // leaves it out, as every config recorded before it did; such a
    // config, read back as a recording's, runs without the bound.
    let off = Config::from_user(None, &["model.trust_region.kl=0".into()]).unwrap();
    assert!(!off.to_toml().contains("trust_region"));
    let on = Config::from_user(None, &[]).unwrap();
    assert!(on.to_toml().contains("[model.trust_region]"));
    assert_eq!(Config::from_recorded_toml(&on.to_toml()).unwrap(), on);
    assert_eq!(
        Config::from_recorded_toml(&off.to_toml())
            .unwrap()
            .model
            .trust_region
            .kl,
        0.0
    );
}

/// The same runs fit q_d to q* by weighted maximum likelihood by default;
/// β > 0 and the MuJoCo tasks climb Eq. 15; a choice the user gives, by
/// flag or in a file, wins.
#[test]
fn the_weighted_fit_is_the_2d_defaults_at_negative_beta() {
    let tilt = |text: Option<&str>, sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Config::from_user(text, &sets).unwrap().model.tilt
    };
    let reparameterised = Tilt::Reparameterised {};
    assert_eq!(tilt(None, &[]), Tilt::weighted_fit());
    assert_eq!(tilt(None, &["beta=-1.0"]), Tilt::weighted_fit());
    assert_eq!(tilt(None, &["agent=\"rsvac-td3\""]), Tilt::weighted_fit());
    assert_eq!(tilt(None, &["beta=8.0"]), reparameterised);
    assert_eq!(tilt(None, &["agent=\"sac\""]), reparameterised);
    assert_eq!(tilt(None, &["env.name=\"half-cheetah\""]), reparameterised);
    let back = "model.tilt.gradient=reparameterised";
    assert_eq!(tilt(None, &[back]), reparameterised);
    let file = "[model.tilt]\ngradient = \"reparameterised\"\n";
    assert_eq!(tilt(Some(file), &[]), reparameterised);
    let file = "[model.tilt]\ngradient = \"score_function\"\n";
    assert_eq!(tilt(Some(file), &[]), Tilt::ScoreFunction { samples: 8 });
    // A variant's setting is read against the defaults before the run's
    // own (which depend on β), so it comes with its gradient.
    let more = ["model.tilt.gradient=weighted_fit", "model.tilt.samples=32"];
    assert_eq!(
        tilt(None, &more),
        Tilt::WeightedFit {
            samples: 32,
            proposal: ResampledProposal::Mixture
        }
    );
}

/// `sac.actor_lr` is left out of a config's TOML while absent (the configs
/// recorded before it existed), reads back when set, and must be a rate.
#[test]
fn the_actors_own_rate_is_optional() {
    let plain = Config::from_user(None, &[]).unwrap();
    assert_eq!(plain.sac.actor_lr, None);
    assert!(!plain.to_toml().contains("actor_lr"));
    let slow = Config::from_user(None, &["sac.actor_lr=1e-4".into()]).unwrap();
    assert_eq!(slow.sac.actor_lr, Some(1e-4));
    slow.validate().unwrap();
    assert_eq!(Config::from_recorded_toml(&slow.to_toml()).unwrap(), slow);
    for bad in ["sac.actor_lr=0.0", "sac.actor_lr=-1e-4", "sac.actor_lr=inf"] {
        let err = Config::from_user(None, &[bad.into()])
            .unwrap()
            .validate()
            .unwrap_err()
            .to_string();
        assert!(err.contains("sac.actor_lr"), "{bad}: {err}");
    }
}
