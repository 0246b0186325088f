//! Small vector and colour types shared by every crate of the pipeline.

use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub};

pub const PI: f64 = std::f64::consts::PI;
pub const TAU: f64 = std::f64::consts::TAU;
pub const FRAC_PI_2: f64 = std::f64::consts::FRAC_PI_2;

/// A 3-vector in double precision.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Vec3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Vec3 {
    pub const ZERO: Self = Self::new(0.0, 0.0, 0.0);
    pub const X: Self = Self::new(1.0, 0.0, 0.0);
    pub const Y: Self = Self::new(0.0, 1.0, 0.0);
    pub const Z: Self = Self::new(0.0, 0.0, 1.0);

    pub const fn new(x: f64, y: f64, z: f64) -> Self {
        Self { x, y, z }
    }
    pub fn dot(self, o: Self) -> f64 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    pub fn cross(self, o: Self) -> Self {
        Self::new(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }
    pub fn length_squared(self) -> f64 {
        self.dot(self)
    }
    pub fn length(self) -> f64 {
        self.length_squared().sqrt()
    }
    /// Unit vector in the same direction; the zero vector stays zero.
    pub fn normalized(self) -> Self {
        let l = self.length();
        if l > 0.0 { self / l } else { self }
    }
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite()
    }
    pub fn max_component(self) -> f64 {
        self.x.max(self.y).max(self.z)
    }
    pub fn min_component(self) -> f64 {
        self.x.min(self.y).min(self.z)
    }
    pub fn abs(self) -> Self {
        Self::new(self.x.abs(), self.y.abs(), self.z.abs())
    }
    pub fn component(self, axis: usize) -> f64 {
        match axis {
            0 => self.x,
            1 => self.y,
            _ => self.z,
        }
    }
    pub fn min(self, o: Self) -> Self {
        Self::new(self.x.min(o.x), self.y.min(o.y), self.z.min(o.z))
    }
    pub fn max(self, o: Self) -> Self {
        Self::new(self.x.max(o.x), self.y.max(o.y), self.z.max(o.z))
    }
    /// Two unit vectors that complete `self` (assumed unit) to a right-handed orthonormal basis
    /// (Duff et al. 2017, branchless).
    pub fn orthonormal_basis(self) -> (Self, Self) {
        let sign = 1f64.copysign(self.z);
        let a = -1.0 / (sign + self.z);
        let b = self.x * self.y * a;
        (
            Self::new(1.0 + sign * self.x * self.x * a, sign * b, -sign * self.x),
            Self::new(b, sign + self.y * self.y * a, -self.y),
        )
    }
}

impl Add for Vec3 {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}
impl AddAssign for Vec3 {
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}
impl Sub for Vec3 {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}
impl Neg for Vec3 {
    type Output = Self;
    fn neg(self) -> Self {
        Self::new(-self.x, -self.y, -self.z)
    }
}
impl Mul<f64> for Vec3 {
    type Output = Self;
    fn mul(self, s: f64) -> Self {
        Self::new(self.x * s, self.y * s, self.z * s)
    }
}
impl Mul<Vec3> for f64 {
    type Output = Vec3;
    fn mul(self, v: Vec3) -> Vec3 {
        v * self
    }
}
impl Div<f64> for Vec3 {
    type Output = Self;
    fn div(self, s: f64) -> Self {
        Self::new(self.x / s, self.y / s, self.z / s)
    }
}

/// Linear RGB triple (radiance, throughput, per-channel attenuation).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Rgb(pub [f64; 3]);

impl Rgb {
    pub const ZERO: Self = Self([0.0; 3]);
    pub const ONE: Self = Self([1.0; 3]);

    pub const fn splat(v: f64) -> Self {
        Self([v, v, v])
    }
    pub const fn new(r: f64, g: f64, b: f64) -> Self {
        Self([r, g, b])
    }
    pub fn map(self, f: impl Fn(f64) -> f64) -> Self {
        Self(self.0.map(f))
    }
    pub fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        Self([f(self.0[0], o.0[0]), f(self.0[1], o.0[1]), f(self.0[2], o.0[2])])
    }
    /// Channel mean: the scalar used wherever a single number must stand for a colour
    /// (lobe selection, Russian roulette).
    pub fn mean(self) -> f64 {
        (self.0[0] + self.0[1] + self.0[2]) / 3.0
    }
    pub fn max_channel(self) -> f64 {
        self.0[0].max(self.0[1]).max(self.0[2])
    }
    pub fn min_channel(self) -> f64 {
        self.0[0].min(self.0[1]).min(self.0[2])
    }
    pub fn luminance(self) -> f64 {
        0.2126 * self.0[0] + 0.7152 * self.0[1] + 0.0722 * self.0[2]
    }
    pub fn is_finite(self) -> bool {
        self.0.iter().all(|c| c.is_finite())
    }
    pub fn is_black(self) -> bool {
        self.0.iter().all(|&c| c == 0.0)
    }
    pub fn exp(self) -> Self {
        self.map(f64::exp)
    }
}

impl Add for Rgb {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        self.zip(o, |a, b| a + b)
    }
}
impl AddAssign for Rgb {
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}
impl Sub for Rgb {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        self.zip(o, |a, b| a - b)
    }
}
impl Mul for Rgb {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        self.zip(o, |a, b| a * b)
    }
}
impl MulAssign for Rgb {
    fn mul_assign(&mut self, o: Self) {
        *self = *self * o;
    }
}
impl Mul<f64> for Rgb {
    type Output = Self;
    fn mul(self, s: f64) -> Self {
        self.map(|a| a * s)
    }
}
impl Mul<Rgb> for f64 {
    type Output = Rgb;
    fn mul(self, c: Rgb) -> Rgb {
        c * self
    }
}
impl MulAssign<f64> for Rgb {
    fn mul_assign(&mut self, s: f64) {
        *self = *self * s;
    }
}
impl Div<f64> for Rgb {
    type Output = Self;
    fn div(self, s: f64) -> Self {
        self.map(|a| a / s)
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    // The hot path sees differences of a few turns: subtract turns directly, fall back to
    // `rem_euclid` (slow) only for large or non-finite inputs.
    let mut x = if a.abs() < 8.0 * TAU { a } else { (a + PI).rem_euclid(TAU) - PI };
    while x > PI {
        x -= TAU;
    }
    while x <= -PI {
        x += TAU;
    }
    x
}

/// sin x for a latitude |x| ≤ π/2 by its Taylor series to x¹⁹ (the next term is below
/// 2.6·10⁻¹⁶ there), and `x.sin()` elsewhere: an aggregated frame takes the sine of nine lobe
/// centres, and the library call was a tenth of the frame's time.
#[inline]
pub fn sin_latitude(x: f64) -> f64 {
    if !(x.abs() <= FRAC_PI_2) {
        return x.sin();
    }
    if x == 0.0 {
        // ±0 keeps its sign (the series would round −0 to +0).
        return x;
    }
    // (−1)^k / (2k + 1)!, k = 9 … 1.
    const C: [f64; 9] = [
        -8.220_635_246_624_329e-18,
        2.811_457_254_345_520_6e-15,
        -7.647_163_731_819_816e-13,
        1.605_904_383_682_161_3e-10,
        -2.505_210_838_544_172e-8,
        2.755_731_922_398_589_3e-6,
        -1.984_126_984_126_984e-4,
        8.333_333_333_333_333e-3,
        -1.666_666_666_666_666_6e-1,
    ];
    let x2 = x * x;
    let p = C.iter().fold(0.0, |acc, &c| acc * x2 + c);
    x + x * x2 * p
}

/// `sqrt(max(x, 0))`: rounding must never turn a square root into NaN.
pub fn safe_sqrt(x: f64) -> f64 {
    x.max(0.0).sqrt()
}

/// `asin` of the argument clamped to [−1, 1].
pub fn safe_asin(x: f64) -> f64 {
    x.clamp(-1.0, 1.0).asin()
}

/// Gauss–Legendre nodes and weights on [−1, 1] (Newton iteration on P_n; weights sum to 2).
pub fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        // Tricomi's initial guess, then Newton.
        let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            let pn = if n == 0 { 1.0 } else if n == 1 { x } else { p1 };
            let pm = if n == 1 { 1.0 } else { p0 };
            dp = n as f64 * (x * pn - pm) / (x * x - 1.0);
            let dx = pn / dp;
            x -= dx;
            if dx.abs() < 1e-16 {
                break;
            }
        }
        out.push((x, 2.0 / ((1.0 - x * x) * dp * dp)));
    }
    out.reverse();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_latitude_sine_matches_the_library_sine() {
        let n = 200_001;
        let worst = (0..n)
            .map(|i| -FRAC_PI_2 + PI * i as f64 / (n - 1) as f64)
            .chain([0.0, -0.0, 1e-300, -1e-300, f64::MIN_POSITIVE, FRAC_PI_2, -FRAC_PI_2])
            .map(|x| (sin_latitude(x) - x.sin()).abs())
            .fold(0.0, f64::max);
        assert!(worst <= 4e-16, "worst {worst:e}");
        // Outside the range and for non-finite input: the library's values.
        for x in [2.0, -3.5, 100.0, f64::INFINITY, f64::NAN, 0.0, -0.0] {
            assert_eq!(sin_latitude(x).to_bits(), x.sin().to_bits(), "{x}");
        }
    }

    #[test]
    fn gauss_legendre_integrates_polynomials_exactly() {
        for n in [1, 2, 5, 16, 64, 150] {
            let q = gauss_legendre(n);
            let w: f64 = q.iter().map(|p| p.1).sum();
            assert!((w - 2.0).abs() < 1e-12, "n {n}: Σw = {w}");
            // ∫ x^(2n−2) = 2/(2n−1)
            let d = (2 * n - 2) as i32;
            let i: f64 = q.iter().map(|p| p.0.powi(d) * p.1).sum();
            assert!((i - 2.0 / (d + 1) as f64).abs() < 1e-12, "n {n}: {i}");
            assert!(q.windows(2).all(|a| a[0].0 < a[1].0));
        }
    }

    #[test]
    fn wrap_angle_range() {
        for a in [-10.0, -PI, -1.0, 0.0, PI, 3.5, 100.0] {
            let w = wrap_angle(a);
            assert!(w > -PI - 1e-12 && w <= PI + 1e-12);
            assert!(((w - a) / TAU - ((w - a) / TAU).round()).abs() < 1e-9);
        }
    }
}
