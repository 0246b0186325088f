//! A fingerprint of what the fur BCSDF computes: a hash of its values at fixed inputs.
//!
//! Stored results that depend on the single-fiber model (the renderer bench's ground truths,
//! which are reused across builds on purpose) keep it in their key, so a change of the model's
//! physics or of its embedded medulla tables invalidates them, while a change elsewhere in the
//! code does not. Values are rounded to 9 significant digits before hashing, so a last-bit
//! difference of a platform's `libm` does not count as a change of the model.

use super::FurBcsdf;
use crate::math::safe_sqrt;
use crate::params::PRESET_NAMES;
use crate::{FiberParams, Vec3};

/// Incident sin θ and relative azimuths the fingerprint evaluates at, per conditioning sin θ.
const SIN_O: [f64; 4] = [-0.93, -0.31, 0.27, 0.88];
const SIN_I: [f64; 3] = [-0.6, 0.05, 0.71];
const PHI: [f64; 3] = [0.4, 1.9, 3.0];

/// The fingerprint of the fur BCSDF as built: 16 hex digits of a hash of `eval` on every preset at
/// 36 direction pairs each, and of each lobe's energy at the 4 conditioning directions. Computed
/// once per process (21 ms here: five materials' tables).
pub fn model_fingerprint() -> &'static str {
    static FINGERPRINT: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    FINGERPRINT.get_or_init(compute)
}

fn compute() -> String {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut add = |x: f64| {
        let text = format!("{x:.8e}");
        for b in text.bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for name in PRESET_NAMES {
        let model = FurBcsdf::new(FiberParams::preset(name).expect("a preset"));
        for so in SIN_O {
            let frame = model.prepare(Vec3::new(so, safe_sqrt(1.0 - so * so), 0.0));
            for e in frame.lobe_energies() {
                e.0.into_iter().for_each(&mut add);
            }
            for si in SIN_I {
                let c = safe_sqrt(1.0 - si * si);
                for phi in PHI {
                    frame.eval(Vec3::new(si, c * phi.cos(), c * phi.sin())).0.into_iter().for_each(&mut add);
                }
            }
        }
    }
    format!("{h:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fingerprint_is_stable_and_sees_the_model() {
        let a = model_fingerprint();
        assert_eq!(a.len(), 16);
        assert_eq!(a, compute(), "the same model gives the same fingerprint");
        // The values it hashes move when the model does: a different preset's values differ.
        let m = |name| FurBcsdf::new(FiberParams::preset(name).unwrap()).prepare(Vec3::new(0.27, safe_sqrt(1.0 - 0.27 * 0.27), 0.0)).albedo();
        assert_ne!(format!("{:.8e}", m("red-fox").0[1]), format!("{:.8e}", m("dark").0[1]));
    }
}
