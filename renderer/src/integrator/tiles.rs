//! The image loop: tiles on the rayon pool, samples per pixel from the pixel's own stream.

use super::path::trace;
use super::counters::Counters;
use super::settings::Settings;
use crate::scene::Scene;
use crate::material::Material;
use bcsdf::sampling::Rng;
use bcsdf::Rgb;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// The rendered image and what it cost.
#[derive(Clone, Debug)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    /// Mean radiance per pixel, row-major, y down.
    pub pixels: Vec<Rgb>,
    /// Variance of each pixel's mean (of the channel mean), for noise-aware tests.
    pub variance: Vec<f64>,
    /// Whether the pixel was rendered (false only after an interruption).
    pub done: Vec<bool>,
    pub counters: Counters,
    pub tiles_done: u32,
    pub tiles_total: u32,
    pub interrupted: bool,
    pub render_s: f64,
}

struct TileOut {
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    sum: Vec<Rgb>,
    var: Vec<f64>,
    counters: Counters,
}

/// Renders `scene` on the current rayon pool. `cancel` stops scheduling new tiles (tiles in
/// flight finish); `on_tile` is called after each finished tile (progress).
pub fn render(scene: &Scene, s: &Settings, cancel: &AtomicBool, on_tile: &(dyn Fn() + Sync)) -> Image {
    use rayon::prelude::*;
    let t0 = Instant::now();
    // The fur materials' azimuthal tables now (tens of ms each), not row by row on the first rays.
    scene.materials().par_iter().for_each(|m| {
        if let Material::Fur(f) = m {
            f.tabulate();
        }
    });
    let (w, h) = (s.width, s.height);
    let ts = s.tile.max(1);
    let mut tiles = Vec::new();
    for ty in (0..h).step_by(ts as usize) {
        for tx in (0..w).step_by(ts as usize) {
            tiles.push((tx, ty, ts.min(w - tx), ts.min(h - ty)));
        }
    }
    let aspect = w as f64 / h as f64;
    let spp = s.spp.max(1);
    let outs: Vec<Option<TileOut>> = tiles
        .par_iter()
        .map(|&(x0, y0, tw, th)| {
            if cancel.load(Ordering::Relaxed) {
                return None;
            }
            let mut counters = Counters::default();
            let mut sum = Vec::with_capacity((tw * th) as usize);
            let mut var = Vec::with_capacity((tw * th) as usize);
            for y in y0..y0 + th {
                for x in x0..x0 + tw {
                    let mut rng = Rng::for_stream(s.seed, y as u64 * w as u64 + x as u64);
                    let mut acc = Rgb::ZERO;
                    let mut s1 = 0.0;
                    let mut s2 = 0.0;
                    for _ in 0..spp {
                        let (jx, jy) = (rng.uniform(), rng.uniform());
                        let ray = scene.camera().ray((x as f64 + jx) / w as f64, (y as f64 + jy) / h as f64, aspect);
                        let v = trace(scene, ray, &mut rng, s, &mut counters);
                        if v.is_finite() {
                            acc += v;
                            let m = v.mean();
                            s1 += m;
                            s2 += m * m;
                        } else {
                            counters.invalid_samples += 1;
                        }
                    }
                    let n = spp as f64;
                    sum.push(acc / n);
                    let mean = s1 / n;
                    var.push(if spp > 1 { ((s2 / n - mean * mean).max(0.0)) / (n - 1.0) } else { 0.0 });
                }
            }
            on_tile();
            Some(TileOut { x0, y0, w: tw, h: th, sum, var, counters })
        })
        .collect();
    let npx = (w * h) as usize;
    let mut img = Image {
        width: w,
        height: h,
        pixels: vec![Rgb::ZERO; npx],
        variance: vec![0.0; npx],
        done: vec![false; npx],
        counters: Counters::default(),
        tiles_done: 0,
        tiles_total: tiles.len() as u32,
        interrupted: false,
        render_s: 0.0,
    };
    for t in outs.into_iter().flatten() {
        img.tiles_done += 1;
        img.counters.add(&t.counters);
        for j in 0..t.h {
            for i in 0..t.w {
                let k = ((t.y0 + j) * w + t.x0 + i) as usize;
                let l = (j * t.w + i) as usize;
                img.pixels[k] = t.sum[l];
                img.variance[k] = t.var[l];
                img.done[k] = true;
            }
        }
    }
    img.interrupted = img.tiles_done < img.tiles_total;
    img.render_s = t0.elapsed().as_secs_f64();
    img
}

