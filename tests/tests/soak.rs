//! The render soak at a tiny size (the documented run is in the README, "Numerical
//! stability"): every dense built-in with every method renders with no NaN/Inf sample, no
//! inference error and no level decrease.

use tests::soak;

#[test]
fn dense_builtins_soak_clean_with_every_method() {
    let mut rows = Vec::new();
    for scene in soak::SCENES {
        for v in &soak::VARIANTS {
            rows.push(soak::soak_one(scene, v, 16, 1, 5, &|| {}).unwrap());
        }
    }
    let t = soak::table(&rows);
    for r in &rows {
        assert!(r.paths > 0, "{t}");
        assert_eq!(r.failures(), 0, "{t}");
    }
    assert!(rows.iter().any(|r| r.network_calls > 0), "{t}");
}
