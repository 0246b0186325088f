//! `renderer bench`: run time against error of every method, against a cached `reference`
//! ground truth. Orchestration lives here; `cache.rs` keys and resumes renders, `stats.rs` turns
//! (seconds, relMSE) curves into speed-ups, `report.rs` writes the CSV, chart, HTML and Markdown,
//! `traversal.rs` is the BVH throughput bench (`renderer bench-bvh`).
//!
//! Invariants: the methods render with another seed than either half of the ground truth
//! (independent noise); the ground truth is two independent halves whose difference measures its
//! own noise, which is subtracted from every relMSE before any speed-up, fit or plot; a render
//! counts as done once its EXR exists in `cache/`, so an interrupted run resumes; a report folder
//! keeps its keyed ground truth (`ground-truth.{exr,json}`, halves `-a`/`-b`) and reuses it. The
//! definitions of every figure in a report are in `docs/bench.md`.

mod cache;
mod config;
mod report;
mod run;
mod stats;
mod summary;
mod traversal;

pub use cache::{ground_truth_path, ground_truth_stored, interrupted_message, render_cache_paths, scene_hash, total_tiles, GroundTruthFiles, GroundTruthKey, GroundTruthSidecar};
pub use config::{BenchConfig, BenchMethod, DEFAULT_METHODS, GT_HALF_SEED_XOR};
pub use report::markdown_table;
pub use run::run;
pub use stats::{bias_floor, corrected_floor, corrected_rel_mse, error_at, floor_fit, ground_truth_noise, projected_reach, reference_time_for, time_to_reach};
pub use summary::{GroundTruth, MethodSummary, PaperPoint, Reach, Row, Summary};
pub use traversal::{bench_traversal, BenchResult};

