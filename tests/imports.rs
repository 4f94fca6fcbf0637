//! The import graph of `src/` (docs/architecture.md, "Where code lives"):
//! which file's code names which other file's, through `use` or a path
//! (`crate::a::b`, `super::x`, `child::f`). It has no circle, so every file
//! can be read knowing only the files below it; a folder's `mod.rs` may
//! re-export its files, but they never reach back up into it.
//!
//! The scan is textual, not a parser: comments and each file's test module
//! are skipped, and a name resolves to the deepest module file it reaches.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

type Module = Vec<String>;

/// Every module of the library and its file's text (less its tests).
fn modules() -> BTreeMap<Module, String> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut out = BTreeMap::new();
    for path in rsvac::recording::files_under(&src, &["rs"]) {
        let path = path.unwrap();
        let rel = path.strip_prefix(&src).unwrap().with_extension("");
        let mut m: Module = rel
            .iter()
            .map(|s| s.to_string_lossy().into_owned())
            .collect();
        if m.last().is_some_and(|s| s == "mod") {
            m.pop();
        }
        match m.as_slice() {
            [one] if one == "main" => continue,
            [one] if one == "lib" => m.clear(),
            _ => {}
        }
        let text = std::fs::read_to_string(&path).unwrap();
        out.insert(m, code_of(&text));
    }
    out
}

/// The text less comment lines and less its test modules (`#[cfg(test)]
/// [pub(crate)] mod … { … }`, skipped to their matching brace).
fn code_of(text: &str) -> String {
    let mut out = String::new();
    let mut lines = text.lines().peekable();
    let mut skipping: Option<i64> = None;
    while let Some(line) = lines.next() {
        let t = line.trim_start();
        if let Some(depth) = skipping.as_mut() {
            *depth += line.matches('{').count() as i64 - line.matches('}').count() as i64;
            if *depth <= 0 {
                skipping = None;
            }
            continue;
        }
        if t.starts_with("#[cfg(test)]")
            && lines.peek().is_some_and(|n| {
                let n = n.trim_start();
                // Shared test helpers make a test module `pub(crate)`.
                let n = n.strip_prefix("pub(crate) ").unwrap_or(n);
                n.strip_prefix("pub ").unwrap_or(n).starts_with("mod ")
            })
        {
            let head = lines.next().unwrap_or_default();
            let depth = head.matches('{').count() as i64 - head.matches('}').count() as i64;
            skipping = (depth > 0).then_some(depth);
            continue;
        }
        if t.starts_with("//") {
            continue;
        }
        // A trailing comment.
        let code = match line.find("// ") {
            Some(i) if !line[..i].contains('"') => &line[..i],
            _ => line,
        };
        out.push_str(code);
        out.push('\n');
    }
    out
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// The identifiers of a path that starts at `s` (`a::b::{c, d::e}` gives
/// [a, b] and the group's first names [c, d]).
fn path_at(s: &str) -> (Vec<String>, Vec<String>) {
    let mut segs = Vec::new();
    let mut rest = s;
    loop {
        let end = rest.find(|c: char| !is_ident(c)).unwrap_or(rest.len());
        if end == 0 {
            break;
        }
        segs.push(rest[..end].to_string());
        rest = &rest[end..];
        match rest.strip_prefix("::") {
            Some(r) => rest = r,
            None => return (segs, Vec::new()),
        }
    }
    let mut group = Vec::new();
    if let Some(r) = rest.strip_prefix('{') {
        let mut depth = 0;
        let mut item = String::new();
        for c in r.chars() {
            match c {
                '{' => depth += 1,
                '}' if depth == 0 => break,
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    group.push(std::mem::take(&mut item));
                    continue;
                }
                _ => {}
            }
            item.push(c);
        }
        group.push(item);
    }
    let group = group
        .iter()
        .filter_map(|g| {
            let g = g.trim();
            let end = g.find(|c: char| !is_ident(c)).unwrap_or(g.len());
            (end > 0).then(|| g[..end].to_string())
        })
        .collect();
    (segs, group)
}

/// Whether `text` at byte `i` starts a path of its own (not `x::here`).
fn starts_path(text: &str, i: usize) -> bool {
    !text[..i].ends_with(|c: char| is_ident(c) || c == ':')
}

/// The deepest module that `path` names.
fn resolve(mods: &BTreeMap<Module, String>, path: &[String]) -> Option<Module> {
    (0..=path.len())
        .rev()
        .map(|k| path[..k].to_vec())
        .find(|m| mods.contains_key(m))
}

/// Who names whom.
fn graph(mods: &BTreeMap<Module, String>) -> BTreeMap<Module, BTreeSet<Module>> {
    let mut edges = BTreeMap::new();
    for (m, text) in mods {
        let mut to = BTreeSet::new();
        let mut add = |full: Vec<String>, group: Vec<String>| {
            let targets = match group.is_empty() {
                true => vec![full],
                false => group
                    .into_iter()
                    .map(|g| full.iter().cloned().chain([g]).collect())
                    .collect(),
            };
            for t in targets {
                if let Some(r) = resolve(mods, &t).filter(|r| r != m) {
                    to.insert(r);
                }
            }
        };
        for (i, _) in text.match_indices("crate::") {
            if starts_path(text, i) {
                let (segs, group) = path_at(&text[i + "crate::".len()..]);
                add(segs, group);
            }
        }
        for (i, _) in text.match_indices("super::") {
            if starts_path(text, i) {
                let (segs, group) = path_at(&text[i..]);
                // A file's module is its folder's child: `super` is the folder.
                let mut base = m.clone();
                base.pop();
                let mut segs = segs.as_slice();
                segs = &segs[1..];
                while segs.first().is_some_and(|s| s == "super") {
                    base.pop();
                    segs = &segs[1..];
                }
                add(
                    base.into_iter().chain(segs.iter().cloned()).collect(),
                    group,
                );
            }
        }
        // Relative paths into its own files: `use child::x`, `child::f()`.
        for child in mods
            .keys()
            .filter(|k| k.len() == m.len() + 1 && k.starts_with(m))
        {
            let name = format!("{}::", child.last().unwrap());
            let named = text.match_indices(&name).any(|(i, _)| {
                starts_path(text, i) || (text[..i].ends_with("self::") && starts_path(text, i - 6))
            });
            if named {
                to.insert(child.clone());
            }
        }
        edges.insert(m.clone(), to);
    }
    edges
}

fn name(m: &Module) -> String {
    match m.is_empty() {
        true => "lib".into(),
        false => m.join("/"),
    }
}

/// A circle through `from`, if there is one: the modules along it.
fn circle_through(
    edges: &BTreeMap<Module, BTreeSet<Module>>,
    from: &Module,
) -> Option<Vec<Module>> {
    let mut stack = vec![(from.clone(), vec![from.clone()])];
    let mut seen = BTreeSet::new();
    while let Some((at, trail)) = stack.pop() {
        for next in edges.get(&at).into_iter().flatten() {
            if next == from {
                return Some(trail);
            }
            if seen.insert(next.clone()) {
                let mut t = trail.clone();
                t.push(next.clone());
                stack.push((next.clone(), t));
            }
        }
    }
    None
}

#[test]
fn the_scan_sees_each_kind_of_reference() {
    let mods = modules();
    let edges = graph(&mods);
    let m = |s: &str| -> Module { s.split('/').map(String::from).collect() };
    let has = |a: &str, b: &str| edges[&m(a)].contains(&m(b));
    // `use crate::…`, `use super::x::{…}`, `super::super::x`, a child by name.
    assert!(has("trainer", "agent"));
    assert!(has("agent/td3", "agent/common"));
    assert!(has("agent/rsvac/rollouts", "agent/common"));
    assert!(has("agent/rsvac", "agent/rsvac/schedule"));
    assert!(has("cli/record", "cli/common"));
    assert!(mods.len() > 50, "{} modules", mods.len());
}

#[test]
fn the_import_graph_of_src_has_no_circle() {
    let mods = modules();
    let edges = graph(&mods);
    let circles: Vec<String> = mods
        .keys()
        .filter_map(|m| circle_through(&edges, m))
        .map(|c| c.iter().map(name).collect::<Vec<_>>().join(" → "))
        .collect();
    assert!(
        circles.is_empty(),
        "circles in src/'s imports:\n{}",
        circles.join("\n")
    );
}

#[test]
fn shared_agent_parts_and_evaluation_name_no_algorithm() {
    let mods = modules();
    let edges = graph(&mods);
    for (from, to) in &edges {
        let f = name(from);
        for t in to.iter().map(name) {
            let algorithm = t.starts_with("agent/") && !t.starts_with("agent/common");
            assert!(
                !(f.starts_with("agent/common") && algorithm),
                "{f} names {t}: agent/common is what the algorithms build on"
            );
            let crosses = (f == "evaluation" && t.starts_with("agent"))
                || (f.starts_with("agent") && t == "evaluation");
            assert!(
                !crosses,
                "{f} names {t}: evaluation and the agents meet only in the run loop"
            );
        }
    }
}
