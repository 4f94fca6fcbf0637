//! Non-finite training (docs/architecture.md, "How a run ends"): the first
//! loss, gradient, parameter or action that is NaN or infinite stops a run
//! at that update.
//!
//! Every optimiser checks what passes through it: the loss before its
//! backward pass, and each gradient and updated parameter inside the fused
//! Adam loop (src/nn/adam.rs), where the test costs one comparison per
//! element on data already in registers. A finding is kept in the run's
//! [`Health`] and the step fails with an error; the run loop
//! (src/trainer.rs) asks its `Health` whether an error was a divergence.
//!
//! The optimisers reach their run's `Health` without being handed it: the
//! trainer builds its agent inside [`within`], and [`Adam::new`](super::Adam)
//! takes the health current on that thread. An optimiser built outside any
//! run (a unit test) gets one of its own. The worker thread's steps use
//! optimisers built on the main thread, so they report to the same one.

use std::cell::RefCell;
use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

/// What became non-finite, in words: "critic loss NaN".
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what}")]
pub struct Fault {
    pub what: String,
}

impl Fault {
    pub fn new(what: impl Into<String>) -> Fault {
        Fault { what: what.into() }
    }
}

/// A run's faults, shared by its optimisers. Two threads can fail in one
/// step (the parallel schedule's two halves); which reports first is a
/// matter of timing, so every fault is kept and they are read in sorted
/// order, once both halves have finished: the same words on every run.
#[derive(Debug, Default)]
pub struct Health {
    faults: Mutex<BTreeSet<String>>,
}

impl Health {
    /// Keeps `what` and returns the error that ends the failing step.
    pub fn report(&self, what: String) -> candle_core::Error {
        let msg = format!("non-finite training: {what}");
        self.faults
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(what);
        candle_core::Error::Msg(msg)
    }

    /// Every fault so far, sorted and joined with "; "; `None` if none.
    pub fn fault(&self) -> Option<Fault> {
        let faults = self.faults.lock().unwrap_or_else(|e| e.into_inner());
        match faults.is_empty() {
            true => None,
            false => Some(Fault::new(
                faults.iter().cloned().collect::<Vec<_>>().join("; "),
            )),
        }
    }
}

thread_local! {
    static CURRENT: RefCell<Option<Arc<Health>>> = const { RefCell::new(None) };
}

/// Runs `f` (which builds a run's agent) with `health` current on this thread.
pub fn within<T>(health: &Arc<Health>, f: impl FnOnce() -> T) -> T {
    let before = CURRENT.with(|c| c.replace(Some(health.clone())));
    let out = f();
    CURRENT.with(|c| *c.borrow_mut() = before);
    out
}

/// The health current on this thread, or a new one of its own.
pub fn current() -> Arc<Health> {
    CURRENT.with(|c| c.borrow().clone()).unwrap_or_default()
}

/// "NaN", "+inf" or "-inf" for a non-finite `x`; its value otherwise.
pub fn describe(x: f64) -> String {
    if x.is_nan() {
        "NaN".into()
    } else if x == f64::INFINITY {
        "+inf".into()
    } else if x == f64::NEG_INFINITY {
        "-inf".into()
    } else {
        format!("{x}")
    }
}

/// The first non-finite value of `xs`, if any.
pub fn first_non_finite(xs: &[f32]) -> Option<f32> {
    xs.iter().copied().find(|x| !x.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_read_in_sorted_order_and_builders_inside_a_run_share_its_health() {
        let h = Arc::new(Health::default());
        let inner = within(&h, current);
        assert!(Arc::ptr_eq(&h, &inner));
        assert!(
            !Arc::ptr_eq(&h, &current()),
            "outside a run: a health of its own"
        );
        assert_eq!(h.fault(), None);
        let e = inner.report("critic loss NaN".into());
        assert_eq!(e.to_string(), "non-finite training: critic loss NaN");
        inner.report("actor loss +inf".into());
        inner.report("critic loss NaN".into());
        assert_eq!(
            h.fault(),
            Some(Fault::new("actor loss +inf; critic loss NaN"))
        );
        assert_eq!(describe(f64::NAN), "NaN");
        assert_eq!(describe(f64::NEG_INFINITY), "-inf");
        assert_eq!(
            first_non_finite(&[1.0, f32::INFINITY, f32::NAN]),
            Some(f32::INFINITY)
        );
        assert_eq!(first_non_finite(&[1.0, 2.0]), None);
    }
}
