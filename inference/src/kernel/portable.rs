//! Plain-Rust kernels for any CPU: fixed-size loops that LLVM auto-vectorises for the baseline
//! target (accumulators stay in memory). Generic over `FMA`, instantiated with `false`: without
//! hardware FMA, `mul_add` is a library call.

use super::{madd, Input, Inputs, Inputs3, Kernel, Path};
use crate::layers::{FiberPrefix, Layers, FIBER_INPUTS, HP, LANES, OP};
use crate::weights::HIDDEN;
use bcsdf::aggregated::{INPUT_COUNT, OUTPUT_COUNT};

pub(super) const KERNEL: Kernel =
    Kernel { path: Path::Portable, name: "portable", raw, forward, lanes, forward_lanes, forward_lanes3, forward_lanes3_prefixed, prefix };

fn prefix(m: &Layers, x: &Input) -> [f32; HP] {
    m.first_layer_prefix::<false>(x)
}

fn raw(m: &Layers, x: &Input) -> [f32; OP] {
    raw_row::<false>(m, x)
}

fn forward(m: &Layers, x: &Input) -> [f32; OUTPUT_COUNT] {
    m.decode_row::<false>(&raw(m, x))
}

fn lanes(m: &Layers, x: &Inputs) -> [[f32; OP]; LANES] {
    let r = raw_lanes::<LANES, false>(m, x);
    std::array::from_fn(|l| std::array::from_fn(|k| r[k][l]))
}

fn forward_lanes(m: &Layers, x: &Inputs) -> [[f32; OUTPUT_COUNT]; LANES] {
    let r = lanes(m, x);
    std::array::from_fn(|l| m.decode_row::<false>(&r[l]))
}

/// 3 inferences as 4 lanes (one SSE register per accumulator); the padding lane repeats lane 0.
fn lanes3(m: &Layers, x: &Inputs3) -> [[f32; OP]; 3] {
    let r = raw_lanes::<4, false>(m, &[x[0], x[1], x[2], x[0]]);
    std::array::from_fn(|l| std::array::from_fn(|k| r[k][l]))
}

fn forward_lanes3(m: &Layers, x: &Inputs3) -> [[f32; OUTPUT_COUNT]; 3] {
    let r = lanes3(m, x);
    std::array::from_fn(|l| m.decode_row::<false>(&r[l]))
}

/// [`forward_lanes3`] from a prepared fiber: lanes as there, the first layer continued from the
/// prefix after the fiber inputs (same chains, same bits).
fn forward_lanes3_prefixed(m: &Layers, p: &FiberPrefix, x: &Inputs3) -> [[f32; OUTPUT_COUNT]; 3] {
    let r = raw_lanes_from::<4, false, FIBER_INPUTS>(m, &[x[0], x[1], x[2], x[0]], [&p.h[0], &p.h[1], &p.h[2], &p.h[0]]);
    std::array::from_fn(|l| m.decode_row::<false>(&std::array::from_fn(|k| r[k][l])))
}

/// One inference, raw and padded.
#[inline(always)]
fn raw_row<const FMA: bool>(m: &Layers, x: &Input) -> [f32; OP] {
    let z = m.normalise(x);
    let mut h1 = dense::<INPUT_COUNT, HP, 1, FMA>(&z, &m.w1, &m.b1);
    leaky(&mut h1, m.slope);
    let h1: &[f32; HIDDEN] = h1[..HIDDEN].try_into().expect("HP >= HIDDEN");
    let mut h2 = dense::<HIDDEN, HP, 2, FMA>(h1, &m.w2, &m.b2);
    leaky(&mut h2, m.slope);
    let h2: &[f32; HIDDEN] = h2[..HIDDEN].try_into().expect("HP >= HIDDEN");
    dense::<HIDDEN, OP, 4, FMA>(h2, &m.w3, &m.b3)
}

/// `L` inferences stored `[padded output][lane]`. Each lane's arithmetic does not depend on `L`,
/// so every width gives the same bits per lane.
#[inline(always)]
fn raw_lanes<const L: usize, const FMA: bool>(m: &Layers, x: &[Input; L]) -> [[f32; L]; OP] {
    raw_lanes_from::<L, FMA, 0>(m, x, [&m.b1; L])
}

/// [`raw_lanes`] with the first layer's accumulators starting at `init` (per lane) after the
/// inputs `..FROM`, which are not read.
#[inline(always)]
fn raw_lanes_from<const L: usize, const FMA: bool, const FROM: usize>(m: &Layers, x: &[Input; L], init: [&[f32; HP]; L]) -> [[f32; L]; OP] {
    let mut z = [[0f32; L]; INPUT_COUNT];
    for (l, xl) in x.iter().enumerate() {
        let zl = m.normalise_from::<FROM>(xl);
        for k in FROM..INPUT_COUNT {
            z[k][l] = zl[k];
        }
    }
    let mut h1 = dense_lanes_from::<INPUT_COUNT, HP, L, FMA, FROM>(&z, &m.w1, init);
    for row in h1.iter_mut() {
        leaky(row, m.slope);
    }
    let h1: &[[f32; L]; HIDDEN] = h1[..HIDDEN].try_into().expect("HP >= HIDDEN");
    let mut h2 = dense_lanes::<HIDDEN, HP, L, FMA>(h1, &m.w2, &m.b2);
    for row in h2.iter_mut() {
        leaky(row, m.slope);
    }
    let h2: &[[f32; L]; HIDDEN] = h2[..HIDDEN].try_into().expect("HP >= HIDDEN");
    dense_lanes::<HIDDEN, OP, L, FMA>(h2, &m.w3, &m.b3)
}

/// `acc = b + Σ_i x_i W_i` with `P` interleaved partial sums to shorten the dependency chains.
#[inline(always)]
fn dense<const NI: usize, const NO: usize, const P: usize, const FMA: bool>(
    x: &[f32; NI],
    w: &[[f32; NO]; NI],
    b: &[f32; NO],
) -> [f32; NO] {
    let mut acc = [[0f32; NO]; P];
    acc[0] = *b;
    let full = NI / P * P;
    let mut i = 0;
    while i < full {
        for p in 0..P {
            let xi = x[i + p];
            let wi = &w[i + p];
            let a = &mut acc[p];
            for j in 0..NO {
                a[j] = madd::<FMA>(xi, wi[j], a[j]);
            }
        }
        i += P;
    }
    while i < NI {
        let xi = x[i];
        for j in 0..NO {
            acc[0][j] = madd::<FMA>(xi, w[i][j], acc[0][j]);
        }
        i += 1;
    }
    let mut out = acc[0];
    for a in acc.iter().skip(1) {
        for j in 0..NO {
            out[j] += a[j];
        }
    }
    out
}

/// The same layer for `L` inputs stored `[feature][lane]`.
#[inline(always)]
fn dense_lanes<const NI: usize, const NO: usize, const L: usize, const FMA: bool>(
    x: &[[f32; L]; NI],
    w: &[[f32; NO]; NI],
    b: &[f32; NO],
) -> [[f32; L]; NO] {
    dense_lanes_from::<NI, NO, L, FMA, 0>(x, w, [b; L])
}

/// [`dense_lanes`] from per-lane accumulators `init` that already hold the inputs `..FROM`.
#[inline(always)]
fn dense_lanes_from<const NI: usize, const NO: usize, const L: usize, const FMA: bool, const FROM: usize>(
    x: &[[f32; L]; NI],
    w: &[[f32; NO]; NI],
    init: [&[f32; NO]; L],
) -> [[f32; L]; NO] {
    let mut out = [[0f32; L]; NO];
    // Blocks of 8 outputs: 8 independent accumulators of `L` lanes.
    let mut j0 = 0;
    while j0 < NO {
        let mut acc = [[0f32; L]; 8];
        for (jj, a) in acc.iter_mut().enumerate() {
            *a = std::array::from_fn(|l| init[l][j0 + jj]);
        }
        for i in FROM..NI {
            let xi = &x[i];
            for (jj, a) in acc.iter_mut().enumerate() {
                let wij = w[i][j0 + jj];
                for l in 0..L {
                    a[l] = madd::<FMA>(wij, xi[l], a[l]);
                }
            }
        }
        out[j0..j0 + 8].copy_from_slice(&acc);
        j0 += 8;
    }
    out
}

#[inline(always)]
fn leaky<const N: usize>(v: &mut [f32; N], slope: f32) {
    for x in v.iter_mut() {
        *x = x.max(*x * slope);
    }
}
