//! f3loc-core's integration tests in one binary: the filter's invariants and
//! the conformance with the reference implementation's recorded outputs.
//! Run one area with its module name as the filter, e.g.
//! `cargo test --release -p f3loc-core --test it golden::`.

mod filter;
mod golden;
mod venue;
