//! Consumers of the event stream (docs/architecture.md, "Data flow"). The MCAP writer is the
//! canonical one (src/recording/writer.rs); here are the trait, a fan-out, a
//! memory sink for tests and the progress bar.

use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

use crate::event::Event;
use crate::pb;

pub trait Sink {
    fn event(&mut self, event: &Event) -> anyhow::Result<()>;
    /// Called once after the last event.
    fn finish(&mut self) -> anyhow::Result<()> {
        Ok(())
    }
}

/// Sends every event to each sink in turn.
pub struct Fanout<'a>(pub Vec<&'a mut dyn Sink>);

impl Sink for Fanout<'_> {
    fn event(&mut self, event: &Event) -> anyhow::Result<()> {
        for s in self.0.iter_mut() {
            s.event(event)?;
        }
        Ok(())
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        for s in self.0.iter_mut() {
            s.finish()?;
        }
        Ok(())
    }
}

/// The run loop's way to a sink, shared with the agent it drives
/// (`crate::agent::Agent`). An agent whose step finishes after the step's
/// metrics are emitted (rsVAC's V_ψ step on the second core) holds the
/// outbox: the metrics and every event after them wait, and the agent
/// releases them once its step is done, filling the metrics in. So a
/// recording's events keep the order of a sequential run.
pub struct Outbox<'a> {
    sink: &'a mut dyn Sink,
    held: Vec<Event>,
    holding: bool,
}

impl<'a> Outbox<'a> {
    pub fn new(sink: &'a mut dyn Sink) -> Outbox<'a> {
        Outbox {
            sink,
            held: Vec::new(),
            holding: false,
        }
    }

    /// Passes `event` on, or keeps it while the outbox is held.
    pub fn emit(&mut self, event: Event) -> anyhow::Result<()> {
        match self.holding {
            true => {
                self.held.push(event);
                Ok(())
            }
            false => self.sink.event(&event),
        }
    }

    /// From now on events wait for [`Outbox::release`].
    pub fn hold(&mut self) {
        self.holding = true;
    }

    /// Lets `fill` complete the first held event, then passes on every held
    /// event in order; events flow straight through again.
    pub fn release(&mut self, fill: impl FnOnce(&mut Event)) -> anyhow::Result<()> {
        self.holding = false;
        if let Some(first) = self.held.first_mut() {
            fill(first);
        }
        for event in std::mem::take(&mut self.held) {
            self.sink.event(&event)?;
        }
        Ok(())
    }
}

/// Keeps every event (tests).
#[derive(Default)]
pub struct Memory(pub Vec<Event>);

impl Sink for Memory {
    fn event(&mut self, event: &Event) -> anyhow::Result<()> {
        self.0.push(event.clone());
        Ok(())
    }
}

/// A terminal progress bar: steps/s, recent episode returns, the last
/// evaluation's exit regions. Draws nothing when stderr is not a terminal.
pub struct Progress {
    bar: ProgressBar,
    started: Instant,
    recent_returns: std::collections::VecDeque<f64>,
    last_eval: Option<pb::Evaluation>,
}

impl Progress {
    pub fn new(total_steps: u64, hidden: bool) -> Progress {
        let bar = if hidden {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(total_steps)
        };
        bar.set_style(
            ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} steps  {per_sec}  eta {eta}\n  {msg}",
            )
            .expect("the progress template is valid"),
        );
        Progress {
            bar,
            started: Instant::now(),
            recent_returns: Default::default(),
            last_eval: None,
        }
    }

    fn message(&self) -> String {
        let n = self.recent_returns.len().max(1) as f64;
        let mean: f64 = self.recent_returns.iter().sum::<f64>() / n;
        let mut s = format!(
            "episode return (last {}): {mean:.1}",
            self.recent_returns.len()
        );
        if let Some(e) = &self.last_eval {
            s += &format!(
                "   eval@{}: return {:.1}; {}",
                e.step + 1,
                e.mean_return,
                e.exits()
            );
        }
        s
    }

    pub fn elapsed_secs(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }
}

impl Sink for Progress {
    fn event(&mut self, event: &Event) -> anyhow::Result<()> {
        match event {
            Event::Transition(t) => {
                self.bar.set_position(t.step + 1);
            }
            Event::Episode(e) => {
                self.recent_returns.push_back(e.episode_return);
                if self.recent_returns.len() > 20 {
                    self.recent_returns.pop_front();
                }
                if e.episode % 10 == 0 {
                    self.bar.set_message(self.message());
                }
            }
            Event::Eval(e) => {
                self.last_eval = Some(e.clone());
                self.bar.set_message(self.message());
            }
            _ => {}
        }
        Ok(())
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        self.bar.finish_and_clear();
        Ok(())
    }
}

/// Runs a sink on its own thread, so that encoding and compressing a
/// recording overlaps with training instead of lengthening each step. Events
/// are handed over in order through a bounded channel; an error of the inner
/// sink surfaces at the next event or at `finish`.
pub struct Background {
    tx: Option<std::sync::mpsc::SyncSender<Event>>,
    worker: Option<std::thread::JoinHandle<anyhow::Result<()>>>,
}

impl Background {
    /// Moves `inner` to a new thread; at most `capacity` events wait in between.
    pub fn new<S: Sink + Send + 'static>(mut inner: S, capacity: usize) -> Background {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Event>(capacity);
        let worker = std::thread::Builder::new()
            .name("rsvac-recorder".into())
            .spawn(move || {
                for e in rx {
                    inner.event(&e)?;
                }
                inner.finish()
            })
            .expect("the recorder thread starts");
        Background {
            tx: Some(tx),
            worker: Some(worker),
        }
    }

    fn join(&mut self) -> anyhow::Result<()> {
        self.tx.take();
        match self.worker.take() {
            Some(w) => w
                .join()
                .map_err(|_| anyhow::anyhow!("the recorder thread panicked"))?,
            None => Ok(()),
        }
    }
}

impl Sink for Background {
    fn event(&mut self, event: &Event) -> anyhow::Result<()> {
        let sent = self.tx.as_ref().map(|tx| tx.send(event.clone()).is_ok());
        match sent {
            Some(true) => Ok(()),
            // The worker stopped: its error says why.
            _ => {
                self.join()?;
                anyhow::bail!("the recorder has stopped")
            }
        }
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        self.join()
    }
}
