//! The bench's orchestration: the ground truth, then every method at every spp, resumable.

use super::cache::{cached_render, ground_truth_path, interrupted_message, render_cache_paths};
use super::config::{BenchConfig, BenchMethod};
use super::report::write_outputs;
use super::stats::{bias_floor, error_at, projected_reach, reference_time_for, time_to_reach};
use super::summary::{GroundTruth, MethodSummary, PaperPoint, Reach, Row, Summary};
use crate::integrator::{render, Image, Settings};
use crate::lod::{LodRule, Method};
use crate::network::ModelInfo;
use crate::output::{self, write_text};
use crate::scene::Scene;
use anyhow::{bail, Context, Result};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

fn render_on(pool: &rayon::ThreadPool, scene: &Scene, s: &Settings, cancel: &AtomicBool, tick: &(dyn Fn() + Sync)) -> Image {
    pool.install(|| render(scene, s, cancel, tick))
}

fn percentile(v: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 * q) as usize).min(v.len() - 1)]
}

/// Runs the bench (see the module documentation). `tick` is called after every rendered tile;
/// `cancel` stops it (the error says how many renders are cached for the next run).
pub fn run(c: &BenchConfig, cancel: &AtomicBool, tick: &(dyn Fn() + Sync), log: &dyn Fn(&str)) -> Result<Summary> {
    c.validate()?;
    let loaded = crate::load::load(&c.scene)?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(c.threads.max(1)).build().context("cannot start the thread pool")?;
    std::fs::create_dir_all(&c.output).with_context(|| format!("cannot create folder {}", c.output.display()))?;
    let settings = |spp: u32, seed: u64| Settings { width: c.width, height: c.height, spp, max_depth: c.max_depth, seed, tile: 16, ..Default::default() };

    // Ground truth: read from the cache or render and cache it.
    let gt_path = ground_truth_path(c, &loaded.name, &loaded.spec);
    // Its render time sits next to it, so a cached run can still report it.
    let gt_time_path = gt_path.with_extension("render_s.txt");
    let (gt, ground_truth) = if gt_path.exists() && !c.fresh {
        let (w, h, px) = output::read_exr(&gt_path)?;
        if (w, h) != (c.width, c.height) {
            bail!("cached ground truth {} is {w}x{h}, expected {}x{}", gt_path.display(), c.width, c.height);
        }
        let render_s = std::fs::read_to_string(&gt_time_path).ok().and_then(|t| t.trim().parse::<f64>().ok()).filter(|t| t.is_finite());
        log(&format!("ground truth: cached {}", gt_path.display()));
        (px, GroundTruth { path: gt_path, cached: true, render_s, spp: c.gt_spp, seed: c.gt_seed })
    } else {
        let lod = BenchMethod::Reference.lod(c);
        let scene = pool.install(|| Scene::build_lod(&loaded.spec, &loaded.name, &loaded.base_dir, Default::default(), lod))?;
        let img = render_on(&pool, &scene, &settings(c.gt_spp, c.gt_seed), cancel, tick);
        if img.interrupted {
            bail!("interrupted while rendering the ground truth (nothing cached yet); run the same command again to start over");
        }
        // The time first: a cache entry is complete once its EXR exists.
        write_text(&gt_time_path, &format!("{}\n", img.render_s))?;
        output::write_exr(&gt_path, img.width, img.height, &img.pixels)?;
        log(&format!("ground truth: {} spp in {:.1} s, cached as {}", c.gt_spp, img.render_s, gt_path.display()));
        // Compared as stored (f32), so a run gives the same errors whether its ground truth was
        // rendered now or read from the cache.
        let stored: Vec<bcsdf::Rgb> = img.pixels.iter().map(|p| bcsdf::Rgb(p.0.map(|v| v as f32 as f64))).collect();
        (stored, GroundTruth { path: gt_path, cached: false, render_s: Some(img.render_s), spp: c.gt_spp, seed: c.gt_seed })
    };
    output::write_png(&c.output.join("ground-truth.png"), c.width, c.height, &gt, 0.0, output::ToneMap::Aces)?;

    let mut rows = Vec::new();
    let mut builds = Vec::new();
    let mut finals: Vec<(BenchMethod, Vec<bcsdf::Rgb>)> = Vec::new();
    let top_spp = *c.spp.last().expect("validated: --spp is not empty");
    for &m in &c.methods {
        let t = Instant::now();
        let scene = pool.install(|| Scene::build_lod(&loaded.spec, &loaded.name, &loaded.base_dir, Default::default(), m.lod(c)))?;
        let build_s = t.elapsed().as_secs_f64();
        let levels = (m.lod(c).method == Method::Lod).then(|| scene.levels().report());
        builds.push((m, build_s, scene.strand_count(), scene.source_strands(), scene.strands().segments.len() as u64, scene.geometry_bytes() as u64, levels));
        for &spp in &c.spp {
            let (json, exr) = render_cache_paths(c, &loaded.name, &loaded.spec, m, spp);
            let (row, pixels) = match cached_render(c, &json, &exr, spp == top_spp)? {
                Some(hit) => hit,
                None => {
                    let img = render_on(&pool, &scene, &settings(spp, c.seed), cancel, tick);
                    if img.interrupted {
                        bail!("{}", interrupted_message(c, rows.len()));
                    }
                    let met = output::metrics(&img.pixels, &gt);
                    let k = img.counters;
                    let row = Row {
                        method: m,
                        spp,
                        seconds: img.render_s,
                        rel_mse: met.rel_mse,
                        mse: met.mse,
                        bounces_per_path: if k.paths > 0 { k.bounces as f64 / k.paths as f64 } else { 0.0 },
                        strands: scene.strand_count(),
                        segments: scene.strands().segments.len() as u64,
                        network_calls: k.network_calls,
                        level_hits: k.level_hits,
                        resumed: false,
                    };
                    // The row first: a cache entry is complete once its EXR exists.
                    write_text(&json, &(serde_json::to_string(&row)? + "\n"))?;
                    output::write_exr(&exr, img.width, img.height, &img.pixels)?;
                    (row, Some(img.pixels))
                }
            };
            log(&format!(
                "{:<13} {:>4} spp: {:>7.2} s, relMSE {:.4e}, {:.2} bounces/path{}",
                m.name(),
                spp,
                row.seconds,
                row.rel_mse,
                row.bounces_per_path,
                if row.resumed { " (cached)" } else { "" }
            ));
            rows.push(row);
            if let (true, Some(px)) = (spp == top_spp, pixels) {
                finals.push((m, px));
            }
        }
    }

    // Images at the highest spp and their difference images on one common scale.
    let maps: Vec<Vec<f64>> = finals.iter().map(|(_, px)| output::rel_error_map(px, &gt)).collect();
    let pooled: Vec<f64> = maps.iter().flatten().copied().collect();
    let diff_scale = {
        let p = percentile(&pooled, 0.99);
        if p > 0.0 { p } else { 1e-6 }
    };
    for ((m, px), map) in finals.iter().zip(&maps) {
        output::write_png(&c.output.join(format!("{}.png", m.name())), c.width, c.height, px, 0.0, output::ToneMap::Aces)?;
        output::write_error_png(&c.output.join(format!("{}-diff.png", m.name())), c.width, c.height, map, diff_scale)?;
    }

    // Speed-ups.
    let curve = |m: BenchMethod| -> Vec<(f64, f64)> { rows.iter().filter(|r| r.method == m).map(|r| (r.seconds, r.rel_mse)).collect() };
    let reference = curve(BenchMethod::Reference);
    let target = reference.last().copied();
    let mut methods = Vec::new();
    for (m, build_s, strands, source_strands, segments, geometry_bytes, levels) in builds {
        let pts = curve(m);
        let spp_err: Vec<(u32, f64)> = rows.iter().filter(|r| r.method == m).map(|r| (r.spp, r.rel_mse)).collect();
        let floor = bias_floor(&spp_err);
        let (reach, speedup, at_ref, ratio, eq_text, et_text) = match target {
            Some((t_ref, e_ref)) => {
                let last = rows.iter().filter(|r| r.method == m).next_back().map(|r| (r.spp, r.seconds));
                let reach = match (time_to_reach(&pts, e_ref), last) {
                    (Reach::NotReached, Some(last)) => match projected_reach(&spp_err, last, e_ref) {
                        Some((spp, seconds)) => Reach::Projected { seconds, spp },
                        None => Reach::NotReached,
                    },
                    (r, _) => r,
                };
                let speedup = match reach {
                    Reach::Reached { seconds } | Reach::Extrapolated { seconds } | Reach::Projected { seconds, .. } => Some(t_ref / seconds),
                    Reach::NotReached => None,
                };
                let eq_text = match (reach, speedup) {
                    (Reach::Reached { seconds }, Some(s)) => format!("{s:.2}× ({seconds:.2} s)"),
                    (Reach::Extrapolated { seconds }, Some(s)) => format!("{s:.2}× ({seconds:.2} s, extrapolated below its lowest spp)"),
                    (Reach::Projected { seconds, spp }, Some(s)) => format!("≈ {s:.2}× ({seconds:.2} s at ≈ {spp:.0} spp, projected from its error floor fit)"),
                    _ if floor > e_ref => format!("not reached (error floor ≈ {floor:.3e} > {e_ref:.3e})"),
                    _ => "not reached within the measured spp".to_string(),
                };
                let (e_at, outside) = error_at(&pts, t_ref);
                let ratio = e_ref / e_at;
                let et_text = format!("{ratio:.2}× lower relMSE{}", if outside { " (outside its measured times)" } else { "" });
                (reach, speedup, e_at, ratio, eq_text, et_text)
            }
            None => (Reach::NotReached, None, f64::NAN, f64::NAN, "no reference in the run".into(), "no reference in the run".into()),
        };
        let paper = rows
            .iter()
            .filter(|r| r.method == m)
            .filter_map(|r| {
                let (reference_seconds, reference_fitted) = reference_time_for(&reference, r.rel_mse)?;
                (r.seconds > 0.0).then(|| PaperPoint { spp: r.spp, seconds: r.seconds, rel_mse: r.rel_mse, reference_seconds, reference_fitted, speedup: reference_seconds / r.seconds })
            })
            .collect();
        methods.push(MethodSummary {
            paper,
            method: m,
            build_s,
            strands,
            source_strands,
            segments,
            geometry_bytes,
            levels,
            bias_floor: floor,
            equal_quality: reach,
            equal_quality_speedup: speedup,
            rel_mse_at_reference_time: at_ref,
            equal_time_ratio: ratio,
            equal_quality_text: eq_text,
            equal_time_text: et_text,
        });
    }
    let summary = Summary {
        config: c.clone(),
        ground_truth,
        target_rel_mse: target.map(|t| t.1),
        target_seconds: target.map(|t| t.0),
        default_lod_rule: LodRule::default(),
        model: ModelInfo::of(&crate::network::default_model(), None),
        ground_truth_noise: {
            let spp_err: Vec<(u32, f64)> = rows.iter().filter(|r| r.method == BenchMethod::Reference).map(|r| (r.spp, r.rel_mse)).collect();
            (!spp_err.is_empty()).then(|| bias_floor(&spp_err))
        },
        diff_scale,
        rows,
        methods,
    };
    write_outputs(&summary)?;
    Ok(summary)
}

