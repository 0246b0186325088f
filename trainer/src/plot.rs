//! A small loss-curve plot drawn directly with `image` (no font, no plotting stack): log-scaled y
//! with grey lines at every decade, x = epoch. Blue: training loss, red: validation loss, green
//! tick: the best epoch.

use crate::train::EpochRecord;
use image::{Rgb, RgbImage};

const W: u32 = 800;
const H: u32 = 500;
const M: i64 = 40;

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && (x as u32) < W && (y as u32) < H {
        img.put_pixel(x as u32, y as u32, c);
    }
}

fn line(img: &mut RgbImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: Rgb<u8>) {
    let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = ((x0 + t * (x1 - x0)).round() as i64, (y0 + t * (y1 - y0)).round() as i64);
        for (dx, dy) in [(0, 0), (1, 0), (0, 1)] {
            put(img, x + dx, y + dy, c);
        }
    }
}

/// Renders the curve; `best_epoch` gets a vertical green tick.
pub fn loss_plot(history: &[EpochRecord], best_epoch: usize) -> RgbImage {
    let mut img = RgbImage::from_pixel(W, H, Rgb([255, 255, 255]));
    let vals: Vec<f64> = history
        .iter()
        .flat_map(|r| [r.train_loss, r.val_loss])
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let (lo, hi) = if vals.is_empty() {
        (1e-3, 1.0)
    } else {
        let lo = vals.iter().cloned().fold(f64::INFINITY, f64::min).log10().floor();
        let hi = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max).log10().ceil();
        (10f64.powf(lo), 10f64.powf(hi.max(lo + 1.0)))
    };
    let (x0, x1, y0, y1) = (M as f64, (W as i64 - M) as f64, (H as i64 - M) as f64, M as f64);
    let n = history.len().max(2) - 1;
    let px = |e: usize| x0 + (x1 - x0) * e as f64 / n as f64;
    let py = |v: f64| y0 + (y1 - y0) * (v.max(lo).log10() - lo.log10()) / (hi.log10() - lo.log10());
    let mut d = lo;
    while d <= hi * 1.0001 {
        line(&mut img, (x0, py(d)), (x1, py(d)), Rgb([220, 220, 220]));
        d *= 10.0;
    }
    let black = Rgb([0, 0, 0]);
    line(&mut img, (x0, y0), (x1, y0), black);
    line(&mut img, (x0, y0), (x0, y1), black);
    if history.len() > best_epoch {
        let bx = px(best_epoch);
        line(&mut img, (bx, y0), (bx, y0 - 15.0), Rgb([0, 160, 0]));
    }
    type Curve = (fn(&EpochRecord) -> f64, Rgb<u8>);
    let curves: [Curve; 2] =
        [(|r| r.train_loss, Rgb([30, 80, 220])), (|r| r.val_loss, Rgb([220, 40, 40]))];
    for (get, c) in curves {
        for (i, w) in history.windows(2).enumerate() {
            line(&mut img, (px(i), py(get(&w[0]))), (px(i + 1), py(get(&w[1]))), c);
        }
    }
    img
}

/// Encodes the plot as PNG bytes.
pub fn loss_plot_png(history: &[EpochRecord], best_epoch: usize) -> anyhow::Result<Vec<u8>> {
    Ok(::plot::png_bytes(&loss_plot(history, best_epoch))?)
}
