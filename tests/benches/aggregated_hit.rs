//! ns per aggregated hit (network outputs given): `AggregatedFrame` preparation plus one `eval`,
//! with the renderer's energy threshold (`SKIP_ENERGY`) and without it, for `red-fox` and the
//! lossless preset over the energy probe's (N, ρ, θ_i) grid. Measures what the threshold saves.
use bcsdf::aggregated::{direct_transmission, AggregatedFrame, AggregatedOutputs, SKIP_ENERGY};
use bcsdf::{FiberParams, FurBcsdf, Vec3};
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use tests::energy::{GRID_N, GRID_RHO, GRID_THETA};

fn bench(c: &mut Criterion) {
    let model = inference::default_model();
    for preset in ["red-fox", "lossless"] {
        let p = FiberParams::preset(preset).unwrap();
        let f = FurBcsdf::new(p);
        let mut hits: Vec<(f64, Vec3, [AggregatedOutputs; 3])> = Vec::new();
        for n in GRID_N {
            for rho in GRID_RHO {
                for theta in GRID_THETA {
                    let wo = Vec3::new(theta.sin(), theta.cos(), 0.0);
                    hits.push((direct_transmission(n, rho), wo, model.predict_rgb(&p, rho, n, theta).unwrap()));
                }
            }
        }
        let wi = Vec3::new(0.3, -0.6, 0.74).normalized();
        let mut g = c.benchmark_group(format!("aggregated hit/{preset}"));
        for (label, threshold) in [("threshold 1e-3", SKIP_ENERGY), ("no threshold", 0.0)] {
            let mut k = 0;
            g.bench_function(format!("prepare + eval, {label}"), |b| {
                b.iter(|| {
                    k = (k + 1) % hits.len();
                    let (a_d, wo, o) = &hits[k];
                    let frame = AggregatedFrame::with_threshold(&f, *a_d, *wo, o, threshold);
                    black_box(frame.eval(black_box(wi)))
                })
            });
        }
        g.finish();
    }
}

/// Short runs: the two variants are compared side by side in one run, not against history.
fn quick() -> Criterion {
    use std::time::Duration;
    Criterion::default().sample_size(20).measurement_time(Duration::from_secs(2)).warm_up_time(Duration::from_millis(500))
}

criterion_group! { name = benches; config = quick(); targets = bench }
criterion_main!(benches);
