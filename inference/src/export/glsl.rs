//! The GLSL 4.50 compute shader: `const float[]` tables and `furlod_mlp_predict`, with a `main`
//! that evaluates one input per invocation from a storage buffer (compiled out by defining
//! `FURLOD_MLP_NO_MAIN`, for pasting the function into another shader).

use super::clike::{self, Dialect};
use super::network::Network;

const GLSL: Dialect = Dialect {
    format: "furlod-aggregated-mlp-glsl",
    float_suffix: "",
    exp: "exp",
    log: "log",
    cbrt: "furlod_mlp_cbrt",
    function: "",
    parameters: "in float x[FURLOD_MLP_INPUTS], out float y[FURLOD_MLP_OUTPUTS]",
    table: |name, len, values| format!("const float {name}[{len}] = float[{len}](\n{values}\n);\n"),
};

const USAGE: &str = "Usage: a compute shader (glslangValidator -S comp, or name it *.comp): invocation i reads\n\
    inputs[13 i .. 13 i + 12] from binding 0 and writes outputs[15 i .. 15 i + 14] to binding 1.\n\
    To call furlod_mlp_predict(x, y) from another shader, take everything but the #version line,\n\
    with FURLOD_MLP_NO_MAIN defined.";

const CBRT: &str = "/* Cube root of v >= 0 (GLSL has none). */
float furlod_mlp_cbrt(float v)
{
    return v > 0.0 ? exp2(log2(v) * (1.0 / 3.0)) : 0.0;
}

";

const MAIN: &str = "#ifndef FURLOD_MLP_NO_MAIN
layout(local_size_x = 64) in;
layout(std430, binding = 0) readonly buffer FurlodMlpInputs { float furlod_mlp_inputs[]; };
layout(std430, binding = 1) writeonly buffer FurlodMlpOutputs { float furlod_mlp_outputs[]; };

void main()
{
    uint n = uint(furlod_mlp_inputs.length()) / uint(FURLOD_MLP_INPUTS);
    uint i = gl_GlobalInvocationID.x;
    if (i >= n) {
        return;
    }
    float x[FURLOD_MLP_INPUTS];
    for (int k = 0; k < FURLOD_MLP_INPUTS; ++k) {
        x[k] = furlod_mlp_inputs[i * uint(FURLOD_MLP_INPUTS) + uint(k)];
    }
    float y[FURLOD_MLP_OUTPUTS];
    furlod_mlp_predict(x, y);
    for (int k = 0; k < FURLOD_MLP_OUTPUTS; ++k) {
        furlod_mlp_outputs[i * uint(FURLOD_MLP_OUTPUTS) + uint(k)] = y[k];
    }
}
#endif
";

pub(super) fn shader(net: &Network) -> String {
    let mut s = String::from("#version 450\n\n");
    s.push_str(&clike::comment(net, &GLSL, USAGE));
    s.push('\n');
    s.push_str(&clike::macros(net));
    s.push('\n');
    s.push_str(&clike::tables(net, &GLSL));
    s.push_str(CBRT);
    s.push_str(&clike::functions(net, &GLSL));
    s.push('\n');
    s.push_str(MAIN);
    s
}
