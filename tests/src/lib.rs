//! # tests — end-to-end tests and cross-crate measurements
//!
//! - `tests/pipeline.rs`: the whole pipeline in miniature (simulate RDMs, fit, train a few steps,
//!   export, check inference parity, render a small aggregated image);
//! - `tests/furnace.rs`: the aggregated model in a white furnace;
//! - [`cross_section`] (and `cargo run --release -p tests --example cross_section`): the
//!   cross-section statistics of the aggregated strands the renderer's grouping builds, which
//!   the simulator's bundle placement is chosen to match;
//! - [`fuzz`] (`--bin fuzz`, `tests/fuzz.rs`): a seeded structure-aware fuzzer of every reader;
//! - [`stress`] (`--bin stress`): random evaluations of every numerical component at scale;
//! - [`soak`] (`--bin soak`): long renders of the dense built-ins with every method, counting
//!   NaN/Inf samples, repairs, inference errors and level decreases.

pub mod cross_section;
pub mod energy;
pub mod fuzz;
pub mod soak;
pub mod stress;
