//! ns per inference: the inference kernel (single, 8 lanes, batch 1024) and burn flex (batch 1 and
//! 1024), in one run, on the embedded default model. Also measures this CPU's f32 FMA peak to give
//! the floor for the 3 900 multiply-adds of one inference.
//!
//! `cargo bench -p trainer --bench kernel`

use bcsdf::aggregated::INPUT_COUNT;
use bcsdf::aggregated::domain::sample_input;
use bcsdf::sampling::Rng;
use burn::prelude::*;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use inference::{Mlp, Weights, MULTIPLY_ADDS};
use std::hint::black_box;
use std::time::{Duration, Instant};
use trainer::encode::network_inputs;
use trainer::model::Mlp as BurnMlp;

/// f32 FMAs per nanosecond on one core, from 12 independent 8-wide accumulator chains.
fn fma_peak_per_ns() -> Option<f64> {
    #[cfg(target_arch = "x86_64")]
    {
        if !(std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")) {
            return None;
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn chains(iters: usize, a: [f32; 8], b: [f32; 8]) -> f32 {
            let mut acc = [[0.5f32; 8]; 12];
            for _ in 0..iters {
                for r in acc.iter_mut() {
                    for l in 0..8 {
                        r[l] = r[l].mul_add(a[l], b[l]);
                    }
                }
            }
            acc.iter().flatten().sum()
        }
        let iters = 20_000_000;
        let (a, b) = (black_box([0.999_9f32; 8]), black_box([1e-4f32; 8]));
        // SAFETY: AVX2 and FMA were detected above.
        let _ = unsafe { chains(iters / 10, a, b) };
        let t = Instant::now();
        let s = unsafe { chains(iters, a, b) };
        black_box(s);
        Some((iters * 96) as f64 / t.elapsed().as_nanos() as f64)
    }
    #[cfg(not(target_arch = "x86_64"))]
    None
}

fn inputs(n: usize) -> Vec<[f32; INPUT_COUNT]> {
    let mut rng = Rng::new(42);
    (0..n).map(|_| sample_input(&mut rng).map(|v| v as f32)).collect()
}

/// Best (minimum) ns per inference over `reps` repetitions of `iters` calls of `f`, each call
/// doing `per_call` inferences: the minimum is the figure least disturbed by other processes.
fn min_ns(reps: usize, iters: usize, per_call: usize, mut f: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        for _ in 0..iters {
            f();
        }
        best = best.min(t.elapsed().as_nanos() as f64 / (iters * per_call) as f64);
    }
    best
}

/// The side-by-side table (min of repetitions), printed before criterion's own statistics.
fn table(weights: &Weights, kernel: &Mlp, xs: &[[f32; INPUT_COUNT]]) {
    let device = Device::flex();
    let model = BurnMlp::from_weights(weights, &device);
    let norm: Vec<[f32; INPUT_COUNT]> = xs.iter().map(network_inputs).collect();
    let flat: Vec<f32> = norm.iter().flatten().copied().collect();
    let mut i = 0usize;
    let single = min_ns(30, 20_000, 1, || {
        i = (i + 1) & 1023;
        black_box(kernel.forward(black_box(&xs[i])));
    });
    let raw = min_ns(30, 20_000, 1, || {
        i = (i + 1) & 1023;
        black_box(kernel.forward_raw(black_box(&xs[i])));
    });
    let lanes = min_ns(30, 2_500, 8, || {
        i = (i + 8) & 1015;
        let x: &[[f32; INPUT_COUNT]; 8] = xs[i..i + 8].try_into().unwrap();
        black_box(kernel.forward_lanes(black_box(x)));
    });
    let mut out = vec![[0f32; 15]; 1024];
    let batch = min_ns(30, 20, 1024, || {
        kernel.forward_batch(black_box(xs), &mut out).unwrap();
        black_box(&out);
    });
    let burn1 = min_ns(15, 2_000, 1, || {
        i = (i + 1) & 1023;
        let t = Tensor::<2>::from_data(TensorData::new(norm[i].to_vec(), [1, INPUT_COUNT]), &device);
        black_box(model.forward(t).into_data());
    });
    let burn1024 = min_ns(15, 20, 1024, || {
        let t = Tensor::<2>::from_data(TensorData::new(flat.clone(), [1024, INPUT_COUNT]), &device);
        black_box(model.forward(t).into_data());
    });
    let floor = fma_peak_per_ns().map(|p| MULTIPLY_ADDS as f64 / p);
    println!("\n| case | ns / inference | burn batch 1 / this | this / FMA floor |");
    println!("|---|---:|---:|---:|");
    for (name, v) in [
        ("kernel single (decoded)", single),
        ("kernel single raw", raw),
        ("kernel 8 lanes (decoded)", lanes),
        ("kernel batch 1024 (decoded)", batch),
        ("burn flex batch 1", burn1),
        ("burn flex batch 1024", burn1024),
    ] {
        let f = floor.map(|f| format!("{:.2}", v / f)).unwrap_or_else(|| "-".into());
        println!("| {name} | {v:.1} | {:.1}x | {f} |", burn1 / v);
    }
    if let Some(f) = floor {
        println!("FMA floor for {MULTIPLY_ADDS} multiply-adds: {f:.1} ns (min-of-repetitions timings)\n");
    }
}

fn bench(c: &mut Criterion) {
    let weights = Weights::from_bytes(inference::DEFAULT_MODEL_BYTES).expect("embedded model");
    let kernel = Mlp::from_weights(&weights);
    if let Some(peak) = fma_peak_per_ns() {
        println!(
            "FMA peak (one core, AVX2 f32): {peak:.1} FMA/ns -> floor for {MULTIPLY_ADDS} multiply-adds: {:.1} ns per inference",
            MULTIPLY_ADDS as f64 / peak
        );
    }
    println!("kernel path: {}", kernel.path_name());
    let xs = inputs(1024);
    table(&weights, &kernel, &xs);
    let mut g = c.benchmark_group("mlp");
    g.sample_size(20).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(2));

    g.throughput(Throughput::Elements(1));
    let mut i = 0usize;
    g.bench_function("kernel/single", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(kernel.forward(black_box(&xs[i])))
        })
    });
    g.bench_function("kernel/single_raw", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(kernel.forward_raw(black_box(&xs[i])))
        })
    });
    g.throughput(Throughput::Elements(8));
    g.bench_function("kernel/lanes8", |b| {
        b.iter(|| {
            i = (i + 8) & 1015;
            let x: &[[f32; INPUT_COUNT]; 8] = xs[i..i + 8].try_into().unwrap();
            black_box(kernel.forward_lanes(black_box(x)))
        })
    });
    g.throughput(Throughput::Elements(1024));
    let mut out = vec![[0f32; 15]; 1024];
    g.bench_function(BenchmarkId::new("kernel/batch", 1024), |b| {
        b.iter(|| {
            kernel.forward_batch(black_box(&xs), &mut out).unwrap();
            black_box(&out);
        })
    });

    let device = Device::flex();
    let model = BurnMlp::from_weights(&weights, &device);
    let norm: Vec<[f32; INPUT_COUNT]> = xs.iter().map(network_inputs).collect();
    g.throughput(Throughput::Elements(1));
    g.bench_function(BenchmarkId::new("burn_flex/batch", 1), |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            let t = Tensor::<2>::from_data(TensorData::new(norm[i].to_vec(), [1, INPUT_COUNT]), &device);
            black_box(model.forward(t).into_data())
        })
    });
    g.throughput(Throughput::Elements(1024));
    let flat: Vec<f32> = norm.iter().flatten().copied().collect();
    g.bench_function(BenchmarkId::new("burn_flex/batch", 1024), |b| {
        b.iter(|| {
            let t = Tensor::<2>::from_data(TensorData::new(flat.clone(), [1024, INPUT_COUNT]), &device);
            black_box(model.forward(t).into_data())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
