//! The second core's worker: one persistent thread that runs a closure beside
//! the caller's, for the parallel training step (`schedule.parallel`).
//!
//! Why not rayon's scope: between two training steps the worker idles for
//! about a millisecond, long enough for rayon's threads to fall asleep, and on
//! this project's VMs a sleeping thread takes 0.2–0.6 ms to wake (measured: the
//! E-step started 0.17 ms late and the main thread saw its end 0.55 ms late, on
//! a 5–6 ms step). Here both sides wait by spinning for a while (yielding, so
//! the recorder's thread still gets the core) and sleep only after that.
//!
//! Jobs run in the order they were posted, which the parallel training step
//! relies on (V_ψ's step before the next E-step that reads it). A job that
//! depends on none before it can be posted through a [`Helper`] instead: its
//! poster, once done with its own side, takes it back and runs it itself if
//! the worker has not started it yet, and a long job on the worker can stop
//! to run such jobs as they come ([`Helper::serve`]). rsVAC-TD3 posts TD3's
//! second critic that way to the E-step's worker, which serves it between
//! the E-step's two halves, while the main thread is in its critic step;
//! the E-step's second half then runs beside the actor's step.
//!
//! Between those coarse jobs, one thread often waits for the other: at the
//! join, for a critic it took back, for the rollouts. The matrix products
//! fill those gaps: a thread with a worker lent to it ([`Helper::share_products`];
//! every worker's thread lends itself) posts the second half of each large
//! product's rows through [`run_halves`], and whichever thread waits on that
//! worker's queue runs the posted halves as they come; nobody waiting, the
//! poster takes its half back. Wherever a job runs, it computes the same
//! bits.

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

/// A queued job, with its number and whether its poster may take it back.
struct Entry {
    n: u64,
    job: Job,
    /// Independent of every job before it ([`Helper::join`]): the poster
    /// runs it itself if the worker has not started it by then.
    stealable: bool,
}

struct Shared {
    /// Jobs in the order they were posted; the worker runs them one by one.
    jobs: Mutex<VecDeque<Entry>>,
    /// Jobs numbered so far.
    posted: AtomicU64,
    /// Jobs in the queue (not yet started by anyone).
    queued: AtomicU64,
    /// Of those, the ones posted through a [`Helper`].
    helped: AtomicU64,
    /// Open while a job on the worker serves helpers' jobs ([`Helper::serve`]).
    gate: AtomicBool,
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
        self.wait_or_help(ready, false)
    }

    /// Waits until `ready()` as [`Shared::wait`] does; with `help`, runs
    /// the jobs posted through helpers meanwhile, as they come (the other
    /// thread's halves of its products, [`run_halves`]).
    fn wait_or_help(&self, ready: impl Fn() -> bool, help: bool) {
        let mut start = Instant::now();
        let helpable = || help && self.helped.load(Ordering::Acquire) > 0;
        while !ready() {
            if helpable() && self.run_one_pending() {
                start = Instant::now();
            } else if start.elapsed() < SPIN {
                std::hint::spin_loop();
                std::thread::yield_now();
            } else {
                let g = self.lock.lock().unwrap_or_else(|e| e.into_inner());
                if !ready() && !helpable() {
                    drop(self.bell.wait_timeout(g, NAP));
                }
            }
        }
    }

    /// Queues `job` and wakes the worker; returns the job's number.
    fn post(&self, job: Job, stealable: bool) -> u64 {
        // Numbered under the queue's lock, so numbers follow the queue's order.
        let mut jobs = self.jobs.lock().unwrap_or_else(|e| e.into_inner());
        let n = self.posted.fetch_add(1, Ordering::AcqRel) + 1;
        jobs.push_back(Entry { n, job, stealable });
        self.queued.fetch_add(1, Ordering::AcqRel);
        if stealable {
            self.helped.fetch_add(1, Ordering::AcqRel);
        }
        drop(jobs);
        self.ring();
        n
    }

    /// Removes the `i`-th queued job (under the queue's lock, `jobs`),
    /// keeping the counts in step.
    fn remove(&self, jobs: &mut VecDeque<Entry>, i: usize) -> Option<Entry> {
        let e = jobs.remove(i)?;
        self.queued.fetch_sub(1, Ordering::AcqRel);
        if e.stealable {
            self.helped.fetch_sub(1, Ordering::AcqRel);
        }
        Some(e)
    }

    /// Runs a job taken from the queue and wakes whoever waits for it.
    fn run(&self, e: Entry) {
        (e.job)(); // never unwinds: every job runs under catch_unwind
        self.ring();
    }

    /// Takes job `n` back out of the queue if it was posted through a
    /// [`Helper`] and no thread has started it; a job that must keep its
    /// place behind earlier ones is never taken back.
    fn take_back(&self, n: u64) -> Option<Entry> {
        let mut jobs = self.jobs.lock().unwrap_or_else(|e| e.into_inner());
        let i = jobs.iter().position(|e| e.n == n && e.stealable)?;
        self.remove(&mut jobs, i)
    }

    /// Runs every job posted through a [`Helper`] that is still queued, on
    /// this thread, leaving the others in their places.
    fn run_pending(&self) {
        while self.run_one_pending() {}
    }

    /// Runs the first job posted through a [`Helper`] that is still queued,
    /// if there is one, on this thread.
    fn run_one_pending(&self) -> bool {
        let mut jobs = self.jobs.lock().unwrap_or_else(|e| e.into_inner());
        let Some(e) = jobs
            .iter()
            .position(|e| e.stealable)
            .and_then(|i| self.remove(&mut jobs, i))
        else {
            return false;
        };
        drop(jobs);
        self.run(e);
        true
    }

    /// Runs `a` (on the worker, or here if `stealable` and the worker has
    /// not started it by the time `b` is done) beside `b` on this thread;
    /// returns both results once both have finished. A panic on either side
    /// is re-raised here, after both have finished.
    fn join<A, RA, B, RB>(&self, a: A, b: B, stealable: bool) -> (RA, RB)
    where
        A: FnOnce() -> RA + Send,
        RA: Send,
        B: FnOnce() -> RB,
    {
        let slot: Mutex<Option<std::thread::Result<RA>>> = Mutex::new(None);
        let done = AtomicBool::new(false);
        let job: Box<dyn FnOnce() + Send + '_> = Box::new(|| {
            let r = catch_unwind(AssertUnwindSafe(a));
            *slot.lock().unwrap_or_else(|e| e.into_inner()) = Some(r);
            done.store(true, Ordering::Release);
        });
        // SAFETY: the job borrows `slot`, `done` and whatever `a` borrows,
        // all of which outlive this call. The call does not return, nor
        // unwind (`b` runs under catch_unwind), before the job has run to its
        // end, here or on the worker: the wait below sees `done` only after
        // the job has stored its result, and a job taken back is run here.
        // The job itself cannot unwind.
        let job: Job = unsafe { std::mem::transmute::<Box<dyn FnOnce() + Send + '_>, Job>(job) };
        let n = self.post(job, stealable);
        let rb = catch_unwind(AssertUnwindSafe(b));
        match self.take_back(n) {
            Some(e) => (e.job)(),
            None => self.wait_or_help(|| done.load(Ordering::Acquire), true),
        }
        let ra = slot
            .into_inner()
            .unwrap_or_else(|e| e.into_inner())
            .expect("the job ran");
        match (ra, rb) {
            (Ok(ra), Ok(rb)) => (ra, rb),
            (Err(p), _) | (_, Err(p)) => resume_unwind(p),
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
            queued: AtomicU64::new(0),
            helped: AtomicU64::new(0),
            gate: AtomicBool::new(false),
            stop: AtomicBool::new(false),
            lock: Mutex::new(()),
            bell: Condvar::new(),
        });
        let s = shared.clone();
        let thread = std::thread::Builder::new()
            .name(name.into())
            .spawn(move || {
                // The products of the worker's jobs share with the thread
                // that waits for them.
                let _lent = Helper { shared: s.clone() }.share_products();
                loop {
                    s.wait(|| {
                        s.queued.load(Ordering::Acquire) > 0 || s.stop.load(Ordering::Acquire)
                    });
                    let mut jobs = s.jobs.lock().unwrap_or_else(|e| e.into_inner());
                    let Some(e) = s.remove(&mut jobs, 0) else {
                        if s.stop.load(Ordering::Acquire) {
                            return; // stopped, nothing pending
                        }
                        continue; // taken back by its poster
                    };
                    drop(jobs);
                    s.run(e);
                }
            })?;
        Ok(Worker {
            shared,
            thread: Some(thread),
        })
    }

    /// Runs `a` on the worker, after any job queued before it, and `b` on
    /// this thread; returns both results once both have finished. A panic
    /// on either side is re-raised here, after both have finished.
    pub fn join<A, RA, B, RB>(&mut self, a: A, b: B) -> (RA, RB)
    where
        A: FnOnce() -> RA + Send,
        RA: Send,
        B: FnOnce() -> RB,
    {
        self.shared.join(a, b, false)
    }

    /// A handle that posts independent jobs to this worker from anywhere,
    /// also from inside a job of [`Worker::join`]'s caller side.
    pub fn helper(&self) -> Helper {
        Helper {
            shared: self.shared.clone(),
        }
    }
}

/// Posts jobs that depend on no job before them to a [`Worker`]'s queue.
#[derive(Clone)]
pub struct Helper {
    shared: Arc<Shared>,
}

impl Helper {
    /// Runs `a` beside `b` (on this thread) and returns both results once
    /// both have finished, as [`Worker::join`] does, but `a` depends on no
    /// job queued before it: if the worker is still busy with earlier jobs
    /// when `b` is done, this thread takes `a` back and runs it itself. The
    /// results are the same wherever `a` runs; only the time differs.
    pub fn join<A, RA, B, RB>(&self, a: A, b: B) -> (RA, RB)
    where
        A: FnOnce() -> RA + Send,
        RA: Send,
        B: FnOnce() -> RB,
    {
        self.shared.join(a, b, true)
    }

    /// Opens the gate for a job about to be posted that will [`Helper::serve`].
    pub fn open(&self) {
        self.shared.gate.store(true, Ordering::Release);
    }

    /// Closes the gate: [`Helper::serve`] returns once nothing it could run
    /// is queued. Closing a closed gate does nothing.
    pub fn close(&self) {
        if self.shared.gate.swap(false, Ordering::AcqRel) {
            self.shared.ring();
        }
    }

    /// A guard that closes the gate when dropped, also while unwinding.
    pub fn closing(&self) -> Closing<'_> {
        Closing(self)
    }

    /// Called inside a job on the worker: runs the jobs posted through
    /// helpers, as they come, until the gate is closed ([`Helper::close`]),
    /// and returns then. The E-step serves TD3's second critic this way
    /// between its two halves: the main thread's side of the step posts
    /// them and closes the gate once its critic steps are done (at the
    /// latest when its side ends), so the wait cannot outlast that side.
    pub fn serve(&self) {
        let s = &*self.shared;
        s.wait_or_help(|| !s.gate.load(Ordering::Acquire), true);
        // Posted before the close: still ours to run.
        s.run_pending();
    }

    /// Lends this helper's worker to the products on this thread until the
    /// guard drops: [`run_halves`] posts one half of each to it. A worker's own
    /// thread lends itself, so its jobs' products share with the thread
    /// that waits for them.
    pub fn share_products(&self) -> Sharing {
        let previous = LENT.with(|l| l.replace(Some(self.clone())));
        Sharing { previous }
    }
}

thread_local! {
    /// The helper [`run_halves`] posts to on this thread ([`Helper::share_products`]).
    static LENT: std::cell::RefCell<Option<Helper>> = const { std::cell::RefCell::new(None) };
}

/// Restores what was lent before on this thread when dropped ([`Helper::share_products`]).
pub struct Sharing {
    previous: Option<Helper>,
}

impl Drop for Sharing {
    fn drop(&mut self) {
        let previous = self.previous.take();
        LENT.with(|l| *l.borrow_mut() = previous);
    }
}

/// Whether [`run_halves`] on this thread may run its first closure on another.
pub fn sharing() -> bool {
    LENT.with(|l| l.borrow().is_some())
}

/// Runs `a` and `b`, two independent parts of one computation (the two
/// halves of a matrix product's rows): `b` on this thread and `a` on the
/// worker lent here ([`Helper::share_products`]) if that worker, or the thread it
/// works for, is waiting when `a` is posted, else both here. Neither may
/// wait for anything. Which thread runs `a` changes only the time.
pub fn run_halves<A: FnOnce() + Send, B: FnOnce()>(a: A, b: B) {
    match LENT.with(|l| l.borrow().clone()) {
        Some(h) => {
            h.join(a, b);
        }
        None => {
            b();
            a();
        }
    }
}

/// Waits until `ready()`, running meanwhile the jobs posted through the
/// helper lent to this thread (on a worker's thread, the halves of the
/// products of the thread it works for); without one, spins and naps as a
/// worker waits.
pub fn help_until(ready: impl Fn() -> bool) {
    let lent = LENT.with(|l| l.borrow().clone());
    match lent {
        Some(h) => h.shared.wait_or_help(ready, true),
        None => {
            let start = Instant::now();
            while !ready() {
                match start.elapsed() < SPIN {
                    true => std::thread::yield_now(),
                    false => std::thread::sleep(Duration::from_micros(100)),
                }
            }
        }
    }
}

/// Closes a [`Helper`]'s gate when dropped ([`Helper::closing`]).
pub struct Closing<'a>(&'a Helper);

impl Drop for Closing<'_> {
    fn drop(&mut self) {
        self.0.close();
    }
}

impl Worker {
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
        let done = Arc::new(AtomicBool::new(false));
        let (out, finished) = (slot.clone(), done.clone());
        self.shared.post(
            Box::new(move || {
                let r = catch_unwind(AssertUnwindSafe(f));
                *out.lock().unwrap_or_else(|e| e.into_inner()) = Some(r);
                finished.store(true, Ordering::Release);
            }),
            false,
        );
        Spawned { slot, done }
    }

    /// Waits for a job from [`Worker::spawn`] to finish and returns its result.
    pub fn wait<R>(&self, job: Spawned<R>) -> R {
        self.shared
            .wait_or_help(|| job.done.load(Ordering::Acquire), true);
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
    done: Arc<AtomicBool>,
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

    /// Spins until `flag` is set; panics after 10 s, so a broken worker
    /// fails the test instead of hanging it.
    fn until(flag: &AtomicBool) {
        let start = Instant::now();
        while !flag.load(Ordering::Acquire) {
            assert!(start.elapsed() < Duration::from_secs(10), "timed out");
            std::thread::yield_now();
        }
    }

    /// A helper's job posted while the worker is busy with an earlier job
    /// runs on the poster once its own side is done; posted to an idle
    /// worker it runs there. A worker's own join never gives its job back.
    #[test]
    fn a_helpers_job_runs_on_its_poster_while_the_worker_is_busy() {
        let mut w = Worker::new("test-worker").unwrap();
        let h = w.helper();
        let here = std::thread::current().id();
        let (released, started) = (AtomicBool::new(false), AtomicBool::new(false));
        let (busy, helped) = w.join(
            || {
                until(&released);
                std::thread::current().id()
            },
            || {
                let (a, b) = h.join(|| std::thread::current().id(), || 1 + 1);
                assert_eq!(b, 2);
                released.store(true, Ordering::Release);
                a
            },
        );
        assert_ne!(busy, here);
        assert_eq!(helped, here, "taken back while the worker was busy");
        // Idle, the worker starts the job while this side waits for it.
        let (a, _) = h.join(
            || {
                started.store(true, Ordering::Release);
                std::thread::current().id()
            },
            || until(&started),
        );
        assert_eq!(a, busy);
        let gate = Arc::new(AtomicBool::new(false));
        let g = gate.clone();
        let job = w.spawn(move || until(&g));
        let (a, _) = w.join(
            || std::thread::current().id(),
            || gate.store(true, Ordering::Release),
        );
        assert_eq!(a, busy, "a join's job waits its turn on the worker");
        w.wait(job);
        // A panic in a job taken back still reaches the caller.
        released.store(false, Ordering::Release);
        let r = catch_unwind(AssertUnwindSafe(|| {
            w.join(
                || until(&released),
                || {
                    let _release = Release(&released);
                    h.join(|| -> u8 { panic!("helper side") }, || 0)
                },
            )
        }));
        assert!(r.is_err());
        assert_eq!(h.join(|| 1, || 2), (1, 2));
    }

    /// Sets a flag when dropped, also while unwinding.
    struct Release<'a>(&'a AtomicBool);

    impl Drop for Release<'_> {
        fn drop(&mut self) {
            self.0.store(true, Ordering::Release);
        }
    }

    /// A job on the worker that serves runs the helper's jobs posted while
    /// it waits, there, and goes on once the gate is closed; a guard closes
    /// it when the caller's side ends without closing it.
    #[test]
    fn a_serving_job_runs_the_helpers_jobs_until_the_gate_closes() {
        let mut w = Worker::new("test-worker").unwrap();
        let h = w.helper();
        let here = std::thread::current().id();
        for close_early in [true, false] {
            h.open();
            let log = Mutex::new(Vec::new());
            let (worker_id, ids) = w.join(
                || {
                    log.lock().unwrap().push("first half");
                    h.serve();
                    log.lock().unwrap().push("second half");
                    std::thread::current().id()
                },
                || {
                    let _close = h.closing();
                    let mut ids = Vec::new();
                    for _ in 0..3 {
                        let started = AtomicBool::new(false);
                        let (a, _) = h.join(
                            || {
                                started.store(true, Ordering::Release);
                                log.lock().unwrap().push("served");
                                std::thread::current().id()
                            },
                            || until(&started),
                        );
                        ids.push(a);
                    }
                    if close_early {
                        h.close();
                    }
                    ids
                },
            );
            assert_ne!(worker_id, here);
            assert_eq!(ids, vec![worker_id; 3], "served on the worker");
            assert_eq!(
                *log.lock().unwrap(),
                ["first half", "served", "served", "served", "second half"]
            );
        }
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

    fn this_thread() -> String {
        std::thread::current().name().unwrap_or("?").to_string()
    }

    /// `run_halves` runs its first closure on a waiting thread: on the lent
    /// worker when it idles, on the worker's caller while that waits at a
    /// join (the worker's own thread lends itself), on the worker while it
    /// waits in `help_until`; with nothing lent, both on the calling thread.
    /// Each second closure waits until the first has started elsewhere, so
    /// a `run_halves` that ran both on one thread would hang (and time out).
    #[test]
    fn run_halves_runs_its_first_half_on_whichever_thread_waits() {
        let mut w = Worker::new("test-worker").unwrap();
        let main = this_thread();
        let pair = || {
            let (ran, started) = (Mutex::new(String::new()), AtomicBool::new(false));
            run_halves(
                || {
                    *ran.lock().unwrap() = this_thread();
                    started.store(true, Ordering::Release);
                },
                || until(&started),
            );
            ran.into_inner().unwrap()
        };
        // Nothing lent: both halves here, the second first.
        let order = Mutex::new(Vec::new());
        run_halves(
            || order.lock().unwrap().push("a"),
            || order.lock().unwrap().push("b"),
        );
        assert_eq!(*order.lock().unwrap(), ["b", "a"]);
        // The idle worker runs the posted half.
        {
            let _lent = w.helper().share_products();
            assert!(sharing());
            assert_eq!(pair(), "test-worker");
        }
        assert!(!sharing(), "the guard restores what was lent before");
        // A job on the worker posts its half; the caller waiting at the join runs it.
        let (on_worker, ()) = w.join(pair, || ());
        assert_eq!(on_worker, main);
        // The worker waiting in help_until runs the caller's half.
        let go = AtomicBool::new(false);
        let helper = w.helper();
        let ((), ran) = w.join(
            || help_until(|| go.load(Ordering::Acquire)),
            || {
                let _lent = helper.share_products();
                let ran = pair();
                go.store(true, Ordering::Release);
                ran
            },
        );
        assert_eq!(ran, "test-worker");
    }
}
