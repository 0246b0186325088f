//! # plot — small image and chart writers
//!
//! - [`colormap`]: a perceptually ordered colour ramp (viridis by 6 stops);
//! - [`heatmap`] / [`heatmap_png`]: a log-scaled heat map of a row-major grid;
//! - [`line_chart_svg`]: an SVG line chart ([`Chart`], [`Series`]) with linear or log axes, a
//!   legend and optional dashed reference lines ([`Guide`]);
//! - [`png_bytes`]: PNG encoding of an RGB image.
//!
//! Everything is produced in memory; callers write the bytes (in this workspace through
//! `bcsdf::io::write_atomic`, so no partial file is ever left under the final name).

use image::{ImageError, ImageFormat, Rgb, RgbImage};
use std::fmt::Write as _;

/// The colour at `t` ∈ [0, 1] (already clamped) of the piecewise-linear ramp through `stops`
/// (at least two, evenly spaced), per channel in the stops' own units.
fn ramp(stops: &[[f64; 3]], t: f64) -> [f64; 3] {
    let x = t * (stops.len() - 1) as f64;
    let i = (x.floor() as usize).min(stops.len() - 2);
    let f = x - i as f64;
    std::array::from_fn(|c| stops[i][c] * (1.0 - f) + stops[i + 1][c] * f)
}

/// A perceptually ordered colour map (approximation of viridis by 6 stops); `t` in [0, 1] (clamped,
/// non-finite → 0). For heat maps of positive quantities.
pub fn colormap(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 6] = [
        [68.0, 1.0, 84.0],
        [65.0, 68.0, 135.0],
        [42.0, 120.0, 142.0],
        [34.0, 168.0, 132.0],
        [122.0, 209.0, 81.0],
        [253.0, 231.0, 37.0],
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    ramp(&STOPS, t).map(|v| v.round() as u8)
}

/// A perceptually ordered false-colour ramp (black → blue → magenta → orange → yellow → white),
/// `t` in [0, 1] (clamped, non-finite → 1: an undefined error shows as the worst). For error maps.
pub fn false_colour(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 6] = [
        [0.0, 0.0, 0.0],
        [0.10, 0.05, 0.50],
        [0.60, 0.10, 0.60],
        [0.95, 0.40, 0.15],
        [1.0, 0.85, 0.15],
        [1.0, 1.0, 1.0],
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 1.0 };
    ramp(&STOPS, t).map(|v| (v * 255.0).round() as u8)
}

/// PNG bytes of `img`.
pub fn png_bytes(img: &RgbImage) -> Result<Vec<u8>, ImageError> {
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), ImageFormat::Png)?;
    Ok(bytes)
}

/// A heat map of `values` (row-major, `rows` × `cols`, row 0 at the bottom) on a log scale spanning
/// `decades` below the maximum (zero and below: the bottom colour), each cell `scale` pixels.
pub fn heatmap(values: &[f64], rows: usize, cols: usize, decades: f64, scale: u32) -> RgbImage {
    let max = values.iter().cloned().fold(0.0, f64::max);
    let mut img = RgbImage::new(cols as u32 * scale, rows as u32 * scale);
    for r in 0..rows {
        for c in 0..cols {
            let v = values[r * cols + c];
            let t = if v > 0.0 && max > 0.0 { 1.0 + (v / max).log10() / decades } else { 0.0 };
            let px = Rgb(colormap(t));
            for dy in 0..scale {
                for dx in 0..scale {
                    img.put_pixel(c as u32 * scale + dx, (rows - 1 - r) as u32 * scale + dy, px);
                }
            }
        }
    }
    img
}

/// [`heatmap`] encoded as PNG.
pub fn heatmap_png(values: &[f64], rows: usize, cols: usize, decades: f64, scale: u32) -> Result<Vec<u8>, ImageError> {
    png_bytes(&heatmap(values, rows, cols, decades, scale))
}

/// How a chart axis maps data to the page and where its ticks go.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// Linear over the data range; 5 equal intervals.
    Linear,
    /// [`Axis::Linear`] with the range extended to include 0.
    LinearFromZero,
    /// log10 over the data range (points ≤ 0 are dropped); 5 equal intervals labelled with values.
    Log,
    /// log10 with the range widened to whole decades (at least one); a tick at every decade,
    /// labelled `0.01` … `1000`, else `1eN`.
    LogDecades,
}

impl Axis {
    fn is_log(self) -> bool {
        matches!(self, Axis::Log | Axis::LogDecades)
    }

    /// The page-independent coordinate of a value: itself, or its log10.
    fn coord(self, v: f64) -> f64 {
        if self.is_log() { v.log10() } else { v }
    }

    /// Whether `v` can be drawn on this axis.
    fn accepts(self, v: f64) -> bool {
        v.is_finite() && (!self.is_log() || v > 0.0)
    }

    /// The coordinate range of the given coordinates, made non-empty.
    fn range(self, coords: impl Iterator<Item = f64>) -> (f64, f64) {
        let (mut lo, mut hi) = coords.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), c| (a.min(c), b.max(c)));
        match self {
            Axis::LogDecades => {
                if !(lo.is_finite() && hi.is_finite()) {
                    (lo, hi) = (0.0, 1.0);
                }
                (lo.floor(), hi.ceil().max(lo.floor() + 1.0))
            }
            _ => {
                if self == Axis::LinearFromZero {
                    lo = lo.min(0.0);
                }
                if !(hi > lo) {
                    hi = lo + 1.0;
                }
                (lo, hi)
            }
        }
    }

    /// Tick coordinates and labels over the coordinate range `(lo, hi)`.
    fn ticks(self, (lo, hi): (f64, f64)) -> Vec<(f64, String)> {
        match self {
            Axis::LogDecades => ((lo as i32)..=(hi as i32)).map(|d| (d as f64, decade_label(d))).collect(),
            _ => (0..=5)
                .map(|k| {
                    let c = lo + (hi - lo) * k as f64 / 5.0;
                    (c, fmt_tick(if self.is_log() { 10f64.powf(c) } else { c }))
                })
                .collect(),
        }
    }
}

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// A polyline, 2 px.
    Line,
    /// A dot (radius 3) at every point.
    Markers,
    /// Both.
    LineAndMarkers,
}

/// One series of a line chart.
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    /// Any SVG colour, e.g. `#1f77b4`.
    pub colour: &'static str,
    pub style: Style,
}

/// A dashed horizontal reference line at data value `y`, labelled just above it at the left.
#[derive(Clone, Debug)]
pub struct Guide {
    pub y: f64,
    pub label: String,
}

/// Where the legend goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Legend {
    /// Inside the plot area at its top right (a colour bar and the label per series).
    Inside,
    /// In the right margin (a line and the label per series): give [`Chart::margins`] room for it.
    /// The title is then centred over the plot area instead of the image.
    Right,
}

/// The layout of a line chart. [`Chart::new`] gives a 720 × 460 chart with a linear x axis, a linear
/// y axis from zero, grid lines at the y ticks only and the legend inside.
#[derive(Clone, Debug)]
pub struct Chart<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub x_axis: Axis,
    pub y_axis: Axis,
    /// Vertical grid lines at the x ticks as well.
    pub x_grid: bool,
    pub legend: Legend,
    /// Image width and height.
    pub size: (f64, f64),
    /// Left, right, top and bottom margins around the plot area.
    pub margins: [f64; 4],
    pub guides: Vec<Guide>,
}

impl<'a> Chart<'a> {
    pub fn new(title: &'a str, x_label: &'a str, y_label: &'a str) -> Self {
        Self {
            title,
            x_label,
            y_label,
            x_axis: Axis::Linear,
            y_axis: Axis::LinearFromZero,
            x_grid: false,
            legend: Legend::Inside,
            size: (720.0, 460.0),
            margins: [70.0, 20.0, 40.0, 55.0],
            guides: Vec::new(),
        }
    }
}

/// The chart as an SVG document. Points that an axis cannot show (non-finite, or ≤ 0 on a log
/// axis) are skipped; every series still gets its polyline element (possibly empty). Text is
/// XML-escaped.
pub fn line_chart_svg(chart: &Chart<'_>, series: &[Series]) -> String {
    let (w, h) = chart.size;
    let [ml, mr, mt, mb] = chart.margins;
    let (xa, ya) = (chart.x_axis, chart.y_axis);
    let valid = |p: &&(f64, f64)| xa.accepts(p.0) && ya.accepts(p.1);
    let all = || series.iter().flat_map(|s| s.points.iter()).filter(valid);
    let (x0, x1) = xa.range(all().map(|p| xa.coord(p.0)));
    let (y0, y1) = ya.range(all().map(|p| ya.coord(p.1)));
    let px = |x: f64| ml + (xa.coord(x) - x0) / (x1 - x0) * (w - ml - mr);
    let py = |y: f64| h - mb - (ya.coord(y) - y0) / (y1 - y0) * (h - mt - mb);
    // Page position of a tick coordinate (x ticks of equal intervals are placed exactly).
    let tick_px = |c: f64, k: usize| if xa == Axis::LogDecades { ml + (c - x0) / (x1 - x0) * (w - ml - mr) } else { ml + (w - ml - mr) * k as f64 / 5.0 };
    let tick_py = |c: f64| h - mb - (c - y0) / (y1 - y0) * (h - mt - mb);
    let title_x = match chart.legend {
        Legend::Inside => w / 2.0,
        Legend::Right => (ml + w - mr) / 2.0,
    };

    let mut s = String::new();
    let _ = writeln!(s, r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">"#);
    let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
    let _ = writeln!(s, r#"<text x="{title_x}" y="22" text-anchor="middle" font-size="15">{}</text>"#, esc(chart.title));
    let _ = writeln!(s, r#"<line x1="{ml}" y1="{}" x2="{}" y2="{}" stroke="black"/>"#, h - mb, w - mr, h - mb);
    let _ = writeln!(s, r#"<line x1="{ml}" y1="{mt}" x2="{ml}" y2="{}" stroke="black"/>"#, h - mb);
    let (xt, yt) = (xa.ticks((x0, x1)), ya.ticks((y0, y1)));
    for k in 0..xt.len().max(yt.len()) {
        if let Some((c, label)) = xt.get(k) {
            let tick_x = tick_px(*c, k);
            if chart.x_grid {
                let _ = writeln!(s, r##"<line x1="{tick_x}" y1="{mt}" x2="{tick_x}" y2="{}" stroke="#ddd"/>"##, h - mb);
            }
            let _ = writeln!(s, r#"<text x="{tick_x}" y="{}" text-anchor="middle">{label}</text>"#, h - mb + 16.0);
        }
        if let Some((c, label)) = yt.get(k) {
            let tick_y = tick_py(*c);
            let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="end">{label}</text>"#, ml - 6.0, tick_y + 4.0);
            let _ = writeln!(s, r##"<line x1="{ml}" y1="{tick_y}" x2="{}" y2="{tick_y}" stroke="#ddd"/>"##, w - mr);
        }
    }
    let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#, (ml + w - mr) / 2.0, h - 12.0, esc(chart.x_label));
    let _ = writeln!(
        s,
        r#"<text x="16" y="{}" text-anchor="middle" transform="rotate(-90 16 {})">{}</text>"#,
        (mt + h - mb) / 2.0,
        (mt + h - mb) / 2.0,
        esc(chart.y_label)
    );
    for g in chart.guides.iter().filter(|g| ya.accepts(g.y)) {
        let y = py(g.y);
        if (mt..=h - mb).contains(&y) {
            let _ = writeln!(
                s,
                r##"<line x1="{ml}" y1="{y:.1}" x2="{}" y2="{y:.1}" stroke="#888" stroke-dasharray="5,4"/><text x="{}" y="{:.1}" fill="#666">{}</text>"##,
                w - mr,
                ml + 4.0,
                y - 4.0,
                esc(&g.label)
            );
        }
    }
    for (i, se) in series.iter().enumerate() {
        let pts: Vec<(f64, f64)> = se.points.iter().filter(valid).map(|p| (px(p.0), py(p.1))).collect();
        if se.style != Style::Markers {
            let d: Vec<String> = pts.iter().map(|p| format!("{:.1},{:.1}", p.0, p.1)).collect();
            let _ = writeln!(s, r#"<polyline fill="none" stroke="{}" stroke-width="2" points="{}"/>"#, se.colour, d.join(" "));
        }
        if se.style != Style::Line {
            for p in &pts {
                let _ = writeln!(s, r#"<circle cx="{:.1}" cy="{:.1}" r="3" fill="{}"/>"#, p.0, p.1, se.colour);
            }
        }
        let label = esc(&se.label);
        match chart.legend {
            Legend::Inside => {
                let ly = mt + 8.0 + 16.0 * i as f64;
                let _ = writeln!(s, r#"<rect x="{}" y="{}" width="12" height="4" fill="{}"/>"#, w - mr - 230.0, ly - 4.0, se.colour);
                let _ = writeln!(s, r#"<text x="{}" y="{}">{label}</text>"#, w - mr - 212.0, ly);
            }
            Legend::Right => {
                let ly = mt + 10.0 + 20.0 * i as f64;
                let _ = writeln!(
                    s,
                    r#"<line x1="{}" y1="{ly}" x2="{}" y2="{ly}" stroke="{}" stroke-width="2"/><text x="{}" y="{}">{label}</text>"#,
                    w - mr + 12.0,
                    w - mr + 36.0,
                    se.colour,
                    w - mr + 42.0,
                    ly + 4.0
                );
            }
        }
    }
    s.push_str("</svg>\n");
    s
}

/// XML-escapes text for an SVG document.
pub fn esc(t: &str) -> String {
    t.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn fmt_tick(v: f64) -> String {
    if v != 0.0 && (v.abs() >= 1e4 || v.abs() < 1e-2) {
        format!("{v:.1e}")
    } else {
        format!("{v:.3}").trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn decade_label(decade: i32) -> String {
    if (-2..=3).contains(&decade) { format!("{}", 10f64.powi(decade)) } else { format!("1e{decade}") }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colormap_ends_and_heatmap_layout() {
        assert_eq!(colormap(0.0), [68, 1, 84]);
        assert_eq!(colormap(1.0), [253, 231, 37]);
        assert_eq!(colormap(f64::NAN), colormap(0.0));
        // Row 0 at the bottom; the maximum gets the top colour, zero the bottom one.
        let img = heatmap(&[1.0, 0.0, 0.0, 0.0], 2, 2, 4.0, 3);
        assert_eq!(img.dimensions(), (6, 6));
        assert_eq!(img.get_pixel(0, 5).0, colormap(1.0));
        assert_eq!(img.get_pixel(5, 0).0, colormap(0.0));
        let png = heatmap_png(&[1.0, 0.1], 1, 2, 2.0, 1).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        // The same bytes as encoding through `DynamicImage` (the simulator's former path).
        let mut dynamic = Vec::new();
        image::DynamicImage::ImageRgb8(img.clone()).write_to(&mut std::io::Cursor::new(&mut dynamic), ImageFormat::Png).unwrap();
        assert_eq!(png_bytes(&img).unwrap(), dynamic);
    }

    #[test]
    fn line_chart_axes_series_and_legend() {
        let series = [
            Series { label: "a < b".into(), points: vec![(1.0, 2.0), (10.0, 4.0), (f64::NAN, 1.0)], colour: "#333", style: Style::Markers },
            Series { label: "fit".into(), points: vec![(1.0, 1.0), (100.0, 3.0)], colour: "#1f77b4", style: Style::Line },
        ];
        let chart = Chart::new("T & t", "x", "y");
        let svg = line_chart_svg(&chart, &series);
        assert_eq!(svg.matches("<circle").count(), 2);
        assert_eq!(svg.matches("<polyline").count(), 1);
        assert!(svg.contains(">T &amp; t</text>") && svg.contains(">a &lt; b</text>"));
        // y from zero: the lowest tick label is 0; 5 intervals on each axis.
        assert!(svg.contains(r#"text-anchor="end">0</text>"#));
        assert_eq!(svg.matches(r##"stroke="#ddd""##).count(), 6);

        let chart = Chart {
            x_axis: Axis::LogDecades,
            y_axis: Axis::LogDecades,
            x_grid: true,
            legend: Legend::Right,
            margins: [80.0, 170.0, 40.0, 55.0],
            guides: vec![Guide { y: 2.0, label: "target".into() }],
            ..Chart::new("log", "s", "err")
        };
        let mut s2 = series.clone();
        s2[1].points.push((0.0, 1.0)); // not drawable on a log axis
        s2[1].style = Style::LineAndMarkers;
        let svg = line_chart_svg(&chart, &s2);
        // x: decades 0..2 (1, 10, 100), y: 0..1 (1, 10); grid lines on both.
        for label in [">1</text>", ">10</text>", ">100</text>"] {
            assert!(svg.contains(label), "{label}\n{svg}");
        }
        assert_eq!(svg.matches(r##"stroke="#ddd""##).count(), 5);
        assert_eq!(svg.matches("<circle").count(), 4);
        assert!(svg.contains("stroke-dasharray") && svg.contains(">target</text>"));
        assert_eq!(decade_label(-3), "1e-3");
        assert_eq!(fmt_tick(0.25), "0.25");
        assert_eq!(fmt_tick(12345.0), "1.2e4");
    }
}
