//! The stress command's checks at a small count (the documented run is in the README,
//! "Numerical stability"): zero failures for every component.

use tests::stress;

#[test]
fn every_component_passes_the_stress_checks() {
    // Counts that finish in seconds in the test profile; the expensive components get fewer.
    for comp in stress::components() {
        let n = match comp.name() {
            "FurBcsdf" | "AggregatedBcsdf" => 10_000,
            _ => 50_000,
        };
        let t = stress::run(comp.as_ref(), n, 7, &|_| {});
        assert_eq!(t.evaluations, n);
        assert_eq!(t.failures(), 0, "{}", stress::table(comp.as_ref(), &t));
    }
}

#[test]
fn runs_are_deterministic_and_cases_replay() {
    let comps = stress::components();
    let comp = comps.iter().find(|c| c.name() == "ray–segment").unwrap();
    let a = stress::run(comp.as_ref(), 3000, 3, &|_| {});
    let b = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| stress::run(comp.as_ref(), 3000, 3, &|_| {}));
    assert_eq!(a, b);
    let (name, case) = stress::decode(&stress::encode(comp.name(), &a.worst_case)).unwrap();
    assert_eq!(name, comp.name());
    assert_eq!(case.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), a.worst_case.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
}

#[test]
fn the_checks_detect_failures() {
    // The tally has power: an out-of-range energy and a NaN are counted.
    let mut t = stress::Tally::default();
    let case = [0.0];
    let mut c = stress::Check { tally: &mut t, case: &case, verbose: false };
    c.value("x", f64::NAN);
    c.ensure(stress::Kind::Energy, 1.1 <= 1.0, || "energy".into());
    assert_eq!((t.nan, t.energy, t.failures()), (1, 1, 2));
}
