//! # simulator — Monte Carlo light transport inside fibers
//!
//! Produces the data the models are built from:
//! - [`medulla`]: the random walk in the medulla cylinder that tabulates the profiles the
//!   single-fiber BCSDF's scattered lobes read (`simulator medulla`);
//! - [`bundle`]: fiber bundles (placement, intersection, cross-section statistics);
//! - [`rdm`]: Radiance Distribution Maps of bundles by random walk (`simulator rdm`);
//! - [`fit`]: the aggregated model fitted to one RDM (`simulator fit`);
//! - [`dataset`]: the training set (`simulator dataset`), [`validation`]: its held-out RDMs
//!   (`simulator refit`);
//! - [`direct`]: the direct transmission A_d(N, ρ) (`simulator direct`);
//! - [`fiber`]: the brute-force physical ground truth of one fiber, compared with the fur BCSDF
//!   (`simulator fiber`).

pub mod bundle;
pub mod cli;
pub mod dataset;
pub mod direct;
pub mod fiber;
pub mod fit;
pub mod fit_table;
pub mod linalg;
pub mod map_loss;
pub mod medulla;
pub mod rdm;
pub mod validation;
