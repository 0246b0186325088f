//! What a bench run measures: the methods and every setting that changes a render.

use crate::lod::{InferenceMode, LodOptions, LodRule, Method};
use anyhow::{bail, Result};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// A method as the bench runs it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BenchMethod {
    Reference,
    Naive,
    Aggregated,
    /// `lod` with the footprint rule.
    LodFootprint,
    /// `lod` with the footprint + bounce rule.
    LodBounce,
}

impl BenchMethod {
    pub fn name(self) -> &'static str {
        match self {
            BenchMethod::Reference => "reference",
            BenchMethod::Naive => "naive",
            BenchMethod::Aggregated => "aggregated",
            BenchMethod::LodFootprint => "lod-footprint",
            BenchMethod::LodBounce => "lod-bounce",
        }
    }
    pub(super) fn colour(self) -> &'static str {
        match self {
            BenchMethod::Reference => "#222222",
            BenchMethod::Naive => "#d62728",
            BenchMethod::Aggregated => "#1f77b4",
            BenchMethod::LodFootprint => "#ff7f0e",
            BenchMethod::LodBounce => "#2ca02c",
        }
    }
    pub(super) fn lod(self, c: &BenchConfig) -> LodOptions {
        let (method, rule) = match self {
            BenchMethod::Reference => (Method::Reference, LodRule::default()),
            BenchMethod::Naive => (Method::Naive, LodRule::default()),
            BenchMethod::Aggregated => (Method::Aggregated, LodRule::default()),
            BenchMethod::LodFootprint => (Method::Lod, LodRule::Footprint),
            BenchMethod::LodBounce => (Method::Lod, LodRule::Bounce),
        };
        LodOptions {
            method,
            group_size: c.group_size,
            rule,
            fraction: c.fraction,
            image_height: c.height,
            build_all_levels: false,
            bounce_k: c.bounce_k,
            // A fit table replaces the network after the build: nothing to tabulate before.
            inference: if c.fit_table.is_some() { InferenceMode::Inline } else { c.inference },
        }
    }
}

/// Default methods, in the order they run.
pub const DEFAULT_METHODS: [BenchMethod; 5] =
    [BenchMethod::Reference, BenchMethod::Naive, BenchMethod::Aggregated, BenchMethod::LodFootprint, BenchMethod::LodBounce];

/// XORed into `--gt-seed` for the seed of the ground truth's second half.
pub const GT_HALF_SEED_XOR: u64 = 0x9E37_79B9_7F4A_7C15;

/// Everything a bench run depends on.
#[derive(Clone, Debug, Serialize)]
pub struct BenchConfig {
    pub scene: String,
    pub width: u32,
    pub height: u32,
    /// The spp series each method is rendered at (ascending, distinct).
    pub spp: Vec<u32>,
    /// Samples per pixel of the ground truth in all: two independent halves of `gt_spp / 2`
    /// (even, at least 2).
    pub gt_spp: u32,
    /// Seed of the ground truth's first half; the second's is [`BenchConfig::gt_half_seeds`].
    pub gt_seed: u64,
    /// Seed of the method renders (must differ from both halves' seeds).
    pub seed: u64,
    pub max_depth: u32,
    pub threads: usize,
    pub group_size: u32,
    pub fraction: f64,
    /// K of the `lod-bounce` floor level.
    pub bounce_k: u32,
    pub inference: InferenceMode,
    /// `--inference table:FILE`: the methods that use the network are shaded from this fit table.
    pub fit_table: Option<PathBuf>,
    pub methods: Vec<BenchMethod>,
    pub output: PathBuf,
    /// Re-render everything, ignoring (and overwriting) the cached renders.
    pub fresh: bool,
    /// The command line that reproduces the run (for the report).
    pub command: String,
}

impl BenchConfig {
    /// The seeds of the ground truth's two halves: `gt_seed` and `gt_seed ^` [`GT_HALF_SEED_XOR`].
    pub fn gt_half_seeds(&self) -> [u64; 2] {
        [self.gt_seed, self.gt_seed ^ GT_HALF_SEED_XOR]
    }

    /// Samples per pixel of each half of the ground truth.
    pub fn gt_half_spp(&self) -> u32 {
        self.gt_spp / 2
    }

    /// Checks the settings; the messages name the flags.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.width > 32768 || self.height > 32768 {
            bail!("--width and --height must be in [1, 32768], got {}x{}", self.width, self.height);
        }
        if self.spp.is_empty() || self.spp.contains(&0) {
            bail!("--spp must be a comma-separated list of integers >= 1");
        }
        if self.spp.windows(2).any(|w| w[0] >= w[1]) {
            bail!("--spp must be strictly increasing, got {:?}", self.spp);
        }
        if self.gt_spp < 2 || !self.gt_spp.is_multiple_of(2) {
            bail!("--gt-spp must be an even number >= 2 (the ground truth is two independent halves of --gt-spp / 2 spp each), got {}", self.gt_spp);
        }
        if self.seed == self.gt_seed {
            bail!("--seed and --gt-seed must differ (the ground truth's noise would be correlated with the methods'), both are {}", self.seed);
        }
        if self.seed == self.gt_half_seeds()[1] {
            bail!("--seed must differ from --gt-seed ^ {GT_HALF_SEED_XOR:#x}, the seed of the ground truth's second half, both are {}", self.seed);
        }
        if self.methods.is_empty() {
            bail!("--methods must name at least one method");
        }
        if let Some(m) = self.methods.iter().enumerate().find(|(i, m)| self.methods[..*i].contains(m)).map(|(_, m)| m) {
            bail!("--methods names `{}` twice", m.name());
        }
        if self.max_depth == 0 {
            bail!("--max-depth must be at least 1");
        }
        self.methods[0].lod(self).validate()?;
        Ok(())
    }
}

