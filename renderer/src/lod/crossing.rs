//! Crossings of aggregated strands: a ray that starts inside an aggregate (they overlap) crosses
//! only part of it, and passes straight through with probability A_d^c.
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

/// The aggregated strands a ray has entered and passed on its current straight line (since its
/// origin), so that leaving one of them again is not a second crossing: its entry's A_d was for
/// the whole chord. A ray that started inside a strand leaves it with the partial crossing of
/// [`exit_crossing`]; a ray that entered it on the way does not cross it again at its far wall,
/// wherever other aggregates that overlap it made the ray stop and go on in between.
/// Remembers the last [`Entered::CAPACITY`] strands (a forgotten one makes its exit a partial
/// crossing, as every exit was before).
#[derive(Clone, Copy, Debug, Default)]
pub struct Entered {
    strands: [u32; Entered::CAPACITY],
    count: usize,
}

impl Entered {
    pub const CAPACITY: usize = 16;

    pub fn contains(&self, strand: u32) -> bool {
        self.strands[..self.count.min(Self::CAPACITY)].contains(&strand)
    }

    pub fn push(&mut self, strand: u32) {
        self.strands[self.count % Self::CAPACITY] = strand;
        self.count += 1;
    }

    pub fn clear(&mut self) {
        self.count = 0;
    }

    /// The probability of passing a hit on an aggregated strand of direct transmission `a_d`
    /// that makes the fraction `crossing` of a full crossing, `exit` at its outward wall: 1 for
    /// the far wall of a strand entered on this line, else A_d^c.
    pub fn pass_probability(&self, strand: u32, exit: bool, a_d: f64, crossing: f64) -> f64 {
        if exit && self.contains(strand) { 1.0 } else { crossing_transmission(a_d, crossing) }
    }

    /// Records a passed hit: an entry is remembered until the ray leaves the line.
    pub fn passed(&mut self, strand: u32, exit: bool) {
        if !exit {
            self.push(strand);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_strand_entered_on_the_line_is_not_crossed_again_at_its_far_wall() {
        let mut e = Entered::default();
        // Nothing entered yet: an entry is a full crossing, an exit (the ray started inside) a
        // partial one.
        assert_eq!(e.pass_probability(7, false, 0.3, 1.0), 0.3);
        assert!((e.pass_probability(7, true, 0.25, 0.5) - 0.5).abs() < 1e-15);
        // Enter 7 and 9 (overlapping): leaving 7, then 9, costs nothing more; leaving 8, never
        // entered, is still a partial crossing; an exit recorded as passed enters nothing.
        e.passed(7, false);
        e.passed(9, false);
        e.passed(8, true);
        assert_eq!(e.pass_probability(7, true, 0.3, 0.4), 1.0);
        assert_eq!(e.pass_probability(9, true, 0.3, 1.0), 1.0);
        assert!((e.pass_probability(8, true, 0.25, 0.5) - 0.5).abs() < 1e-15);
        // Entering 7 again (a second crossing of a curved strand) is a full crossing again.
        assert_eq!(e.pass_probability(7, false, 0.3, 1.0), 0.3);
        // A scattering event ends the line.
        e.clear();
        assert!(!e.contains(7) && e.pass_probability(7, true, 0.3, 1.0) == 0.3);
        // Past the capacity the oldest entry is forgotten (its exit counts as before the rule).
        for s in 0..Entered::CAPACITY as u32 + 1 {
            e.passed(100 + s, false);
        }
        assert!(!e.contains(100) && e.contains(101) && e.contains(100 + Entered::CAPACITY as u32));
    }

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
