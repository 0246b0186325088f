//! Property tests (proptest, fixed seed): the kernel's output is finite and valid for any input
//! (finite ones, and NaN, ±∞, subnormals, ±f32::MAX), on every compiled code path, one at a
//! time and in lanes.

use bcsdf::aggregated::domain::check_outputs;
use bcsdf::aggregated::{INPUT_COUNT, OUTPUT_COUNT};
use inference::{Mlp, DEFAULT_MODEL_BYTES, LANES};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn config(cases: u32) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(0x5eed_1401), failure_persistence: None, ..Config::default() }
}

/// Any finite f32, weighted toward the edges: subnormals, ±0, ±1e6, ±f32::MAX, the domain.
fn finite() -> impl Strategy<Value = f32> {
    prop_oneof![
        3 => any::<f32>().prop_filter("finite", |v| v.is_finite()),
        3 => -2.0f32..1000.0,
        1 => Just(f32::MIN_POSITIVE / 4.0),
        1 => Just(-0.0f32),
        1 => Just(1e6f32),
        1 => Just(-1e6f32),
        1 => Just(f32::MAX),
        1 => Just(f32::MIN),
    ]
}

fn anything() -> impl Strategy<Value = f32> {
    prop_oneof![4 => finite(), 1 => Just(f32::NAN), 1 => Just(f32::INFINITY), 1 => Just(f32::NEG_INFINITY)]
}

fn models() -> [Box<Mlp>; 2] {
    let simd = Mlp::from_bytes(DEFAULT_MODEL_BYTES).unwrap();
    let mut portable = Mlp::from_bytes(DEFAULT_MODEL_BYTES).unwrap();
    portable.set_portable(true);
    [simd, portable]
}

fn check(x: &[f32; INPUT_COUNT], y: &[f32; OUTPUT_COUNT], path: &str) -> Result<(), TestCaseError> {
    prop_assert!(y.iter().all(|v| v.is_finite()), "{path}: non-finite output {:?} for input {:?}", y, x);
    let d: [f64; OUTPUT_COUNT] = y.map(f64::from);
    if let Err((k, rule)) = check_outputs(&d) {
        return Err(TestCaseError::fail(format!("{path}: output {k} breaks `{rule}`: {y:?} for input {x:?}")));
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(1000))]

    /// Finite input → finite, valid output, on the SIMD and the portable path.
    #[test]
    fn forward_finite_for_finite_input(v in proptest::collection::vec(finite(), INPUT_COUNT)) {
        let x: [f32; INPUT_COUNT] = v.try_into().unwrap();
        for m in models().iter() {
            check(&x, &m.forward(&x), m.path_name())?;
            prop_assert!(m.forward_raw(&x).iter().all(|v| v.is_finite()));
        }
    }

    /// Even NaN and ±∞ inputs (clamped to the domain) give finite, valid outputs; the lanes
    /// agree with single calls.
    #[test]
    fn forward_finite_for_any_input(xs in proptest::collection::vec(anything(), INPUT_COUNT * LANES)) {
        let lanes: [[f32; INPUT_COUNT]; LANES] = std::array::from_fn(|l| std::array::from_fn(|k| xs[l * INPUT_COUNT + k]));
        for m in models().iter() {
            let out = m.forward_lanes(&lanes);
            for (x, y) in lanes.iter().zip(out.iter()) {
                check(x, y, m.path_name())?;
                let single = m.forward(x);
                for k in 0..OUTPUT_COUNT {
                    let (a, b) = (y[k], single[k]);
                    prop_assert!((a - b).abs() <= 1e-4 * a.abs().max(b.abs()).max(1.0), "lane vs single {k}: {a} vs {b}");
                }
            }
        }
    }
}
