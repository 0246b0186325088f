//! Property test (proptest, fixed seed): a render does not depend on the thread count. Tiny
//! images of `furball` with every fur method, random seeds, sizes, tile edges and spp, rendered
//! on 1 and on 2 rayon threads, must be bit-identical (pixels and counters).

use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use renderer::accel::BvhKind;
use renderer::lod::{LodOptions, Method};
use renderer::{render, Image, Scene, Settings};
use std::sync::atomic::AtomicBool;
use std::sync::OnceLock;

const METHODS: [Method; 4] = [Method::Reference, Method::Naive, Method::Aggregated, Method::Lod];

fn scenes() -> &'static Vec<Scene> {
    static SCENES: OnceLock<Vec<Scene>> = OnceLock::new();
    SCENES.get_or_init(|| {
        let l = renderer::load("furball").unwrap();
        METHODS
            .iter()
            .map(|&method| {
                let lod = LodOptions { method, group_size: 8, image_height: 16, ..Default::default() };
                Scene::build_lod(&l.spec, &l.name, &l.base_dir, BvhKind::default(), lod).unwrap()
            })
            .collect()
    })
}

fn run(scene: &Scene, s: &Settings, threads: usize) -> Image {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| render(scene, s, &AtomicBool::new(false), &|| {}))
}

proptest! {
    #![proptest_config(Config { cases: 48, rng_seed: RngSeed::Fixed(0x5eed_1402), failure_persistence: None, ..Config::default() })]

    #[test]
    fn identical_across_thread_counts(m in 0..METHODS.len(), seed in any::<u64>(), width in 1u32..=16, height in 1u32..=16, tile in 1u32..=9, spp in 1u32..=2) {
        let scene = &scenes()[m];
        let s = Settings { width, height, spp, max_depth: 16, seed, tile, ..Settings::default() };
        let a = run(scene, &s, 1);
        let b = run(scene, &s, 2);
        let bits = |img: &Image| img.pixels.iter().flat_map(|p| p.0.map(f64::to_bits)).collect::<Vec<u64>>();
        prop_assert_eq!(bits(&a), bits(&b), "{:?} seed {} {}x{} tile {} spp {}", METHODS[m], seed, width, height, tile, spp);
        prop_assert_eq!(format!("{:?}", a.counters), format!("{:?}", b.counters));
    }
}
