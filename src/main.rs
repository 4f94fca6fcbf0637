//! `rsvac`: the binary. Errors become one `rsvac:` line and an exit code
//! (0 success, 1 error, 2 usage, 3 replay divergence / recordings differ,
//! 4 training diverged, 130 / 143 interrupted by SIGINT / SIGTERM).

use std::alloc::{GlobalAlloc, Layout, System};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};

use clap::Parser as _;
use rsvac::cli::{Cli, Command};

/// The system allocator with a ceiling on one allocation, off unless
/// `RSVAC_ALLOC_LIMIT` (bytes) is set: `rsvac fuzz` sets it in its workers, so
/// that an allocation a damaged file's size fields ask for fails (an abort
/// the fuzzer counts) instead of succeeding on an overcommitting kernel.
struct Guard;

static LIMIT: AtomicUsize = AtomicUsize::new(usize::MAX);

// SAFETY: every method defers to `System`, or returns null, which the
// `GlobalAlloc` contract allows for any request.
unsafe impl GlobalAlloc for Guard {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > LIMIT.load(Ordering::Relaxed) {
            return std::ptr::null_mut();
        }
        // SAFETY: the caller's layout, as `GlobalAlloc::alloc` received it.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() > LIMIT.load(Ordering::Relaxed) {
            return std::ptr::null_mut();
        }
        // SAFETY: as `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System` through this allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > LIMIT.load(Ordering::Relaxed) {
            return std::ptr::null_mut();
        }
        // SAFETY: as `dealloc`, with the caller's new size.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GUARD: Guard = Guard;

fn main() -> ExitCode {
    if let Some(n) = std::env::var("RSVAC_ALLOC_LIMIT")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
    {
        LIMIT.store(n, Ordering::Relaxed);
    }
    // One gemm thread: faster for 128-row matrices (docs/performance.md)
    // and the same bits whatever the core count. A user's setting wins.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // SAFETY: set before any other thread exists.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
    }
    // A closed pipe on stdout (`rsvac sweep --dry-run | head`) ends the
    // process quietly, as it does every Unix tool, instead of a panic in
    // println!.
    // SAFETY: restores the default disposition before any thread exists.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Record(a) => rsvac::cli::record::run(a),
        Command::Replay(a) => rsvac::cli::replay::run(a),
        Command::Resume(a) => rsvac::cli::resume::run(a),
        Command::Fork(a) => rsvac::cli::fork::run(a),
        Command::Info(a) => rsvac::cli::info::run(a),
        Command::Diff(a) => rsvac::cli::diff::run(a),
        Command::Bench(a) => rsvac::cli::bench::run(a),
        Command::BenchEnv(a) => rsvac::cli::bench_env::run(a),
        Command::View(a) => rsvac::cli::view::run(a),
        Command::Figure(a) => rsvac::cli::figure::run(a),
        Command::Sweep(a) => rsvac::cli::sweep::run(a),
        Command::Card(a) => rsvac::cli::card::run(a),
        Command::Export(a) => rsvac::cli::export::run(a),
        Command::Fuzz(a) => rsvac::cli::fuzz::run(a),
        Command::Tabular(a) => rsvac::cli::tabular::run(a),
        Command::Exact2d(a) => rsvac::cli::exact2d::run(a),
    };
    match result {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("rsvac: {}", chain.join(": "));
            ExitCode::from(if rsvac::source::is_divergence(&e) {
                3
            } else {
                1
            })
        }
    }
}
