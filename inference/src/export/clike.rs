//! The source text C and GLSL share: the comment block, the size and index macros, the constant
//! tables and the body of `furlod_mlp_predict`, written once and specialised by a [`Dialect`].
//!
//! The body repeats the kernel's steps in its order (clamp; scale; affine map; each layer as
//! `acc_j += x_i · W[i][j]` over `i`; LeakyReLU; de-standardise; clamp; decode), so the two
//! differ only in rounding: the kernel splits its sums into partial chains and uses a polynomial
//! `exp`.

use super::network::{Dense, Input, Network, Output, ANGLE_FACTOR};
use super::EXPORT_VERSION;
use crate::weights::{Encoding, InputScale, ARCHITECTURE};
use std::fmt::Write;

/// How one language spells what the shared text needs.
pub(super) struct Dialect {
    /// The format's name in the comment block.
    pub format: &'static str,
    /// Suffix of a single-precision literal (`f` in C).
    pub float_suffix: &'static str,
    /// Single-precision `exp` and `ln`.
    pub exp: &'static str,
    pub log: &'static str,
    /// The cube root of a non-negative value.
    pub cbrt: &'static str,
    /// Qualifiers of a function, with a trailing space (`static inline ` in C).
    pub function: &'static str,
    /// `furlod_mlp_predict`'s parameter list.
    pub parameters: &'static str,
    /// Declares a constant `float` table: `(name, length, values)`.
    pub table: fn(&str, usize, &str) -> String,
}

/// Prefix of every name the exported code defines.
pub(super) const PREFIX: &str = "furlod_mlp";

impl Dialect {
    /// A single-precision literal that reads back as exactly `v`: the shortest round-trip digits,
    /// always with a `.` or an exponent (`1.0`, `0.01`, `1e-8`), so never an integer literal.
    pub fn float(&self, v: f32) -> String {
        format!("{v:?}{}", self.float_suffix)
    }
}

/// Text safe inside a `/* */` comment of either language: printable ASCII, other characters as
/// `\u{…}`, no `*/`.
pub(super) fn comment_text(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        if c.is_ascii_graphic() || c == ' ' {
            out.push(c);
        } else {
            let _ = write!(out, "\\u{{{:x}}}", c as u32);
        }
    }
    out.replace("*/", "* /")
}

/// The comment block: what the file is, the model's provenance and the input and output order.
pub(super) fn comment(net: &Network, d: &Dialect, usage: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "/* The furlod aggregated-fur MLP ({ARCHITECTURE}, LeakyReLU slope {}), with its input", net.slope);
    let _ = writeln!(s, " * normalisation and output decoding: `{PREFIX}_predict` maps the 13 raw inputs to the 15");
    let _ = writeln!(s, " * decoded outputs exactly as the Rust kernel `inference::Mlp::forward` does (up to rounding).");
    let _ = writeln!(s, " * Written by `inference::export` ({}, version {EXPORT_VERSION}; docs/formats.md).", d.format);
    for line in usage.lines() {
        let _ = writeln!(s, " * {line}");
    }
    let _ = writeln!(s, " *");
    let _ = writeln!(s, " * Inputs x[k], physical units (angles in radians); each is clamped to [min, max] (NaN to min),");
    let _ = writeln!(s, " * put on its scale, then mapped to [-1, 1]:");
    let _ = writeln!(s, " *   k  name         min            max            scale");
    for (k, i) in net.inputs.iter().enumerate() {
        let _ = writeln!(s, " *  {k:2}  {:<12} {:<14} {:<14} {}", i.name, i.min, i.max, i.scale.name());
    }
    let _ = writeln!(s, " * Outputs y[k], decoded (physical units, angles in radians):");
    let _ = writeln!(s, " *   k  name         encoding  decoded as");
    for (k, o) in net.outputs.iter().enumerate() {
        let how = match o.encoding {
            Encoding::Logit => format!("1 / (1 + exp(-t)), t in [{}, {}]", o.lo, o.hi),
            Encoding::Angle => format!("t * {ANGLE_FACTOR}, t in [{}, {}]", o.lo, o.hi),
            Encoding::Log => format!("exp(t), t in [{}, {}]", o.lo, o.hi),
        };
        let _ = writeln!(s, " *  {k:2}  {:<12} {:<9} {how}", o.name, o.encoding.name());
    }
    let _ = writeln!(s, " *");
    let _ = writeln!(s, " * Provenance (the weights file's metadata):");
    for (key, value) in net.metadata {
        let _ = writeln!(s, " *   {}: {}", comment_text(key), comment_text(value));
    }
    s.push_str(" */\n");
    s
}

/// Upper-case identifier part of a name (`beta_m_ext` → `BETA_M_EXT`).
fn macro_name(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_uppercase() } else { '_' }).collect()
}

/// `#define`s of the sizes and of each input's and output's index (the same in C and GLSL).
pub(super) fn macros(net: &Network) -> String {
    let p = PREFIX.to_ascii_uppercase();
    let mut s = String::new();
    let _ = writeln!(s, "#define {p}_EXPORT_VERSION {EXPORT_VERSION}");
    let _ = writeln!(s, "#define {p}_INPUTS {}", net.inputs.len());
    let _ = writeln!(s, "#define {p}_HIDDEN {}", net.layers[0].d_out);
    let _ = writeln!(s, "#define {p}_OUTPUTS {}", net.outputs.len());
    s.push('\n');
    for (k, i) in net.inputs.iter().enumerate() {
        let _ = writeln!(s, "#define {p}_IN_{} {k}", macro_name(i.name));
    }
    s.push('\n');
    for (k, o) in net.outputs.iter().enumerate() {
        let _ = writeln!(s, "#define {p}_OUT_{} {k}", macro_name(o.name));
    }
    s
}

/// The values of a table, ten to a line, indented.
fn values(d: &Dialect, v: &[f32]) -> String {
    let lines: Vec<String> =
        v.chunks(10).map(|c| format!("    {}", c.iter().map(|&x| d.float(x)).collect::<Vec<_>>().join(", "))).collect();
    lines.join(",\n")
}

/// The constant tables: input bounds and normalisation, the three layers, output de-standardisation.
pub(super) fn tables(net: &Network, d: &Dialect) -> String {
    let mut s = String::new();
    let mut table = |name: &str, comment: &str, v: &[f32]| {
        let _ = writeln!(s, "/* {comment} */");
        s.push_str(&(d.table)(&format!("{PREFIX}_{name}"), v.len(), &values(d, v)));
        s.push('\n');
    };
    let col = |f: fn(&Input) -> f32| net.inputs.iter().map(f).collect::<Vec<f32>>();
    table("input_min", "Domain lower bounds, physical units.", &col(|i| i.min));
    table("input_max", "Domain upper bounds.", &col(|i| i.max));
    table("input_mul", "z = v * input_mul + input_add, with v the clamped input on its scale.", &col(|i| i.mul));
    table("input_add", "See input_mul.", &col(|i| i.add));
    for (n, l) in net.layers.iter().enumerate() {
        let what = |x: &Dense| format!("{} inputs, {} outputs", x.d_in, x.d_out);
        table(
            &format!("w{}", n + 1),
            &format!("Layer {} weights ({}), [d_in][d_out] row-major: w[i * {} + j] from input i to output j.", n + 1, what(l), l.d_out),
            &l.weight,
        );
        table(&format!("b{}", n + 1), &format!("Layer {} biases.", n + 1), &l.bias);
    }
    let outs = |f: fn(&Output) -> f32| net.outputs.iter().map(f).collect::<Vec<f32>>();
    table("output_std", "Encoded output t = r * output_std + output_mean, r the last layer's output.", &outs(|o| o.std));
    table("output_mean", "See output_std.", &outs(|o| o.mean));
    s
}

/// The helpers and `furlod_mlp_predict`.
pub(super) fn functions(net: &Network, d: &Dialect) -> String {
    let (p, up) = (PREFIX, PREFIX.to_ascii_uppercase());
    let f = |v: f32| d.float(v);
    let mut s = String::new();
    let _ = writeln!(s, "/* max(v, lo) then min(., hi), as the kernel: NaN becomes lo. */");
    let _ = writeln!(s, "{}float {p}_clamp(float v, float lo, float hi)", d.function);
    let _ = writeln!(s, "{{\n    v = v > lo ? v : lo;\n    return v < hi ? v : hi;\n}}\n");
    let _ = writeln!(s, "/* y: the decoded outputs for the raw inputs x, in the order of the index macros above. */");
    let _ = writeln!(s, "{}void {p}_predict({})", d.function, d.parameters);
    s.push_str("{\n");
    let _ = writeln!(s, "    float v[{up}_INPUTS];");
    let _ = writeln!(s, "    float h1[{up}_HIDDEN];");
    let _ = writeln!(s, "    float h2[{up}_HIDDEN];");
    let _ = writeln!(s, "    float r[{up}_OUTPUTS];");
    let _ = writeln!(s, "    float t[{up}_OUTPUTS];");
    let _ = writeln!(s, "    /* Clamp to the domain, put each input on its scale, map to [-1, 1]. */");
    let _ = writeln!(s, "    for (int i = 0; i < {up}_INPUTS; ++i) {{");
    let _ = writeln!(s, "        v[i] = {p}_clamp(x[i], {p}_input_min[i], {p}_input_max[i]);");
    s.push_str("    }\n");
    for i in &net.inputs {
        let macro_k = format!("{up}_IN_{}", macro_name(i.name));
        match i.scale {
            InputScale::Linear => {}
            InputScale::Log => {
                let _ = writeln!(s, "    v[{macro_k}] = {}(v[{macro_k}]); /* log scale; min > 0 */", d.log);
            }
            InputScale::CubeRoot => {
                let _ = writeln!(s, "    v[{macro_k}] = {}(v[{macro_k}]); /* cube-root scale; min >= 0 */", d.cbrt);
            }
        }
    }
    let _ = writeln!(s, "    for (int i = 0; i < {up}_INPUTS; ++i) {{");
    let _ = writeln!(s, "        v[i] = v[i] * {p}_input_mul[i] + {p}_input_add[i];");
    s.push_str("    }\n");
    let layer = |s: &mut String, n: usize, x: &str, acc: &str, l: &Dense, n_in: &str, n_out: &str| {
        let _ = writeln!(s, "    /* Layer {n}{}. */", if l.leaky { ", LeakyReLU" } else { "" });
        let _ = writeln!(s, "    for (int j = 0; j < {n_out}; ++j) {{\n        {acc}[j] = {p}_b{n}[j];\n    }}");
        let _ = writeln!(s, "    for (int i = 0; i < {n_in}; ++i) {{");
        let _ = writeln!(s, "        for (int j = 0; j < {n_out}; ++j) {{");
        let _ = writeln!(s, "            {acc}[j] += {x}[i] * {p}_w{n}[i * {n_out} + j];");
        s.push_str("        }\n    }\n");
        if l.leaky {
            let _ = writeln!(s, "    for (int j = 0; j < {n_out}; ++j) {{");
            let _ = writeln!(s, "        {acc}[j] = {acc}[j] < {} ? {acc}[j] * {} : {acc}[j];", f(0.0), f(net.slope));
            s.push_str("    }\n");
        }
    };
    let (ni, nh, no) = (format!("{up}_INPUTS"), format!("{up}_HIDDEN"), format!("{up}_OUTPUTS"));
    layer(&mut s, 1, "v", "h1", &net.layers[0], &ni, &nh);
    layer(&mut s, 2, "h1", "h2", &net.layers[1], &nh, &nh);
    layer(&mut s, 3, "h2", "r", &net.layers[2], &nh, &no);
    let _ = writeln!(s, "    /* De-standardise, clamp to the encoding's range, decode. */");
    let _ = writeln!(s, "    for (int k = 0; k < {no}; ++k) {{");
    let _ = writeln!(s, "        t[k] = r[k] * {p}_output_std[k] + {p}_output_mean[k];");
    s.push_str("    }\n");
    for o in &net.outputs {
        let k = format!("{up}_OUT_{}", macro_name(o.name));
        let t = format!("{p}_clamp(t[{k}], {}, {})", f(o.lo), f(o.hi));
        let value = match o.encoding {
            Encoding::Logit => format!("{} / ({} + {}(-{t}))", f(1.0), f(1.0), d.exp),
            Encoding::Angle => format!("{t} * {}", f(ANGLE_FACTOR)),
            Encoding::Log => format!("{}({t})", d.exp),
        };
        let _ = writeln!(s, "    y[{k}] = {value};");
    }
    s.push_str("}\n");
    s
}
