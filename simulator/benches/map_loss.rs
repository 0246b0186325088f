//! What training in RDM space costs per pair (`simulator::map_loss`): the one-off part (the fiber's
//! tables and its bin-averaged map F on the shards' 18 × 36 grid) and the per-step part (the loss and
//! its gradient with respect to the 15 outputs).
use bcsdf::aggregated::AggregatedOutputs;
use bcsdf::{FiberParams, FurBcsdf};
use criterion::{Criterion, criterion_group, criterion_main};
use simulator::map_loss::{HalfGrid, PairLoss};

fn bench(c: &mut Criterion) {
    let p = FiberParams::preset("red-fox").unwrap();
    let target = vec![0.05f32; 18 * 18];
    let o = AggregatedOutputs {
        u: 0.4, theta_t: 0.6, theta_m: 0.05, theta_b: -0.7, beta_t: 0.2, beta_m: 0.4, beta_b: 0.25,
        a_t: 0.05, a_m: 0.12, a_b: 0.03, y: [1.3, 1.1, 0.9, 0.8, 0.9],
    };
    let grid = HalfGrid::new(18, 36);
    let mut g = c.benchmark_group("map_loss red-fox 18x36");
    g.bench_function("fiber tables + F (once per pair)", |b| b.iter(|| PairLoss::new(&FurBcsdf::new(p), 1, 0.3, &grid, &target)));
    let fiber = FurBcsdf::new(p);
    g.bench_function("F alone (fiber built)", |b| b.iter(|| PairLoss::new(&fiber, 1, 0.3, &grid, &target)));
    let l = PairLoss::new(&fiber, 1, 0.3, &grid, &target);
    g.bench_function("loss", |b| b.iter(|| l.loss(&o)));
    g.bench_function("loss + gradient (per step)", |b| b.iter(|| l.gradient(&o)));
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
