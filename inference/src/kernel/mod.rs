//! The compiled forward passes, and the one place that picks among them.
//!
//! Every path evaluates the padded [`Layers`] as broadcast-FMA updates of 8-wide
//! accumulators (`acc[j..j+8] += x_i · W[i][j..j+8]`): 7 for a hidden layer, 2 for the output
//! layer. The paths differ in how they split the sums into chains and whether they fuse, so they
//! agree to rounding, not bit for bit; the tests check each against an f64 reference. Within a
//! path, the 3-lane entry (`predict_rgb`) repeats the lane arithmetic of the [`LANES`]-wide one
//! bit for bit: it only drops the lanes that call would waste.
//!
//! - [`portable`]: plain Rust that LLVM auto-vectorises for the baseline target (any CPU);
//! - `x86`: AVX2+FMA intrinsics, and an AVX-512 variant with 512-bit vectors (the same chains,
//!   the same bits, half the instructions).
//!
//! A [`Kernel`] is one path's table of entry points; [`Kernel::new`] is the only code that maps a
//! [`Path`] to its functions, so adding a path means adding a variant, its table and one arm there.

use crate::layers::{FiberPrefix, Layers, HP, LANES, OP};
use bcsdf::aggregated::{INPUT_COUNT, OUTPUT_COUNT};

mod portable;
#[cfg(target_arch = "x86_64")]
mod x86;

/// `a · b + c`, fused when `FMA`: a compile-time switch so that one generic body serves the
/// portable path (`false`) and the FMA paths (`true`).
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// A compiled code path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Path {
    Portable,
    Avx2,
    Avx512,
}

type Input = [f32; INPUT_COUNT];
type Inputs = [[f32; INPUT_COUNT]; LANES];
type Inputs3 = [[f32; INPUT_COUNT]; 3];

/// One path's entry points, chosen once when the model is loaded.
///
/// Invariant: the fields are private to this module and a `Kernel` leaves it only through
/// [`Kernel::new`], which hands out a path's table only when the CPU has the features its
/// functions are compiled for. That is what makes calling the `unsafe fn` pointers sound.
#[derive(Clone, Copy)]
pub(crate) struct Kernel {
    path: Path,
    name: &'static str,
    /// One inference, raw (standardised, encoded) outputs, padded.
    raw: unsafe fn(&Layers, &Input) -> [f32; OP],
    /// One inference, decoded.
    forward: unsafe fn(&Layers, &Input) -> [f32; OUTPUT_COUNT],
    /// [`LANES`] inferences, raw, `[lane][padded output]`.
    lanes: unsafe fn(&Layers, &Inputs) -> [[f32; OP]; LANES],
    /// [`LANES`] inferences, decoded.
    forward_lanes: unsafe fn(&Layers, &Inputs) -> [[f32; OUTPUT_COUNT]; LANES],
    /// 3 inferences (`predict_rgb`'s channels), decoded, each lane bit-identical to `forward_lanes`.
    forward_lanes3: unsafe fn(&Layers, &Inputs3) -> [[f32; OUTPUT_COUNT]; 3],
    /// `forward_lanes3` from a prepared fiber (inputs `..FIBER_INPUTS` are not read), each lane
    /// bit-identical to `forward_lanes3` on the full inputs.
    forward_lanes3_prefixed: unsafe fn(&Layers, &FiberPrefix, &Inputs3) -> [[f32; OUTPUT_COUNT]; 3],
    /// The first layer's accumulators after the fiber inputs of one input row (what
    /// `forward_lanes3_prefixed` continues from), summed as this path sums them.
    prefix: unsafe fn(&Layers, &Input) -> [f32; HP],
}

impl Kernel {
    /// The table of `path`, or `None` where this CPU lacks its features.
    pub(crate) fn new(path: Path) -> Option<Self> {
        match path {
            Path::Portable => Some(Self::portable()),
            #[cfg(target_arch = "x86_64")]
            Path::Avx2 => x86::has_avx2().then_some(x86::AVX2),
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => x86::has_avx512().then_some(x86::AVX512),
            #[cfg(not(target_arch = "x86_64"))]
            Path::Avx2 | Path::Avx512 => None,
        }
    }

    /// The path that runs on any CPU.
    pub(crate) fn portable() -> Self {
        portable::KERNEL
    }

    /// The fastest path this CPU runs.
    pub(crate) fn detect() -> Self {
        [Path::Avx512, Path::Avx2].into_iter().find_map(Self::new).unwrap_or_else(Self::portable)
    }

    pub(crate) fn path(&self) -> Path {
        self.path
    }

    /// What [`Mlp::path_name`](crate::Mlp::path_name) reports.
    pub(crate) fn name(&self) -> &'static str {
        self.name
    }

    #[inline]
    pub(crate) fn raw(&self, m: &Layers, x: &Input) -> [f32; OP] {
        // SAFETY: the CPU has this table's features (the type's invariant).
        unsafe { (self.raw)(m, x) }
    }

    #[inline]
    pub(crate) fn forward(&self, m: &Layers, x: &Input) -> [f32; OUTPUT_COUNT] {
        // SAFETY: as in `raw`.
        unsafe { (self.forward)(m, x) }
    }

    #[inline]
    pub(crate) fn lanes(&self, m: &Layers, x: &Inputs) -> [[f32; OP]; LANES] {
        // SAFETY: as in `raw`.
        unsafe { (self.lanes)(m, x) }
    }

    #[inline]
    pub(crate) fn forward_lanes(&self, m: &Layers, x: &Inputs) -> [[f32; OUTPUT_COUNT]; LANES] {
        // SAFETY: as in `raw`.
        unsafe { (self.forward_lanes)(m, x) }
    }

    #[inline]
    pub(crate) fn forward_lanes3(&self, m: &Layers, x: &Inputs3) -> [[f32; OUTPUT_COUNT]; 3] {
        // SAFETY: as in `raw`.
        unsafe { (self.forward_lanes3)(m, x) }
    }

    #[inline]
    pub(crate) fn forward_lanes3_prefixed(&self, m: &Layers, p: &FiberPrefix, x: &Inputs3) -> [[f32; OUTPUT_COUNT]; 3] {
        // SAFETY: as in `raw`.
        unsafe { (self.forward_lanes3_prefixed)(m, p, x) }
    }

    /// Whether this path fuses its multiply-adds (the prefix of a prepared fiber must match).
    pub(crate) fn fma(&self) -> bool {
        self.path != Path::Portable
    }

    #[inline]
    pub(crate) fn prefix(&self, m: &Layers, x: &Input) -> [f32; HP] {
        // SAFETY: as in `raw`.
        unsafe { (self.prefix)(m, x) }
    }
}
