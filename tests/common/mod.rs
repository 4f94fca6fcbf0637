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

/// Copies the recording `src` to `dst` message by message: `f` gives the
/// bytes to write for each message, or `None` to leave it out.
pub fn copy_recording(src: &Path, dst: &Path, f: impl Fn(&mcap::Message) -> Option<Vec<u8>>) {
    let bytes = std::fs::read(src).unwrap();
    let file = std::fs::File::create(dst).unwrap();
    let mut w = mcap::Writer::new(std::io::BufWriter::new(file)).unwrap();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let Some(data) = f(&m) else { continue };
        w.write(&mcap::Message {
            channel: m.channel.clone(),
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
            data: data.into(),
        })
        .unwrap();
    }
    w.finish().unwrap();
}
