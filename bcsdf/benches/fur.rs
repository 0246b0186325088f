//! ns per `prepare`, `eval` (prepared), `sample` (prepared, includes the pdf) and one whole fiber
//! vertex (prepare + eval + sample, as a path tracer or the bundle simulator does per scattering
//! event), for the tabulated model and its quadrature form side by side.
use bcsdf::sampling::Rng;
use bcsdf::{FiberParams, FurBcsdf, Vec3};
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

/// Benches one form through closures so that both forms run the same loops.
macro_rules! bench_form {
    ($g:expr, $form:literal, $prepare:expr, $wos:expr, $wis:expr) => {{
        let (wos, wis) = ($wos, $wis);
        let mut k = 0;
        $g.bench_function(concat!($form, "/prepare"), |b| {
            b.iter(|| {
                k = (k + 1) % wos.len();
                black_box($prepare(black_box(wos[k])).albedo())
            })
        });
        let frame = $prepare(wos[3]);
        let mut i = 0;
        $g.bench_function(concat!($form, "/eval (prepared)"), |b| {
            b.iter(|| {
                i = (i + 1) % wis.len();
                black_box(frame.eval(black_box(wis[i])))
            })
        });
        let mut rng = Rng::new(5);
        $g.bench_function(concat!($form, "/sample (prepared, with pdf)"), |b| b.iter(|| black_box(frame.sample(rng.uniform4()))));
        $g.bench_function(concat!($form, "/vertex (prepare + eval + sample)"), |b| {
            b.iter(|| {
                i = (i + 1) % wis.len();
                let f = $prepare(black_box(wos[i % wos.len()]));
                black_box((f.eval(black_box(wis[i])), f.sample(rng.uniform4())))
            })
        });
    }};
}

fn bench(c: &mut Criterion) {
    let wos = dirs(64, 1);
    let wis = dirs(1024, 2);
    for name in ["red-fox", "example-b", "dark"] {
        let f = FurBcsdf::new(FiberParams::preset(name).unwrap());
        f.tabulate();
        let size = f.table_size();
        let mut g = c.benchmark_group(format!("fur/{name} ({} nodes, table {}×{})", f.node_count(), size.n_theta, size.n_phi));
        bench_form!(g, "tabulated", |w| f.prepare(w), &wos, &wis);
        bench_form!(g, "quadrature", |w| f.quadrature().prepare(w), &wos, &wis);
        g.finish();
    }
    c.bench_function("fur/red-fox/tabulate (every row)", |b| {
        b.iter(|| {
            let f = FurBcsdf::new(FiberParams::preset("red-fox").unwrap());
            f.tabulate();
            black_box(f.table_size())
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(2)).warm_up_time(std::time::Duration::from_millis(500));
    targets = bench
}
criterion_main!(benches);
