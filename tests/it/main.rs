//! The integration tests, one module per area, in one test binary: linking
//! one binary instead of thirteen saves about eight minutes of a cold CI
//! build on a 2-core machine (each binary links the whole library with thin
//! LTO).
//!
//! Run one area with its module name as the filter, e.g.
//! `cargo test --release --test it golden::` (the conformance tests with the
//! reference's recorded outputs) or `--test it doors::`.
//!
//! The C, JNI and Kotlin tests (`c_api`, `jni`, `kotlin`) and the bindings
//! check (`bindings`) need `cargo build --release` (and
//! `cargo build --profile tool -p uniffi-bindgen`) first: `tools/test.sh` does both.

mod common;

mod bindings;
mod c_api;
mod cli;
mod doors;
mod filter;
mod golden;
mod header;
mod jni;
mod kotlin;
mod listener;
mod localizer;
mod observation;
mod recording;
