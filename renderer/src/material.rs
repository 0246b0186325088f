//! What a surface or a fiber is made of: the renderer's materials.

use bcsdf::{FurBcsdf, Rgb};

/// A surface or fiber material.
#[derive(Clone, Debug)]
pub enum Material {
    Lambert(Rgb),
    Fur(Box<FurBcsdf>),
}
