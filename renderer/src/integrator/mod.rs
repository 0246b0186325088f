//! The integrator: unidirectional path tracing with next-event estimation and multiple
//! importance sampling (power heuristic), Russian roulette, rayon over tiles.
//!
//! Invariant (determinism): every pixel owns the random stream `Rng::for_stream(seed,
//! y·width + x)` and sums its samples in a fixed order, so the image is bit-identical for any
//! thread count and tile schedule. `max_depth` cuts paths (the only bias); Russian roulette from
//! the second bounce on is unbiased. Conventions (fiber frames, where cosines go) are in the
//! crate README, "Integrator".

mod bsdf;
mod counters;
mod mis;
mod nee;
mod path;
mod settings;
mod tiles;

pub use counters::Counters;
pub use nee::{transmittance, transmittance_stepped};
pub use path::trace;
pub use settings::{MeasureSwitches, Settings};
pub use tiles::{render, Image};

