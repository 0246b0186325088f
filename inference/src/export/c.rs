//! The C99 header: `static const float` tables and one `static inline` function, no allocation,
//! only `<math.h>`'s `expf`, `logf` and `cbrtf`.

use super::clike::{self, Dialect, PREFIX};
use super::network::Network;

const C: Dialect = Dialect {
    format: "furlod-aggregated-mlp-c",
    float_suffix: "f",
    exp: "expf",
    log: "logf",
    cbrt: "cbrtf",
    function: "static inline ",
    parameters: "const float x[FURLOD_MLP_INPUTS], float y[FURLOD_MLP_OUTPUTS]",
    table: |name, len, values| format!("static const float {name}[{len}] = {{\n{values}\n}};\n"),
};

const USAGE: &str = "Usage: #include this header in one or more C99 (or later) files; link with -lm.\n\
    float y[FURLOD_MLP_OUTPUTS]; furlod_mlp_predict(x, y);";

pub(super) fn header(net: &Network) -> String {
    let guard = format!("{}_H", PREFIX.to_ascii_uppercase());
    let mut s = clike::comment(net, &C, USAGE);
    s.push_str(&format!("#ifndef {guard}\n#define {guard}\n\n#include <math.h>\n\n"));
    s.push_str(&clike::macros(net));
    s.push('\n');
    s.push_str(&clike::tables(net, &C));
    s.push_str(&clike::functions(net, &C));
    s.push_str(&format!("\n#endif /* {guard} */\n"));
    s
}
