//! Explicit SIMD kernels: the accumulators live in registers (the auto-vectorised portable code
//! keeps them in memory). One set of kernels, written over a register type ([`Reg`]): `__m256`
//! for AVX2+FMA (8 outputs a register, a hidden layer's 56 in seven) and `__m512` for AVX-512
//! (16 outputs a register, 56 in four, the last loaded and stored masked). A lane's chains are the
//! same at either width, and a fused multiply-add rounds each element alike, so the widths give
//! the same bits for the same chains (test below). Every function here either has
//! `target_feature` or is inlined into one that has.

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

/// A SIMD register of f32 that the kernels are written over. In the kernels, `R` and `RO` are how
/// many registers a hidden row ([`HP`] floats) and an output row ([`OP`]) take.
trait Reg: Copy {
    unsafe fn zero() -> Self;
    unsafe fn splat(x: f32) -> Self;
    /// a · b + c, fused.
    unsafe fn fmadd(a: Self, b: Self, c: Self) -> Self;
    unsafe fn add(a: Self, b: Self) -> Self;
    /// LeakyReLU: max(v, v · slope).
    unsafe fn leaky(v: Self, slope: Self) -> Self;
    /// Register `j` of a padded row; lanes past the row's end read as 0.
    unsafe fn load<const N: usize>(row: &[f32; N], j: usize) -> Self;
    /// Stores register `j` of a row (the lanes within the row).
    unsafe fn store<const N: usize>(row: &mut [f32; N], j: usize, v: Self);
}

impl Reg for __m256 {
    #[inline(always)]
    unsafe fn zero() -> Self {
        unsafe { _mm256_setzero_ps() }
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> Self {
        unsafe { _mm256_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn fmadd(a: Self, b: Self, c: Self) -> Self {
        unsafe { _mm256_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn add(a: Self, b: Self) -> Self {
        unsafe { _mm256_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn leaky(v: Self, slope: Self) -> Self {
        unsafe { _mm256_max_ps(v, _mm256_mul_ps(v, slope)) }
    }
    #[inline(always)]
    unsafe fn load<const N: usize>(row: &[f32; N], j: usize) -> Self {
        assert!(8 * j + 8 <= N);
        // SAFETY: bounds checked above; `loadu` has no alignment requirement.
        unsafe { _mm256_loadu_ps(row.as_ptr().add(8 * j)) }
    }
    #[inline(always)]
    unsafe fn store<const N: usize>(row: &mut [f32; N], j: usize, v: Self) {
        assert!(8 * j + 8 <= N);
        // SAFETY: as in `load`.
        unsafe { _mm256_storeu_ps(row.as_mut_ptr().add(8 * j), v) }
    }
}

impl Reg for __m512 {
    #[inline(always)]
    unsafe fn zero() -> Self {
        unsafe { _mm512_setzero_ps() }
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> Self {
        unsafe { _mm512_set1_ps(x) }
    }
    #[inline(always)]
    unsafe fn fmadd(a: Self, b: Self, c: Self) -> Self {
        unsafe { _mm512_fmadd_ps(a, b, c) }
    }
    #[inline(always)]
    unsafe fn add(a: Self, b: Self) -> Self {
        unsafe { _mm512_add_ps(a, b) }
    }
    #[inline(always)]
    unsafe fn leaky(v: Self, slope: Self) -> Self {
        unsafe { _mm512_max_ps(v, _mm512_mul_ps(v, slope)) }
    }
    #[inline(always)]
    unsafe fn load<const N: usize>(row: &[f32; N], j: usize) -> Self {
        let at = 16 * j;
        assert!(at < N);
        // SAFETY: a full load within the row, or a masked one that reads only its last N − at
        // elements (masked-out lanes are not accessed).
        unsafe {
            if at + 16 <= N {
                _mm512_loadu_ps(row.as_ptr().add(at))
            } else {
                _mm512_maskz_loadu_ps(((1u32 << (N - at)) - 1) as u16, row.as_ptr().add(at))
            }
        }
    }
    #[inline(always)]
    unsafe fn store<const N: usize>(row: &mut [f32; N], j: usize, v: Self) {
        let at = 16 * j;
        assert!(at < N);
        // SAFETY: as in `load`.
        unsafe {
            if at + 16 <= N {
                _mm512_storeu_ps(row.as_mut_ptr().add(at), v)
            } else {
                _mm512_mask_storeu_ps(row.as_mut_ptr().add(at), ((1u32 << (N - at)) - 1) as u16, v)
            }
        }
    }
}

/// One inference; see [`Mlp::forward_raw`](crate::Mlp::forward_raw). `P` interleaved partial sums
/// in layers 1 and 2 (`R × P` accumulators must fit the registers: P = 2 only with AVX-512's 32),
/// four in layer 3.
#[inline(always)]
unsafe fn raw_body<V: Reg, const R: usize, const RO: usize, const P: usize>(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
    unsafe {
        let z = m.normalise(x);
        let slope = V::splat(m.slope);
        let mut h = [0f32; HP];
        dense_p::<V, R, INPUT_COUNT, INPUT_COUNT, P>(&z, &m.w1, &m.b1, slope, &mut h);
        let h1 = h;
        dense_p::<V, R, HIDDEN, HP, P>(&h1, &m.w2, &m.b2, slope, &mut h);
        let mut c = [[V::zero(); RO]; 4];
        for (j, cj) in c[0].iter_mut().enumerate() {
            *cj = V::load(&m.b3, j);
        }
        let full = HIDDEN / 4 * 4;
        for i0 in (0..full).step_by(4) {
            for (p, cp) in c.iter_mut().enumerate() {
                let xb = V::splat(h[i0 + p]);
                for (j, cj) in cp.iter_mut().enumerate() {
                    *cj = V::fmadd(xb, V::load(&m.w3[i0 + p], j), *cj);
                }
            }
        }
        for i in full..HIDDEN {
            let xb = V::splat(h[i]);
            for (j, cj) in c[0].iter_mut().enumerate() {
                *cj = V::fmadd(xb, V::load(&m.w3[i], j), *cj);
            }
        }
        let mut out = [0f32; OP];
        for j in 0..RO {
            V::store(&mut out, j, V::add(V::add(c[0][j], c[1][j]), V::add(c[2][j], c[3][j])));
        }
        out
    }
}

/// A hidden layer ([`HP`] padded outputs in `R` registers) with `P` interleaved partial sums,
/// then LeakyReLU, stored to `out`.
#[inline(always)]
unsafe fn dense_p<V: Reg, const R: usize, const NI: usize, const XW: usize, const P: usize>(
    x: &[f32; XW],
    w: &[[f32; HP]; NI],
    b: &[f32; HP],
    slope: V,
    out: &mut [f32; HP],
) {
    unsafe {
        let mut a = [[V::zero(); R]; P];
        for (j, aj) in a[0].iter_mut().enumerate() {
            *aj = V::load(b, j);
        }
        let full = NI / P * P;
        let mut i = 0;
        while i < full {
            for (p, ap) in a.iter_mut().enumerate() {
                let xb = V::splat(x[i + p]);
                for (j, aj) in ap.iter_mut().enumerate() {
                    *aj = V::fmadd(xb, V::load(&w[i + p], j), *aj);
                }
            }
            i += P;
        }
        while i < NI {
            let xb = V::splat(x[i]);
            for (j, aj) in a[0].iter_mut().enumerate() {
                *aj = V::fmadd(xb, V::load(&w[i], j), *aj);
            }
            i += 1;
        }
        for j in 0..R {
            let mut v = a[0][j];
            for ap in a.iter().skip(1) {
                v = V::add(v, ap[j]);
            }
            V::store(out, j, V::leaky(v, slope));
        }
    }
}

/// `L` inferences interleaved, the first layer's accumulators starting at `init` (per lane)
/// after the inputs `..FROM`, which are not read (the bias for `FROM = 0`; a prepared fiber's
/// prefix: same chains, same bits). Each weight row is read once and used for all `L` inputs,
/// and the `L × R` accumulators are independent chains (no latency stall). A lane's arithmetic
/// does not depend on `L` or on the other lanes, so any grouping gives the same bits per lane.
#[inline(always)]
unsafe fn raw_multi_from<V: Reg, const R: usize, const RO: usize, const L: usize, const FROM: usize>(
    m: &Layers,
    x: &[[f32; INPUT_COUNT]],
    init: [&[f32; HP]; L],
) -> [[f32; OP]; L] {
    unsafe {
        let slope = V::splat(m.slope);
        let mut z = [[0f32; INPUT_COUNT]; L];
        for l in 0..L {
            z[l] = m.normalise_from::<FROM>(&x[l]);
        }
        let mut h1 = [[0f32; HP]; L];
        hidden_multi::<V, R, INPUT_COUNT, INPUT_COUNT, L, FROM>(&z, &m.w1, init, slope, &mut h1);
        let mut h = [[0f32; HP]; L];
        hidden_multi::<V, R, HIDDEN, HP, L, 0>(&h1, &m.w2, [&m.b2; L], slope, &mut h);
        let mut c = [[V::zero(); RO]; L];
        for cl in c.iter_mut() {
            for (j, cj) in cl.iter_mut().enumerate() {
                *cj = V::load(&m.b3, j);
            }
        }
        for i in 0..HIDDEN {
            let w: [V; RO] = std::array::from_fn(|j| V::load(&m.w3[i], j));
            for (l, cl) in c.iter_mut().enumerate() {
                let xb = V::splat(h[l][i]);
                for (j, cj) in cl.iter_mut().enumerate() {
                    *cj = V::fmadd(xb, w[j], *cj);
                }
            }
        }
        let mut out = [[0f32; OP]; L];
        for l in 0..L {
            for j in 0..RO {
                V::store(&mut out[l], j, c[l][j]);
            }
        }
        out
    }
}

#[inline(always)]
unsafe fn hidden_multi<V: Reg, const R: usize, const NI: usize, const XW: usize, const L: usize, const FROM: usize>(
    x: &[[f32; XW]; L],
    w: &[[f32; HP]; NI],
    init: [&[f32; HP]; L],
    slope: V,
    out: &mut [[f32; HP]; L],
) {
    unsafe {
        let mut a = [[V::zero(); R]; L];
        for (al, il) in a.iter_mut().zip(init) {
            for (j, aj) in al.iter_mut().enumerate() {
                *aj = V::load(il, j);
            }
        }
        for i in FROM..NI {
            for (l, al) in a.iter_mut().enumerate() {
                let xb = V::splat(x[l][i]);
                for (j, aj) in al.iter_mut().enumerate() {
                    *aj = V::fmadd(xb, V::load(&w[i], j), *aj);
                }
            }
        }
        for (l, al) in a.iter().enumerate() {
            for (j, aj) in al.iter().enumerate() {
                V::store(&mut out[l], j, V::leaky(*aj, slope));
            }
        }
    }
}

/// The AVX2 instantiations: 7 + 2 registers a row.
type Y = __m256;
/// The AVX-512 instantiations: 4 + 1 registers a row.
type Z = __m512;

/// AVX2+FMA: one chain per accumulator (16 registers).
#[target_feature(enable = "avx2,fma")]
fn raw(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
    // SAFETY: AVX2+FMA are enabled for this function.
    unsafe { raw_body::<Y, 7, 2, 1>(m, x) }
}

/// AVX-512: two chains per accumulator.
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn raw512(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; OP] {
    // SAFETY: AVX-512F is enabled for this function.
    unsafe { raw_body::<Z, 4, 1, 2>(m, x) }
}

/// Decoded single inference (decoding vectorised with AVX2 too).
#[target_feature(enable = "avx2,fma")]
fn forward(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
    m.decode_row::<true>(&raw(m, x))
}

#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn forward512(m: &Layers, x: &[f32; INPUT_COUNT]) -> [f32; OUTPUT_COUNT] {
    m.decode_row::<true>(&raw512(m, x))
}

/// [`LANES`] raw inferences, `[lane][output]`, in groups of 2 (AVX2's 16 registers).
#[target_feature(enable = "avx2,fma")]
fn lanes(m: &Layers, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OP]; LANES] {
    let mut out = [[0f32; OP]; LANES];
    for g in 0..LANES / 2 {
        // SAFETY: AVX2+FMA are enabled for this function.
        let r = unsafe { raw_multi_from::<Y, 7, 2, 2, 0>(m, &x[2 * g..2 * g + 2], [&m.b1; 2]) };
        out[2 * g..2 * g + 2].copy_from_slice(&r);
    }
    out
}

/// The same in groups of 4 (16 accumulators of 512 bits).
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn lanes512(m: &Layers, x: &[[f32; INPUT_COUNT]; LANES]) -> [[f32; OP]; LANES] {
    let mut out = [[0f32; OP]; LANES];
    for g in 0..LANES / 4 {
        // SAFETY: AVX-512F is enabled for this function.
        let r = unsafe { raw_multi_from::<Z, 4, 1, 4, 0>(m, &x[4 * g..4 * g + 4], [&m.b1; 4]) };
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

/// 3 raw inferences from `init` after the inputs `..FROM`, as a group of 2 and a single one:
/// 2 + 1 lanes cost less than 2 + 2 in AVX2's registers, and the single one's 7 chains are still
/// nearly enough to hide the FMA latency.
#[target_feature(enable = "avx2,fma")]
fn lanes3_from<const FROM: usize>(m: &Layers, x: &[[f32; INPUT_COUNT]; 3], init: [&[f32; HP]; 3]) -> [[f32; OP]; 3] {
    // SAFETY: AVX2+FMA are enabled for this function.
    let (a, b) = unsafe { (raw_multi_from::<Y, 7, 2, 2, FROM>(m, &x[..2], [init[0], init[1]]), raw_multi_from::<Y, 7, 2, 1, FROM>(m, &x[2..], [init[2]])) };
    [a[0], a[1], b[0]]
}

/// 3 raw inferences in one group (12 accumulators of 512 bits).
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn lanes3_from512<const FROM: usize>(m: &Layers, x: &[[f32; INPUT_COUNT]; 3], init: [&[f32; HP]; 3]) -> [[f32; OP]; 3] {
    // SAFETY: AVX-512F is enabled for this function.
    unsafe { raw_multi_from::<Z, 4, 1, 3, FROM>(m, x, init) }
}

#[target_feature(enable = "avx2,fma")]
fn forward_lanes3(m: &Layers, x: &[[f32; INPUT_COUNT]; 3]) -> [[f32; OUTPUT_COUNT]; 3] {
    // (Decoded here, not in a closure: a closure would not share this function's features.)
    let r = lanes3_from::<0>(m, x, [&m.b1; 3]);
    [m.decode_row::<true>(&r[0]), m.decode_row::<true>(&r[1]), m.decode_row::<true>(&r[2])]
}

#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn forward_lanes3_512(m: &Layers, x: &[[f32; INPUT_COUNT]; 3]) -> [[f32; OUTPUT_COUNT]; 3] {
    // (Decoded here, not in a closure: a closure would not share this function's features.)
    let r = lanes3_from512::<0>(m, x, [&m.b1; 3]);
    [m.decode_row::<true>(&r[0]), m.decode_row::<true>(&r[1]), m.decode_row::<true>(&r[2])]
}

/// [`forward_lanes3`] from a prepared fiber.
#[target_feature(enable = "avx2,fma")]
fn forward_lanes3_prefixed(m: &Layers, p: &FiberPrefix, x: &[[f32; INPUT_COUNT]; 3]) -> [[f32; OUTPUT_COUNT]; 3] {
    // (Decoded here, not in a closure: a closure would not share this function's features.)
    let r = lanes3_from::<FIBER_INPUTS>(m, x, [&p.h[0], &p.h[1], &p.h[2]]);
    [m.decode_row::<true>(&r[0]), m.decode_row::<true>(&r[1]), m.decode_row::<true>(&r[2])]
}

/// [`forward_lanes3_512`] from a prepared fiber.
#[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
fn forward_lanes3_prefixed_512(m: &Layers, p: &FiberPrefix, x: &[[f32; INPUT_COUNT]; 3]) -> [[f32; OUTPUT_COUNT]; 3] {
    // (Decoded here, not in a closure: a closure would not share this function's features.)
    let r = lanes3_from512::<FIBER_INPUTS>(m, x, [&p.h[0], &p.h[1], &p.h[2]]);
    [m.decode_row::<true>(&r[0]), m.decode_row::<true>(&r[1]), m.decode_row::<true>(&r[2])]
}

#[cfg(test)]
mod tests {
    use super::*;
    use bcsdf::aggregated::domain::sample_input;
    use bcsdf::sampling::Rng;

    type Pair<T> = [T; 2];

    /// The 256-bit and the 512-bit registers on the same chains and inputs: single (two partial
    /// sums), four lanes, three lanes from a prepared fiber.
    #[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
    fn both(m: &Layers, x: &[[f32; INPUT_COUNT]; 4], prefix: [&[f32; HP]; 3]) -> (Pair<[f32; OP]>, Pair<[[f32; OP]; 4]>, Pair<[[f32; OP]; 3]>) {
        // SAFETY: the features are enabled for this function.
        unsafe {
            (
                [raw_body::<Y, 7, 2, 2>(m, &x[0]), raw_body::<Z, 4, 1, 2>(m, &x[0])],
                [raw_multi_from::<Y, 7, 2, 4, 0>(m, x, [&m.b1; 4]), raw_multi_from::<Z, 4, 1, 4, 0>(m, x, [&m.b1; 4])],
                [raw_multi_from::<Y, 7, 2, 3, FIBER_INPUTS>(m, &x[..3], prefix), raw_multi_from::<Z, 4, 1, 3, FIBER_INPUTS>(m, &x[..3], prefix)],
            )
        }
    }

    #[test]
    fn the_512_bit_registers_give_the_bits_of_the_256_bit_ones() {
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
