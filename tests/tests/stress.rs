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

#[test]
fn regression_aggregated_direct_lobe_at_u_one_minus_epsilon() {
    // The first open AggregatedBcsdf case of the README (u₃ = 1 − ε drew the direct lobe's φ
    // 8.1 widths out, past where its density is evaluated): no failure since the sampler stays
    // inside the evaluated 7 widths.
    let (name, case) = stress::decode("AggregatedBcsdf:3fa49bd13b2e57a5,3ff7825d88c21606,3fa74be0a78155ec,3fbc0ad98c1d9617,3fe21ace0290de0e,403fd5aa164aad60,40783e8c6740c760,4087132b9fd5dfc0,3faf91860750d3a1,3ffd72564321d81e,3fc51eadb962f143,3f847ae147ae147b,3fd563736da37ff4,3ff212c2622a59db,bf99ef4619aacc80,3ffe13fb4031adf7,bfe9aca13b0cf346,3fd8b10e54dadeb3,3fd64cdc73cdcb52,3fe7a27597fd7f8b,3fd06ae000f6fae4,3fefffffffffffff,0000000000000000,3f533a930271cb9d,bed6d550bf8519ff,3ec4ccc942c6cc20,3fe3b61c1f1485fa,bf50624dd2f1a9fc,3fd76176cef67d5d,3fb5f51e7386f18f,3f604b1bf9d884d1,bfc67da4d4a92147,ffe1ccf385ebc8a0,3ff6ec821ed69801,4056923ca677a245,3fdb4706184793f4,3f03cfeb746bef13,3fe3b1ab21985f46,3ff29be389fb4e26,40105ea9d84ac89f,3f0a8e5e60b119cb,3ff0000000000000,3ff68f5cc11f754d,3fdbe1941dda3411,4060d9bbe62eb4a3,c12e848000000000,00000000000007e8,bed773e31f272fec,3f2b3ef6648903b2,3fb8a289851a906e,3f28375041b33599,3ff0d01f48989eb0,3fe5bf7cab75754a,3f84fcb9bce8cacd,3ff0000000000000,4005b682a4893e8a,3fb8cb78d80540a4,40045bda4ad640e9,3f443d8dba4bdbb7,3ff8c1ab61efe924,3ff6c5b38a669976,3fd86435c555b662,3ff286fc8162231e,3ff621c198a4f50d,3fe83b02094d9b5a,3ff18e06b331183f,3ff80ff35dd1a9ef,7ff0000000000000").unwrap();
    let comps = stress::components();
    let comp = comps.iter().find(|c| c.name() == name).unwrap();
    let mut t = stress::Tally::default();
    stress::run_case(comp.as_ref(), &case, &mut t, false);
    assert_eq!((t.evaluations, t.failures()), (1, 0), "{}", stress::table(comp.as_ref(), &t));
}

#[test]
fn regression_ray_segment_flat_disc_cones_have_no_surface() {
    // The first open ray–segment case of the README: a cone 1e-7 long of radius 5e-3 (a flat
    // disc) that the renderer hit at t = 39.08 and the reference missed. Segments shorter than a
    // thousandth of their radius now have no lateral surface on both sides.
    let (name, case) = stress::decode("ray–segment:3fe5375400000000,3fe8497580000000,3fdef8b800000000,3fe5375420000000,3fe8497560000000,3fdef8b7e0000000,3f74658ce0000000,0000000000000000,c02c08e634468a4b,c03a150df64e8e27,4038ce3ab0569201,3fd80b2abd68efb4,3fe5fa3ecabf7948,bfe3e952d81602da").unwrap();
    let comps = stress::components();
    let comp = comps.iter().find(|c| c.name() == name).unwrap();
    let mut t = stress::Tally::default();
    stress::run_case(comp.as_ref(), &case, &mut t, false);
    assert_eq!((t.evaluations, t.failures()), (1, 0), "{}", stress::table(comp.as_ref(), &t));
    // The rule's edge: 0.9e-3 radii long has no surface, 1.1e-3 radii long is hit head-on.
    use renderer::geometry::{Ray, Segment};
    use bcsdf::Vec3;
    let ray = Ray::new(Vec3::new(0.0, 0.0, -1.0), Vec3::new(0.0, 0.0, 1.0));
    let disc = |len: f64| Segment::new(Vec3::new(0.0, 0.0, 0.0), 1.0, Vec3::new(0.0, 0.0, len), 0.0).intersect(&ray, 0.0, f64::INFINITY);
    assert!(disc(0.9e-3).is_none());
    let h = disc(1.1e-3).expect("a cone 1.1e-3 radii long has a surface");
    assert!((h.t - 1.0).abs() < 2e-3, "{}", h.t);
}
