//! The per-ray level choice and the pruning of levels no ray can select.
//!
//! Invariant: [`choose_level`] is monotone (a wider footprint or a higher floor never gives a
//! finer level), which is what makes [`selectable_levels`] exact.

/// The coarsest level whose width is at most `fraction` × `footprint` (0 if none), at least
/// `floor`. `widths` are per level, level 0 first.
#[inline]
pub fn choose_level(widths: &[f64], fraction: f64, footprint: f64, floor: usize) -> usize {
    let limit = fraction * footprint;
    let mut best = 0;
    for (l, &w) in widths.iter().enumerate() {
        if w <= limit {
            best = l;
        }
    }
    best.max(floor).min(widths.len().saturating_sub(1))
}

/// Which levels [`choose_level`] can return for footprints in `[min, max]` = `footprints` and
/// the path floors a path can reach (`bounce_floor`: the bounce rule's floor, if any). See `docs/lod.md`,
/// "Pruning".
pub fn selectable_levels(widths: &[f64], fraction: f64, footprints: (f64, f64), bounce_floor: Option<usize>) -> Vec<bool> {
    let mut sel = vec![false; widths.len()];
    if widths.is_empty() {
        return sel;
    }
    let (min, max) = footprints;
    let mut footprints = vec![min, max];
    footprints.extend(widths.iter().map(|w| w / fraction).filter(|w| (min..=max).contains(w)));
    let mut chosen: Vec<usize> = footprints.iter().map(|&w| choose_level(widths, fraction, w, 0)).collect();
    if let Some(b) = bounce_floor {
        chosen.extend(chosen.clone().into_iter().map(|l| l.max(b).min(widths.len() - 1)));
    }
    // A path floor is a level chosen earlier on the path: the max of two selectable levels is
    // one of them, so the set is closed already.
    for l in chosen {
        sel[l] = true;
    }
    sel
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn level_choice_is_the_coarsest_fine_enough_level_and_monotone() {
        let widths = [1.0, 4.0, 16.0, 64.0];
        assert_eq!(choose_level(&widths, 1.0, 0.5, 0), 0);
        assert_eq!(choose_level(&widths, 1.0, 4.0, 0), 1);
        assert_eq!(choose_level(&widths, 1.0, 20.0, 0), 2);
        assert_eq!(choose_level(&widths, 0.5, 20.0, 0), 1);
        assert_eq!(choose_level(&widths, 1.0, 1e9, 0), 3);
        assert_eq!(choose_level(&widths, 1.0, 0.5, 2), 2);
        // Wider footprints and higher floors never choose a finer level.
        let mut last = 0;
        for i in 0..200 {
            let l = choose_level(&widths, 1.0, i as f64 * 0.5, 0);
            assert!(l >= last);
            last = l;
        }
        assert_eq!(selectable_levels(&widths, 1.0, (0.0, 5.0), None), vec![true, true, false, false]);
        assert_eq!(selectable_levels(&widths, 1.0, (0.0, 5.0), Some(2)), vec![true, true, true, false]);
        assert_eq!(selectable_levels(&widths, 1.0, (0.0, 100.0), None), vec![true; 4]);
        assert_eq!(selectable_levels(&widths, 1.0, (5.0, 17.0), None), vec![false, true, true, false]);
        assert_eq!(selectable_levels(&widths, 1.0, (5.0, 17.0), Some(3)), vec![false, true, true, true]);
    }
}
