//! Multiple importance sampling weights.

/// The power heuristic (β = 2) weight of a sample drawn with pdf `a` against pdf `b`; total for
/// zero, huge and non-finite pdfs.
pub(super) fn power_heuristic(a: f64, b: f64) -> f64 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 && (a2 + b2).is_finite() { a2 / (a2 + b2) } else if a > b { 1.0 } else { 0.0 }
}
