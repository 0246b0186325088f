//! What the scattered lobes' shape would be with the exact exit: light that scattered in the
//! medulla is traced as the medulla tables' walks leave (at its next boundary hit, unrefracted:
//! `Boundary::ModelExit`), then followed through the real boundary by `fiber::follow_exit` with its
//! own exit point and direction (so its circulation is kept), and compared with the physical fiber.
//! Light that scatters in the medulla again on the way is either given the first exit's
//! distribution (renewal, the escape factor's assumption) or spread uniformly in φ.
//! `docs/single-fiber-model.md`, "Where the error is".
//!
//!     cargo run --release -p simulator --example exit_oracle -- PRESET THETA_DEG [FIBER_OVERRIDES]
//!
//! The fiber must be untilted (`alpha=0` among the overrides). Green channel, 2²¹ photons per
//! side, marginals on 32 sin θ and 36 φ bins.

use bcsdf::math::{PI, TAU, wrap_angle};
use bcsdf::sampling::Rng;
use bcsdf::{Lobe, Vec3};
use simulator::fiber::{Boundary, Outcome, follow_exit, trace};
use simulator::fiber::compare::shape_rel_l2;

const SIN_BINS: usize = 32;
const PHI_BINS: usize = 36;
const GREEN: usize = 1;

/// sin θ and φ marginals, one scalar channel.
#[derive(Default)]
struct Marginals {
    sin: Vec<f64>,
    phi: Vec<f64>,
}

impl Marginals {
    fn new() -> Self {
        Self { sin: vec![0.0; SIN_BINS], phi: vec![0.0; PHI_BINS] }
    }
    fn add(&mut self, d: Vec3, w: f64) {
        let s = d.x.clamp(-1.0, 1.0);
        let phi = wrap_angle(d.z.atan2(d.y));
        self.sin[(((s + 1.0) * 0.5 * SIN_BINS as f64) as usize).min(SIN_BINS - 1)] += w;
        self.phi[(((phi + PI) / TAU * PHI_BINS as f64) as usize).min(PHI_BINS - 1)] += w;
    }
    /// Shape errors (sin θ, φ) against `reference`.
    fn against(&self, reference: &Marginals) -> (f64, f64) {
        let rgb = |v: &[f64]| v.iter().map(|&x| bcsdf::Rgb::splat(x)).collect::<Vec<_>>();
        (shape_rel_l2(&rgb(&self.sin), &rgb(&reference.sin)).0[0], shape_rel_l2(&rgb(&self.phi), &rgb(&reference.phi)).0[0])
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(preset), Some(theta)) = (args.get(1), args.get(2)) else {
        anyhow::bail!("usage: exit_oracle PRESET THETA_DEG [FIBER_OVERRIDES]");
    };
    let p = simulator::cli::fiber_params(preset, args.get(3).map(String::as_str))?;
    anyhow::ensure!(p.alpha == 0.0, "the exact exit is followed for an untilted fiber: add alpha=0 to the overrides");
    let theta_i = theta.parse::<f64>()?.to_radians();
    let photons = 1u64 << 21;
    let mut fixups = 0;
    let scattered = |l: Lobe| matches!(l, Lobe::TTs | Lobe::TRTs);

    let mut physical = Marginals::new();
    let mut rng = Rng::for_stream(5, 0);
    for _ in 0..photons {
        let h = 2.0 * rng.uniform() - 1.0;
        if let Outcome::Exit(e) = trace(&p, Boundary::Cuticle, theta_i, h, &mut rng, &mut fixups) {
            if scattered(e.lobe) {
                physical.add(e.dir, e.weight.0[GREEN]);
            }
        }
    }
    let (mut unrefracted, mut exact) = (Marginals::new(), Marginals::new());
    let (mut first, mut again) = (0.0, 0.0);
    let mut rng = Rng::for_stream(6, 0);
    for _ in 0..photons {
        let h = 2.0 * rng.uniform() - 1.0;
        let Outcome::Exit(e) = trace(&p, Boundary::ModelExit, theta_i, h, &mut rng, &mut fixups) else { continue };
        if !scattered(e.lobe) {
            continue;
        }
        unrefracted.add(e.dir, e.weight.0[GREEN]);
        first += e.weight.0[GREEN];
        again += follow_exit(&p, &e, |d, w| exact.add(d, w.0[GREEN])).0[GREEN];
    }
    // Re-scattered light spread uniformly in φ instead: the share B of what leaves.
    let b = again / first;
    let total: f64 = exact.phi.iter().sum();
    let uniform = Marginals {
        sin: exact.sin.clone(),
        phi: exact.phi.iter().map(|v| (1.0 - b) * v / total + b / PHI_BINS as f64).collect(),
    };
    let (u, x, y) = (unrefracted.against(&physical), exact.against(&physical), uniform.against(&physical));
    let per = |m: &Marginals| m.phi.iter().sum::<f64>() / photons as f64;
    println!(
        "{preset} θ_i {theta}°: per photon (G), scattered light leaving the physical fiber {:.4}; reaching the boundary at the first exit {:.4}, of which leaving at once or after reflections {:.4}, scattering in the medulla again {:.4}",
        per(&physical), first / photons as f64, per(&exact), again / photons as f64
    );
    println!(
        "{preset} θ_i {theta}°: shape of the scattered marginals against the physical fiber, sin θ / φ: unrefracted {:.3} / {:.3}; exact first exit, renewal {:.3} / {:.3}; re-scattered uniform in φ (B = {b:.3}) {:.3} / {:.3}",
        u.0, u.1, x.0, x.1, y.0, y.1
    );
    Ok(())
}
