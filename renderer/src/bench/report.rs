//! The bench report files: `bench.csv`, `bench.svg`, `speedup.svg`, `summary.json`, `index.html`,
//! `table.md`.

use super::summary::{Row, Summary};
use crate::output::write_text;
use anyhow::Result;
use std::fmt::Write as _;

/// One sentence each: the two equal-quality speed-ups (table.md and index.html say them).
const PAPER_DEFINITION: &str = "equal quality (paper): for a method's render at a given spp, the time the reference needs to reach that render's corrected relMSE (interpolated on its curve, or from its relMSE = v/t fit outside it) divided by the render's time (Zhu et al.'s Fig. 1).";
const TARGET_DEFINITION: &str = "equal quality (target): the reference's time at its top spp divided by the time the method needs to reach the reference's corrected relMSE at that spp (interpolated on its curve, extrapolated ∝ 1/t below its lowest spp, or projected from its b + v/spp fit, marked ≈).";

/// The ground-truth noise line of table.md and index.html (plain text).
fn noise_text(s: &Summary) -> String {
    let mut t = format!(
        "Ground truth noise (two halves): n = {:.3e} relMSE (mean over pixels and channels of ((a − b)²/4)/(gt² + ε), a and b its two halves of {} spp), subtracted from every relMSE (clamped at {:.1e}); n / smallest measured relMSE = {:.3}.",
        s.ground_truth_noise, s.ground_truth.half_spp, s.corrected_floor, s.ground_truth_noise_ratio
    );
    if s.ground_truth_noise_high {
        t += " WARNING: above 1/10, the ground truth is too noisy for this table: raise --gt-spp.";
    }
    t
}

pub(super) fn write_outputs(s: &Summary) -> Result<()> {
    let out = &s.config.output;
    let mut csv = String::from("method,spp,seconds,rel_mse,mse,bounces_per_path,strands,segments,network_calls\n");
    for r in &s.rows {
        let _ = writeln!(csv, "{},{},{:.6},{:.6e},{:.6e},{:.4},{},{},{}", r.method.name(), r.spp, r.seconds, r.rel_mse, r.mse, r.bounces_per_path, r.strands, r.segments, r.network_calls);
    }
    write_text(&out.join("bench.csv"), &csv)?;
    write_text(&out.join("bench.svg"), &plot_svg(s))?;
    write_text(&out.join("speedup.svg"), &speedup_svg(s))?;
    // serde_json writes non-finite numbers (no reference in the run) as null.
    let v = serde_json::to_value(s)?;
    write_text(&out.join("summary.json"), &(serde_json::to_string_pretty(&v)? + "\n"))?;
    write_text(&out.join("index.html"), &html(s))?;
    write_text(&out.join("table.md"), &markdown_table(s))?;
    Ok(())
}

/// The per-method table as Markdown (what the READMEs and notes quote), with the command.
pub fn markdown_table(s: &Summary) -> String {
    let mut o = String::new();
    let target = match (s.target_rel_mse, s.target_seconds) {
        (Some(e), Some(t)) => format!("target corrected relMSE {e:.4} = reference at its top spp in {t:.2} s"),
        _ => "no reference in the run".to_string(),
    };
    let _ = writeln!(o, "**{}** (`{}`; {target}):\n", s.config.scene, s.config.command);
    let _ = writeln!(o, "{}\n", noise_text(s));
    let top = s.config.spp.last().copied().unwrap_or(0);
    let prev = s.config.spp.iter().rev().nth(1).copied().unwrap_or(top);
    let _ = writeln!(
        o,
        "| method | strands | segments | build s | s @ {prev} / {top} spp | relMSE measured @ {prev} / {top} spp | relMSE corrected @ {prev} / {top} spp | bounces/path | error floor | equal quality (paper) @ {top} spp | equal quality (target) | equal time |"
    );
    o += "|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for m in &s.methods {
        let at = |spp: u32| s.rows.iter().find(|r| r.method == m.method && r.spp == spp);
        let (a, b) = (at(prev), at(top));
        let secs = |r: Option<&Row>| r.map_or("–".into(), |r| format!("{:.2}", r.seconds));
        let err = |r: Option<&Row>| r.map_or("–".into(), |r| format!("{:.4}", r.rel_mse));
        let corr = |r: Option<&Row>| r.map_or("–".into(), |r| format!("{:.4}", r.rel_mse_corrected));
        let _ = writeln!(
            o,
            "| {} | {} | {} | {:.2} | {} / {} | {} / {} | {} / {} | {:.2} | {:.4} | {} | {} | {} |",
            m.method.name(),
            m.strands,
            m.segments,
            m.build_s,
            secs(a),
            secs(b),
            err(a),
            err(b),
            corr(a),
            corr(b),
            b.map_or(0.0, |r| r.bounces_per_path),
            m.bias_floor,
            m.paper.iter().find(|p| p.spp == top).map_or("–".into(), |p| format!("{:.2}×{}", p.speedup, if p.reference_fitted { " (reference v/t fit)" } else { "" })),
            m.equal_quality_text,
            m.equal_time_text
        );
    }
    let _ = writeln!(
        o,
        "\nSpeed-ups, error floors and plots use the corrected relMSE (measured − n). {PAPER_DEFINITION} {TARGET_DEFINITION} Equal time: the reference's corrected relMSE at its top spp over the method's at the same time."
    );
    o
}

/// The paper's equal-quality speed-up against the error each render reached, one series per
/// method (the reference's own points sit at 1×).
fn speedup_svg(s: &Summary) -> String {
    let c = &s.config;
    let series: Vec<plot::Series> = s
        .methods
        .iter()
        .map(|m| plot::Series { label: m.method.name().into(), points: m.paper.iter().map(|p| (p.rel_mse, p.speedup)).collect(), colour: m.method.colour(), style: plot::Style::LineAndMarkers })
        .collect();
    let title = format!("{}: equal-quality speed-up against corrected relMSE ({}×{}, {} threads)", c.scene, c.width, c.height, c.threads);
    let guides = vec![plot::Guide { y: 1.0, label: "reference".into() }];
    plot::line_chart_svg(&log_log_chart(&title, "relMSE vs ground truth, its noise subtracted", "reference time to that relMSE / method time", guides), &series)
}

/// The log-log chart of relMSE against seconds, one polyline per method.
fn plot_svg(s: &Summary) -> String {
    let c = &s.config;
    let series: Vec<plot::Series> = c
        .methods
        .iter()
        .map(|m| plot::Series {
            label: m.name().into(),
            points: s.rows.iter().filter(|r| r.method == *m).map(|r| (r.seconds, r.rel_mse_corrected)).collect(),
            colour: m.colour(),
            style: plot::Style::LineAndMarkers,
        })
        .collect();
    let title = format!("{}: corrected relMSE against render time ({}×{}, {} threads)", c.scene, c.width, c.height, c.threads);
    let guides = s.target_rel_mse.filter(|t| *t > 0.0).map(|y| plot::Guide { y, label: format!("reference at {} spp", c.spp.last().copied().unwrap_or(0)) });
    plot::line_chart_svg(&log_log_chart(&title, "render time (s)", "relMSE vs ground truth, its noise subtracted", guides.into_iter().collect()), &series)
}

/// The layout both bench charts share: log decades on both axes, a grid, the legend at the right.
fn log_log_chart<'a>(title: &'a str, x_label: &'a str, y_label: &'a str, guides: Vec<plot::Guide>) -> plot::Chart<'a> {
    plot::Chart {
        x_axis: plot::Axis::LogDecades,
        y_axis: plot::Axis::LogDecades,
        x_grid: true,
        legend: plot::Legend::Right,
        margins: [80.0, 170.0, 40.0, 55.0],
        guides,
        ..plot::Chart::new(title, x_label, y_label)
    }
}

fn html(s: &Summary) -> String {
    let c = &s.config;
    let mut o = String::new();
    let _ = writeln!(o, "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>bench: {}</title>", plot::esc(&c.scene));
    o += "<style>body{font-family:sans-serif;margin:2em;max-width:1200px} table{border-collapse:collapse} td,th{border:1px solid #ccc;padding:3px 8px;text-align:right} th{background:#f3f3f3} figure{display:inline-block;margin:4px;text-align:center} figcaption{font-size:12px} img{image-rendering:pixelated;width:256px} code{background:#f3f3f3;padding:2px}</style></head><body>\n";
    let _ = writeln!(o, "<h1>renderer bench: {}</h1>", plot::esc(&c.scene));
    let _ = writeln!(o, "<p>Reproduce: <code>{}</code></p>", plot::esc(&c.command));
    let _ = writeln!(
        o,
        "<p>{}×{}, spp {:?}, max depth {}, {} threads, seed {} (ground truth: reference, {} spp as two independent halves of {} spp, seeds {} and {}, {}). Network: embedded model (<code>training_data_source = {}</code>{}). relMSE = mean (a−b)²/(b²+10⁻²). Times are render seconds (scene builds apart).</p>",
        c.width, c.height, c.spp, c.max_depth, c.threads, c.seed, s.ground_truth.spp, s.ground_truth.half_spp, s.ground_truth.half_seeds[0], s.ground_truth.half_seeds[1],
        match (s.ground_truth.source.as_str(), s.ground_truth.render_s) {
            ("rendered", Some(t)) => format!("rendered in {t:.1} s"),
            ("report", Some(t)) => format!("read from this folder's <code>ground-truth.exr</code>; it rendered in {t:.1} s"),
            (_, Some(t)) => format!("read from the cache; it rendered in {t:.1} s"),
            _ => "read from the cache".to_string(),
        },
        plot::esc(&s.model.training_data_source), if s.model.placeholder { ", a placeholder" } else { "" }
    );
    if let (Some(t), Some(e)) = (s.target_seconds, s.target_rel_mse) {
        let _ = writeln!(o, "<p>Target: the reference's corrected relMSE at {} spp, {e:.4e}, reached in {t:.2} s. The default <code>--lod-rule</code> is <b>{}</b>.</p>", c.spp.last().copied().unwrap_or(0), format!("{:?}", s.default_lod_rule).to_lowercase());
    }
    let _ = writeln!(o, "<p{}>{}</p>", if s.ground_truth_noise_high { " style=\"color:#b00000;font-weight:bold\"" } else { "" }, plot::esc(&noise_text(s)));
    let top = c.spp.last().copied().unwrap_or(0);
    o += "<h2>Speed-ups against reference</h2>\n<table><tr><th>method</th><th>strands</th><th>segments</th><th>build s</th><th>bounces/path</th><th>relMSE at top spp, measured</th><th>relMSE at top spp, corrected</th><th>error floor</th>";
    let _ = writeln!(o, "<th>equal quality (paper) at {top} spp</th><th>equal quality (target)</th><th>equal time (at the reference's top-spp time)</th></tr>");
    for m in &s.methods {
        let last = s.rows.iter().rfind(|r| r.method == m.method);
        let paper = m.paper.iter().find(|p| p.spp == top).map_or("–".into(), |p| format!("{:.2}×{}", p.speedup, if p.reference_fitted { " (reference v/t fit)" } else { "" }));
        let _ = writeln!(
            o,
            "<tr><td style=\"text-align:left\">{}</td><td>{}</td><td>{}</td><td>{:.3}</td><td>{:.2}</td><td>{:.4e}</td><td>{:.4e}</td><td>{:.3e}</td><td>{}</td><td style=\"text-align:left\">{}</td><td style=\"text-align:left\">{}</td></tr>",
            m.method.name(), m.strands, m.segments, m.build_s, last.map_or(0.0, |r| r.bounces_per_path), last.map_or(f64::NAN, |r| r.rel_mse), last.map_or(f64::NAN, |r| r.rel_mse_corrected), m.bias_floor, plot::esc(&paper), plot::esc(&m.equal_quality_text), plot::esc(&m.equal_time_text)
        );
    }
    let _ = writeln!(o, "</table>\n<p>Speed-ups, error floors and plots use the corrected relMSE (measured − n). {} {}</p>", plot::esc(PAPER_DEFINITION), plot::esc(TARGET_DEFINITION));
    o += "<h2>relMSE against time</h2>\n<p><img src=\"bench.svg\" style=\"width:720px;image-rendering:auto\" alt=\"log-log plot\"></p>\n<h2>Equal-quality speed-up against error (the paper's metric)</h2>\n<p><img src=\"speedup.svg\" style=\"width:720px;image-rendering:auto\" alt=\"speed-up against relMSE\"></p>\n";
    let _ = writeln!(o, "<h2>Images at {} spp and their errors</h2>\n<p>Difference images: per-pixel relative squared error against the ground truth, black = 0 to white = {:.3e} (the 99th percentile over all methods; colour bar along the bottom).</p>", c.spp.last().copied().unwrap_or(0), s.diff_scale);
    o += "<div><figure><img src=\"ground-truth.png\"><figcaption>ground truth</figcaption></figure>";
    for m in &c.methods {
        let _ = write!(o, "<figure><img src=\"{0}.png\"><figcaption>{0}</figcaption></figure>", m.name());
    }
    o += "</div>\n<div><figure style=\"width:256px\"></figure>";
    for m in &c.methods {
        let _ = write!(o, "<figure><img src=\"{0}-diff.png\"><figcaption>{0}: difference</figcaption></figure>", m.name());
    }
    o += "</div>\n<h2>Every render</h2>\n<p>Also in <a href=\"bench.csv\">bench.csv</a>; everything in <a href=\"summary.json\">summary.json</a>.</p>\n<table><tr><th>method</th><th>spp</th><th>seconds</th><th>relMSE measured</th><th>relMSE corrected</th><th>bounces/path</th><th>network calls</th><th>fur hits per level 0/1/2/3</th></tr>\n";
    for r in &s.rows {
        let _ = writeln!(o, "<tr><td style=\"text-align:left\">{}</td><td>{}</td><td>{:.3}</td><td>{:.4e}</td><td>{:.4e}</td><td>{:.3}</td><td>{}</td><td>{:?}</td></tr>", r.method.name(), r.spp, r.seconds, r.rel_mse, r.rel_mse_corrected, r.bounces_per_path, r.network_calls, r.level_hits);
    }
    o += "</table>\n";
    for m in s.methods.iter().filter(|m| m.levels.is_some()) {
        let _ = writeln!(o, "<h2>{}: levels</h2>\n<table><tr><th>asset</th><th>level</th><th>K</th><th>built</th><th>median width</th><th>strands</th><th>segments</th><th>aggregate s</th><th>BVH s</th><th>bytes</th></tr>", m.method.name());
        for l in m.levels.iter().flatten() {
            let _ = writeln!(o, "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.3e}</td><td>{}</td><td>{}</td><td>{:.4}</td><td>{:.4}</td><td>{}</td></tr>", l.asset, l.level, l.k, l.built, l.width, l.strands, l.segments, l.aggregate_s, l.bvh_build_s, l.bytes);
        }
        o += "</table>\n";
    }
    o += "</body></html>\n";
    o
}

