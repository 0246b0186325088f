//! The single-fiber far-field fur BCSDF. (Stub: physics lands with issue 2.)
use crate::{Bcsdf, BcsdfSample, FiberParams, Lobe, Rgb, Vec3};

/// The single-fiber fur BCSDF for one parameter set.
#[derive(Clone, Debug)]
pub struct FurBcsdf {
    params: FiberParams,
}

impl FurBcsdf {
    pub fn new(params: FiberParams) -> Self {
        Self { params }
    }
    pub fn params(&self) -> &FiberParams {
        &self.params
    }
}

impl Bcsdf for FurBcsdf {
    fn eval(&self, _wi: Vec3, _wo: Vec3) -> Rgb {
        Rgb::splat(1.0 / (4.0 * crate::math::PI))
    }
    fn pdf(&self, _wi: Vec3, _wo: Vec3) -> f64 {
        1.0 / (4.0 * crate::math::PI)
    }
    fn sample(&self, _wo: Vec3, u: [f64; 4]) -> Option<BcsdfSample> {
        let z = 1.0 - 2.0 * u[0];
        let r = (1.0 - z * z).max(0.0).sqrt();
        let phi = crate::math::TAU * u[1];
        let wi = Vec3::new(z, r * phi.cos(), r * phi.sin());
        Some(BcsdfSample { wi, value: Rgb::splat(1.0 / (4.0 * crate::math::PI)), pdf: 1.0 / (4.0 * crate::math::PI), lobe: Lobe::Residual })
    }
    fn albedo(&self, _wo: Vec3) -> Rgb {
        Rgb::ONE
    }
}
