//! Compiles `proto/` with protox (no system `protoc`) into prost types, and
//! keeps the FileDescriptorSet so each MCAP schema record can carry it.
use std::{env, path::PathBuf, process::Command};

fn main() {
    println!("cargo::rerun-if-changed=proto");
    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    let fds = protox::compile(["rsvac/v1/rsvac.proto"], ["proto"]).unwrap_or_else(|e| {
        panic!("proto/rsvac/v1/rsvac.proto does not compile: {e}");
    });
    let bytes = prost::Message::encode_to_vec(&fds);
    std::fs::write(out.join("rsvac_descriptor.bin"), bytes).expect("write descriptor set");
    // The same set less its comments (source code info): what a result card
    // carries in each schema record, a fifth of the size.
    let mut compact = fds.clone();
    for f in &mut compact.file {
        f.source_code_info = None;
    }
    std::fs::write(
        out.join("rsvac_descriptor_compact.bin"),
        prost::Message::encode_to_vec(&compact),
    )
    .expect("write the compact descriptor set");
    prost_build::Config::new()
        .compile_fds(fds)
        .expect("prost-build generates the rsvac.v1 types");

    // The commit that built this binary goes into every run header.
    let commit = Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".to_string());
    // GIT_OPTIONAL_LOCKS=0: `git status` must not refresh and rewrite the
    // index, which it does on a fresh clone; the rewritten .git/index (watched
    // below) re-ran this script and recompiled the crate on the next cargo
    // command (34 s of CI's config-test step, docs/performance.md).
    let dirty = Command::new("git")
        .env("GIT_OPTIONAL_LOCKS", "0")
        .args(["status", "--porcelain", "--untracked-files=no"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| !o.stdout.is_empty())
        .unwrap_or(false);
    let commit = if dirty {
        format!("{commit}-dirty")
    } else {
        commit
    };
    println!("cargo::rustc-env=RSVAC_GIT_COMMIT={commit}");
    println!("cargo::rerun-if-changed=.git/HEAD");
    println!("cargo::rerun-if-changed=.git/index");
    // An edit to the sources changes the dirty flag without touching the
    // index: without this a binary built from edited sources named the last
    // clean commit in its recordings.
    println!("cargo::rerun-if-changed=src");

    if env::var_os("CARGO_FEATURE_MUJOCO").is_some() {
        mujoco();
    }
}

/// With the `mujoco` feature: the binaries find libmujoco.so.3.17.0 through a
/// runpath to the directory mujoco-rs linked from (a link-arg printed by
/// mujoco-rs itself would not reach our binaries), and the environments find
/// Gymnasium's XML assets where `scripts/setup` links them.
fn mujoco() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let lib = env::var("MUJOCO_DYNAMIC_LINK_DIR").unwrap_or_default();
    if lib.is_empty() || !PathBuf::from(&lib).join("libmujoco.so").exists() {
        panic!(
            "the `mujoco` feature needs MuJoCo 3.17.0: run scripts/setup (it installs it into \
             .tools/mujoco), or set MUJOCO_DYNAMIC_LINK_DIR to a directory holding libmujoco.so"
        );
    }
    println!("cargo::rustc-link-arg=-Wl,-rpath,{lib}");
    let manifest = PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("cargo sets it"));
    let assets = manifest.join(".tools/mujoco/assets");
    println!("cargo::rustc-env=RSVAC_MUJOCO_ASSETS={}", assets.display());
}
