//! gvf-safety integration tests: one binary, one module per area (`cargo test -p gvf-tests`).
//! Shared helpers (workspace paths, the Python venv, lcm-gen, private network namespaces,
//! subprocess guards, a raw LCM bus) are in the `gvf_tests` library (`tests/lib.rs`).

mod daemon;
mod docs;
mod experiments;
mod foxglove;
mod install;
mod interop;
mod models;
mod record;
mod reliability;
