//! # simulator — Monte Carlo light transport inside fibers
//!
//! Produces the data the models are built from: the medulla profiles the single-fiber BCSDF reads.
