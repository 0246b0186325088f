use super::*;
use crate::decode::exp_lanes;
use crate::kernel::{Kernel, Path};
use crate::layers::OP;
use bcsdf::aggregated::domain::{check_outputs, input_domain, normalise_inputs, sample_input, INPUT_SCALE};
use bcsdf::aggregated::{INPUT_COUNT, INPUT_NAMES, OUTPUT_COUNT, OUTPUT_NAMES};
use bcsdf::sampling::Rng;
use bcsdf::FiberParams;
use std::collections::BTreeMap;

/// Random weights with the build's domain, deterministic.
pub(crate) fn random_weights(seed: u64) -> Weights {
    let mut rng = Rng::new(seed);
    let mut v = |n: usize, s: f64| -> Vec<f32> { (0..n).map(|_| ((rng.uniform() * 2.0 - 1.0) * s) as f32).collect() };
    let d = input_domain();
    Weights {
        l1_weight: v(INPUT_COUNT * HIDDEN, 0.5),
        l1_bias: v(HIDDEN, 0.1),
        l2_weight: v(HIDDEN * HIDDEN, 0.25),
        l2_bias: v(HIDDEN, 0.1),
        l3_weight: v(HIDDEN * OUTPUT_COUNT, 0.25),
        l3_bias: v(OUTPUT_COUNT, 0.1),
        input_min: d.map(|p| p.0 as f32),
        input_max: d.map(|p| p.1 as f32),
        input_scale: INPUT_SCALE,
        output_mean: std::array::from_fn(|k| if k >= 4 { -2.0 } else { 0.1 }),
        output_std: [1.5; OUTPUT_COUNT],
        leaky_relu_slope: 0.01,
        metadata: BTreeMap::new(),
    }
}

/// The kernel paths this CPU can run.
fn available_paths() -> Vec<Path> {
    [Path::Portable, Path::Avx2, Path::Avx512].into_iter().filter(|&p| Kernel::new(p).is_some()).collect()
}

/// Straightforward f64 reference of the documented forward pass.
fn reference(w: &Weights, x: &[f64; INPUT_COUNT]) -> [f64; OUTPUT_COUNT] {
    let z = normalise_inputs(x);
    let layer = |x: &[f64], wt: &[f32], b: &[f32], no: usize, act: bool| -> Vec<f64> {
        (0..no)
            .map(|j| {
                let s = b[j] as f64 + x.iter().enumerate().map(|(i, &xi)| xi * wt[i * no + j] as f64).sum::<f64>();
                if act && s < 0.0 { s * w.leaky_relu_slope as f64 } else { s }
            })
            .collect()
    };
    let h1 = layer(&z, &w.l1_weight, &w.l1_bias, HIDDEN, true);
    let h2 = layer(&h1, &w.l2_weight, &w.l2_bias, HIDDEN, true);
    let r = layer(&h2, &w.l3_weight, &w.l3_bias, OUTPUT_COUNT, false);
    std::array::from_fn(|k| {
        let t = r[k] * w.output_std[k] as f64 + w.output_mean[k] as f64;
        match OUTPUT_ENCODING[k] {
            Encoding::Logit => 1.0 / (1.0 + (-t.clamp(-15.0, 15.0)).exp()),
            Encoding::Angle => t.clamp(-1.0, 1.0) * std::f64::consts::FRAC_PI_2,
            Encoding::Log => t.clamp(1e-8f64.ln(), 4.0).exp(),
        }
    })
}

fn rel(a: f64, b: f64, k: usize) -> f64 {
    let floor = if OUTPUT_ENCODING[k] == Encoding::Angle { std::f64::consts::FRAC_PI_2 } else { 1e-30 };
    (a - b).abs() / b.abs().max(floor)
}

#[test]
fn kernel_matches_the_f64_reference_on_both_paths() {
    let w = random_weights(11);
    let mut m = Mlp::from_weights(&w);
    let mut rng = Rng::new(5);
    for path in available_paths() {
        m.kernel = Kernel::new(path).unwrap();
        let portable = path;
        let mut worst = 0f64;
        for _ in 0..2000 {
            let x = sample_input(&mut rng);
            let xf = x.map(|v| v as f32);
            let got = m.forward(&xf);
            let want = reference(&w, &xf.map(|v| v as f64));
            for k in 0..OUTPUT_COUNT {
                worst = worst.max(rel(got[k] as f64, want[k], k));
            }
        }
        assert!(worst < 1e-5, "{portable:?}: worst relative difference {worst}");
    }
}

#[test]
fn lanes_and_batch_match_single() {
    let w = random_weights(3);
    let mut m = Mlp::from_weights(&w);
    let mut rng = Rng::new(9);
    let xs: Vec<[f32; INPUT_COUNT]> = (0..21).map(|_| sample_input(&mut rng).map(|v| v as f32)).collect();
    for portable in available_paths() {
        m.kernel = Kernel::new(portable).unwrap();
        let mut out = vec![[0f32; OUTPUT_COUNT]; xs.len()];
        m.forward_batch(&xs, &mut out).unwrap();
        for (x, o) in xs.iter().zip(&out) {
            let want = reference(&w, &x.map(|v| v as f64));
            for k in 0..OUTPUT_COUNT {
                assert!(rel(o[k] as f64, want[k], k) < 1e-5, "{portable:?} {}: {} vs {}", OUTPUT_NAMES[k], o[k], want[k]);
            }
        }
    }
}

#[test]
fn outputs_are_finite_and_valid_for_any_input() {
    let m = Mlp::from_weights(&random_weights(4));
    let specials = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1e30, -1e30, 0.0, -0.0, f32::MIN_POSITIVE];
    let mut rng = Rng::new(1);
    for s in specials {
        for k in 0..INPUT_COUNT {
            let mut x = sample_input(&mut rng).map(|v| v as f32);
            x[k] = s;
            let o = m.forward(&x);
            check_outputs(&o.map(|v| v as f64)).unwrap_or_else(|(j, rule)| {
                panic!("input {k} = {s}: output {} = {} ({rule})", OUTPUT_NAMES[j], o[j])
            });
        }
    }
    // Extreme weights drive every output into its clamp and must still decode to valid values.
    let mut w = random_weights(4);
    w.l3_bias = [1e6; OUTPUT_COUNT].to_vec();
    let o = Mlp::from_weights(&w).forward(&[0.5; INPUT_COUNT]);
    check_outputs(&o.map(|v| v as f64)).unwrap();
    w.l3_bias = [-1e6; OUTPUT_COUNT].to_vec();
    let o = Mlp::from_weights(&w).forward(&[0.5; INPUT_COUNT]);
    check_outputs(&o.map(|v| v as f64)).unwrap();
}

#[test]
fn out_of_domain_inputs_are_clamped() {
    let m = Mlp::from_weights(&random_weights(6));
    let d = input_domain();
    let mut rng = Rng::new(2);
    let x = sample_input(&mut rng).map(|v| v as f32);
    for k in 0..INPUT_COUNT {
        let (mut lo, mut hi) = (x, x);
        lo[k] = d[k].0 as f32;
        hi[k] = d[k].1 as f32;
        let (mut below, mut above) = (x, x);
        below[k] = d[k].0 as f32 - 5.0;
        above[k] = d[k].1 as f32 + 500.0;
        assert_eq!(m.forward(&below), m.forward(&lo), "{}", INPUT_NAMES[k]);
        assert_eq!(m.forward(&above), m.forward(&hi), "{}", INPUT_NAMES[k]);
    }
}

#[test]
fn predict_rejects_nan_with_the_input_name() {
    let m = Mlp::from_weights(&random_weights(7));
    let mut short = vec![[0f32; OUTPUT_COUNT]; 2];
    assert_eq!(
        m.forward_batch(&[[0.5; INPUT_COUNT]; 3], &mut short).unwrap_err().to_string(),
        "forward_batch: 3 inputs but 2 output slots"
    );
    let mut x = sample_input(&mut Rng::new(3));
    x[12] = f64::NAN;
    assert_eq!(m.predict(&x).unwrap_err().to_string(), "network input `theta_i` is NaN, which is not a finite number");
    let fiber = FiberParams::preset("red-fox").unwrap();
    let e = m.predict_rgb(&fiber, 0.3, f64::INFINITY, 0.2).unwrap_err();
    assert_eq!(e.to_string(), "network input `n_fibers` is inf, which is not a finite number");
    let e = m.predict_params(&fiber, 0.3, 50.0, 0.2, f64::NAN).unwrap_err();
    assert_eq!(e.to_string(), "direct transmission a_d is NaN, which is not a finite number");
    let p = m.predict_params(&fiber, 0.3, 50.0, 0.2, 0.1).unwrap();
    let rgb = m.predict_rgb(&fiber, 0.3, 50.0, 0.2).unwrap();
    assert_eq!(p.outputs, rgb);
    assert_eq!((p.rho, p.n_fibers, p.a_d), (0.3, 50.0, 0.1));
    for (c, o) in rgb.iter().enumerate() {
        let mut x = [0f64; INPUT_COUNT];
        x[..10].copy_from_slice(&fiber.to_array(c));
        x[10] = 0.3;
        x[11] = 50.0;
        x[12] = 0.2;
        let single = m.predict(&x).unwrap().to_array();
        for (k, (a, b)) in o.to_array().iter().zip(single.iter()).enumerate() {
            assert!(rel(*a, *b, k) < 1e-5, "channel {c} {}: {a} vs {b}", OUTPUT_NAMES[k]);
        }
    }
}

#[test]
fn weights_round_trip_and_errors_name_the_problem() {
    let w = random_weights(8);
    let mut extra = BTreeMap::new();
    extra.insert("note".to_string(), "test".to_string());
    let bytes = w.to_bytes(&extra).unwrap();
    let r = Weights::from_bytes(&bytes).unwrap();
    assert_eq!(r.l2_weight, w.l2_weight);
    assert_eq!(r.output_std, w.output_std);
    assert_eq!(r.input_scale, w.input_scale);
    assert_eq!(r.metadata["note"], "test");
    assert_eq!(r.metadata["format"], weights::FORMAT_NAME);

    // Rewrites the file with one tensor or metadata entry changed.
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, h) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta = h.metadata().clone().unwrap();
    let edit = |skip: &str,
                add: Option<(&str, safetensors::Dtype, Vec<usize>, Vec<u8>)>,
                meta_edit: &dyn Fn(&mut std::collections::HashMap<String, String>)| {
        let mut owned: Vec<(String, safetensors::Dtype, Vec<usize>, Vec<u8>)> = st
            .tensors()
            .into_iter()
            .filter(|(n, _)| n != skip)
            .map(|(n, t)| (n, t.dtype(), t.shape().to_vec(), t.data().to_vec()))
            .collect();
        if let Some((n, d, s, b)) = add {
            owned.push((n.to_string(), d, s, b));
        }
        let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = owned
            .iter()
            .map(|(n, d, s, b)| (n.clone(), safetensors::tensor::TensorView::new(*d, s.clone(), b).unwrap()))
            .collect();
        let mut m = meta.clone();
        meta_edit(&mut m);
        Weights::from_bytes(&safetensors::serialize(views, Some(m)).unwrap()).unwrap_err().to_string()
    };
    let none = |_: &mut std::collections::HashMap<String, String>| {};
    assert_eq!(edit("l2.bias", None, &none), "weights file: tensor `l2.bias` is missing");
    assert_eq!(
        edit("l2.bias", Some(("l2.bias", safetensors::Dtype::F32, vec![49], vec![0; 49 * 4])), &none),
        "weights file: tensor `l2.bias` has shape [49], expected [50]"
    );
    assert_eq!(
        edit("l2.bias", Some(("l2.bias", safetensors::Dtype::F64, vec![50], vec![0; 50 * 8])), &none),
        "weights file: tensor `l2.bias` has dtype F64, expected F32"
    );
    let mut nan = vec![0u8; 50 * 4];
    nan[12..16].copy_from_slice(&f32::NAN.to_le_bytes());
    assert_eq!(
        edit("l2.bias", Some(("l2.bias", safetensors::Dtype::F32, vec![50], nan)), &none),
        "weights file: tensor `l2.bias` element 3 is NaN, which is not finite"
    );
    assert_eq!(
        edit("", Some(("l4.weight", safetensors::Dtype::F32, vec![1], vec![0; 4])), &none),
        "weights file: unexpected tensor `l4.weight`"
    );
    assert_eq!(
        edit("", None, &|m| {
            m.insert("version".into(), "4".into());
        }),
        "weights file: metadata `version` is `4`, expected `3`"
    );
    // A version-1 file (boolean `norm.input_log`) is refused with what to do about it, before its
    // tensor set is looked at.
    let scale_bytes = st.tensor("norm.input_scale").unwrap().data().to_vec();
    assert_eq!(
        edit("norm.input_scale", Some(("norm.input_log", safetensors::Dtype::F32, vec![13], scale_bytes)), &|m| {
            m.insert("version".into(), "1".into());
        }),
        "weights file: format version 1 is no longer supported (this build reads version 3; its `norm.input_scale` \
         replaces `norm.input_log`); retrain the model with the current trainer (trainer/README.md)"
    );
    // A version-2 file has today's layout but learned the previous fiber model.
    assert_eq!(
        edit("", None, &|m| {
            m.insert("version".into(), "2".into());
        }),
        "weights file: format version 2 is no longer supported (this build reads version 3; version 2 models learned \
         bundles of the fiber model before its escape factor (medulla tables version 1)); retrain the model with the current trainer (trainer/README.md)"
    );
    let scales = |k: usize, v: f32| {
        let mut c: Vec<f32> = w.input_scale.iter().map(|s| s.code()).collect();
        c[k] = v;
        let b: Vec<u8> = c.iter().flat_map(|x| x.to_le_bytes()).collect();
        edit("norm.input_scale", Some(("norm.input_scale", safetensors::Dtype::F32, vec![13], b)), &none)
    };
    assert_eq!(
        scales(7, 3.0),
        "weights file: input `sigma_ms`: norm.input_scale is 3, expected 0 (linear), 1 (log) or 2 (cube root)"
    );
    assert_eq!(
        scales(0, 0.5),
        "weights file: input `kappa`: norm.input_scale is 0.5, expected 0 (linear), 1 (log) or 2 (cube root)"
    );
    // κ's domain starts at 0: fine on a cube-root scale, not on a log scale.
    let mut cube = w.clone();
    cube.input_scale[0] = InputScale::CubeRoot;
    assert_eq!(Weights::from_bytes(&cube.to_bytes(&BTreeMap::new()).unwrap()).unwrap().input_scale, cube.input_scale);
    let mut log0 = w.clone();
    log0.input_scale[0] = InputScale::Log;
    assert_eq!(
        log0.to_bytes(&BTreeMap::new()).unwrap_err().to_string(),
        "weights file: input `kappa` is on a log scale but norm.input_min is 0 (must be > 0)"
    );
    let mut neg = w.clone();
    neg.input_scale[2] = InputScale::CubeRoot;
    neg.input_min[2] = -0.1;
    assert_eq!(
        neg.to_bytes(&BTreeMap::new()).unwrap_err().to_string(),
        "weights file: input `alpha` is on a cube-root scale but norm.input_min is -0.1 (must be ≥ 0)"
    );
    assert_eq!(
        edit("", None, &|m| {
            m.remove("leaky_relu_slope");
        }),
        "weights file: metadata key `leaky_relu_slope` is missing"
    );
    assert_eq!(
        edit("", None, &|m| {
            m.insert("leaky_relu_slope".into(), "NaN".into());
        }),
        "weights file: metadata `leaky_relu_slope` is `NaN`, expected a number in [0, 1)"
    );
    let mut zero_std = w.clone();
    zero_std.output_std[4] = 0.0;
    assert_eq!(
        zero_std.to_bytes(&BTreeMap::new()).unwrap_err().to_string(),
        "weights file: output `beta_t`: norm.output_std is 0 (must be > 0)"
    );
    assert!(Weights::from_bytes(b"garbage").unwrap_err().to_string().starts_with("weights file: not a safetensors file"));
    let e = Mlp::load(std::path::Path::new("/nonexistent/model.safetensors")).unwrap_err();
    assert!(e.to_string().starts_with("cannot read weights file /nonexistent/model.safetensors"), "{e}");
}

#[test]
fn embedded_default_model_loads_and_is_usable() {
    let m = default_model();
    let mut rng = Rng::new(12);
    for _ in 0..200 {
        let x = sample_input(&mut rng);
        let o = m.predict(&x).unwrap().to_array();
        check_outputs(&o).unwrap();
    }
    assert!(m.metadata().contains_key("note"));
    assert_eq!(MULTIPLY_ADDS, 3900);
}

#[test]
fn vector_exp_and_decoding_match_the_scalar_reference() {
    let mut worst = 0f64;
    for i in 0..=20000 {
        let x = -20.0 + 40.0 * i as f32 / 20000.0;
        for e in [exp_lanes::<false>(&[x; OP])[0] as f64, exp_lanes::<true>(&[x; OP])[0] as f64] {
            worst = worst.max((e - (x as f64).exp()).abs() / (x as f64).exp());
        }
    }
    assert!(worst < 3e-7, "exp_lanes relative error {worst}");
    let m = Mlp::from_weights(&random_weights(21));
    let mut rng = Rng::new(8);
    for _ in 0..2000 {
        let r: [f32; OP] = std::array::from_fn(|_| (rng.uniform() * 40.0 - 20.0) as f32);
        for got in [m.layers.decode_row::<false>(&r), m.layers.decode_row::<true>(&r)] {
            for k in 0..OUTPUT_COUNT {
                let want = decode_value(k, r[k] * m.layers.out_std[k] + m.layers.out_mean[k]) as f64;
                assert!(rel(got[k] as f64, want, k) < 1e-6, "{}: {} vs {want}", OUTPUT_NAMES[k], got[k]);
            }
        }
    }
}

#[test]
fn kernel_normalisation_matches_the_reference_on_every_scale() {
    // Dense in the low-absorption end, where the cube root is steepest (and σ = 0 exactly).
    let m = Mlp::from_weights(&random_weights(31));
    let d = input_domain();
    let mut rng = Rng::new(4);
    let mut worst = 0f64;
    for i in 0..5000 {
        let mut x = sample_input(&mut rng);
        let t = i as f64 / 4999.0;
        for k in [5, 6, 7] {
            x[k] = d[k].1 * t.powi(6);
        }
        let xf = x.map(|v| v as f32);
        let zk = m.layers.normalise(&xf);
        let zr = normalise_inputs(&xf.map(|v| v as f64));
        for k in 0..INPUT_COUNT {
            assert!(zk[k].is_finite() && zk[k].abs() <= 1.0 + 1e-6, "{}: {}", INPUT_NAMES[k], zk[k]);
            worst = worst.max((zk[k] as f64 - zr[k]).abs());
        }
    }
    assert!(worst < 1e-6, "kernel vs f64 normalisation: {worst}");
    let zero = m.layers.normalise(&d.map(|p| p.0 as f32));
    assert!(zero.iter().all(|&z| (z + 1.0).abs() < 1e-6), "{zero:?}");
}

/// What `predict_rgb` computed before its 3-lane path: the channels in lanes 0–2 of one
/// [`LANES`]-wide pass, the other lanes repeating channel 0.
fn rgb_via_8_lanes(m: &Mlp, x: &[[f32; INPUT_COUNT]; 3]) -> [[f32; OUTPUT_COUNT]; 3] {
    let lanes: [[f32; INPUT_COUNT]; LANES] = std::array::from_fn(|l| if l < 3 { x[l] } else { x[0] });
    let out = m.forward_lanes(&lanes);
    [out[0], out[1], out[2]]
}

#[test]
fn rgb_lanes_are_bit_identical_to_the_8_lane_pass_on_every_path() {
    let d = input_domain();
    let mut rng = Rng::new(17);
    let mut inputs: Vec<[[f32; INPUT_COUNT]; 3]> = Vec::new();
    // Random in-domain triples, with independent lanes and with lanes differing only in σ_c,a.
    for _ in 0..3000 {
        inputs.push(std::array::from_fn(|_| sample_input(&mut rng).map(|v| v as f32)));
        let base = sample_input(&mut rng).map(|v| v as f32);
        inputs.push(std::array::from_fn(|c| {
            let mut x = base;
            x[5] = (rng.uniform() * d[5].1) as f32 * (c as f32 + 1.0) / 3.0;
            x
        }));
    }
    // Edges: each input at its bounds, outside them, and at non-finite values (clamped).
    let edges = |k: usize| [d[k].0 as f32, d[k].1 as f32, d[k].0 as f32 - 1.0, d[k].1 as f32 * 2.0 + 1.0, 0.0, f32::NAN];
    for k in 0..INPUT_COUNT {
        let e = edges(k);
        for v in e {
            let base = sample_input(&mut rng).map(|v| v as f32);
            inputs.push(std::array::from_fn(|c| {
                let mut x = base;
                x[k] = if c == 1 { v } else { e[(c * 2) % e.len()] };
                x
            }));
        }
    }
    inputs.push([d.map(|p| p.0 as f32), d.map(|p| p.1 as f32), [f32::INFINITY; INPUT_COUNT]]);
    // Every preset's three channels over a (ρ, N, θ_i) grid, as the renderer calls it.
    for name in bcsdf::params::PRESET_NAMES {
        let fiber = FiberParams::preset(name).unwrap();
        for rho in [d[10].0, 0.1, 0.35, d[10].1] {
            for n in [d[11].0, 5.0, 40.0, d[11].1] {
                for theta in [d[12].0, -0.5, 0.0, 0.7, d[12].1] {
                    inputs.push(std::array::from_fn(|c| {
                        let mut x = [0f64; INPUT_COUNT];
                        x[..10].copy_from_slice(&fiber.to_array(c));
                        x[10] = rho;
                        x[11] = n;
                        x[12] = theta;
                        x.map(|v| v as f32)
                    }));
                }
            }
        }
    }
    let models = [Mlp::from_weights(&random_weights(41)), Mlp::from_bytes(DEFAULT_MODEL_BYTES).unwrap()];
    for mut m in models {
        for path in available_paths() {
            m.kernel = Kernel::new(path).unwrap();
            for x in &inputs {
                let got = m.kernel.forward_lanes3(&m.layers, x);
                let want = rgb_via_8_lanes(&m, x);
                for c in 0..3 {
                    for k in 0..OUTPUT_COUNT {
                        assert_eq!(
                            got[c][k].to_bits(),
                            want[c][k].to_bits(),
                            "{path:?} channel {c} {}: {} vs {} for {:?}",
                            OUTPUT_NAMES[k],
                            got[c][k],
                            want[c][k],
                            x[c]
                        );
                    }
                }
            }
        }
    }
    // And through the public call, on the default model's detected path.
    let m = default_model();
    for name in bcsdf::params::PRESET_NAMES {
        let fiber = FiberParams::preset(name).unwrap();
        let got = m.predict_rgb(&fiber, 0.3, 50.0, 0.2).unwrap();
        let x: [[f32; INPUT_COUNT]; 3] = std::array::from_fn(|c| {
            let mut x = [0f64; INPUT_COUNT];
            x[..10].copy_from_slice(&fiber.to_array(c));
            x[10..].copy_from_slice(&[0.3, 50.0, 0.2]);
            x.map(|v| v as f32)
        });
        let want = rgb_via_8_lanes(m, &x);
        for c in 0..3 {
            assert_eq!(got[c], to_outputs(&want[c]), "{name} channel {c}");
        }
    }
}

#[test]
fn prepared_fibers_give_the_bits_of_predict_rgb_on_every_path() {
    let d = input_domain();
    let mut rng = Rng::new(23);
    // Random fibers over the whole valid range (in and out of the training domain: clamped alike)
    // and the presets, each at random and edge (ρ, N, θ_i).
    let mut fibers: Vec<FiberParams> = bcsdf::params::PRESET_NAMES.iter().map(|n| FiberParams::preset(n).unwrap()).collect();
    for _ in 0..200 {
        let x = sample_input(&mut rng);
        let mut a: [f64; 10] = std::array::from_fn(|k| x[k]);
        a[5] *= 3.0 * rng.uniform();
        let f = FiberParams::from_array(a).unwrap();
        fibers.push(FiberParams { sigma_ca: bcsdf::Rgb::new(a[5], 0.5 * a[5], 2.0 * a[5] + 9e3 * rng.uniform().powi(8)), ..f });
    }
    let edges = |k: usize| [d[k].0, d[k].1, d[k].0 - 1.0, d[k].1 * 2.0 + 1.0, 0.0];
    let models = [Mlp::from_weights(&random_weights(43)), Mlp::from_bytes(DEFAULT_MODEL_BYTES).unwrap()];
    for mut m in models {
        for path in available_paths() {
            m.kernel = Kernel::new(path).unwrap();
            for f in &fibers {
                let p = m.prepare_fiber(f).unwrap();
                let mut points: Vec<[f64; 3]> = (0..8).map(|_| {
                    let x = sample_input(&mut rng);
                    [x[10], x[11], x[12]]
                }).collect();
                for (i, k) in (10..13).enumerate() {
                    for e in edges(k) {
                        let mut q = [0.3, 20.0, 0.1];
                        q[i] = e;
                        points.push(q);
                    }
                }
                for [rho, n, theta] in points {
                    let want = m.predict_rgb(f, rho, n, theta).unwrap();
                    let got = m.predict_rgb_prepared(&p, rho, n, theta).unwrap();
                    for c in 0..3 {
                        for (k, (a, b)) in got[c].to_array().iter().zip(want[c].to_array()).enumerate() {
                            assert_eq!(a.to_bits(), b.to_bits(), "{path:?} channel {c} {}: {a} vs {b} at ρ {rho}, N {n}, θ {theta}, {f:?}", OUTPUT_NAMES[k]);
                        }
                    }
                }
            }
        }
    }
    let m = default_model();
    let p = m.prepare_fiber(&FiberParams::preset("red-fox").unwrap()).unwrap();
    assert_eq!(m.predict_rgb_prepared(&p, f64::NAN, 8.0, 0.0).unwrap_err().to_string(), "network input `rho` is NaN, which is not a finite number");
    assert_eq!(
        m.predict_rgb_prepared(&p, 0.2, 8.0, f64::INFINITY).unwrap_err().to_string(),
        "network input `theta_i` is inf, which is not a finite number"
    );
}
