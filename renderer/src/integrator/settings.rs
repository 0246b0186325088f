//! What a render is asked for.

/// Render settings.
#[derive(Clone, Debug)]
pub struct Settings {
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub max_depth: u32,
    pub seed: u64,
    /// Tile edge in pixels.
    pub tile: u32,
    /// Switches that measure what a skip saves (all off for rendering).
    pub measure: MeasureSwitches,
}

impl Default for Settings {
    fn default() -> Self {
        Settings { width: 256, height: 256, spp: 16, max_depth: 256, seed: 0, tile: 16, measure: MeasureSwitches::default() }
    }
}

/// Switches for measuring what the skips save (crate README, "Skips"); off by default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MeasureSwitches {
    /// Call the network also on aggregated-method strands with N = 1.
    pub network_at_n1: bool,
    /// Shadow rays find the closest hit and build its hit record (what shading work on shadow
    /// rays would start with) instead of an any-hit query.
    pub shadow_closest: bool,
    /// Shadow rays through aggregates step from crossing to crossing with one closest-hit query
    /// each, instead of one any-hit walk (the estimate is the same in expectation).
    pub shadow_stepped: bool,
}

