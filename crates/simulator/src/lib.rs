//! # simulator — Monte Carlo light transport inside fibers
//!
//! Produces the data the models are built from:
//! - [`medulla`]: the random walk in the medulla cylinder that tabulates the profiles the
//!   single-fiber BCSDF's scattered lobes read (`simulator medulla`).

pub mod io;
pub mod medulla;
