//! libzmq with CURVE, for the `zmq` crate.
//!
//! This crate has no Rust items: its build script is the point. It compiles libzmq with
//! libsodium (zmq-sys 0.12 always compiles it without), and the workspace's
//! `.cargo/config.toml` overrides zmq-sys's `links = "zmq"` build script with
//! `-l static:-bundle=zmq` and `-l static:-bundle=sodium`. Those are resolved at the final
//! link through the search paths this crate's and libsodium-sys-stable's build scripts
//! export, and placed right after zmq-sys on the linker's line, where the `zmq` crate's
//! calls need them. Depend on this crate from every crate that links `zmq`;
//! `zmq::has("curve")` then answers true (a test in cpggym-env checks it).
