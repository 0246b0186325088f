//! The exported formats against the kernel: the C header compiled with the system C compiler and
//! run on the parity points, the GLSL shader through `glslangValidator`, the JSON parsed back and
//! evaluated by a plain reference, and the errors of a bad weights file. The C and GLSL tests skip
//! with a message when their tool is absent.
//!
//! Tolerance: 1e-5 relative, the parity check's (`trainer::parity`): `|a − b| / max(|b|, floor)`
//! with floor π/2 for the angles and 1e-30 otherwise. Relative because the log-encoded outputs
//! span 1e-8 … 55 (an absolute bound would be meaningless for the small ones and too tight for
//! the large); the angles against their range because a lobe centre near 0 has no scale of its own.

use bcsdf::aggregated::domain::{input_domain, sample_input};
use bcsdf::aggregated::{INPUT_COUNT, INPUT_NAMES, OUTPUT_COUNT, OUTPUT_NAMES};
use bcsdf::sampling::Rng;
use inference::export::{export, export_file, Format, EXPORT_VERSION, JSON_FORMAT_NAME};
use inference::{default_model, Encoding, InputScale, Mlp, Weights, DEFAULT_MODEL_BYTES, OUTPUT_ENCODING};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const TOLERANCE: f64 = 1e-5;

fn rel_diff(k: usize, a: f64, b: f64) -> f64 {
    let floor = if OUTPUT_ENCODING[k] == Encoding::Angle { std::f64::consts::FRAC_PI_2 } else { 1e-30 };
    (a - b).abs() / b.abs().max(floor)
}

/// The points of `trainer parity` at its defaults (`trainer::parity::inputs(100_000, 7)`: every
/// corner of the domain box, the centre, then `sample_input` draws with seed 7; repeated here
/// because `inference` cannot depend on the trainer), then the clamping edges: each input at
/// NaN, ±∞ and outside its domain.
fn parity_points() -> Vec<[f32; INPUT_COUNT]> {
    let (count, seed) = (100_000, 7);
    let d = input_domain();
    let mut v: Vec<[f32; INPUT_COUNT]> = (0..1usize << INPUT_COUNT)
        .map(|c| std::array::from_fn(|k| if (c >> k) & 1 == 1 { d[k].1 as f32 } else { d[k].0 as f32 }))
        .collect();
    v.push(std::array::from_fn(|k| (0.5 * (d[k].0 + d[k].1)) as f32));
    let mut rng = Rng::new(seed);
    while v.len() < count {
        v.push(sample_input(&mut rng).map(|x| x as f32));
    }
    let centre = v[1 << INPUT_COUNT];
    for k in 0..INPUT_COUNT {
        for e in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, d[k].0 as f32 - 1.0, d[k].1 as f32 * 2.0 + 1.0] {
            let mut x = centre;
            x[k] = e;
            v.push(x);
        }
    }
    v
}

/// The default model, and one with other input scales and another LeakyReLU slope (so that
/// nothing the exporters write can be a constant of the default model), as files read back.
fn models() -> Vec<(&'static str, Weights, Box<Mlp>)> {
    let default = Weights::from_bytes(DEFAULT_MODEL_BYTES).unwrap();
    let mut w = default.clone();
    w.leaky_relu_slope = 0.2;
    w.input_scale[0] = InputScale::CubeRoot; // κ ∈ [0, 0.95]
    w.input_scale[1] = InputScale::Log; // η ∈ [1.4, 1.7]
    w.input_scale[11] = InputScale::Linear; // N
    let note = BTreeMap::from([("note".to_string(), "the default model rescaled, for the export tests".to_string())]);
    let rescaled = Weights::from_bytes(&w.to_bytes(&note).unwrap()).unwrap();
    [("default", default), ("rescaled", rescaled)].into_iter().map(|(n, w)| { let m = Mlp::from_weights(&w); (n, w, m) }).collect()
}

/// A fresh scratch folder for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("furlod-export-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Whether `tool --version` runs.
fn have(tool: &str) -> bool {
    Command::new(tool).arg("--version").output().is_ok_and(|o| o.status.success())
}

fn run(cmd: &mut Command) {
    let out = cmd.output().unwrap_or_else(|e| panic!("cannot run {cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed ({}):\n{}{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Worst difference of `got` against the kernel's `forward`, with the output and input it occurs at.
fn worst_against_kernel(m: &Mlp, xs: &[[f32; INPUT_COUNT]], got: &[[f64; OUTPUT_COUNT]]) -> (f64, usize, usize) {
    let mut worst = (0.0, 0, 0);
    for (n, (x, g)) in xs.iter().zip(got).enumerate() {
        let want = m.forward(x);
        for k in 0..OUTPUT_COUNT {
            let r = rel_diff(k, g[k], want[k] as f64);
            assert!(r.is_finite(), "{}: {} vs kernel {} at {x:?}", OUTPUT_NAMES[k], g[k], want[k]);
            if r > worst.0 {
                worst = (r, k, n);
            }
        }
    }
    worst
}

const DRIVER: &str = r#"#include <stdio.h>
#include "furlod_mlp.h"

void other_unit(const float x[FURLOD_MLP_INPUTS], float y[FURLOD_MLP_OUTPUTS]);

/* Reads records of 13 floats from argv[1], writes records of 15 floats to argv[2]. */
int main(int argc, char **argv)
{
    float x[FURLOD_MLP_INPUTS];
    float y[FURLOD_MLP_OUTPUTS];
    float y2[FURLOD_MLP_OUTPUTS];
    FILE *in;
    FILE *out;
    if (argc != 3 || !(in = fopen(argv[1], "rb")) || !(out = fopen(argv[2], "wb"))) {
        return 2;
    }
    while (fread(x, sizeof x, 1, in) == 1) {
        furlod_mlp_predict(x, y);
        other_unit(x, y2);
        for (int k = 0; k < FURLOD_MLP_OUTPUTS; ++k) {
            if (y[k] != y2[k]) {
                return 3;
            }
        }
        if (fwrite(y, sizeof y, 1, out) != 1) {
            return 4;
        }
    }
    return fclose(out) == 0 && fclose(in) == 0 ? 0 : 5;
}
"#;

/// A second translation unit including the header: `static` tables and functions do not clash.
const OTHER_UNIT: &str = r#"#include "furlod_mlp.h"

void other_unit(const float x[FURLOD_MLP_INPUTS], float y[FURLOD_MLP_OUTPUTS])
{
    furlod_mlp_predict(x, y);
}
"#;

#[test]
fn c_header_compiled_with_the_system_compiler_matches_the_kernel_on_the_parity_points() {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    if !have(&cc) {
        eprintln!("skipping the C header test: no C compiler `{cc}` found (install one, or set CC)");
        return;
    }
    let xs = parity_points();
    for (name, _, m) in models() {
        let dir = scratch(&format!("c-{name}"));
        std::fs::write(dir.join("furlod_mlp.h"), export(&m, Format::C)).unwrap();
        std::fs::write(dir.join("driver.c"), DRIVER).unwrap();
        std::fs::write(dir.join("other.c"), OTHER_UNIT).unwrap();
        let exe = dir.join("driver");
        run(Command::new(&cc)
            .current_dir(&dir)
            .args(["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "driver.c", "other.c", "-o"])
            .arg(&exe)
            .arg("-lm"));
        let bytes: Vec<u8> = xs.iter().flatten().flat_map(|v| v.to_ne_bytes()).collect();
        std::fs::write(dir.join("in.bin"), bytes).unwrap();
        run(Command::new(&exe).arg(dir.join("in.bin")).arg(dir.join("out.bin")));
        let out = std::fs::read(dir.join("out.bin")).unwrap();
        assert_eq!(out.len(), xs.len() * OUTPUT_COUNT * 4, "{name}: the driver wrote a short file");
        let got: Vec<[f64; OUTPUT_COUNT]> = out
            .chunks_exact(OUTPUT_COUNT * 4)
            .map(|r| std::array::from_fn(|k| f32::from_ne_bytes(r[4 * k..4 * k + 4].try_into().unwrap()) as f64))
            .collect();
        let (worst, k, n) = worst_against_kernel(&m, &xs, &got);
        println!(
            "C header ({name} model, {cc}) vs kernel ({}) on {} points: max relative difference {worst:.3e} ({})",
            m.path_name(),
            xs.len(),
            OUTPUT_NAMES[k]
        );
        assert!(worst <= TOLERANCE, "{name}: {} differs by {worst:.3e} at {:?}", OUTPUT_NAMES[k], xs[n]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// A fragment shader that takes the exported text without its `#version` line, with
/// `FURLOD_MLP_NO_MAIN`, and calls the function: the "paste into another shader" use.
fn fragment_user(shader: &str) -> String {
    let body = shader.strip_prefix("#version 450\n").expect("the shader starts with #version 450");
    format!(
        "#version 450\n#define FURLOD_MLP_NO_MAIN\n{body}\nlayout(location = 0) in vec4 params[4];\n\
         layout(location = 0) out vec4 colour;\nvoid main()\n{{\n    float x[FURLOD_MLP_INPUTS];\n    \
         for (int k = 0; k < FURLOD_MLP_INPUTS; ++k) {{\n        x[k] = params[k / 4][k % 4];\n    }}\n    \
         float y[FURLOD_MLP_OUTPUTS];\n    furlod_mlp_predict(x, y);\n    \
         colour = vec4(y[FURLOD_MLP_OUT_U], y[FURLOD_MLP_OUT_A_T], y[FURLOD_MLP_OUT_A_M], y[FURLOD_MLP_OUT_A_B]);\n}}\n"
    )
}

#[test]
fn glsl_shader_passes_glslang_validator() {
    if !have("glslangValidator") {
        eprintln!("skipping the GLSL test: `glslangValidator` not found (Debian/Ubuntu: apt-get install glslang-tools)");
        return;
    }
    for (name, _, m) in models() {
        let dir = scratch(&format!("glsl-{name}"));
        let shader = export(&m, Format::Glsl);
        let comp = dir.join("furlod_mlp.comp");
        std::fs::write(&comp, &shader).unwrap();
        let frag = dir.join("user.frag");
        std::fs::write(&frag, fragment_user(&shader)).unwrap();
        // OpenGL semantics, then SPIR-V for Vulkan, then the function inside a fragment shader.
        run(Command::new("glslangValidator").arg(&comp));
        run(Command::new("glslangValidator").arg("-V").arg(&comp).arg("-o").arg(dir.join("comp.spv")));
        run(Command::new("glslangValidator").arg(&frag));
        run(Command::new("glslangValidator").arg("-V").arg(&frag).arg("-o").arg(dir.join("frag.spv")));
        println!("GLSL ({name} model): glslangValidator accepts the compute shader and the fragment use");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

fn num(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn nums(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().unwrap_or_else(|| panic!("not an array: {v}")).iter().map(num).collect()
}

struct JsonLayer {
    /// `weight[i][j]`: from input `i` to output `j`.
    weight: Vec<Vec<f64>>,
    bias: Vec<f64>,
    leaky_relu_slope: Option<f64>,
}

/// The network read from the JSON document alone, evaluated in f64 from the documented
/// definitions (the normalisation from min, max and scale, not from the stored `mul`/`add`).
struct JsonNet {
    /// `(min, max, scale)`.
    inputs: Vec<(f64, f64, String)>,
    layers: Vec<JsonLayer>,
    /// `(mean, std, clamp, decode, factor)`.
    outputs: Vec<(f64, f64, Vec<f64>, String, f64)>,
}

impl JsonNet {
    fn parse(doc: &serde_json::Value) -> Self {
        let list = |key: &str| doc[key].as_array().unwrap_or_else(|| panic!("`{key}` is not an array")).clone();
        let text = |v: &serde_json::Value| v.as_str().unwrap_or_else(|| panic!("not a string: {v}")).to_string();
        let inputs = list("inputs").iter().map(|i| (num(&i["min"]), num(&i["max"]), text(&i["scale"]))).collect();
        let layers = list("layers")
            .iter()
            .map(|l| {
                let slope = match l["activation"].as_str() {
                    Some("leaky_relu") => Some(num(&l["leaky_relu_slope"])),
                    Some("none") => None,
                    other => panic!("unknown activation {other:?}"),
                };
                JsonLayer {
                    weight: l["weight"].as_array().unwrap().iter().map(nums).collect(),
                    bias: nums(&l["bias"]),
                    leaky_relu_slope: slope,
                }
            })
            .collect();
        let outputs = list("outputs")
            .iter()
            .map(|o| {
                let factor = if o["decode"] == "scale" { num(&o["factor"]) } else { 0.0 };
                (num(&o["mean"]), num(&o["std"]), nums(&o["clamp"]), text(&o["decode"]), factor)
            })
            .collect();
        JsonNet { inputs, layers, outputs }
    }

    fn eval(&self, x: &[f32; INPUT_COUNT]) -> [f64; OUTPUT_COUNT] {
        let mut z: Vec<f64> = Vec::new();
        for (k, (lo, hi, scale)) in self.inputs.iter().enumerate() {
            let s = |v: f64| match scale.as_str() {
                "linear" => v,
                "log" => v.ln(),
                "cube_root" => v.cbrt(),
                other => panic!("unknown scale {other}"),
            };
            let v = x[k] as f64;
            let v = if v > *lo { v } else { *lo }; // NaN to the lower bound
            let v = v.min(*hi);
            z.push(2.0 * (s(v) - s(*lo)) / (s(*hi) - s(*lo)) - 1.0);
        }
        for layer in &self.layers {
            let mut h = layer.bias.clone();
            for (i, row) in layer.weight.iter().enumerate() {
                for (j, wij) in row.iter().enumerate() {
                    h[j] += z[i] * wij;
                }
            }
            if let Some(slope) = layer.leaky_relu_slope {
                h.iter_mut().for_each(|v| *v = if *v < 0.0 { *v * slope } else { *v });
            }
            z = h;
        }
        std::array::from_fn(|k| {
            let (mean, std, clamp, decode, factor) = &self.outputs[k];
            let t = (z[k] * std + mean).clamp(clamp[0], clamp[1]);
            match decode.as_str() {
                "logistic" => 1.0 / (1.0 + (-t).exp()),
                "scale" => t * factor,
                "exp" => t.exp(),
                other => panic!("unknown decode {other}"),
            }
        })
    }
}

#[test]
fn json_round_trips_and_a_plain_reference_on_it_matches_the_kernel() {
    let xs = parity_points();
    for (name, w, m) in models() {
        let text = export(&m, Format::Json);
        let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(doc["format"], JSON_FORMAT_NAME);
        assert_eq!(doc["version"], EXPORT_VERSION);
        assert_eq!(doc["architecture"], "13-50-50-15");
        let names: Vec<&str> = doc["inputs"].as_array().unwrap().iter().map(|i| i["name"].as_str().unwrap()).collect();
        assert_eq!(names, INPUT_NAMES);
        let names: Vec<&str> = doc["outputs"].as_array().unwrap().iter().map(|o| o["name"].as_str().unwrap()).collect();
        assert_eq!(names, OUTPUT_NAMES);
        let meta: BTreeMap<String, String> = serde_json::from_value(doc["metadata"].clone()).unwrap();
        assert_eq!(&meta, m.metadata());

        // Every stored number reads back as the weights file's f32, bit for bit.
        let layers = doc["layers"].as_array().unwrap();
        let expect = [(&w.l1_weight, &w.l1_bias, 13, 50), (&w.l2_weight, &w.l2_bias, 50, 50), (&w.l3_weight, &w.l3_bias, 50, 15)];
        for (l, (wt, b, d_in, d_out)) in layers.iter().zip(expect) {
            assert_eq!((l["d_in"].as_u64(), l["d_out"].as_u64()), (Some(d_in as u64), Some(d_out as u64)));
            let rows = l["weight"].as_array().unwrap();
            assert_eq!(rows.len(), d_in);
            let flat: Vec<f32> = rows.iter().flat_map(nums).map(|v| v as f32).collect();
            assert_eq!(&flat, wt, "{name}: weights");
            assert_eq!(&nums(&l["bias"]).iter().map(|&v| v as f32).collect::<Vec<_>>(), b, "{name}: biases");
        }
        for (k, o) in doc["outputs"].as_array().unwrap().iter().enumerate() {
            assert_eq!(num(&o["mean"]) as f32, w.output_mean[k]);
            assert_eq!(num(&o["std"]) as f32, w.output_std[k]);
            assert_eq!(o["encoding"], OUTPUT_ENCODING[k].name());
        }
        for (k, i) in doc["inputs"].as_array().unwrap().iter().enumerate() {
            assert_eq!((num(&i["min"]) as f32, num(&i["max"]) as f32), (w.input_min[k], w.input_max[k]));
            assert_eq!(i["scale"], w.input_scale[k].name());
        }

        let net = JsonNet::parse(&doc);
        let got: Vec<[f64; OUTPUT_COUNT]> = xs.iter().map(|x| net.eval(x)).collect();
        let (worst, k, n) = worst_against_kernel(&m, &xs, &got);
        println!("JSON ({name} model) in an f64 reference vs kernel ({}): max relative difference {worst:.3e}", m.path_name());
        assert!(worst <= TOLERANCE, "{name}: {} differs by {worst:.3e} at {:?}", OUTPUT_NAMES[k], xs[n]);
    }
}

/// The default model's file with `l2.bias` cut to 49 values.
fn malformed_weights() -> Vec<u8> {
    use safetensors::tensor::TensorView;
    let st = safetensors::SafeTensors::deserialize(DEFAULT_MODEL_BYTES).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(DEFAULT_MODEL_BYTES).unwrap();
    let owned: Vec<(String, Vec<usize>, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(n, t)| {
            if n == "l2.bias" { (n, vec![49], t.data()[..49 * 4].to_vec()) } else { (n, t.shape().to_vec(), t.data().to_vec()) }
        })
        .collect();
    let views: Vec<(String, TensorView<'_>)> = owned
        .iter()
        .map(|(n, s, b)| (n.clone(), TensorView::new(safetensors::Dtype::F32, s.clone(), b).unwrap()))
        .collect();
    safetensors::serialize(views, header.metadata().clone()).unwrap()
}

#[test]
fn bad_inputs_are_refused_with_the_problem_named_and_nothing_written() {
    let dir = scratch("errors");
    let out = dir.join("model.h");
    let bad = dir.join("bad.safetensors");
    std::fs::write(&bad, malformed_weights()).unwrap();
    let e = export_file(Some(&bad), Format::C, &out).unwrap_err();
    assert_eq!(
        e.to_string(),
        format!("cannot export {}: weights file: tensor `l2.bias` has shape [49], expected [50]", bad.display())
    );
    std::fs::write(&bad, &DEFAULT_MODEL_BYTES[..200]).unwrap();
    let e = export_file(Some(&bad), Format::Json, &out).unwrap_err().to_string();
    assert!(e.starts_with(&format!("cannot export {}: weights file: not a safetensors file", bad.display())), "{e}");
    let missing = dir.join("missing.safetensors");
    let e = export_file(Some(&missing), Format::Glsl, &out).unwrap_err().to_string();
    assert!(e.starts_with(&format!("cannot read weights file {}: ", missing.display())), "{e}");
    assert!(!out.exists(), "a failed export left {}", out.display());
    assert_eq!("hlsl".parse::<Format>().unwrap_err().to_string(), "unknown export format `hlsl` (expected c, glsl or json)");

    // And the good path writes exactly `export`'s text.
    for f in Format::ALL {
        let path = dir.join(format!("model.{}", f.extension()));
        let n = export_file(None, f, &path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!((n, text), (export(default_model(), f).len(), export(default_model(), f)));
        assert_eq!(f.name().parse::<Format>().unwrap(), f);
    }
    let _ = std::fs::remove_dir_all(Path::new(&dir));
}
