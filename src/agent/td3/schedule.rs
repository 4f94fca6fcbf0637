//! Which core runs which side of TD3's critic step (`schedule.parallel`):
//! Q₂'s side (its target critic's value, its forward and its backward pass)
//! on a second thread beside Q₁'s. The two sides are independent but for the
//! target y, which joins them: the gradient of a sum of the two critics'
//! terms reaches each critic as that of its own term (the sum passes 1 to
//! both), so the bits are those of one thread
//! (`the_critics_on_two_threads_give_the_bits_of_one`).

use crate::worker::{Helper, Sharing, Worker};

/// The critics' second thread: the E-step's worker under rsVAC-TD3
/// ([`super::ActorCritic::share_worker`]), else a thread of TD3's own.
#[derive(Default)]
pub(super) struct CriticThreads {
    helper: Option<Helper>,
    own: Option<Worker>,
    parallel: bool,
}

impl CriticThreads {
    /// Whether Q₂'s side may run on a second thread.
    pub(super) fn set_parallel(&mut self, on: bool) {
        self.parallel = on;
    }

    /// Q₂'s side goes to `helper`, a worker that already runs.
    pub(super) fn share(&mut self, helper: Helper) {
        self.helper = Some(helper);
    }

    /// Before an update: starts TD3's own thread if it needs one and has
    /// none, and lends the update's matrix products to it while the
    /// returned guard lives.
    pub(super) fn share_products(&mut self) -> candle_core::Result<Option<Sharing>> {
        if self.parallel && self.helper.is_none() {
            let w = Worker::new("rsvac-critic").map_err(|e| {
                candle_core::Error::Msg(format!("starting the critics' thread: {e}"))
            })?;
            self.helper = Some(w.helper());
            self.own = Some(w);
        }
        Ok(self.active().map(Helper::share_products))
    }

    fn active(&self) -> Option<&Helper> {
        self.helper.as_ref().filter(|_| self.parallel)
    }

    /// Runs `two` (Q₂'s side) on the second thread and `one` (Q₁'s) on this
    /// one, or both here, `one` first, when the critics run on one thread
    /// (or the worker is busy).
    pub(super) fn twin<R: Send>(
        &self,
        two: impl FnOnce() -> candle_core::Result<R> + Send,
        one: impl FnOnce() -> candle_core::Result<R>,
    ) -> candle_core::Result<(R, R)> {
        let (r2, r1) = match self.active() {
            Some(h) => h.join(two, one),
            None => {
                let r1 = one();
                (two(), r1)
            }
        };
        Ok((r1?, r2?))
    }

    /// Nothing more for the second thread this update: an E-step serving
    /// the critics goes on with its second half.
    pub(super) fn close(&self) {
        if let Some(h) = self.active() {
            h.close();
        }
    }
}
