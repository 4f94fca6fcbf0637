//! Helpers shared by the end-to-end tests: the real `rsvac` binary, run in a
//! directory, and its output.

#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

pub fn rsvac(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rsvac"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the rsvac binary runs")
}

/// stdout and stderr as text.
pub fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// stdout and stderr of a run that must have succeeded.
pub fn ok(o: &Output) -> (String, String) {
    let (out, err) = text(o);
    assert!(o.status.success(), "rsvac failed: {out}\n{err}");
    (out, err)
}
