//! The pinhole camera.

use crate::geometry::Ray;
use bcsdf::Vec3;

#[derive(Clone, Copy, Debug)]
pub struct Camera {
    pub from: Vec3,
    pub forward: Vec3,
    pub right: Vec3,
    pub up: Vec3,
    /// tan(fov/2).
    pub tan_half: f64,
}

impl Camera {
    pub fn new(from: Vec3, to: Vec3, up: Vec3, fov_deg: f64) -> Self {
        let forward = (to - from).normalized();
        let right = forward.cross(up).normalized();
        let up = right.cross(forward);
        Self { from, forward, right, up, tan_half: (fov_deg.to_radians() * 0.5).tan() }
    }
    /// Ray through film position (sx, sy) ∈ [0,1]² (y down), for an image of `aspect` = w / h.
    pub fn ray(&self, sx: f64, sy: f64, aspect: f64) -> Ray {
        let x = (2.0 * sx - 1.0) * self.tan_half * aspect;
        let y = (1.0 - 2.0 * sy) * self.tan_half;
        Ray::new(self.from, (self.forward + self.right * x + self.up * y).normalized())
    }
}
