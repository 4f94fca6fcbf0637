//! Which core runs which part of an rsVAC training step (`schedule.parallel`).
//! The step itself, in `super`, reads as Algorithm 1 does; this file is the
//! thread plumbing under it.
//!
//! Algorithm 1 generates the rollouts after the model step; here they come
//! just before it, from the models as the previous step left them. That makes
//! the E-step independent of the rollouts' results and of the critic/actor
//! updates within a step, so in the parallel schedule it runs on the second
//! core's [`Worker`] while this thread does the rollouts, the critic and actor
//! updates and V_ψ's target ([`Schedule::fork`]). Where the E-step must wait
//! for the other side, it says so through the step's [`Handoff`]: it steps
//! q_φ (and p_θ, where the rollouts' log-ratio or candidate moves read it)
//! only once the rollouts have read them, and between its two halves it runs
//! the M-step's independent jobs (TD3's second critic). V_ψ's step, which
//! needs the main side's target, then runs on the second core while the run
//! loop acts in the environment and draws the next step's inputs
//! ([`Schedule::value_step`]), and the next E-step, which reads V_ψ, runs
//! after it on the same core. The step's metrics, which carry V_ψ's loss, and
//! every event after them are held back in the [`Outbox`] until that step has
//! run ([`Schedule::finish_pending`]), so a recording's events keep the order of a
//! sequential run. The difference from Algorithm 1 is one gradient step of
//! q_φ's age, and the E-step still reads V_ψ after its update from the
//! previous step's target. All noise and minibatches are drawn on the main
//! thread before the fork, in a fixed order, so the result does not depend on
//! threads (docs/determinism.md); the sequential schedule runs the same
//! functions one after the other and gives the same bits.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context as _;
use candle_core::Tensor;

use super::super::common::{ActorCritic, PhaseTimes};
use super::super::sac::ValueCritic;
use crate::event::Event;
use crate::sink::Outbox;
use crate::worker::{Helper, Spawned, Worker};

/// Where the parts of rsVAC's training steps run.
pub(super) struct Schedule {
    parallel: bool,
    /// The E-step's worker for the parallel schedule, started on first use.
    worker: Option<Worker>,
    /// V_ψ's step of the last training step, running on the worker: its loss
    /// and its duration. While it is set the outbox is held; the first held
    /// event is that step's metrics, whose `value_loss` it fills in.
    pending_value: Option<Spawned<candle_core::Result<(f32, Duration)>>>,
    /// The M-step took the worker's helper ([`ActorCritic::share_worker`]).
    serves: bool,
}

/// The meeting points of one training step's two sides.
pub(super) struct Handoff<'a> {
    /// Raised once the rollouts have read the models (or the main side has
    /// ended without them).
    read: AtomicBool,
    /// The M-step's jobs that the E-step serves between its halves, until the
    /// M-step closes the gate (at the latest when the main side ends).
    serve: Option<&'a Helper>,
}

impl Handoff<'_> {
    /// The E-step's side: returns once the rollouts have read the models,
    /// running the rollouts' halves of their products meanwhile.
    pub fn await_rollouts(&self) {
        crate::worker::help_until(|| self.read.load(Ordering::Acquire));
    }

    /// The E-step's side, between its halves: runs the M-step's independent
    /// jobs (TD3's second critic) until the M-step says it posts no more.
    pub fn serve_m_step(&self) {
        if let Some(h) = self.serve {
            h.serve();
        }
    }

    /// The rollouts' side: they have read the models, which the E-step may
    /// now step.
    pub fn rollouts_done(&self) {
        self.read.store(true, Ordering::Release);
    }
}

/// V_ψ, locked: uncontended, as the worker runs its users one at a time.
pub(super) fn lock_value(
    v: &Mutex<ValueCritic>,
) -> candle_core::Result<std::sync::MutexGuard<'_, ValueCritic>> {
    v.lock()
        .map_err(|_| candle_core::Error::Msg("V_ψ poisoned by a panic".into()))
}

/// Raises its flag when dropped, also when its holder returns early.
struct RaiseOnDrop<'a>(&'a AtomicBool);

impl Drop for RaiseOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

impl Schedule {
    pub fn new(parallel: bool) -> Schedule {
        Schedule {
            parallel,
            worker: None,
            pending_value: None,
            serves: false,
        }
    }

    /// Starts the second core's worker on first use (parallel schedule) and
    /// offers its helper to the M-step's actor-critic.
    pub fn start(&mut self, ac: &mut dyn ActorCritic) -> anyhow::Result<()> {
        if self.parallel && self.worker.is_none() {
            let w = Worker::new("rsvac-e-step").context("starting the E-step's thread")?;
            self.serves = ac.share_worker(w.helper());
            self.worker = Some(w);
        }
        Ok(())
    }

    /// Runs `e_step` beside `m_side` (the rollouts, the critic and actor
    /// updates and V_ψ's target) and returns both results once both have
    /// finished: `e_step` on the worker in the parallel schedule, `m_side` on
    /// this thread; in the sequential one `m_side` first, then `e_step`.
    /// `model_turn`: this step has an E-step that may serve the M-step's jobs.
    pub fn fork<RE: Send, RM>(
        &mut self,
        model_turn: bool,
        e_step: impl FnOnce(&Handoff<'_>) -> RE + Send,
        m_side: impl FnOnce(&Handoff<'_>) -> RM,
    ) -> (RE, RM) {
        let serve = self
            .worker
            .as_ref()
            .filter(|_| self.serves && model_turn)
            .map(Worker::helper);
        if let Some(h) = &serve {
            h.open();
        }
        // The main side's products share with the worker when it waits.
        let lend = self.worker.as_ref().map(Worker::helper);
        let handoff = Handoff {
            read: AtomicBool::new(false),
            serve: serve.as_ref(),
        };
        let h = &handoff;
        let main = move || {
            let _close = h.serve.map(Helper::closing);
            let _lent = lend.as_ref().map(Helper::share_products);
            let _read = RaiseOnDrop(&h.read);
            m_side(h)
        };
        let e_step = move || e_step(h);
        match self.worker.as_mut() {
            Some(worker) => worker.join(e_step, main),
            None => {
                let main = main();
                (e_step(), main)
            }
        }
    }

    /// V_ψ's step toward `target` at `obs`: on the worker while this thread
    /// goes on to the next environment step (then its loss reaches the held
    /// metrics at [`Schedule::finish_pending`] and this returns None), or here in the
    /// sequential schedule (its loss returned).
    pub fn value_step(
        &mut self,
        value: &Arc<Mutex<ValueCritic>>,
        obs: Tensor,
        target: Tensor,
        times: &mut StepTimes,
    ) -> anyhow::Result<Option<f32>> {
        match self.worker.as_mut() {
            Some(worker) => {
                let value = value.clone();
                self.pending_value = Some(worker.spawn(move || {
                    let t0 = Instant::now();
                    let loss = lock_value(&value)?.fit(&obs, &target)?;
                    Ok((loss, t0.elapsed()))
                }));
                Ok(None)
            }
            None => {
                let t0 = Instant::now();
                let loss = lock_value(value)?.fit(&obs, &target)?;
                times.value_step += t0.elapsed();
                Ok(Some(loss))
            }
        }
    }

    /// Whether a V_ψ step is still running: the events from this step's
    /// metrics on wait for it.
    pub fn holds(&self) -> bool {
        self.pending_value.is_some()
    }

    /// Waits for a pending V_ψ step and lets the held events go, its loss in
    /// the held metrics: after a join, before anything that reads V_ψ (a
    /// checkpoint, the resampled rollouts) and at the end.
    pub fn finish_pending(
        &mut self,
        out: &mut Outbox<'_>,
        times: &mut StepTimes,
    ) -> anyhow::Result<()> {
        if let Some(job) = self.pending_value.take() {
            let worker = self
                .worker
                .as_ref()
                .context("a pending V_ψ step without its worker")?;
            let (loss, took) = worker.wait(job)?;
            times.value_step += took;
            out.release(|first| {
                if let Event::Metrics(m) = first {
                    m.value_loss = loss;
                }
            })?;
        }
        Ok(())
    }
}

/// Wall time spent in the parts of the training steps so far (what `rsvac
/// bench` reports, through [`StepTimes::phases`]; never recorded). In the parallel schedule `e_step` runs on
/// the second core during `fork`, beside `rollouts`, `critic_actor` and
/// `value_target`.
#[derive(Debug, Clone, Default)]
pub struct StepTimes {
    pub steps: u64,
    /// Whole training steps, from the first draw to the metrics event (in the
    /// parallel schedule V_ψ's step runs on after it, on the second core).
    pub total: Duration,
    pub rollouts: Duration,
    /// The SAC updates (Eq. 16, 17) and their Polyak step.
    pub critic_actor: Duration,
    pub value_target: Duration,
    /// Priors and variational models (Eq. 12, 14, 15).
    pub e_step: Duration,
    /// V_ψ's step: on the second core, beside the next step's acting, in the
    /// parallel schedule.
    pub value_step: Duration,
    /// From the fork to the join of the two sides.
    pub fork: Duration,
    /// After the join: the dual β step, the rollout and metrics events.
    pub after_join: Duration,
}

/// The main side's parts of one training step.
#[derive(Debug, Clone, Copy)]
pub(super) struct MainTimes {
    pub rollouts: Duration,
    /// The actor-critic's updates on D_model.
    pub critic_actor: Duration,
    pub value_target: Duration,
}

impl StepTimes {
    /// Adds one training step: its main side's parts, its E-step's time (none
    /// off the model's turn), fork to join, after the join, the whole step.
    pub(super) fn add(
        &mut self,
        main: MainTimes,
        e_step: Option<Duration>,
        fork: Duration,
        after_join: Duration,
        total: Duration,
    ) {
        self.steps += 1;
        self.rollouts += main.rollouts;
        self.critic_actor += main.critic_actor;
        self.value_target += main.value_target;
        self.e_step += e_step.unwrap_or_default();
        self.fork += fork;
        self.after_join += after_join;
        self.total += total;
    }

    /// The parts by name, for `rsvac bench` ([`breakdown`] reads them back).
    pub fn phases(&self) -> PhaseTimes {
        PhaseTimes {
            steps: self.steps,
            phases: vec![
                ("total", self.total),
                ("rollouts", self.rollouts),
                ("critic_actor", self.critic_actor),
                ("value_target", self.value_target),
                ("e_step", self.e_step),
                ("value_step", self.value_step),
                ("fork", self.fork),
                ("after_join", self.after_join),
            ],
        }
    }
}

/// `rsvac bench`'s line on where rsVAC's steps' time went: mean milliseconds
/// per step of each part over `runs`, by the core that ran it under the
/// `parallel` schedule.
pub fn breakdown(runs: &[PhaseTimes], parallel: bool) -> String {
    let ms = |name| PhaseTimes::mean_ms(runs, name);
    let (r, c, v) = (ms("rollouts"), ms("critic_actor"), ms("value_target"));
    let (vs, e, fork, after, total) = (
        ms("value_step"),
        ms("e_step"),
        ms("fork"),
        ms("after_join"),
        ms("total"),
    );
    let sides = if parallel {
        format!(
            "main thread: rollouts {r:.2} + critic/actor {c:.2} + V target {v:.2} = {:.2}; second core: V step (beside the next step's acting) {vs:.2} + E-step {e:.2} = {:.2}",
            r + c + v,
            vs + e
        )
    } else {
        format!(
            "rollouts {r:.2}, critic/actor {c:.2}, V target {v:.2}, V step {vs:.2}, E-step {e:.2}"
        )
    };
    format!(
        "  time per training step (ms, recording off): {sides}; fork to join {fork:.2}, after it {after:.2}; whole step {total:.2} (the rest of the ms/step: acting, the environment, events)"
    )
}
