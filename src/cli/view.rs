//! `rsvac view FILE.mcap`: a recording drawn in Rerun exactly as a live run
//! draws it: MCAP reader → events → the same [`RerunSink`].

use std::path::PathBuf;

use clap::Args;

use crate::recording::Recording;
use crate::sink::Sink as _;
use crate::view::{RerunSink, Targets};

#[derive(Debug, Args)]
pub struct ViewArgs {
    /// The recording (live, replayed, truncated or from datasets/).
    pub file: PathBuf,
    /// Write an .rrd file instead of streaming to a viewer.
    #[arg(long, value_name = "OUT")]
    pub rrd: Option<PathBuf>,
    /// Stream to the viewer at ADDR (default when --rrd is absent:
    /// rerun+http://127.0.0.1:9876/proxy; `host:port` works too).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = crate::view::DEFAULT_VIEWER)]
    pub connect: Option<String>,
}

pub fn run(a: ViewArgs) -> anyhow::Result<u8> {
    let rec = Recording::open(&a.file)?;
    let mut targets = Targets {
        connect: None,
        rrd: a.rrd.clone(),
    };
    if a.connect.is_some() || a.rrd.is_none() {
        let url =
            crate::view::viewer_url(a.connect.as_deref().unwrap_or(crate::view::DEFAULT_VIEWER))?;
        if let Err(why) = crate::view::viewer_listening(&url) {
            anyhow::bail!(
                "no Rerun viewer at {url} ({why}): start one with `rerun`, or write a file with --rrd OUT.rrd"
            );
        }
        targets.connect = Some(url);
    }
    if let Some(why) = &rec.truncated {
        eprintln!(
            "rsvac: note: {} is truncated ({why}); drawing its {} messages up to step {}",
            a.file.display(),
            rec.messages.len(),
            rec.last_step()
        );
    }
    let mut sink = RerunSink::new(&targets, &rec.header)?;
    let mut n = 0usize;
    for event in rec.all_events()? {
        sink.event(&event)?;
        n += 1;
    }
    sink.finish()?;
    match (&targets.rrd, &targets.connect) {
        (Some(p), _) => println!(
            "wrote {n} events of {} to {}",
            a.file.display(),
            p.display()
        ),
        (None, Some(url)) => println!("sent {n} events of {} to {url}", a.file.display()),
        _ => {}
    }
    Ok(0)
}
