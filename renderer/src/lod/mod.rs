//! Level of detail for fur: how it is rendered ([`Method`]), aggregated strands, the LoD levels
//! of `--method lod` and the per-ray choice among them, and crossings of aggregates.
//!
//! Invariant: every method renders the same grown fur; `naive` and `aggregated` replace each
//! asset by aggregates of about K strands, `lod` keeps levels K ∈ [`LEVEL_GROUP_SIZES`] and a
//! ray's level never decreases along its path. The rules, their reasons and their measurements
//! are in `docs/lod.md`.

mod aggregate;
mod choice;
mod crossing;
mod levels;
mod options;

pub use aggregate::{aggregate, ancestor_rank, group_by_root, group_strands, median_width, morton_ranks, split_sparse, group_vertices, Aggregated, GroupVertex};
pub use choice::{choose_level, selectable_levels};
pub use crossing::{crossing_transmission, exit_crossing};
pub use levels::{add_asset_levels, AssetLevels, ConeState, Hierarchy, LevelReport, LodLevel};
pub use options::{InferenceMode, LodError, LodOptions, LodRule, Method, BOUNCE_LEVEL_K, DEFAULT_FRACTION, LEVEL_GROUP_SIZES, MAX_GROUP_SIZE};
