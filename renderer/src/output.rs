//! Image files (PNG, EXR), tone mapping and image comparison.
//!
//! Every file is written under a temporary name in the destination folder and renamed into
//! place, so an interrupted write never leaves a truncated image.

use anyhow::{bail, Context, Result};
use bcsdf::Rgb;
use std::path::Path;

/// Tone-mapping operator applied after exposure, before the sRGB transfer curve.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ToneMap {
    /// Clamp to [0, 1].
    Clamp,
    /// x / (1 + x).
    Reinhard,
    /// The Narkowicz fit of the ACES filmic curve.
    Aces,
}

pub fn tonemap(x: f64, op: ToneMap) -> f64 {
    let x = if x.is_finite() { x.max(0.0) } else { 0.0 };
    match op {
        ToneMap::Clamp => x.min(1.0),
        ToneMap::Reinhard => x / (1.0 + x),
        ToneMap::Aces => ((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14)).clamp(0.0, 1.0),
    }
}

pub fn srgb_encode(x: f64) -> u8 {
    let x = x.clamp(0.0, 1.0);
    let v = if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * x.powf(1.0 / 2.4) - 0.055 };
    (v * 255.0 + 0.5).floor().clamp(0.0, 255.0) as u8
}

/// Writes via `f(temp)` then renames onto `path` ([`bcsdf::io::write_atomic_with`]).
pub fn write_atomic(path: &Path, f: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    bcsdf::io::write_atomic_with(path, f)
}

/// Writes `text` to `path` atomically.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    write_atomic(path, |tmp| std::fs::write(tmp, text).with_context(|| format!("cannot write {}", path.display())))
}

/// 8-bit sRGB PNG of `pixels` after `× 2^exposure` and tone mapping.
pub fn write_png(path: &Path, w: u32, h: u32, pixels: &[Rgb], exposure: f64, op: ToneMap) -> Result<()> {
    let k = 2f64.powf(exposure);
    let mut buf = Vec::with_capacity(pixels.len() * 3);
    for p in pixels {
        for c in p.0 {
            buf.push(srgb_encode(tonemap(c * k, op)));
        }
    }
    write_png_rgb8(path, w, h, buf)
}

pub fn write_png_rgb8(path: &Path, w: u32, h: u32, buf: Vec<u8>) -> Result<()> {
    let img = image::RgbImage::from_raw(w, h, buf).context("image buffer size mismatch")?;
    write_atomic(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png).with_context(|| format!("cannot write {}", path.display()))
    })
}

/// Linear 32-bit float RGB EXR.
pub fn write_exr(path: &Path, w: u32, h: u32, pixels: &[Rgb]) -> Result<()> {
    let wu = w as usize;
    write_atomic(path, |tmp| {
        exr::prelude::write_rgb_file(tmp, wu, h as usize, |x, y| {
            let p = pixels[y * wu + x].0;
            let f = |v: f64| if v.is_finite() { v as f32 } else { 0.0 };
            (f(p[0]), f(p[1]), f(p[2]))
        })
        .with_context(|| format!("cannot write {}", path.display()))
    })
}

/// Reads the first RGB(A) layer of an EXR as linear RGB.
pub fn read_exr(path: &Path) -> Result<(u32, u32, Vec<Rgb>)> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read EXR {}", path.display()))?;
    read_exr_bytes(&bytes).with_context(|| format!("cannot read EXR {}", path.display()))
}

/// [`read_exr`] on a file held in memory (what `compare` reads, and what the fuzzer feeds).
pub fn read_exr_bytes(bytes: &[u8]) -> Result<(u32, u32, Vec<Rgb>)> {
    use exr::prelude::*;
    // The pixel buffer is allocated from the header's data window: refuse a window far larger
    // than the file could hold (deflate compresses at most ~1032:1) before allocating it.
    let meta = exr::meta::MetaData::read_from_buffered(std::io::Cursor::new(bytes), false)?;
    for h in meta.headers.iter() {
        let (w, ht) = (h.layer_size.width(), h.layer_size.height());
        let pixels = w as u128 * ht as u128;
        if pixels > 1024 * bytes.len() as u128 {
            bail!("the data window {w} × {ht} declares {pixels} pixels, far more than a {}-byte file can hold", bytes.len());
        }
        // A block is decompressed into a buffer of its declared size, whatever the data window:
        // a 1 × 1 image with 2²⁶ × 64 tiles made a 430-byte file allocate 128 MiB before `exr`
        // refused it (`tests --bin fuzz`, exr, seed 1). No EXR codec packs more than deflate's
        // 1032:1, so a block larger than that ratio allows cannot be in the file.
        let block_pixels = match h.blocks {
            exr::meta::BlockDescription::Tiles(t) => t.tile_size.0 as u128 * t.tile_size.1 as u128,
            exr::meta::BlockDescription::ScanLines => h.compression.scan_lines_per_block() as u128 * w as u128,
        };
        let block_bytes = block_pixels * h.channels.bytes_per_pixel as u128;
        if block_bytes > 1032 * bytes.len() as u128 + (1 << 20) {
            bail!("the header declares blocks of {block_bytes} bytes, far more than a {}-byte file can hold", bytes.len());
        }
    }
    let img = read()
        .no_deep_data()
        .largest_resolution_level()
        .rgba_channels(
            |res, _| (res.width(), vec![Rgb::ZERO; res.width() * res.height()]),
            |(w, px): &mut (usize, Vec<Rgb>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
                px[pos.y() * *w + pos.x()] = Rgb::new(r as f64, g as f64, b as f64);
            },
        )
        .first_valid_layer()
        .all_attributes()
        .from_buffered(std::io::Cursor::new(bytes))?;
    let size = img.layer_data.size;
    let (_, px) = img.layer_data.channel_data.pixels;
    Ok((size.width() as u32, size.height() as u32, px))
}

/// ε of the relative MSE: `mean((a − b)² / (b² + ε))` over pixels and channels, b the reference.
pub const REL_MSE_EPS: f64 = 1e-2;

/// Image-difference metrics.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Metrics {
    pub rel_mse: f64,
    pub mse: f64,
    /// 10·log10(1 / MSE), peak 1.0 in linear units; `null` in JSON for identical images.
    pub psnr_db: f64,
    pub rel_mse_eps: f64,
}

pub fn metrics(a: &[Rgb], b: &[Rgb]) -> Metrics {
    let mut se = 0.0;
    let mut rel = 0.0;
    for (p, q) in a.iter().zip(b) {
        for c in 0..3 {
            let d = p.0[c] - q.0[c];
            se += d * d;
            rel += d * d / (q.0[c] * q.0[c] + REL_MSE_EPS);
        }
    }
    let n = (a.len().max(1) * 3) as f64;
    let mse = se / n;
    let psnr = if mse > 0.0 { 10.0 * (1.0 / mse).log10() } else { f64::INFINITY };
    Metrics { rel_mse: rel / n, mse, psnr_db: psnr, rel_mse_eps: REL_MSE_EPS }
}

/// Per-pixel relative squared error (mean over channels).
pub fn rel_error_map(a: &[Rgb], b: &[Rgb]) -> Vec<f64> {
    a.iter()
        .zip(b)
        .map(|(p, q)| (0..3).map(|c| (p.0[c] - q.0[c]).powi(2) / (q.0[c] * q.0[c] + REL_MSE_EPS)).sum::<f64>() / 3.0)
        .collect()
}

/// Writes the false-colour error map, with a colour bar (0 at the left, `scale` at the right)
/// along the bottom 8 rows. Values ≥ `scale` saturate to white.
pub fn write_error_png(path: &Path, w: u32, h: u32, err: &[f64], scale: f64) -> Result<()> {
    if w == 0 || h == 0 {
        bail!("empty image");
    }
    let bar = 8u32.min(h);
    let mut buf = Vec::with_capacity((w * (h + bar)) as usize * 3);
    let s = if scale > 0.0 && scale.is_finite() { scale } else { 1.0 };
    for e in err {
        buf.extend_from_slice(&plot::false_colour(e / s));
    }
    for _ in 0..bar {
        for x in 0..w {
            buf.extend_from_slice(&plot::false_colour((x as f64 + 0.5) / w as f64));
        }
    }
    write_png_rgb8(path, w, h + bar, buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_and_tonemap() {
        assert_eq!(srgb_encode(0.0), 0);
        assert_eq!(srgb_encode(1.0), 255);
        assert_eq!(srgb_encode(0.215_861), 128);
        assert_eq!(tonemap(f64::NAN, ToneMap::Aces), 0.0);
        assert_eq!(tonemap(5.0, ToneMap::Clamp), 1.0);
        assert!((tonemap(1.0, ToneMap::Reinhard) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn exr_round_trip_and_metrics() {
        let dir = std::env::temp_dir().join(format!("furlod-out-{}", std::process::id()));
        let px: Vec<Rgb> = (0..12).map(|i| Rgb::new(i as f64 * 0.25, 1.0, 0.5)).collect();
        let p = dir.join("a.exr");
        write_exr(&p, 4, 3, &px).unwrap();
        let (w, h, back) = read_exr(&p).unwrap();
        assert_eq!((w, h), (4, 3));
        assert_eq!(back, px);
        let m = metrics(&px, &px);
        assert_eq!(m.mse, 0.0);
        let q: Vec<Rgb> = px.iter().map(|c| *c * 1.1).collect();
        let m = metrics(&q, &px);
        assert!(m.rel_mse > 0.0 && m.mse > 0.0 && m.psnr_db.is_finite());
        write_error_png(&dir.join("d.png"), 4, 3, &rel_error_map(&q, &px), 0.01).unwrap();
        assert!(dir.join("d.png").exists());
        // No temp files are left behind.
        let leftovers = std::fs::read_dir(&dir).unwrap().filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().ends_with(".tmp")).count();
        assert_eq!(leftovers, 0);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
