//! Explicit AVX2+FMA kernels: the accumulators live in registers (the auto-vectorised portable
//! code keeps them in memory), 8 outputs per `__m256`. The AVX-512 variants use 512-bit vectors,
//! 16 outputs per `__m512` (a hidden layer's 56 outputs in four, the last loaded and stored
//! masked), with the same chains in the same order as the 256-bit code they replaced, so they
//! give its bits: a fused multiply-add rounds each element alike at any width (test below). Every
//! function here either has `target_feature` or is inlined into one that has.

use super::{Kernel, Path};
use crate::layers::{FiberPrefix, Layers, FIBER_INPUTS, HP, LANES, OP};
use crate::weights::HIDDEN;
use bcsdf::aggregated::{INPUT_COUNT, OUTPUT_COUNT};
use std::arch::is_x86_feature_detected as has;
use std::arch::x86_64::*;

/// AVX2+FMA: 16 ymm registers.
pub(super) const AVX2: Kernel =
    Kernel { path: Path::Avx2, name: "avx2+fma", raw, forward, lanes, forward_lanes, forward_lanes3, forward_lanes3_prefixed, prefix };

/// AVX2+FMA instructions with AVX-512VL's 32 ymm registers.
pub(super) const AVX512: Kernel = Kernel {
    path: Path::Avx512,
    name: "avx2+fma+avx512vl",
    raw: raw512,
    forward: forward512,
    lanes: lanes512,
    forward_lanes: forward_lanes512,
    forward_lanes3: forward_lanes3_512,
    forward_lanes3_prefixed: forward_lanes3_prefixed_512,
    prefix,
};

/// A prepared fiber's first-layer prefix with hardware FMA (both FMA paths sum it alike).
#[target_feature(enable = "avx2,fma")]
fn prefix(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; HP] {
    m.first_layer_prefix::<true>(x)
}

/// The features [`AVX2`]'s functions are compiled for.
pub(super) fn has_avx2() -> bool {
    has!("avx2") && has!("fma")
}

/// The features [`AVX512`]'s functions are compiled for.
pub(super) fn has_avx512() -> bool {
    has_avx2() && has!("avx512f") && has!("avx512vl")
}

/// Loads 8 floats at `p[at..at + 8]`.
#[inline(always)]
fn ld(p: &[f32], at: usize) -> __m256 {
    assert!(at + 8 <= p.len());
    // SAFETY: bounds checked above; `loadu` has no alignment requirement. Only reached from
    // functions compiled with AVX2 enabled.
    unsafe { _mm256_loadu_ps(p.as_ptr().add(at)) }
}

#[inline(always)]
fn st(p: &mut [f32], at: usize, v: __m256) {
    assert!(at + 8 <= p.len());
    // SAFETY: as in `ld`.
    unsafe { _mm256_storeu_ps(p.as_mut_ptr().add(at), v) }
}

/// One inference; see [`Mlp::forward_raw`](crate::Mlp::forward_raw). `P` interleaved partial sums
/// in layers 1 and 2 (2 needs 14 accumulators: only with AVX-512VL's 32 registers).
#[inline(always)]
fn raw_body<const P: usize>(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
    // SAFETY: only inlined into functions compiled with AVX2+FMA (checked at load time).
    unsafe { raw_body_inner::<P>(m, x) }
}

#[inline(always)]
unsafe fn raw_body_inner<const P: usize>(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
    unsafe {
        let z = m.normalise(x);
        let slope = _mm256_set1_ps(m.slope);

        // Layer 1: 7 accumulators (56 outputs), one broadcast per input.
        let mut h = [0f32; HP];
        dense_p::<INPUT_COUNT, INPUT_COUNT, P>(&z, &m.w1, &m.b1, slope, &mut h);

        // Layer 2: the same, 50 inputs.
        let h1 = h;
        dense_p::<HIDDEN, HP, P>(&h1, &m.w2, &m.b2, slope, &mut h);

        // Layer 3: 16 outputs = 2 registers, 4 interleaved partial sums to shorten the chains.
        let mut c = [[_mm256_setzero_ps(); 2]; 4];
        c[0] = [ld(&m.b3, 0), ld(&m.b3, 8)];
        let full = HIDDEN / 4 * 4;
        for i0 in (0..full).step_by(4) {
            for (p, cp) in c.iter_mut().enumerate() {
                let xb = _mm256_set1_ps(h[i0 + p]);
                cp[0] = _mm256_fmadd_ps(xb, ld(&m.w3[i0 + p], 0), cp[0]);
                cp[1] = _mm256_fmadd_ps(xb, ld(&m.w3[i0 + p], 8), cp[1]);
            }
        }
        for i in full..HIDDEN {
            let xb = _mm256_set1_ps(h[i]);
            c[0][0] = _mm256_fmadd_ps(xb, ld(&m.w3[i], 0), c[0][0]);
            c[0][1] = _mm256_fmadd_ps(xb, ld(&m.w3[i], 8), c[0][1]);
        }
        let mut out = [0f32; OP];
        for r in 0..2 {
            let s = _mm256_add_ps(_mm256_add_ps(c[0][r], c[1][r]), _mm256_add_ps(c[2][r], c[3][r]));
            st(&mut out, 8 * r, s);
        }
        out
    }
}

/// A hidden layer (56 padded outputs = 7 registers) with `P` interleaved partial sums, then
/// LeakyReLU, stored to `out`.
#[inline(always)]
unsafe fn dense_p<const NI: usize, const XW: usize, const P: usize>(
    x: &[f32; XW],
    w: &[[f32; HP]; NI],
    b: &[f32; HP],
    slope: __m256,
    out: &mut [f32; HP],
) {
    unsafe {
        let mut a = [[_mm256_setzero_ps(); 7]; P];
        for j in 0..7 {
            a[0][j] = ld(b, 8 * j);
        }
        let full = NI / P * P;
        let mut i = 0;
        while i < full {
            for (p, ap) in a.iter_mut().enumerate() {
                let xb = _mm256_set1_ps(x[i + p]);
                for (j, aj) in ap.iter_mut().enumerate() {
                    *aj = _mm256_fmadd_ps(xb, ld(&w[i + p], 8 * j), *aj);
                }
            }
            i += P;
        }
        while i < NI {
            let xb = _mm256_set1_ps(x[i]);
            for (j, aj) in a[0].iter_mut().enumerate() {
                *aj = _mm256_fmadd_ps(xb, ld(&w[i], 8 * j), *aj);
            }
            i += 1;
        }
        for j in 0..7 {
            let mut v = a[0][j];
            for ap in a.iter().skip(1) {
                v = _mm256_add_ps(v, ap[j]);
            }
            st(out, 8 * j, _mm256_max_ps(v, _mm256_mul_ps(v, slope)));
        }
    }
}

/// AVX2+FMA: one chain per accumulator (16 registers).
#[target_feature(enable = "avx2,fma")]
fn raw(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
    raw_body::<1>(m, x)
}

/// AVX-512: two chains per accumulator, as [`raw`] has one (the 512-bit registers hold them).
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn raw512(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
    // SAFETY: AVX-512F is enabled for this function.
    unsafe { z::raw_body::<2>(m, x) }
}

/// Decoded single inference (decoding vectorised with AVX2 too).
#[target_feature(enable = "avx2,fma")]
fn forward(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
    m.decode_row::<true>(&raw_body::<1>(m, x))
}

#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn forward512(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
    // SAFETY: AVX-512F is enabled for this function.
    m.decode_row::<true>(&unsafe { z::raw_body::<2>(m, x) })
}

/// `L` inferences interleaved: each weight row is read once and used for all `L` inputs, and
/// the `L × 7` accumulators are independent chains (no latency stall). `L = 2` fits AVX2's 16
/// registers, `L = 4` AVX-512VL's 32. A lane's arithmetic does not depend on `L` or on the other
/// lanes, so any grouping gives the same bits per lane.
#[inline(always)]
unsafe fn raw_multi<const L: usize>(m: &Layers, x: &[[f32; INPUT_COUNT]]) -> [[f32; OP]; L] {
    // SAFETY: the caller's target features.
    unsafe { raw_multi_from::<L, 0>(m, x, [&m.b1; L]) }
}

/// [`raw_multi`] with the first layer's accumulators starting at `init` (per lane) after the
/// inputs `..FROM`, which are not read (a prepared fiber: same chains, same bits).
#[inline(always)]
unsafe fn raw_multi_from<const L: usize, const FROM: usize>(m: &Layers, x: &[[f32; INPUT_COUNT]], init: [&[f32; HP]; L]) -> [[f32; OP]; L] {
    unsafe {
        let slope = _mm256_set1_ps(m.slope);
        let mut z = [[0f32; INPUT_COUNT]; L];
        for l in 0..L {
            z[l] = m.normalise_from::<FROM>(&x[l]);
        }
        let mut h1 = [[0f32; HP]; L];
        hidden_multi::<INPUT_COUNT, INPUT_COUNT, L, FROM>(&z, &m.w1, init, slope, &mut h1);
        let mut h = [[0f32; HP]; L];
        hidden_multi::<HIDDEN, HP, L, 0>(&h1, &m.w2, [&m.b2; L], slope, &mut h);
        let mut c = [[_mm256_setzero_ps(); 2]; L];
        for cl in c.iter_mut() {
            *cl = [ld(&m.b3, 0), ld(&m.b3, 8)];
        }
        for i in 0..HIDDEN {
            let w0 = ld(&m.w3[i], 0);
            let w1 = ld(&m.w3[i], 8);
            for (l, cl) in c.iter_mut().enumerate() {
                let xb = _mm256_set1_ps(h[l][i]);
                cl[0] = _mm256_fmadd_ps(xb, w0, cl[0]);
                cl[1] = _mm256_fmadd_ps(xb, w1, cl[1]);
            }
        }
        let mut out = [[0f32; OP]; L];
        for l in 0..L {
            st(&mut out[l], 0, c[l][0]);
            st(&mut out[l], 8, c[l][1]);
        }
        out
    }
}

#[inline(always)]
unsafe fn hidden_multi<const NI: usize, const XW: usize, const L: usize, const FROM: usize>(
    x: &[[f32; XW]; L],
    w: &[[f32; HP]; NI],
    init: [&[f32; HP]; L],
    slope: __m256,
    out: &mut [[f32; HP]; L],
) {
    unsafe {
        let mut a = [[_mm256_setzero_ps(); 7]; L];
        for (al, il) in a.iter_mut().zip(init) {
            for (j, aj) in al.iter_mut().enumerate() {
                *aj = ld(il, 8 * j);
            }
        }
        for i in FROM..NI {
            for (l, al) in a.iter_mut().enumerate() {
                let xb = _mm256_set1_ps(x[l][i]);
                for (j, aj) in al.iter_mut().enumerate() {
                    *aj = _mm256_fmadd_ps(xb, ld(&w[i], 8 * j), *aj);
                }
            }
        }
        for (l, al) in a.iter().enumerate() {
            for (j, aj) in al.iter().enumerate() {
                st(&mut out[l], 8 * j, _mm256_max_ps(*aj, _mm256_mul_ps(*aj, slope)));
            }
        }
    }
}

/// [`LANES`] raw inferences, `[lane][output]`, in groups of 2 (AVX2).
#[target_feature(enable = "avx2,fma")]
fn lanes(m: &Layers, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OP]; LANES] {
    let mut out = [[0f32; OP]; LANES];
    for g in 0..LANES / 2 {
        // SAFETY: AVX2+FMA are enabled for this function.
        let r = unsafe { raw_multi::<2>(m, &x[2 * g..2 * g + 2]) };
        out[2 * g..2 * g + 2].copy_from_slice(&r);
    }
    out
}

/// The same in groups of 4 (512-bit registers: 16 accumulators).
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn lanes512(m: &Layers, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OP]; LANES] {
    let mut out = [[0f32; OP]; LANES];
    for g in 0..LANES / 4 {
        // SAFETY: AVX-512F is enabled for this function.
        let r = unsafe { z::raw_multi_from::<4, 0>(m, &x[4 * g..4 * g + 4], [&m.b1; 4]) };
        out[4 * g..4 * g + 4].copy_from_slice(&r);
    }
    out
}

#[target_feature(enable = "avx2,fma")]
fn forward_lanes(m: &Layers, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OUTPUT_COUNT]; LANES] {
    let r = lanes(m, x);
    let mut out = [[0f32; OUTPUT_COUNT]; LANES];
    for l in 0..LANES {
        out[l] = m.decode_row::<true>(&r[l]);
    }
    out
}

#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn forward_lanes512(m: &Layers, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OUTPUT_COUNT]; LANES] {
    let r = lanes512(m, x);
    let mut out = [[0f32; OUTPUT_COUNT]; LANES];
    for l in 0..LANES {
        out[l] = m.decode_row::<true>(&r[l]);
    }
    out
}

/// 3 raw inferences as a group of 2 and a single one: 2 + 1 lanes cost less than 2 + 2, and the
/// single one's 7 chains are still nearly enough to hide the FMA latency.
#[target_feature(enable = "avx2,fma")]
fn lanes3(m: &Layers, x: &[[f32; INPUT_COUNT]; 3]) -> [[f32; OP]; 3] {
    // SAFETY: AVX2+FMA are enabled for this function.
    let (a, b) = unsafe { (raw_multi::<2>(m, &x[..2]), raw_multi::<1>(m, &x[2..])) };
    [a[0], a[1], b[0]]
}

/// 3 raw inferences in one group (12 accumulators of 512 bits).
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn lanes3_512(m: &Layers, x: &[[f32; INPUT_COUNT]; 3]) -> [[f32; OP]; 3] {
    // SAFETY: AVX-512F is enabled for this function.
    unsafe { z::raw_multi_from::<3, 0>(m, x, [&m.b1; 3]) }
}

#[target_feature(enable = "avx2,fma")]
fn forward_lanes3(m: &Layers, x: &[[f32; INPUT_COUNT]; 3]) -> [[f32; OUTPUT_COUNT]; 3] {
    let r = lanes3(m, x);
    [m.decode_row::<true>(&r[0]), m.decode_row::<true>(&r[1]), m.decode_row::<true>(&r[2])]
}

#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn forward_lanes3_512(m: &Layers, x: &[[f32; INPUT_COUNT]; 3]) -> [[f32; OUTPUT_COUNT]; 3] {
    let r = lanes3_512(m, x);
    [m.decode_row::<true>(&r[0]), m.decode_row::<true>(&r[1]), m.decode_row::<true>(&r[2])]
}

/// [`forward_lanes3`] from a prepared fiber (the same 2 + 1 grouping).
#[target_feature(enable = "avx2,fma")]
fn forward_lanes3_prefixed(m: &Layers, p: &FiberPrefix, x: &[[f32; INPUT_COUNT]; 3]) -> [[f32; OUTPUT_COUNT]; 3] {
    // SAFETY: AVX2+FMA are enabled for this function.
    let (a, b) = unsafe {
        (raw_multi_from::<2, FIBER_INPUTS>(m, &x[..2], [&p.h[0], &p.h[1]]), raw_multi_from::<1, FIBER_INPUTS>(m, &x[2..], [&p.h[2]]))
    };
    [m.decode_row::<true>(&a[0]), m.decode_row::<true>(&a[1]), m.decode_row::<true>(&b[0])]
}

/// [`forward_lanes3_512`] from a prepared fiber (one group of 3).
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn forward_lanes3_prefixed_512(m: &Layers, p: &FiberPrefix, x: &[[f32; INPUT_COUNT]; 3]) -> [[f32; OUTPUT_COUNT]; 3] {
    // SAFETY: AVX-512F is enabled for this function.
    let r = unsafe { z::raw_multi_from::<3, FIBER_INPUTS>(m, x, [&p.h[0], &p.h[1], &p.h[2]]) };
    [m.decode_row::<true>(&r[0]), m.decode_row::<true>(&r[1]), m.decode_row::<true>(&r[2])]
}

/// The 512-bit kernels: [`raw_body`], [`raw_multi_from`] and their layers with 16 outputs per
/// register. Callers enable AVX-512F.
mod z {
    use super::*;

    /// The 16 floats of `row` from `16 j` (j < 3), or its last 8 with the upper lanes zero
    /// (j = 3): a masked load reads nothing beyond the row.
    #[inline(always)]
    unsafe fn ld_hidden(row: &[f32; HP], j: usize) -> __m512 {
        // SAFETY: 16 j + 16 ≤ 48 + 8 = HP for j < 3; the masked load reads elements 48..56 only.
        unsafe { if j < 3 { _mm512_loadu_ps(row.as_ptr().add(16 * j)) } else { _mm512_maskz_loadu_ps(0x00ff, row.as_ptr().add(48)) } }
    }

    #[inline(always)]
    unsafe fn st_hidden(row: &mut [f32; HP], j: usize, v: __m512) {
        // SAFETY: as in `ld_hidden`.
        unsafe {
            if j < 3 {
                _mm512_storeu_ps(row.as_mut_ptr().add(16 * j), v)
            } else {
                _mm512_mask_storeu_ps(row.as_mut_ptr().add(48), 0x00ff, v)
            }
        }
    }

    #[inline(always)]
    unsafe fn leaky(v: __m512, slope: __m512) -> __m512 {
        unsafe { _mm512_max_ps(v, _mm512_mul_ps(v, slope)) }
    }

    /// [`super::raw_body`] in 512-bit registers (the same `P` partial sums in the same order).
    #[inline(always)]
    pub(super) unsafe fn raw_body<const P: usize>(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
        unsafe {
            let zin = m.normalise(x);
            let slope = _mm512_set1_ps(m.slope);
            let mut h = [0f32; HP];
            dense_p::<INPUT_COUNT, INPUT_COUNT, P>(&zin, &m.w1, &m.b1, slope, &mut h);
            let h1 = h;
            dense_p::<HIDDEN, HP, P>(&h1, &m.w2, &m.b2, slope, &mut h);
            let mut c = [_mm512_setzero_ps(); 4];
            c[0] = _mm512_loadu_ps(m.b3.as_ptr());
            let full = HIDDEN / 4 * 4;
            for i0 in (0..full).step_by(4) {
                for (p, cp) in c.iter_mut().enumerate() {
                    *cp = _mm512_fmadd_ps(_mm512_set1_ps(h[i0 + p]), _mm512_loadu_ps(m.w3[i0 + p].as_ptr()), *cp);
                }
            }
            for i in full..HIDDEN {
                c[0] = _mm512_fmadd_ps(_mm512_set1_ps(h[i]), _mm512_loadu_ps(m.w3[i].as_ptr()), c[0]);
            }
            let mut out = [0f32; OP];
            _mm512_storeu_ps(out.as_mut_ptr(), _mm512_add_ps(_mm512_add_ps(c[0], c[1]), _mm512_add_ps(c[2], c[3])));
            out
        }
    }

    /// [`super::dense_p`] in 512-bit registers.
    #[inline(always)]
    unsafe fn dense_p<const NI: usize, const XW: usize, const P: usize>(x: &[f32; XW], w: &[[f32; HP]; NI], b: &[f32; HP], slope: __m512, out: &mut [f32; HP]) {
        unsafe {
            let mut a = [[_mm512_setzero_ps(); 4]; P];
            for j in 0..4 {
                a[0][j] = ld_hidden(b, j);
            }
            let full = NI / P * P;
            let mut i = 0;
            while i < full {
                for (p, ap) in a.iter_mut().enumerate() {
                    let xb = _mm512_set1_ps(x[i + p]);
                    for (j, aj) in ap.iter_mut().enumerate() {
                        *aj = _mm512_fmadd_ps(xb, ld_hidden(&w[i + p], j), *aj);
                    }
                }
                i += P;
            }
            while i < NI {
                let xb = _mm512_set1_ps(x[i]);
                for (j, aj) in a[0].iter_mut().enumerate() {
                    *aj = _mm512_fmadd_ps(xb, ld_hidden(&w[i], j), *aj);
                }
                i += 1;
            }
            for j in 0..4 {
                let mut v = a[0][j];
                for ap in a.iter().skip(1) {
                    v = _mm512_add_ps(v, ap[j]);
                }
                st_hidden(out, j, leaky(v, slope));
            }
        }
    }

    /// [`super::raw_multi_from`] in 512-bit registers.
    #[inline(always)]
    pub(super) unsafe fn raw_multi_from<const L: usize, const FROM: usize>(m: &Layers, x: &[[f32; INPUT_COUNT]], init: [&[f32; HP]; L]) -> [[f32; OP]; L] {
        unsafe {
            let slope = _mm512_set1_ps(m.slope);
            let mut zin = [[0f32; INPUT_COUNT]; L];
            for l in 0..L {
                zin[l] = m.normalise_from::<FROM>(&x[l]);
            }
            let mut h1 = [[0f32; HP]; L];
            hidden_multi::<INPUT_COUNT, INPUT_COUNT, L, FROM>(&zin, &m.w1, init, slope, &mut h1);
            let mut h = [[0f32; HP]; L];
            hidden_multi::<HIDDEN, HP, L, 0>(&h1, &m.w2, [&m.b2; L], slope, &mut h);
            let mut c = [_mm512_loadu_ps(m.b3.as_ptr()); L];
            for i in 0..HIDDEN {
                let w = _mm512_loadu_ps(m.w3[i].as_ptr());
                for (l, cl) in c.iter_mut().enumerate() {
                    *cl = _mm512_fmadd_ps(_mm512_set1_ps(h[l][i]), w, *cl);
                }
            }
            let mut out = [[0f32; OP]; L];
            for l in 0..L {
                _mm512_storeu_ps(out[l].as_mut_ptr(), c[l]);
            }
            out
        }
    }

    /// [`super::hidden_multi`] in 512-bit registers.
    #[inline(always)]
    unsafe fn hidden_multi<const NI: usize, const XW: usize, const L: usize, const FROM: usize>(
        x: &[[f32; XW]; L],
        w: &[[f32; HP]; NI],
        init: [&[f32; HP]; L],
        slope: __m512,
        out: &mut [[f32; HP]; L],
    ) {
        unsafe {
            let mut a = [[_mm512_setzero_ps(); 4]; L];
            for (al, il) in a.iter_mut().zip(init) {
                for (j, aj) in al.iter_mut().enumerate() {
                    *aj = ld_hidden(il, j);
                }
            }
            for i in FROM..NI {
                for (l, al) in a.iter_mut().enumerate() {
                    let xb = _mm512_set1_ps(x[l][i]);
                    for (j, aj) in al.iter_mut().enumerate() {
                        *aj = _mm512_fmadd_ps(xb, ld_hidden(&w[i], j), *aj);
                    }
                }
            }
            for (l, al) in a.iter().enumerate() {
                for (j, aj) in al.iter().enumerate() {
                    st_hidden(&mut out[l], j, leaky(*aj, slope));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bcsdf::aggregated::domain::sample_input;
    use bcsdf::sampling::Rng;

    type Pair<T> = [T; 2];

    /// The 256-bit and the 512-bit code on the same inputs: single (two partial sums), four lanes,
    /// three lanes from a prepared fiber.
    #[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
    fn both(m: &Layers, x: &[[f32; INPUT_COUNT]; 4], prefix: [&[f32; HP]; 3]) -> (Pair<[f32; OP]>, Pair<[[f32; OP]; 4]>, Pair<[[f32; OP]; 3]>) {
        // SAFETY: the features are enabled for this function.
        unsafe {
            (
                [raw_body::<2>(m, &x[0]), z::raw_body::<2>(m, &x[0])],
                [raw_multi::<4>(m, x), z::raw_multi_from::<4, 0>(m, x, [&m.b1; 4])],
                [raw_multi_from::<3, FIBER_INPUTS>(m, &x[..3], prefix), z::raw_multi_from::<3, FIBER_INPUTS>(m, &x[..3], prefix)],
            )
        }
    }

    #[test]
    fn the_512_bit_kernels_give_the_bits_of_the_256_bit_chains() {
        if !has_avx512() {
            eprintln!("skipped: this CPU has no AVX-512");
            return;
        }
        let m = Layers::from_weights(&crate::tests::random_weights(17));
        let mut rng = Rng::new(3);
        let bits = |v: &[f32; OP]| v.map(f32::to_bits);
        for case in 0..2000 {
            let mut x: [[f32; INPUT_COUNT]; 4] = std::array::from_fn(|_| sample_input(&mut rng).map(|v| v as f32));
            if case % 10 == 0 {
                // Edges: out of the domain, zero, huge.
                x[0][case / 10 % INPUT_COUNT] = [1e30, -1e30, 0.0, f32::MIN_POSITIVE][case / 10 % 4];
            }
            let p: [[f32; HP]; 3] = std::array::from_fn(|l| m.first_layer_prefix::<true>(&x[l]));
            // SAFETY: AVX-512 was checked above.
            let (single, four, three) = unsafe { both(&m, &x, [&p[0], &p[1], &p[2]]) };
            assert_eq!(bits(&single[0]), bits(&single[1]), "case {case}: single");
            for l in 0..4 {
                assert_eq!(bits(&four[0][l]), bits(&four[1][l]), "case {case}: lane {l} of 4");
            }
            for l in 0..3 {
                assert_eq!(bits(&three[0][l]), bits(&three[1][l]), "case {case}: lane {l} of 3, prepared");
            }
        }
    }
}
