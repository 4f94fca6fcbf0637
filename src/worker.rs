//! The second core's worker: one persistent thread that runs a closure beside
//! the caller's, for the parallel training step (`schedule.parallel`).
//!
//! Why not rayon's scope: between two training steps the worker idles for
//! about a millisecond, long enough for rayon's threads to fall asleep, and on
//! this project's VMs a sleeping thread takes 0.2–0.6 ms to wake (measured: the
//! E-step started 0.17 ms late and the main thread saw its end 0.55 ms late, on
//! a 5–6 ms step). Here both sides wait by spinning for a while (yielding, so
//! the recorder's thread still gets the core) and sleep only after that.

use std::collections::VecDeque;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

type Job = Box<dyn FnOnce() + Send + 'static>;

/// How long a waiting side spins before it sleeps.
const SPIN: Duration = Duration::from_millis(3);
/// A sleeper rechecks this often, so a missed wake-up costs at most this.
const NAP: Duration = Duration::from_millis(1);

struct Shared {
    /// Jobs in the order they were posted; the worker runs them one by one.
    jobs: Mutex<VecDeque<Job>>,
    posted: AtomicU64,
    finished: AtomicU64,
    stop: AtomicBool,
    /// Guards nothing; pairs with `bell` for sleeping sides.
    lock: Mutex<()>,
    bell: Condvar,
}

impl Shared {
    fn ring(&self) {
        let _g = self.lock.lock().unwrap_or_else(|e| e.into_inner());
        self.bell.notify_all();
    }

    /// Waits until `ready()`: spins (yielding) for [`SPIN`], then naps.
    fn wait(&self, ready: impl Fn() -> bool) {
        let start = Instant::now();
        while !ready() {
            if start.elapsed() < SPIN {
                std::hint::spin_loop();
                std::thread::yield_now();
            } else {
                let g = self.lock.lock().unwrap_or_else(|e| e.into_inner());
                if !ready() {
                    drop(self.bell.wait_timeout(g, NAP));
                }
            }
        }
    }
}

/// One worker thread; [`Worker::join`] runs two closures side by side.
pub struct Worker {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl Worker {
    pub fn new(name: &str) -> std::io::Result<Worker> {
        let shared = Arc::new(Shared {
            jobs: Mutex::new(VecDeque::new()),
            posted: AtomicU64::new(0),
            finished: AtomicU64::new(0),
            stop: AtomicBool::new(false),
            lock: Mutex::new(()),
            bell: Condvar::new(),
        });
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                let mut done = 0u64;
                loop {
                    s.wait(|| {
                        s.posted.load(Ordering::Acquire) > done || s.stop.load(Ordering::Acquire)
                    });
                    if s.posted.load(Ordering::Acquire) == done {
                        return; // stopped, nothing pending
                    }
                    let job = s.jobs.lock().unwrap_or_else(|e| e.into_inner()).pop_front();
                    if let Some(job) = job {
                        job(); // never unwinds: `join` and `spawn` wrap it in catch_unwind
                    }
                    done += 1;
                    s.finished.store(done, Ordering::Release);
                    s.ring();
                }
            })?;
        Ok(Worker {
            shared,
            thread: Some(thread),
        })
    }

    /// Runs `a` on the worker, after any job [`Worker::spawn`] queued, and `b`
    /// on this thread; returns both results once both have finished. A panic
    /// on either side is re-raised here, after both have finished.
    pub fn join<A, RA, B, RB>(&mut self, a: A, b: B) -> (RA, RB)
    where
        A: FnOnce() -> RA + Send,
        RA: Send,
        B: FnOnce() -> RB,
    {
        let slot: Mutex<Option<std::thread::Result<RA>>> = Mutex::new(None);
        let job: Box<dyn FnOnce() + Send + '_> = Box::new(|| {
            let r = catch_unwind(AssertUnwindSafe(a));
            *slot.lock().unwrap_or_else(|e| e.into_inner()) = Some(r);
        });
        // SAFETY: the job borrows `slot` and whatever `a` borrows, all of
        // which outlive this call. The call does not return, nor unwind (`b`
        // runs under catch_unwind), before the worker has run the job to its
        // end: the wait below sees `finished` reach this job's number only
        // after the job has returned. The job itself cannot unwind.
        let job: Job = unsafe { std::mem::transmute::<Box<dyn FnOnce() + Send + '_>, Job>(job) };
        let n = self.post(job);
        let s = &self.shared;
        let rb = catch_unwind(AssertUnwindSafe(b));
        s.wait(|| s.finished.load(Ordering::Acquire) >= n);
        let ra = slot
            .into_inner()
            .unwrap_or_else(|e| e.into_inner())
            .expect("the worker ran the job");
        match (ra, rb) {
            (Ok(ra), Ok(rb)) => (ra, rb),
            (Err(p), _) | (_, Err(p)) => resume_unwind(p),
        }
    }
}

impl Worker {
    /// Queues `job` and wakes the worker; returns the job's number.
    fn post(&self, job: Job) -> u64 {
        let s = &self.shared;
        // Numbered under the queue's lock, so numbers follow the queue's order.
        let mut jobs = s.jobs.lock().unwrap_or_else(|e| e.into_inner());
        jobs.push_back(job);
        let n = s.posted.fetch_add(1, Ordering::AcqRel) + 1;
        drop(jobs);
        s.ring();
        n
    }

    /// Queues `f` on the worker and returns at once: the caller goes on with
    /// its own work while the worker runs it. `f` owns what it uses. The next
    /// [`Worker::join`] runs its side after `f`; [`Worker::wait`] returns
    /// `f`'s result (or re-raises its panic).
    pub fn spawn<R, F>(&mut self, f: F) -> Spawned<R>
    where
        F: FnOnce() -> R + Send + 'static,
        R: Send + 'static,
    {
        let slot: Arc<Mutex<Option<std::thread::Result<R>>>> = Arc::new(Mutex::new(None));
        let out = slot.clone();
        let n = self.post(Box::new(move || {
            let r = catch_unwind(AssertUnwindSafe(f));
            *out.lock().unwrap_or_else(|e| e.into_inner()) = Some(r);
        }));
        Spawned { slot, n }
    }

    /// Waits for a job from [`Worker::spawn`] to finish and returns its result.
    pub fn wait<R>(&self, job: Spawned<R>) -> R {
        let s = &self.shared;
        s.wait(|| s.finished.load(Ordering::Acquire) >= job.n);
        let r = job
            .slot
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take()
            .expect("a finished job has stored its result");
        match r {
            Ok(r) => r,
            Err(p) => resume_unwind(p),
        }
    }
}

/// A job queued by [`Worker::spawn`]; [`Worker::wait`] gives its result.
#[must_use = "wait for the job to get its result"]
pub struct Spawned<R> {
    slot: Arc<Mutex<Option<std::thread::Result<R>>>>,
    n: u64,
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        self.shared.ring();
        if let Some(t) = self.thread.take() {
            t.join().ok();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_both_sides_with_borrowed_data_and_returns_both_results() {
        let mut w = Worker::new("test-worker").unwrap();
        let data: Vec<u64> = (0..1000).collect();
        for round in 0..200u64 {
            let (a, b) = w.join(
                || data.iter().map(|x| x * round).sum::<u64>(),
                || data.len() as u64 + round,
            );
            assert_eq!(a, 499_500 * round);
            assert_eq!(b, 1000 + round);
        }
    }

    /// A spawned job runs before the next join's worker side, and its result
    /// (or its panic) comes back through `wait`.
    #[test]
    fn spawned_jobs_run_in_order_before_the_next_join() {
        let mut w = Worker::new("test-worker").unwrap();
        let log = Arc::new(Mutex::new(Vec::new()));
        for round in 0..100u64 {
            let l = log.clone();
            let job = w.spawn(move || {
                std::thread::sleep(Duration::from_micros(50));
                l.lock().unwrap().push(2 * round);
                round
            });
            let (_, b) = w.join(|| log.lock().unwrap().push(2 * round + 1), || round);
            assert_eq!(b, round);
            assert_eq!(w.wait(job), round);
        }
        let log = log.lock().unwrap();
        assert_eq!(*log, (0..200).collect::<Vec<u64>>());
        let job = w.spawn(|| -> u8 { panic!("spawned") });
        assert!(catch_unwind(AssertUnwindSafe(|| w.wait(job))).is_err());
        assert_eq!(w.join(|| 1, || 2), (1, 2));
    }

    #[test]
    fn a_panic_on_either_side_reaches_the_caller_after_both_finish() {
        let mut w = Worker::new("test-worker").unwrap();
        let flag = AtomicBool::new(false);
        let r = catch_unwind(AssertUnwindSafe(|| {
            w.join(
                || {
                    std::thread::sleep(Duration::from_millis(20));
                    flag.store(true, Ordering::SeqCst);
                },
                || panic!("main side"),
            )
        }));
        assert!(r.is_err());
        assert!(
            flag.load(Ordering::SeqCst),
            "join returned before the worker finished"
        );
        let r = catch_unwind(AssertUnwindSafe(|| w.join(|| panic!("worker side"), || 7)));
        assert!(r.is_err());
        // The worker survives both and keeps working.
        assert_eq!(w.join(|| 1, || 2), (1, 2));
    }
}
