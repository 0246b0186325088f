//! Counters gathered while rendering (per tile, summed in tile order).

use serde::Serialize;

/// Counters gathered while rendering.
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
pub struct Counters {
    pub camera_rays: u64,
    pub extension_rays: u64,
    pub shadow_rays: u64,
    pub paths: u64,
    /// Scattering events, summed over paths.
    pub bounces: u64,
    /// Paths whose camera ray hits fur first (the pixels that see fur), and their scattering
    /// events: the bounces per path where fur is seen.
    pub fur_paths: u64,
    pub fur_path_bounces: u64,
    /// Paths cut by `max_depth`.
    pub depth_limited_paths: u64,
    /// Samples dropped because they were not finite (should stay 0).
    pub invalid_samples: u64,
    /// `aggregated`: hits shaded with the aggregated BCSDF (one network evaluation of the three
    /// colour channels each).
    pub network_calls: u64,
    /// `aggregated`: network refusals (non-finite inputs); those hits use the single fiber.
    pub inference_errors: u64,
    /// `aggregated`: hits whose network outputs the repair rule had to change: values moved into
    /// their ranges (or non-finite ones replaced), and energies scaled down to keep the total ≤ 1.
    pub repaired_range_hits: u64,
    pub repaired_energy_hits: u64,
    /// `--inference cached`: hits shaded from the tables (also counted in `network_calls`).
    pub table_lookups: u64,
    /// Fur hits per LoD level (index = level; everything is level 0 without `lod`).
    pub level_hits: [u64; 4],
    /// Fur hits at a finer level than an earlier fur hit of the same path (the transition rule
    /// forbids it: always 0, checked by the tests).
    pub level_decreases: u64,
    /// `aggregated` / `lod`: walls of aggregated strands that paths passed straight through
    /// (direct transport, a null collision: no shading, no bounce; decided inside the line query).
    pub pass_throughs: u64,
    /// Of those, the walls a line passes for certain (the far wall of a strand it entered, a wall
    /// inside its strand).
    pub free_walls: u64,
}

impl Counters {
    pub(super) fn add(&mut self, o: &Counters) {
        self.camera_rays += o.camera_rays;
        self.extension_rays += o.extension_rays;
        self.shadow_rays += o.shadow_rays;
        self.paths += o.paths;
        self.bounces += o.bounces;
        self.fur_paths += o.fur_paths;
        self.fur_path_bounces += o.fur_path_bounces;
        self.depth_limited_paths += o.depth_limited_paths;
        self.invalid_samples += o.invalid_samples;
        self.network_calls += o.network_calls;
        self.inference_errors += o.inference_errors;
        self.repaired_range_hits += o.repaired_range_hits;
        self.repaired_energy_hits += o.repaired_energy_hits;
        self.table_lookups += o.table_lookups;
        self.level_decreases += o.level_decreases;
        self.pass_throughs += o.pass_throughs;
        self.free_walls += o.free_walls;
        for l in 0..4 {
            self.level_hits[l] += o.level_hits[l];
        }
    }
    /// Mean scattering events per path over the paths that see fur first (0 without them).
    pub fn fur_bounces_per_path(&self) -> f64 {
        if self.fur_paths == 0 { 0.0 } else { self.fur_path_bounces as f64 / self.fur_paths as f64 }
    }
    pub fn rays(&self) -> u64 {
        self.camera_rays + self.extension_rays + self.shadow_rays
    }
}

