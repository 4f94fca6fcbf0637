//! `rsvac diff`: the first differing message of two recordings' deterministic
//! channels (everything but `/rsvac/host`). Exit 0 when they agree, 3 when
//! they differ.

use std::path::PathBuf;

use clap::Args;

use crate::compare::first_difference;
use crate::event;
use crate::recording::reader::RecordedMessage;
use crate::recording::{Recording, step_of};

#[derive(Debug, Args)]
pub struct DiffArgs {
    pub a: PathBuf,
    pub b: PathBuf,
}

pub fn run(a: DiffArgs) -> anyhow::Result<u8> {
    let ra = Recording::open(&a.a)?;
    let rb = Recording::open(&a.b)?;
    let (text, same) = render(&ra, &rb);
    println!("{text}");
    Ok(if same { 0 } else { 3 })
}

/// The report and whether the recordings agree. A difference in the run
/// header (another config or seed) is reported, and the comparison goes on
/// with the rest, so "same results under another config" stays visible.
pub fn render(a: &Recording, b: &Recording) -> (String, bool) {
    let mut text = String::new();
    for (r, name) in [(a, "A"), (b, "B")] {
        if r.truncated.is_some() {
            text += &format!(
                "note: {name} ({}) is truncated after step {}\n",
                r.path.display(),
                r.last_step()
            );
        }
    }
    let split = |r: &Recording| -> (Vec<RecordedMessage>, Vec<RecordedMessage>) {
        r.messages
            .iter()
            .filter(|m| m.channel.deterministic)
            .cloned()
            .partition(|m| m.channel == event::HEADER)
    };
    let ((ha, ma), (hb, mb)) = (split(a), split(b));
    let header = first_difference_in(&ha, &hb);
    let body = first_difference_in(&ma, &mb);
    let same = header.is_none() && body.is_none();
    if let Some(h) = &header {
        text += &format!("{h}\n");
    }
    match body {
        Some(d) => text += &d,
        None => {
            let mut c: Vec<&str> = ma.iter().map(|m| m.channel.topic).collect();
            c.sort();
            c.dedup();
            let what = if header.is_some() {
                "after the header, "
            } else {
                "no difference: "
            };
            text += &format!(
                "{what}{} messages on {} deterministic channels agree",
                ma.len() + ha.len(),
                c.len() + 1
            );
        }
    }
    (text, same)
}

fn first_difference_in(ma: &[RecordedMessage], mb: &[RecordedMessage]) -> Option<String> {
    for (i, (x, y)) in ma.iter().zip(mb).enumerate() {
        if x.channel != y.channel {
            return Some(format!(
                "first difference at message {i}: A has {} at step {}, B has {} at step {}",
                x.channel.topic,
                step_of(x.log_time),
                y.channel.topic,
                step_of(y.log_time)
            ));
        }
        if x.data != y.data || x.log_time != y.log_time {
            let d = first_difference(x.channel.schema, &x.data, &y.data);
            return Some(format!(
                "first difference at step {} on {}: field {}: A = {}, B = {}",
                step_of(x.log_time),
                x.channel.topic,
                d.field,
                d.expected,
                d.actual
            ));
        }
    }
    if ma.len() != mb.len() {
        let (longer, name) = if ma.len() > mb.len() {
            (ma, "A")
        } else {
            (mb, "B")
        };
        let extra = &longer[ma.len().min(mb.len())];
        return Some(format!(
            "the first {} messages agree; {name} goes on with {} at step {} ({} vs {} messages)",
            ma.len().min(mb.len()),
            extra.channel.topic,
            step_of(extra.log_time),
            ma.len(),
            mb.len()
        ));
    }
    None
}
