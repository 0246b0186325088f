//! What a bench run produces: a row per render, a summary per method, the whole report.

use super::config::{BenchConfig, BenchMethod};
use crate::lod::{LevelReport, LodRule};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// One render of one method.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    pub method: BenchMethod,
    pub spp: u32,
    /// Render seconds (scene build excluded).
    pub seconds: f64,
    /// relMSE against the ground truth as measured (its noise included).
    pub rel_mse: f64,
    /// `rel_mse` less the ground truth's noise ([`super::stats::corrected_rel_mse`]): what the
    /// speed-ups, fits, plots and tables use. Recomputed every run (not taken from the cache).
    #[serde(default)]
    pub rel_mse_corrected: f64,
    pub mse: f64,
    pub bounces_per_path: f64,
    pub strands: u64,
    pub segments: u64,
    pub network_calls: u64,
    /// Fur hits per LoD level.
    pub level_hits: [u64; 4],
    /// Read from the cache of an earlier, interrupted or identical run (not rendered now).
    #[serde(default)]
    pub resumed: bool,
}

/// When a method reaches the target error.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Reach {
    /// Interpolated between two measurements.
    Reached { seconds: f64 },
    /// Already below the target at its lowest spp: extrapolated with relMSE ∝ 1/t.
    Extrapolated { seconds: f64 },
    /// Not reached within its spp, but its fitted floor is below the target: where the fit
    /// b + v/spp meets the target, timed at its measured seconds per spp ([`projected_reach`]).
    Projected { seconds: f64, spp: f64 },
    NotReached,
}

/// One render of a method against the reference, as the paper's Fig. 1 measures equal quality:
/// the time the reference needs to reach this render's relMSE over this render's time.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct PaperPoint {
    pub spp: u32,
    pub seconds: f64,
    /// The render's corrected relMSE (the ground truth's noise subtracted).
    pub rel_mse: f64,
    /// The reference's time to reach `rel_mse` ([`super::stats::reference_time_for`]).
    pub reference_seconds: f64,
    /// Whether that time comes from the reference's v/t fit (outside its measured errors).
    pub reference_fitted: bool,
    pub speedup: f64,
}

/// Per-method results.
#[derive(Clone, Debug, Serialize)]
pub struct MethodSummary {
    pub method: BenchMethod,
    pub build_s: f64,
    pub strands: u64,
    pub source_strands: u64,
    pub segments: u64,
    pub geometry_bytes: u64,
    /// `lod` methods: every asset's levels (built or not, width, build time, bytes).
    pub levels: Option<Vec<LevelReport>>,
    /// Least-squares relMSE = b + v/spp: b, the converged error floor estimate.
    pub bias_floor: f64,
    pub equal_quality: Reach,
    /// t_ref / time to reach the target (None when not reached).
    pub equal_quality_speedup: Option<f64>,
    /// relMSE at the reference's highest-spp time, and relMSE_ref / that.
    pub rel_mse_at_reference_time: f64,
    pub equal_time_ratio: f64,
    /// Human-readable versions of the two speed-ups.
    pub equal_quality_text: String,
    pub equal_time_text: String,
    /// The paper's equal-quality speed-up at every spp of the method.
    pub paper: Vec<PaperPoint>,
}

#[derive(Clone, Debug, Serialize)]
pub struct GroundTruth {
    /// The average image read or rendered (in `cache/`, or the report's `ground-truth.exr`).
    pub path: PathBuf,
    /// Its halves, beside it.
    pub halves: [PathBuf; 2],
    /// Whether it was read from disk (no render).
    pub cached: bool,
    /// Where it came from: "rendered", "cache" or "report" (the report folder's
    /// `ground-truth.exr`, e.g. a committed one).
    pub source: String,
    /// Render seconds of both halves together (recorded in its sidecar when read back).
    pub render_s: Option<f64>,
    pub spp: u32,
    pub seed: u64,
    /// Each half: spp and seed.
    pub half_spp: u32,
    pub half_seeds: [u64; 2],
}

#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub config: BenchConfig,
    pub ground_truth: GroundTruth,
    /// The reference's relMSE at its highest spp and that render's seconds.
    pub target_rel_mse: Option<f64>,
    pub target_seconds: Option<f64>,
    pub default_lod_rule: LodRule,
    pub model: crate::network::ModelInfo,
    /// The ground truth's own noise as the relMSE it adds to every comparison, measured from
    /// its two halves ([`super::stats::ground_truth_noise`]); subtracted from every row.
    pub ground_truth_noise: f64,
    /// `ground_truth_noise` / the smallest measured relMSE of the run, and whether it is above
    /// 1/10 (the ground truth is then too noisy for the table: raise `--gt-spp`).
    pub ground_truth_noise_ratio: f64,
    pub ground_truth_noise_high: bool,
    /// The floor corrected relMSEs are clamped at ([`super::stats::corrected_floor`]).
    pub corrected_floor: f64,
    /// The reference's fitted error floor on its corrected errors (≈ 0 for an unbiased
    /// reference once the ground truth's noise is subtracted). None without a reference.
    pub reference_floor: Option<f64>,
    pub diff_scale: f64,
    pub rows: Vec<Row>,
    pub methods: Vec<MethodSummary>,
}

