//! `rsvac`: the binary. Errors become one `rsvac:` line and an exit code
//! (0 success, 1 error, 2 usage, 3 replay divergence / recordings differ).

use std::process::ExitCode;

use clap::Parser as _;
use rsvac::cli::{Cli, Command};

fn main() -> ExitCode {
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
        Command::Info(a) => rsvac::cli::info::run(a),
        Command::Diff(a) => rsvac::cli::diff::run(a),
        Command::Bench(a) => rsvac::cli::bench::run(a),
        Command::BenchEnv(a) => rsvac::cli::bench_env::run(a),
        Command::View(a) => rsvac::cli::view::run(a),
        Command::Figure(a) => rsvac::cli::figure::run(a),
        Command::Sweep(a) => rsvac::cli::sweep::run(a),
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
