//! `renderer bench`: run time against error of every method, against a cached `reference`
//! ground truth. Orchestration lives here; `cache.rs` keys and resumes renders, `stats.rs` turns
//! (seconds, relMSE) curves into speed-ups, `report.rs` writes the CSV, chart, HTML and Markdown,
//! `traversal.rs` is the BVH throughput bench (`renderer bench-bvh`).
//!
//! Invariants: the methods render with another seed than the ground truth (independent noise);
//! a render counts as done once its EXR exists in `cache/`, so an interrupted run resumes. The
//! definitions of every figure in a report are in `docs/bench.md`.

mod cache;
mod config;
mod report;
mod run;
mod stats;
mod summary;
mod traversal;

pub use cache::{ground_truth_path, interrupted_message, render_cache_paths, total_tiles};
pub use config::{BenchConfig, BenchMethod, DEFAULT_METHODS};
pub use report::markdown_table;
pub use run::run;
pub use stats::{bias_floor, error_at, floor_fit, projected_reach, reference_time_for, time_to_reach};
pub use summary::{GroundTruth, MethodSummary, PaperPoint, Reach, Row, Summary};
pub use traversal::{bench_traversal, BenchResult};

