//! Minimal image and chart output: heat-map PNGs and SVG line charts with labelled axes.

use crate::io::write_atomic;
use std::fmt::Write as _;
use std::path::Path;

/// A perceptually ordered colour map (approximation of viridis by 6 stops).
pub fn colormap(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 6] = [
        [68.0, 1.0, 84.0],
        [65.0, 68.0, 135.0],
        [42.0, 120.0, 142.0],
        [34.0, 168.0, 132.0],
        [122.0, 209.0, 81.0],
        [253.0, 231.0, 37.0],
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * (STOPS.len() - 1) as f64;
    let i = (t as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    std::array::from_fn(|c| (STOPS[i][c] * (1.0 - f) + STOPS[i + 1][c] * f).round() as u8)
}

/// Writes a heat map of `values` (row-major, `rows` × `cols`, row 0 at the bottom) on a log scale
/// spanning `decades` below the maximum, each cell `scale` pixels.
pub fn heatmap_png(path: &Path, values: &[f64], rows: usize, cols: usize, decades: f64, scale: u32) -> anyhow::Result<()> {
    let max = values.iter().cloned().fold(0.0, f64::max);
    let mut img = image::RgbImage::new(cols as u32 * scale, rows as u32 * scale);
    for r in 0..rows {
        for c in 0..cols {
            let v = values[r * cols + c];
            let t = if v > 0.0 && max > 0.0 { 1.0 + (v / max).log10() / decades } else { 0.0 };
            let px = image::Rgb(colormap(t));
            for dy in 0..scale {
                for dx in 0..scale {
                    img.put_pixel(c as u32 * scale + dx, (rows - 1 - r) as u32 * scale + dy, px);
                }
            }
        }
    }
    let mut bytes = Vec::new();
    image::DynamicImage::ImageRgb8(img).write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)?;
    write_atomic(path, &bytes)
}

/// One series of a line chart.
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub colour: &'static str,
    /// Draw markers instead of a line.
    pub markers: bool,
}

/// Writes an SVG chart; `log_x` plots x on a log10 axis.
pub fn line_chart_svg(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[Series], log_x: bool) -> anyhow::Result<()> {
    let (w, h, ml, mr, mt, mb) = (720.0, 460.0, 70.0, 20.0, 40.0, 55.0);
    let tx = |x: f64| if log_x { x.max(1e-300).log10() } else { x };
    let pts = series.iter().flat_map(|s| s.points.iter()).filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in pts {
        x0 = x0.min(tx(p.0));
        x1 = x1.max(tx(p.0));
        y0 = y0.min(p.1);
        y1 = y1.max(p.1);
    }
    if !(x1 > x0) {
        x1 = x0 + 1.0;
    }
    y0 = y0.min(0.0);
    if !(y1 > y0) {
        y1 = y0 + 1.0;
    }
    let px = |x: f64| ml + (tx(x) - x0) / (x1 - x0) * (w - ml - mr);
    let py = |y: f64| h - mb - (y - y0) / (y1 - y0) * (h - mt - mb);
    let mut s = String::new();
    let _ = writeln!(s, r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#);
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(s, r#"<text x="{}" y="22" text-anchor="middle" font-size="15">{title}</text>"#, w / 2.0);
    let _ = writeln!(s, r#"<line x1="{ml}" y1="{}" x2="{}" y2="{}" stroke="black"/>"#, h - mb, w - mr, h - mb);
    let _ = writeln!(s, r#"<line x1="{ml}" y1="{mt}" x2="{ml}" y2="{}" stroke="black"/>"#, h - mb);
    for k in 0..=5 {
        let fx = x0 + (x1 - x0) * k as f64 / 5.0;
        let xv = if log_x { 10f64.powf(fx) } else { fx };
        let tick_x = ml + (w - ml - mr) * k as f64 / 5.0;
        let _ = writeln!(s, r#"<text x="{tick_x}" y="{}" text-anchor="middle">{}</text>"#, h - mb + 16.0, fmt_tick(xv));
        let fy = y0 + (y1 - y0) * k as f64 / 5.0;
        let tick_y = py(fy);
        let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="end">{}</text>"#, ml - 6.0, tick_y + 4.0, fmt_tick(fy));
        let _ = writeln!(s, r##"<line x1="{ml}" y1="{tick_y}" x2="{}" y2="{tick_y}" stroke="#ddd"/>"##, w - mr);
    }
    let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="middle">{x_label}</text>"#, (ml + w - mr) / 2.0, h - 12.0);
    let _ = writeln!(s, r#"<text x="16" y="{}" text-anchor="middle" transform="rotate(-90 16 {})">{y_label}</text>"#, (mt + h - mb) / 2.0, (mt + h - mb) / 2.0);
    for (i, se) in series.iter().enumerate() {
        let valid: Vec<&(f64, f64)> = se.points.iter().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
        if se.markers {
            for p in &valid {
                let _ = writeln!(s, r#"<circle cx="{:.1}" cy="{:.1}" r="3" fill="{}"/>"#, px(p.0), py(p.1), se.colour);
            }
        } else {
            let d: Vec<String> = valid.iter().map(|p| format!("{:.1},{:.1}", px(p.0), py(p.1))).collect();
            let _ = writeln!(s, r#"<polyline fill="none" stroke="{}" stroke-width="2" points="{}"/>"#, se.colour, d.join(" "));
        }
        let ly = mt + 8.0 + 16.0 * i as f64;
        let _ = writeln!(s, r#"<rect x="{}" y="{}" width="12" height="4" fill="{}"/>"#, w - mr - 230.0, ly - 4.0, se.colour);
        let _ = writeln!(s, r#"<text x="{}" y="{}">{}</text>"#, w - mr - 212.0, ly, se.label);
    }
    s.push_str("</svg>\n");
    write_atomic(path, s.as_bytes())
}

fn fmt_tick(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e4 || v.abs() < 1e-2) { format!("{v:.1e}") } else { format!("{v:.3}").trim_end_matches('0').trim_end_matches('.').to_string() }
}
