//! Crossings of aggregated strands: a ray that starts inside an aggregate (they overlap) crosses
//! only part of it, and passes straight through with probability A_d^c. Which wall of a line is
//! which crossing: `scene::Line`.
//!
//! Invariant: c ∈ [0, 1] for every input (NaN and degenerate inputs give a full crossing), so the
//! pass probability stays in [0, 1].

/// The fraction of a full crossing made by a ray that started inside an aggregated strand of
/// radius `radius` and leaves it after `t`, with `along` = cos of the angle between the ray and
/// the strand's axis (`docs/lod.md`, "Rays that start inside an aggregate").
pub fn exit_crossing(t: f64, radius: f64, along: f64) -> f64 {
    // NaN `along` (a degenerate tangent) takes the longest chord, as along the axis (f64::max
    // ignores NaN).
    let across = (1.0 - along * along).max(0.0).sqrt().max(0.1);
    let chord = 0.5 * std::f64::consts::PI * radius / across;
    if chord > 0.0 && chord.is_finite() && t.is_finite() {
        (t.max(0.0) / chord).min(1.0)
    } else {
        1.0
    }
}

/// The probability of passing straight through a crossing that makes the fraction `crossing`
/// of a full one, A_d^c (A_d itself for a full crossing); used by paths and shadow rays alike.
pub fn crossing_transmission(a_d: f64, crossing: f64) -> f64 {
    if crossing < 1.0 { a_d.powf(crossing) } else { a_d }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_crossings_are_fractions_of_the_mean_chord() {
        use std::f64::consts::PI;
        // Across the strand (along = 0) the mean chord is π R / 2.
        let r = 2e-3;
        assert_eq!(exit_crossing(0.0, r, 0.0), 0.0);
        assert!((exit_crossing(0.25 * PI * r, r, 0.0) - 0.5).abs() < 1e-12);
        assert_eq!(exit_crossing(10.0 * r, r, 0.0), 1.0);
        // Inclined rays have longer chords, down to 10 × at grazing and along the axis.
        let inclined = exit_crossing(0.25 * PI * r, r, 0.8);
        assert!((inclined - 0.5 * 0.6).abs() < 1e-12, "{inclined}");
        for along in [1.0, -1.0, 1.0 + 1e-12] {
            assert!((exit_crossing(0.25 * PI * r, r, along) - 0.05).abs() < 1e-9, "{along}");
        }
        // Degenerate inputs count as a full crossing, never NaN.
        for (t, radius, along) in [(f64::NAN, r, 0.0), (f64::INFINITY, r, 0.0), (1e-3, 0.0, 0.0), (1e-3, f64::NAN, 0.0), (-1.0, r, 0.0), (1e-3, r, f64::NAN)] {
            let c = exit_crossing(t, radius, along);
            assert!((0.0..=1.0).contains(&c), "({t}, {radius}, {along}) -> {c}");
        }
        assert_eq!(exit_crossing(-1.0, r, 0.0), 0.0);
        // A_d^c: a full crossing gives A_d, none passes, and c in between interpolates.
        assert_eq!(crossing_transmission(0.3, 1.0), 0.3);
        assert_eq!(crossing_transmission(0.3, 0.0), 1.0);
        assert!((crossing_transmission(0.25, 0.5) - 0.5).abs() < 1e-15);
        assert_eq!(crossing_transmission(0.0, 0.5), 0.0);
    }
}
