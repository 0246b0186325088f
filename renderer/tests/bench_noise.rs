//! The bench's ground-truth noise estimator on synthetic images with a known answer: a "true"
//! image, two ground-truth halves = true + independent Gaussian noise of known variance, and a
//! method image = true · (1 ± bias) + noise of known variance. The two-halves estimate must
//! recover the ground truth's noise, and the corrected relMSE the method's relMSE against the
//! true image, while the measured relMSE is visibly off.

use bcsdf::Rgb;
use renderer::bench::{corrected_rel_mse, ground_truth_noise};
use renderer::output::{metrics, REL_MSE_EPS};

/// splitmix64: a small fixed-seed generator (no dependency).
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in (0, 1).
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    /// Standard normal (Box–Muller).
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

struct Case {
    /// The estimator's n and its expectation given the realised ground truth.
    noise: f64,
    noise_expected: f64,
    /// relMSE of the method against the ground truth as measured, corrected, and the method's
    /// true relMSE: E[(x − true)²] / (true² + ε), averaged over pixels and channels.
    measured: f64,
    corrected: f64,
    method_true: f64,
}

/// `pixels` pixels; the ground truth's relative noise `s_gt` (per half: √2 · s_gt, so their
/// average has s_gt), the method's relative bias `bias` (sign random per pixel and channel) and
/// relative noise `s_x`.
fn case(seed: u64, pixels: usize, s_gt: f64, bias: f64, s_x: f64) -> Case {
    let mut rng = Rng(seed);
    let (mut truth, mut a, mut b, mut x) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut method_true = 0.0;
    let mut var_gt = Vec::new();
    for _ in 0..pixels {
        let t: [f64; 3] = std::array::from_fn(|_| 0.5 + 1.5 * rng.uniform());
        let half = |rng: &mut Rng| Rgb(t.map(|t| t + std::f64::consts::SQRT_2 * s_gt * t * rng.normal()));
        a.push(half(&mut rng));
        b.push(half(&mut rng));
        let mut px = [0.0; 3];
        for c in 0..3 {
            let sign = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
            px[c] = t[c] * (1.0 + sign * bias) + s_x * t[c] * rng.normal();
            method_true += ((bias * t[c]).powi(2) + (s_x * t[c]).powi(2)) / (t[c] * t[c] + REL_MSE_EPS);
            var_gt.push((s_gt * t[c]).powi(2));
        }
        x.push(Rgb(px));
        truth.push(Rgb(t));
    }
    let gt: Vec<Rgb> = a.iter().zip(&b).map(|(p, q)| Rgb([0, 1, 2].map(|c| 0.5 * (p.0[c] + q.0[c])))).collect();
    let n_values = (pixels * 3) as f64;
    // E[n | gt]: a − b is independent of a + b for Gaussian halves of equal variance, so the
    // estimator is unbiased for the ground truth's variance over the realised denominators.
    let noise_expected = gt.iter().flat_map(|g| g.0).zip(&var_gt).map(|(g, v)| v / (g * g + REL_MSE_EPS)).sum::<f64>() / n_values;
    let noise = ground_truth_noise(&a, &b, &gt);
    let measured = metrics(&x, &gt).rel_mse;
    Case { noise, noise_expected, measured, corrected: corrected_rel_mse(measured, noise), method_true: method_true / n_values }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b
}

#[test]
fn two_halves_recover_the_ground_truth_noise_and_the_corrected_relmse_the_true_error() {
    // Relative noise 4 % in the ground truth (n ≈ 1.6e-3), a method with 5 % bias and 5 % noise
    // (true relMSE ≈ 5e-3): measured ≈ 6.6e-3, a third too high. 300 × 300 pixels: the
    // statistical error of the relMSE is ~0.4 %, of n ~0.2 %; what the first-order correction
    // leaves (the ground truth's noise in the denominator: +3 s² on the method's term,
    // 6 s⁴ / relMSE on the noise term) is ~0.8 %.
    for seed in [1u64, 2, 3] {
        let c = case(seed, 300 * 300, 0.04, 0.05, 0.05);
        eprintln!("seed {seed}: n {:.5e} (expected {:.5e}), measured {:.5e}, corrected {:.5e}, true {:.5e}", c.noise, c.noise_expected, c.measured, c.corrected, c.method_true);
        assert!(rel(c.noise, c.noise_expected) < 0.01, "seed {seed}: n = {} vs {}", c.noise, c.noise_expected);
        // Against the nominal variance s² over the true image's denominator (mean t²/(t² + ε)
        // = 0.990 for t uniform in [0.5, 2]), E[1/gt²] = (1 + 3 s²)/t²: within the statistics.
        assert!(rel(c.noise, 0.04f64.powi(2) * 0.990 * (1.0 + 3.0 * 0.04f64.powi(2))) < 0.01, "seed {seed}: n = {}", c.noise);
        assert!(rel(c.corrected, c.method_true) < 0.025, "seed {seed}: corrected {} vs true {}", c.corrected, c.method_true);
        assert!(rel(c.measured, c.method_true) > 0.25, "seed {seed}: measured {} vs true {}: the case must need the correction", c.measured, c.method_true);
        assert!((c.measured - c.corrected - c.noise).abs() < 1e-15);
    }
}

#[test]
fn a_noise_free_ground_truth_measures_no_noise_and_changes_nothing() {
    let c = case(7, 100 * 100, 0.0, 0.05, 0.05);
    assert_eq!(c.noise, 0.0);
    assert_eq!(c.corrected, c.measured);
    assert!(rel(c.corrected, c.method_true) < 0.02, "{} vs {}", c.corrected, c.method_true);
}

#[test]
fn a_method_no_better_than_the_ground_truth_noise_is_clamped_at_the_floor() {
    // The method is the true image exactly: its measured relMSE is the ground truth's noise
    // alone, so the corrected one is statistically at 0: it stays positive (the floor).
    let mut c = case(11, 100 * 100, 0.05, 0.0, 0.0);
    assert!(rel(c.measured, c.noise) < 0.1, "{} vs {}", c.measured, c.noise);
    assert!(c.corrected > 0.0 && c.corrected < 0.1 * c.noise, "{}", c.corrected);
    c.corrected = corrected_rel_mse(0.5 * c.noise, c.noise);
    assert_eq!(c.corrected, 1e-3 * c.noise);
}
