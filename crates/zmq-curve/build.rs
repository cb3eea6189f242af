//! Builds libzmq with CURVE: zmq-sys 0.12 builds it through zeromq-src with no
//! libsodium and offers no switch, so this crate builds the same source with the
//! libsodium that libsodium-sys-stable built, and .cargo/config.toml replaces zmq-sys's
//! build script with a plain `-lzmq` that finds this library (see docs/architecture.md).

use std::path::PathBuf;

/// A `links` value of libsodium-sys-stable, which cargo hands to direct dependents.
fn sodium(key: &str) -> PathBuf {
    let var = format!("DEP_SODIUM_{key}");
    match std::env::var_os(&var) {
        Some(v) => PathBuf::from(v),
        // A build script reports by panicking; this is the build, not a request.
        None => panic!("{var} is not set: libsodium-sys-stable must be a direct dependency of cpggym-zmq-curve"),
    }
}

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    let include = sodium("INCLUDE");
    let lib = sodium("LIB");
    for (what, dir) in [("include", &include), ("lib", &lib)] {
        if !dir.is_dir() {
            panic!("libsodium's {what} directory {} does not exist", dir.display());
        }
    }
    // libzmq's sources are not ours to fix: their compiler warnings would print hundreds
    // of lines on every cold build of this workspace member. cc reads these flags.
    for var in ["CFLAGS", "CXXFLAGS"] {
        let before = std::env::var(var).unwrap_or_default();
        std::env::set_var(var, format!("{before} -w"));
    }
    zeromq_src::Build::new().with_libsodium(Some(zeromq_src::LibLocation::new(lib, include))).build();
}
