//! Bundle random-walk throughput: one batch of photons through a red-fox bundle (N = 100, ρ = 0.3).
//! Divide the reported interactions by the time for interactions per second.
use bcsdf::{FiberParams, FurBcsdf};
use criterion::{Criterion, criterion_group, criterion_main};
use simulator::bundle::{Bundle, Placement};
use simulator::rdm::{RdmSettings, simulate};

fn bench(c: &mut Criterion) {
    let fiber = FurBcsdf::new(FiberParams::preset("red-fox").unwrap());
    let bundles = vec![Bundle::generate(100, 0.3, Placement::Uniform, 1).unwrap()];
    let s = RdmSettings { max_rays: 4096, batch: 4096, noise_target: 0.0, ..Default::default() };
    let probe = simulate(&fiber, &bundles, 0.0, &s, |_, _| {});
    let mut g = c.benchmark_group(format!("rdm red-fox N100 rho0.3 ({} interactions per batch)", probe.interactions));
    g.bench_function("4096 photons", |b| b.iter(|| simulate(&fiber, &bundles, 0.0, &s, |_, _| {})));
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).measurement_time(std::time::Duration::from_secs(5));
    targets = bench
}
criterion_main!(benches);
