//! How fur is rendered and the settings of the level of detail, validated.

/// How fur is rendered.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Every strand, single-fiber BCSDF.
    #[default]
    Reference,
    /// Aggregated geometry, single-fiber BCSDF on the thick strands (the industry's shortcut).
    Naive,
    /// Aggregated geometry, aggregated BCSDF with the network's outputs at every hit.
    Aggregated,
    /// The level-of-detail hierarchy (K ∈ [`LEVEL_GROUP_SIZES`]), a level chosen per ray by
    /// [`LodRule`]; aggregated BCSDF on aggregated levels.
    Lod,
}

impl Method {
    /// Whether aggregated strands are shaded with the aggregated BCSDF and the network.
    pub fn uses_network(self) -> bool {
        matches!(self, Method::Aggregated | Method::Lod)
    }
}

/// How `lod` chooses a level for a ray (`docs/lod.md`, "Level choice").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LodRule {
    /// The coarsest level whose strand width is under `fraction` × the ray-cone footprint (the
    /// default: on `furball` it has no measurable bias, `bounce` has relMSE ≈ 0.04 at equal
    /// speed; README, "bench").
    #[default]
    Footprint,
    /// `footprint`, and every ray leaving a scattering vertex uses at least the level of
    /// K = `bounce_k` (default [`BOUNCE_LEVEL_K`]).
    Bounce,
}

/// How the network is evaluated at aggregated hits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum InferenceMode {
    /// One network call (three colour lanes) per hit.
    #[default]
    Inline,
    /// Tables over (ρ, θ_i) per (material, N), built once per scene, interpolated bilinearly
    /// ([`crate::network`]).
    Cached,
    /// No network: fits of simulated bundles from a fit table (`--inference table:FILE`, set
    /// with `Scene::set_fit_table`), interpolated like `cached`.
    #[value(skip)]
    Table,
}

impl InferenceMode {
    pub fn name(self) -> &'static str {
        match self {
            InferenceMode::Inline => "inline",
            InferenceMode::Cached => "cached",
            InferenceMode::Table => "table",
        }
    }
}

/// Strands per aggregate of the LoD levels: level 0 is every strand.
pub const LEVEL_GROUP_SIZES: [u32; 4] = [1, 8, 64, 512];
/// The `bounce` rule's default floor after the first scattering event: the level of this K.
pub const BOUNCE_LEVEL_K: u32 = 64;
/// Default footprint fraction f: a level is fine enough while its width ≤ f × footprint.
pub const DEFAULT_FRACTION: f64 = 1.0;

/// Level-of-detail options for building a scene.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct LodOptions {
    pub method: Method,
    /// Strands per aggregate (K) for `naive`/`aggregated`; ignored by `reference` and `lod`.
    pub group_size: u32,
    /// `lod`: the level-choice rule and its footprint fraction f.
    pub rule: LodRule,
    pub fraction: f64,
    /// `lod`: image height the footprints are computed for (pixel spread angle =
    /// 2 tan(fov/2) / height).
    pub image_height: u32,
    /// `lod`: also build levels no ray can select (for measuring what pruning saves).
    pub build_all_levels: bool,
    /// `lod`, rule `bounce`: K of the floor level after the first scattering event.
    pub bounce_k: u32,
    pub inference: InferenceMode,
}

impl Default for LodOptions {
    fn default() -> Self {
        LodOptions {
            method: Method::Reference,
            group_size: 8,
            rule: LodRule::default(),
            fraction: DEFAULT_FRACTION,
            image_height: 256,
            build_all_levels: false,
            bounce_k: BOUNCE_LEVEL_K,
            inference: InferenceMode::Inline,
        }
    }
}

/// Largest K: the network's N domain ends at 1000.
pub const MAX_GROUP_SIZE: u32 = 1000;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LodError {
    #[error("--group-size must be in [1, {MAX_GROUP_SIZE}] (the network's N domain), got {0}")]
    GroupSize(u32),
    #[error("--lod-fraction must be a finite number > 0, got {0}")]
    Fraction(f64),
    #[error("--height must be at least 1")]
    Height,
    #[error("--lod-bounce-k must be one of the aggregated levels 8, 64, 512, got {0}")]
    BounceK(u32),
    #[error("fur asset {asset}: {segments} segments are not {strands} strands of equal segment count")]
    Ragged { asset: usize, segments: usize, strands: usize },
}

impl LodOptions {
    pub fn validate(&self) -> Result<(), LodError> {
        if self.group_size == 0 || self.group_size > MAX_GROUP_SIZE {
            return Err(LodError::GroupSize(self.group_size));
        }
        if !(self.fraction > 0.0 && self.fraction.is_finite()) {
            return Err(LodError::Fraction(self.fraction));
        }
        if self.image_height == 0 {
            return Err(LodError::Height);
        }
        if !LEVEL_GROUP_SIZES[1..].contains(&self.bounce_k) {
            return Err(LodError::BounceK(self.bounce_k));
        }
        Ok(())
    }
}

