//! Old configs: the fields recordings of earlier versions hold, translated so
//! that those recordings replay, and the hints for keys that moved.

/// Fields added since recording format v1 whose default changed the
/// arithmetic, with the value the code before them ran: (section, key, value).
/// The value is a TOML literal (`"clamp"`, `0.0`, `false`).
/// The section is a dotted path, in today's spelling ([`MOVED`] runs first).
pub const RECORDED_BEFORE: &[(&str, &str, &str)] = &[
    ("sac", "log_std_bound", "\"clamp\""),
    ("env.stochastic2d", "heading_density", "\"line\""),
    ("sac", "target_clip", "0.0"),
    ("sac", "actor_first", "false"),
    ("model", "reward_sees_done", "false"),
];

/// Keys that moved to the section of the code that reads them, as (old, new)
/// dotted paths: the heading policy's density shapes every agent's actions in
/// the 2D world, V_ψ's pace is the E-step's (Eq. 15's tilt reads it), and
/// D_env serves every off-policy agent, not only the models. A recording, a
/// user's config or an override that names the old key reads as the new one.
pub const MOVED: &[(&str, &str)] = &[
    ("sac.heading_density", "env.stochastic2d.heading_density"),
    ("sac.value_tau", "model.value_tau"),
    ("model.env_buffer", "env_buffer"),
];

/// Today's spelling of the dotted `key`, where it is one that moved.
pub(super) fn moved_to(key: &str) -> Option<&'static str> {
    MOVED
        .iter()
        .find(|(old, _)| *old == key)
        .map(|(_, new)| *new)
}

/// The table at the dotted `path` of `tree` (the root for ""), if there is one.
pub(super) fn table_at<'a>(tree: &'a mut toml::Table, path: &str) -> Option<&'a mut toml::Table> {
    path.split('.')
        .filter(|s| !s.is_empty())
        .try_fold(tree, |t, seg| t.get_mut(seg)?.as_table_mut())
}

/// Moves every [`MOVED`] key of `tree` to its new place; naming both the old
/// and the new key is an error, as two values for one setting.
pub(super) fn move_keys(tree: &mut toml::Table) -> Result<(), String> {
    for (old, new) in MOVED {
        let (old_section, old_key) = old.rsplit_once('.').unwrap_or(("", old));
        let Some(value) = table_at(tree, old_section).and_then(|t| t.remove(old_key)) else {
            continue;
        };
        let (section, key) = new.rsplit_once('.').unwrap_or(("", new));
        let mut at = &mut *tree;
        for seg in section.split('.').filter(|s| !s.is_empty()) {
            let next = at
                .entry(seg.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            at = next
                .as_table_mut()
                .ok_or_else(|| format!("{seg} must be a table (it holds {new})"))?;
        }
        if at.contains_key(key) {
            return Err(format!("{old} moved to {new}: give only {new}"));
        }
        at.insert(key.to_string(), value);
    }
    Ok(())
}

/// A [`RECORDED_BEFORE`] value as TOML.
pub(super) fn recorded_literal(literal: &str) -> toml::Value {
    let mut t: toml::Table =
        toml::from_str(&format!("v = {literal}")).expect("RECORDED_BEFORE holds TOML literals");
    t.remove("v").expect("the literal was parsed under `v`")
}

/// Fields that recordings may hold but this version no longer has, because
/// nothing ever read them (they changed no arithmetic): dropped when a
/// recorded config is read, so that those recordings still replay.
/// `schedule.epoch_steps` was Table 1's epoch; its evaluations and fields are
/// `eval.every` and `recording.field_every`.
pub const RECORDED_REMOVED: &[(&str, &str)] = &[("schedule", "epoch_steps")];

/// Writes every value of `top` into `base`, section by section.
/// The model switches that earlier versions had, each with what replaced it
/// (`model.next_state` and `model.tilt` became tagged tables, the diagnostics
/// a section of their own). Recordings that hold them are translated
/// ([`upgrade_model_switches`]); a user's config or override that names one
/// is told the new spelling.
const REPLACED: &[(&str, &str)] = &[
    (
        "resampled_q_d",
        "model.next_state.draw = \"resampled\" with model.next_state.candidates = K",
    ),
    (
        "resampled_proposal",
        "model.next_state.proposal (with model.next_state.draw = \"resampled\")",
    ),
    (
        "exact_q_d",
        "model.next_state.draw = \"exact\" with model.next_state.candidates = K",
    ),
    (
        "tilt_samples",
        "model.tilt.gradient = \"score_function\" with model.tilt.samples = K",
    ),
    (
        "log_ratio_in_reward",
        "model.log_ratio = \"all\" (or \"dynamics\", or \"none\")",
    ),
    (
        "log_ratio_reward_term",
        "model.log_ratio = \"dynamics\" (only the dynamics' term) or \"all\"",
    ),
    ("known_reward", "diagnostics.known_reward"),
    ("closed_form_q_r", "diagnostics.closed_form_q_r"),
    ("exact_value", "diagnostics.exact_value"),
    ("exact_grid", "diagnostics.exact_grid"),
];

/// One line naming a replaced model switch in `tree` and its new spelling.
pub(super) fn replaced_key(tree: &toml::Table) -> Option<String> {
    let model = tree.get("model")?.as_table()?;
    if let Some(toml::Value::String(v)) = model.get("next_state") {
        return Some(format!(
            "model.next_state = {v:?} is now a table: model.next_state.draw = \"gaussian\" (was \"variational\"), \"resampled\", \"exact\" or \"real\""
        ));
    }
    model.keys().find_map(|k| replaced_hint(k))
}

/// What replaced the model switch `key` (a key of the `model` section), if
/// it is one that earlier versions had.
pub(super) fn replaced_hint(key: &str) -> Option<String> {
    REPLACED
        .iter()
        .find(|(old, _)| *old == key)
        .map(|(old, now)| format!("model.{old} was replaced by {now} (docs/rsvac.md)"))
}

/// Translates a recorded config's model switches from the flat spelling of
/// earlier versions (a `next_state` string, `resampled_q_d`, `exact_q_d`,
/// `tilt_samples`, the log-ratio pair, the diagnostics among them) into the
/// tagged tables and the `diagnostics` section: the same arithmetic, so those
/// recordings replay. A recording already in today's spelling is untouched.
pub(super) fn upgrade_model_switches(tree: &mut toml::Table) {
    let Some(toml::Value::Table(m)) = tree.get_mut("model") else {
        return;
    };
    let int = |m: &mut toml::Table, k: &str| m.remove(k).and_then(|v| v.as_integer());
    let flag = |m: &mut toml::Table, k: &str| m.remove(k).and_then(|v| v.as_bool());
    let table = |pairs: &[(&str, toml::Value)]| {
        toml::Value::Table(
            pairs
                .iter()
                .map(|(k, v)| (k.to_string(), v.clone()))
                .collect(),
        )
    };
    let old = match m.get("next_state") {
        Some(toml::Value::String(s)) => Some(s.clone()),
        None => Some("variational".to_string()),
        Some(_) => None,
    };
    if let Some(old) = old {
        let resampled = int(m, "resampled_q_d").unwrap_or(0);
        let proposal = m.remove("resampled_proposal");
        let exact = int(m, "exact_q_d").unwrap_or(0);
        let draw = |d: &str| ("draw", toml::Value::String(d.into()));
        let next = if old == "real" {
            table(&[draw("real")])
        } else if exact >= 2 {
            table(&[draw("exact"), ("candidates", toml::Value::Integer(exact))])
        } else if resampled >= 2 {
            let mut t = vec![
                draw("resampled"),
                ("candidates", toml::Value::Integer(resampled)),
            ];
            if let Some(p) = proposal {
                t.push(("proposal", p));
            }
            table(&t)
        } else {
            table(&[draw("gaussian")])
        };
        m.insert("next_state".into(), next);
    }
    if let Some(k) = int(m, "tilt_samples") {
        let gradient = |g: &str| ("gradient", toml::Value::String(g.into()));
        let tilt = match k >= 2 {
            true => table(&[
                gradient("score_function"),
                ("samples", toml::Value::Integer(k)),
            ]),
            false => table(&[gradient("reparameterised")]),
        };
        m.insert("tilt".into(), tilt);
    }
    let in_reward = flag(m, "log_ratio_in_reward");
    let reward_term = flag(m, "log_ratio_reward_term").unwrap_or(true);
    if let Some(in_reward) = in_reward {
        let real = m
            .get("next_state")
            .and_then(|v| v.get("draw"))
            .and_then(|v| v.as_str())
            == Some("real");
        // With real next states only the reward's term ever existed.
        let terms = match (in_reward, reward_term) {
            (false, _) => "none",
            (true, true) => "all",
            (true, false) if real => "none",
            (true, false) => "dynamics",
        };
        m.insert("log_ratio".into(), toml::Value::String(terms.into()));
    }
    let mut moved = toml::Table::new();
    for key in [
        "known_reward",
        "closed_form_q_r",
        "exact_value",
        "exact_grid",
    ] {
        if let Some(v) = m.remove(key) {
            moved.insert(key.into(), v);
        }
    }
    if !moved.is_empty() {
        tree.insert("diagnostics".into(), toml::Value::Table(moved));
    }
}
