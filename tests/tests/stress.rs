//! The stress command's checks at a small count (the documented run is in the README,
//! "Numerical stability"): zero failures for every component.

use tests::stress;

/// Runs one case printed by the stress command (`NAME:HEX,…`): its tally and table.
fn replay(case: &str) -> (stress::Tally, String) {
    let (name, v) = stress::decode(case).unwrap();
    let comps = stress::components();
    let comp = comps.iter().find(|c| c.name() == name).unwrap();
    let mut t = stress::Tally::default();
    stress::run_case(comp.as_ref(), &v, &mut t, false);
    let table = stress::table(comp.as_ref(), &t);
    (t, table)
}

#[test]
fn every_component_passes_the_stress_checks() {
    // Counts that finish in seconds in the test profile; the expensive components get fewer.
    for comp in stress::components() {
        let n = match comp.name() {
            "FurBcsdf" | "AggregatedBcsdf" => 10_000,
            _ => 50_000,
        };
        let t = stress::run(comp.as_ref(), n, 7, 1, &|_| {});
        assert_eq!(t.evaluations, n);
        assert_eq!(t.failures(), 0, "{}", stress::table(comp.as_ref(), &t));
    }
}

#[test]
fn runs_are_deterministic_and_cases_replay() {
    let comps = stress::components();
    let comp = comps.iter().find(|c| c.name() == "ray–segment").unwrap();
    let a = stress::run(comp.as_ref(), 3000, 3, 1, &|_| {});
    let b = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| stress::run(comp.as_ref(), 3000, 3, 1, &|_| {}));
    assert_eq!(a, b);
    let (name, case) = stress::decode(&stress::encode(comp.name(), &a.worst_case)).unwrap();
    assert_eq!(name, comp.name());
    assert_eq!(case.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), a.worst_case.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
}

#[test]
fn blocks_of_cases_share_a_material_and_replay_alone() {
    // `per_material`: the fur components draw one material per block of cases (the way 10⁸
    // cases fit in a run). The same for any thread count; every case replays alone to the
    // same tally as in its block (the cached tables change nothing).
    let comps = stress::components();
    for name in ["FurBcsdf", "AggregatedBcsdf"] {
        let comp = comps.iter().find(|c| c.name() == name).unwrap();
        let a = stress::run(comp.as_ref(), 3000, 5, 500, &|_| {});
        let b = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| stress::run(comp.as_ref(), 3000, 5, 500, &|_| {}));
        assert_eq!(a, b, "{name}");
        assert_eq!(a.failures(), 0, "{}", stress::table(comp.as_ref(), &a));
        let mut alone = stress::Tally::default();
        stress::run_case(comp.as_ref(), &a.worst_case, &mut alone, false);
        assert_eq!(alone.worst.to_bits(), a.worst.to_bits(), "{name}: the worst case replays to its discrepancy");
        // Blocks really share: a run with blocks draws different cases than one without. Seen
        // through the worst case, so only where there is one: the aggregated checks compare
        // exactly (worst 0, no case kept); the block code is the same for both.
        if name == "FurBcsdf" {
            assert!(a.worst > 0.0);
            let c = stress::run(comp.as_ref(), 3000, 5, 1, &|_| {});
            assert_ne!(a.worst_case, c.worst_case, "{name}");
        }
    }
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
    let (t, table) = replay("AggregatedBcsdf:3fa49bd13b2e57a5,3ff7825d88c21606,3fa74be0a78155ec,3fbc0ad98c1d9617,3fe21ace0290de0e,403fd5aa164aad60,40783e8c6740c760,4087132b9fd5dfc0,3faf91860750d3a1,3ffd72564321d81e,3fc51eadb962f143,3f847ae147ae147b,3fd563736da37ff4,3ff212c2622a59db,bf99ef4619aacc80,3ffe13fb4031adf7,bfe9aca13b0cf346,3fd8b10e54dadeb3,3fd64cdc73cdcb52,3fe7a27597fd7f8b,3fd06ae000f6fae4,3fefffffffffffff,0000000000000000,3f533a930271cb9d,bed6d550bf8519ff,3ec4ccc942c6cc20,3fe3b61c1f1485fa,bf50624dd2f1a9fc,3fd76176cef67d5d,3fb5f51e7386f18f,3f604b1bf9d884d1,bfc67da4d4a92147,ffe1ccf385ebc8a0,3ff6ec821ed69801,4056923ca677a245,3fdb4706184793f4,3f03cfeb746bef13,3fe3b1ab21985f46,3ff29be389fb4e26,40105ea9d84ac89f,3f0a8e5e60b119cb,3ff0000000000000,3ff68f5cc11f754d,3fdbe1941dda3411,4060d9bbe62eb4a3,c12e848000000000,00000000000007e8,bed773e31f272fec,3f2b3ef6648903b2,3fb8a289851a906e,3f28375041b33599,3ff0d01f48989eb0,3fe5bf7cab75754a,3f84fcb9bce8cacd,3ff0000000000000,4005b682a4893e8a,3fb8cb78d80540a4,40045bda4ad640e9,3f443d8dba4bdbb7,3ff8c1ab61efe924,3ff6c5b38a669976,3fd86435c555b662,3ff286fc8162231e,3ff621c198a4f50d,3fe83b02094d9b5a,3ff18e06b331183f,3ff80ff35dd1a9ef,7ff0000000000000");
    assert_eq!((t.evaluations, t.failures()), (1, 0), "{table}");
}

#[test]
fn regression_ray_segment_grazing_a_tapered_tip_near_its_apex() {
    // `stress --count 1e8 --cases-per-material 1e5 --seed 1`, ray–segment's first failure (2 of
    // 10⁸): a cone tapering to radius 0, a ray passing 4e-8 m from its apex. The brute force hits
    // it at t = 1.30144e-3 (radius 1.6e-9 there); the quadratic formed from the centre's closest
    // point (offset 6e-3 from the axis) lost the discriminant to cancellation and missed.
    // Near tangency it is now solved again from the ray's closest approach to the axis.
    let (t, table) = replay("ray–segment:3fe39615c0000000,bfeb42c060000000,3fe8dc59c0000000,3fe3af6a40000000,bfea7bde40000000,3fe92a49e0000000,3f41dbc0a0000000,0000000000000000,3fe3aaa504a2dc55,bfea72903c71d811,3fe92c5de5cc9e43,3fdca2e47a1036d8,bfebee06d7cf36be,bfc8f4188dc55dd0");
    assert_eq!((t.evaluations, t.failures()), (1, 0), "{table}");
    use renderer::geometry::{Ray, Segment};
    use bcsdf::Vec3;
    let seg = Segment::new(Vec3::new(0.6120709180831909, -0.8518983721733093, 0.7768982648849487), 0.0005449953605420887, Vec3::new(0.6151629686355591, -0.8276206254959106, 0.7864121794700623), 0.0);
    let ray = Ray::new(Vec3::new(0.6145806398916515, -0.8264847927628144, 0.7866658676402455), Vec3::new(0.4474421684288763, -0.8728059973743354, -0.19494921610269822));
    let hit = seg.intersect(&ray, 0.0, f64::INFINITY).expect("the ray grazes the tip");
    assert!((hit.t - 1.3014402341702202e-3).abs() < 1e-12, "t = {:e}", hit.t);
}

#[test]
fn regression_ray_segment_flat_disc_cones_have_no_surface() {
    // The first open ray–segment case of the README: a cone 1e-7 long of radius 5e-3 (a flat
    // disc) that the renderer hit at t = 39.08 and the reference missed. Segments shorter than a
    // thousandth of their radius now have no lateral surface on both sides.
    let (t, table) = replay("ray–segment:3fe5375400000000,3fe8497580000000,3fdef8b800000000,3fe5375420000000,3fe8497560000000,3fdef8b7e0000000,3f74658ce0000000,0000000000000000,c02c08e634468a4b,c03a150df64e8e27,4038ce3ab0569201,3fd80b2abd68efb4,3fe5fa3ecabf7948,bfe3e952d81602da");
    assert_eq!((t.evaluations, t.failures()), (1, 0), "{table}");
    // The rule's edge: 0.9e-3 radii long has no surface, 1.1e-3 radii long is hit head-on.
    use renderer::geometry::{Ray, Segment};
    use bcsdf::Vec3;
    let ray = Ray::new(Vec3::new(0.0, 0.0, -1.0), Vec3::new(0.0, 0.0, 1.0));
    let disc = |len: f64| Segment::new(Vec3::new(0.0, 0.0, 0.0), 1.0, Vec3::new(0.0, 0.0, len), 0.0).intersect(&ray, 0.0, f64::INFINITY);
    assert!(disc(0.9e-3).is_none());
    let h = disc(1.1e-3).expect("a cone 1.1e-3 radii long has a surface");
    assert!((h.t - 1.0).abs() < 2e-3, "{}", h.t);
}

#[test]
fn regression_fur_sample_pdf_at_the_smallest_roughness() {
    // β_m = 0.02: the sample's pdf and a fresh one at its direction differ by 1.8e-12 relative
    // (θ_i re-derived from the unit vector, a few ulps off, through a lobe of width 0.01): the
    // lobe's conditioning, not a bug, so the check's tolerance follows it (`resample_tol`). The
    // material is the one the stress search first found; its case has been re-found three times as
    // the model changed which lobe its uniforms draw. Since the tilted facets (2026-12-24) its
    // prism (α = −0.5, η = 2.96) traps TT at the old case's θ_o, and no uniform on a 16³ grid
    // drew a narrow lobe there; this case is the worst of `stress --only FurBcsdf --count 200000
    // --cases-per-material 10000 --seed 1`, re-found after R's cone was moved per node
    // (2026-12-24: R's offset is read between φ points, so the fresh evaluation's φ, a few ulps
    // off, moves the lobe too: 1.705e-12).
    let case = "FurBcsdf:3fe01173269a7a7b,4007a7c306732bec,bfe0000000000000,3f947ae147ae147b,3fb55aa7c2a5c8a2,408555b9f2c551c1,3feae761831271c4,401c8bb7ee8555f8,3ff5b4613e09739d,40212b3d7d64600c,3fe29a03753ef1d3,3ff2b9577942f650,3fd8107ab025d6f4,3fd88c10e8d122f9,3fe665a4eb5fe4c0,400f6ec4e5d08cd6,0000000000000000,0000000000000000,3fe4adc73be77860,3fd9b7007b48e694,0000000000000000";
    let (t, table) = replay(case);
    assert_eq!((t.evaluations, t.failures()), (1, 0), "{table}");
    // The discrepancy is real, above the same-code tolerance, and below the lobe's bound.
    assert!(t.worst > stress::fur::SAME_CODE_TOL && t.worst < stress::fur::resample_tol(0.02), "{:e}", t.worst);
}

#[test]
fn regression_fur_sample_at_a_pole_keeps_its_azimuth() {
    // `stress --count 1e8 --cases-per-material 1e5 --seed 1`, FurBcsdf's first failure: the
    // conditioning direction at the pole (sin θ_o = 1), β_n at its minimum; a lobe drew
    // sin θ_i = 1 exactly, the direction (1, 0, 0) lost the azimuth drawn and its pdf was 0.
    let case = "FurBcsdf:3fee666666666666,3ff791fc2503f65c,0000000000000000,3fb310738489ee5d,3f947ae147ae147b,400ac485599e0dcb,4052464ae684cc25,4009c593b85b1f29,3f9172853ef7e87e,4000948da7008b31,0000000000000000,3ff5b0f49def4c94,3ff0000000000000,3fdac258814a952e,3feffffffffffff7,3ff5286c71644cf7,3feba1eb10b0bc17,0000000000000000,3fe11e81da7980dc,3fc173ba368b697c,3fe7e54ca2f4e01e";
    let (t, table) = replay(case);
    assert_eq!((t.evaluations, t.failures()), (1, 0), "{table}");
}

#[test]
fn regression_aggregated_spline_sample_at_the_fold() {
    // `stress --count 1e8 --cases-per-material 1e5 --seed 1` after the fix below, AggregatedBcsdf's
    // first failure (11 of 10⁸): the middle lobe's spline (wild outputs: a zero at φ = 0 next to
    // a subnormal control value) was sampled with u₃ = 1/2, the fold between the two halves, and
    // the drawn φ = 8e-7 had density 0. The half's own uniform is now kept off its tails.
    let (t, table) = replay("AggregatedBcsdf:3fc780b714118daf,4006c27fcb5c2678,bfb09487af05cd00,3fbf296fbb6a52e1,3ff2e1f8e01af27b,40795a4430df5eab,3fd70c7aa4283798,0000000000000000,40c1fcfec147fcb3,4024000000000000,3fefae147ae147ae,3fd38f7f3a6b3d6f,3fd56731373ecfbe,3ff0000000000000,bff0000000000000,400292194305b1f7,3fdcaf92ad1cafe8,40049adfd8a6b75f,3fd45e94f2fecc3a,3fe8d758cbec4266,3fd76ba096eea09e,3fe0000000000000,3ff0000000000000,3fa449e67762299f,3ff921fb54442d18,ffe1ccf385ebc8a0,3fe082804a8ec596,c038eecd5b6d34a2,3fe83d5932f91462,4063048ee30e4918,3fde3e14dff6a4af,3fd5b7e8a4f142d5,3eebca2ae6cafaf9,80000000000007e8,0000000000000000,3fe1d1a22757e344,bf943c774033a0a8,0000000000000000,c12e848000000000,407b7751e19356fb,3fdc6a0729359b19,3ff0000000000000,3fcbb1eb7602c5ba,3ff921fb54442d18,bfc2264d6e0cfc40,3ff37b8a83163e6b,40755939c2087164,4064779ba8603dbd,3eb8678222dfb0d0,bfb680d2cbd4be61,3fe6f4f2b520245c,00000000000007e8,bf50624dd2f1a9fc,3eccd5803547ddb6,3ef5b6859084d9cf,3fec7906f7af0240,3fe4ef0138f11cc9,4001b1dd12594738,3ec643670b67b162,3ff1b6691ea6b5ae,c06ccac4174bcd13,bf50624dd2f1a9fc,bfc1b05913627ba5,3ff376024fe18969,3ff171fcd9442f72,3fd408f2df428b33,3f32da3b34bc4010,401e0b5d5c7a0395");
    assert_eq!((t.evaluations, t.failures()), (1, 0), "{table}");
}

#[test]
fn regression_aggregated_spline_sample_at_u_zero() {
    // `stress --count 1e8 --cases-per-material 1e5 --seed 1`, AggregatedBcsdf's first failure
    // (26 of 10⁸): wild outputs put 1e308 in one control value, so after scaling the top lobe's
    // spline runs 0 … 3e-313 over its first segment; u₃ = 0 chose that segment and the drawn
    // direction had pdf 0. The spline sampler now keeps u off the tails.
    let (t, table) = replay("AggregatedBcsdf:3fe0000000000000,3ff00068db8bac71,3f8d2c694d555bd9,3fc089b07eda46d0,3ff54eba7305251a,3fffe99636c773ec,4007bb609ef6cbe9,3f93c17b5ee3eee4,407fe5c3b03b464c,405666ce4793708b,3fc1833b7afb3f5a,402af4dd55395b96,3fc7151d3b2275d6,406387732f76c8c6,3fdad24e399b81b8,3fe2e1830e31985e,bfee5dfd8e8dc374,40178b984e547e02,3fbc03230bd43400,3fe2c6b875013c39,3fe2e9ee7d5feb1c,0000000000000000,3ff0000000000000,3f002ccaf63cc8f6,401301c917ef4c36,3fc10a8b21259c7c,7fe1ccf385ebc8a0,bf7e350220471760,3fce5d7b69b2b1d4,bff02056708c7094,bfb19d8014638f56,3f02f8d44a460d3f,bfaca78c198522bc,0000000000000000,bfd6d7c16e49770c,3fd8b65869b313d3,3f1a2f322f857a04,bff465041234cdc6,bf9f3c8272ebc598,407f62bc9261c872,3eda356ced0264d3,4050e6f272c76c1c,bf9f07909eab7088,3ff668774974730f,7ff8000000000000,407b42590e634f1d,405e673d736f7f61,40814f0975b3b694,3fca3ad602732cb8,7fe1ccf385ebc8a0,fff0000000000000,3eff2e7c493894b3,bf50624dd2f1a9fc,c12e848000000000,3f031e6127a14533,3ec000af42023971,3f0a6ae54f7fcd36,3f476a5736417f85,3fd60790818fe24d,3ff8dce3a362bb2d,3ff14174d8b2aa1b,fff0000000000000,00000000000007e8,3ff10c59e719825f,3fe5edb7f368875e,3ff0a78d3733c884,3f1884e74be7c345,3fc785189bec30ae");
    assert_eq!((t.evaluations, t.failures()), (1, 0), "{table}");
}
