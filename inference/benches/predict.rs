//! ns per `Mlp::predict_rgb` call (one aggregated hit's three channels): the 3-lane path against
//! the 8-lane pass it replaced, rebuilt here from the public API, and the prepared-fiber call the
//! renderer makes (`predict_rgb_prepared`: the fiber's share of the first layer once per
//! material), on the detected and the portable path.
//!
//! `cargo bench -p inference --bench predict`
use bcsdf::aggregated::{AggregatedOutputs, INPUT_COUNT};
use bcsdf::FiberParams;
use criterion::{criterion_group, criterion_main, Criterion};
use inference::{to_outputs, Mlp, DEFAULT_MODEL_BYTES, LANES};
use std::hint::black_box;

/// `predict_rgb` before the 3-lane path: the channels in lanes 0–2 of one `forward_lanes`.
fn predict_rgb_8_lanes(m: &Mlp, fiber: &FiberParams, rho: f64, n: f64, theta: f64) -> Option<[AggregatedOutputs; 3]> {
    let mut lanes = [[0f32; INPUT_COUNT]; LANES];
    for (c, lane) in lanes.iter_mut().enumerate().take(3) {
        let mut x = [0f64; INPUT_COUNT];
        x[..10].copy_from_slice(&fiber.to_array(c));
        x[10] = rho;
        x[11] = n;
        x[12] = theta;
        if x.iter().any(|v| !v.is_finite()) {
            return None;
        }
        *lane = x.map(|v| v as f32);
    }
    for l in 3..LANES {
        lanes[l] = lanes[0];
    }
    let out = m.forward_lanes(&lanes);
    Some([to_outputs(&out[0]), to_outputs(&out[1]), to_outputs(&out[2])])
}

fn bench(c: &mut Criterion) {
    let fiber = FiberParams::preset("red-fox").unwrap();
    let hits: Vec<(f64, f64, f64)> =
        (0..64).map(|i| (0.05 + 0.005 * i as f64, 2.0 + i as f64, -1.2 + 0.035 * i as f64)).collect();
    for portable in [false, true] {
        let mut m = Mlp::from_bytes(DEFAULT_MODEL_BYTES).unwrap();
        m.set_portable(portable);
        let mut g = c.benchmark_group(format!("predict_rgb/{}", m.path_name()));
        let mut k = 0;
        g.bench_function("before: 8 lanes", |b| {
            b.iter(|| {
                k = (k + 1) % hits.len();
                let (rho, n, theta) = hits[k];
                black_box(predict_rgb_8_lanes(&m, black_box(&fiber), rho, n, theta))
            })
        });
        g.bench_function("after: 3 lanes", |b| {
            b.iter(|| {
                k = (k + 1) % hits.len();
                let (rho, n, theta) = hits[k];
                black_box(m.predict_rgb(black_box(&fiber), rho, n, theta))
            })
        });
        let prepared = m.prepare_fiber(&fiber).unwrap();
        g.bench_function("prepared fiber: 3 lanes", |b| {
            b.iter(|| {
                k = (k + 1) % hits.len();
                let (rho, n, theta) = hits[k];
                black_box(m.predict_rgb_prepared(black_box(&prepared), rho, n, theta))
            })
        });
        g.bench_function("prepare_fiber (once per material)", |b| b.iter(|| black_box(m.prepare_fiber(black_box(&fiber)))));
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
