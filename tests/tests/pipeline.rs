//! The whole pipeline in miniature: simulate bundle RDMs and fit them into dataset shards, train
//! the network a few epochs, export the weights, check the hand-written kernel against burn, and
//! render a small image with the aggregated method and the trained model.

use renderer::accel::BvhKind;
use renderer::lod::{LodOptions, Method};
use renderer::{render, Settings};
use renderer::scene::Scene;
use simulator::bundle::Placement;
use simulator::dataset::{run_shard, shard_paths, Absorption, DatasetSettings, SampleBudget};
use std::sync::atomic::AtomicBool;
use trainer::train::{train, TrainConfig};

#[test]
fn simulate_fit_train_export_parity_render() {
    let dir = std::env::temp_dir().join(format!("furlod-pipeline-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);

    // 1. Simulate and fit: 2 shards × 10 bundles, 3 pairs each (one per colour channel).
    let s = DatasetSettings {
        samples: 20,
        shard_size: 10,
        budget: SampleBudget { rays: 4000, max_interactions: 40_000, n_theta: 8, n_phi: 16, realisations: 2, placement: Placement::Clumped },
        absorption: Absorption::Cubic,
        seed: 5,
        max_fit_error: 0.9,
        command: "pipeline test".into(),
    };
    let mut pairs = 0;
    for j in 0..2 {
        pairs += run_shard(&dir, j, &s, &|| {}).unwrap().expect("a new shard").pairs;
    }
    assert!(pairs >= 30, "only {pairs} of 60 fits kept");
    let paths: Vec<_> = (0..2).flat_map(|j| { let (t, v) = shard_paths(&dir, j); [t, v] }).collect();
    let data = bcsdf::shard::read_shards(&paths).unwrap();
    assert_eq!(data.len(), pairs);
    assert!(data.fit_error.iter().all(|e| e.is_finite() && *e <= 0.9));

    // 2. Train a few epochs: the validation loss must fall below its starting value.
    let cfg = TrainConfig { max_epochs: 40, batch_size: 8, lr: 3e-3, lr_min: 1e-4, val_fraction: 0.2, patience: 1000, seed: 2, progress: false, weight_decay: 0.0, energy_weight: 1.0, map_weight: 0.0, lossless_weight: 0.0 };
    let res = train(&data, &cfg).unwrap();
    assert!(res.history.iter().all(|h| h.train_loss.is_finite() && h.val_loss.is_finite()));
    assert!(res.best_val_loss < res.history[0].val_loss, "{:?}", &res.history[..3]);

    // 3. Export, reload with the inference crate, and check parity with burn.
    let model_path = dir.join("model.safetensors");
    trainer::save(&model_path, &data, &cfg, &res, "pipeline test").unwrap();
    let kernel = inference::Mlp::load(&model_path).unwrap();
    let report = trainer::parity::run(&res.weights, &kernel, &trainer::parity::inputs(9000, 1));
    assert!(report.passed(), "{report}");

    // 4. Render a small aggregated image with the trained model.
    let src = renderer::builtins::builtin("furball").unwrap();
    let spec = renderer::parse(&src, "furball").unwrap();
    let mut scene = Scene::build_lod(&spec, "furball", std::path::Path::new("."), BvhKind::default(), LodOptions { method: Method::Aggregated, group_size: 8, ..LodOptions::default() }).unwrap();
    scene.set_model(std::sync::Arc::from(kernel)).unwrap();
    let img = render(&scene, &Settings { width: 16, height: 16, spp: 2, max_depth: 32, seed: 1, tile: 8, ..Default::default() }, &AtomicBool::new(false), &|| {});
    assert_eq!(img.counters.invalid_samples, 0);
    assert_eq!(img.counters.inference_errors, 0);
    assert!(img.counters.network_calls > 0);
    assert!(img.pixels.iter().all(|p| p.is_finite() && p.0.iter().all(|&c| c >= 0.0)));
    assert!(renderer::mean_radiance(&img).iter().all(|&c| c > 0.0));
    let _ = std::fs::remove_dir_all(&dir);
}
