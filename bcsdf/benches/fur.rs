//! ns per `prepare`, `eval` (prepared) and `sample` (prepared, includes the pdf) for three presets.
use bcsdf::sampling::Rng;
use bcsdf::{Bcsdf, FiberParams, FurBcsdf, Vec3};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn dirs(n: usize, seed: u64) -> Vec<Vec3> {
    let mut rng = Rng::new(seed);
    (0..n)
        .map(|_| {
            let s = 2.0 * rng.uniform() - 1.0;
            let p = std::f64::consts::TAU * rng.uniform();
            let c = (1.0 - s * s).sqrt();
            Vec3::new(s, c * p.cos(), c * p.sin())
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let wos = dirs(64, 1);
    let wis = dirs(1024, 2);
    for name in ["red-fox", "example-b", "dark"] {
        let f = FurBcsdf::new(FiberParams::preset(name).unwrap());
        let mut g = c.benchmark_group(format!("fur/{name} ({} nodes)", f.node_count()));
        let mut k = 0;
        g.bench_function("prepare", |b| {
            b.iter(|| {
                k = (k + 1) % wos.len();
                black_box(f.prepare(black_box(wos[k])).albedo())
            })
        });
        let frame = f.prepare(wos[3]);
        let mut i = 0;
        g.bench_function("eval (prepared)", |b| {
            b.iter(|| {
                i = (i + 1) % wis.len();
                black_box(frame.eval(black_box(wis[i])))
            })
        });
        let mut rng = Rng::new(5);
        g.bench_function("sample (prepared, with pdf)", |b| b.iter(|| black_box(frame.sample(rng.uniform4()))));
        g.bench_function("eval (trait: prepare + eval)", |b| {
            b.iter(|| {
                i = (i + 1) % wis.len();
                black_box(f.eval(black_box(wis[i]), black_box(wos[i % wos.len()])))
            })
        });
        g.finish();
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(500));
    targets = bench
}
criterion_main!(benches);
