//! The bench's orchestration: the ground truth, then every method at every spp, resumable.

use super::cache::{as_stored, average_of, cached_render, interrupted_message, render_cache_paths, GroundTruthFiles, GroundTruthImages, GroundTruthKey, GroundTruthSidecar};
use super::config::{BenchConfig, BenchMethod};
use super::report::write_outputs;
use super::stats::{bias_floor, corrected_floor, corrected_rel_mse, error_at, ground_truth_noise, projected_reach, reference_time_for, time_to_reach};
use super::summary::{GroundTruth, MethodSummary, PaperPoint, Reach, Row, Summary};
use crate::integrator::{render, Image, Settings};
use crate::lod::{LodRule, Method};
use crate::network::ModelInfo;
use crate::output::{self, write_text};
use crate::scene::Scene;
use anyhow::{bail, Context, Result};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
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

    // Ground truth: two independent halves and their average, read from the cache, from the
    // report folder (a committed report's `ground-truth.*`) or rendered.
    let key = GroundTruthKey::of(c, &loaded.name, &loaded.spec);
    let in_cache = GroundTruthFiles::in_cache(c, &loaded.name, &loaded.spec);
    let in_report = GroundTruthFiles::in_report(c);
    let mut found = None;
    if !c.fresh {
        for (files, source) in [(&in_cache, "cache"), (&in_report, "report")] {
            match files.load(&key) {
                Ok((side, images)) => {
                    found = Some((files.clone(), source, side, images));
                    break;
                }
                // A missing set is the normal first run; anything else is worth a line.
                Err(why) if files.sidecar.exists() || files.average.exists() => log(&format!("ground truth: not reusing the {source} copy: {why}; rendering it unless another copy matches")),
                Err(_) => {}
            }
        }
    }
    let (files, source, side, images) = match found {
        Some(hit) => hit,
        None => {
            let lod = BenchMethod::Reference.lod(c);
            let scene = pool.install(|| Scene::build_lod(&loaded.spec, &loaded.name, &loaded.base_dir, Default::default(), lod))?;
            // The two halves together count as one render's tiles in the progress
            // ([`super::cache::total_tiles`]): every second tile ticks.
            let tiles = AtomicU64::new(0);
            let half_tick = || {
                if tiles.fetch_add(1, Ordering::Relaxed) % 2 == 1 {
                    tick();
                }
            };
            let mut halves = Vec::new();
            let mut seconds = [0.0; 2];
            for (i, seed) in c.gt_half_seeds().into_iter().enumerate() {
                let img = render_on(&pool, &scene, &settings(c.gt_half_spp(), seed), cancel, &half_tick);
                if img.interrupted {
                    bail!("interrupted while rendering the ground truth (nothing cached yet); run the same command again to start over");
                }
                seconds[i] = img.render_s;
                halves.push(as_stored(&img.pixels));
            }
            let halves: [Vec<bcsdf::Rgb>; 2] = halves.try_into().expect("two halves");
            let average = average_of(&halves[0], &halves[1]);
            let noise = ground_truth_noise(&halves[0], &halves[1], &average);
            let side = GroundTruthSidecar { key: key.clone(), render_s: seconds[0] + seconds[1], half_render_s: seconds, noise };
            let images = GroundTruthImages { average, halves };
            in_cache.store(c, &side, &images)?;
            log(&format!(
                "ground truth: 2 halves of {} spp (seeds {} and {}) in {:.1} s, cached as {}",
                c.gt_half_spp(),
                key.half_seeds[0],
                key.half_seeds[1],
                side.render_s,
                in_cache.average.display()
            ));
            (in_cache.clone(), "rendered", side, images)
        }
    };
    match source {
        "cache" => log(&format!("ground truth: cached {}", files.average.display())),
        "report" => log(&format!("ground truth: reused {} (its ground-truth.json matches this run; not rendered)", files.average.display())),
        _ => {}
    }
    // The report keeps its own keyed copy, so a committed report re-runs without rendering it.
    if source != "report" && (source == "rendered" || in_report.sidecar_matching(&key).is_err()) {
        in_report.store(c, &side, &images)?;
        log(&format!("ground truth: written to {} (with its halves and ground-truth.json)", in_report.average.display()));
    }
    // Recomputed from the images read or rendered (the sidecar's value is for readers).
    let noise = ground_truth_noise(&images.halves[0], &images.halves[1], &images.average);
    log(&format!("ground truth noise (two halves): {noise:.4e} relMSE, subtracted from every relMSE"));
    let ground_truth = GroundTruth {
        path: files.average.clone(),
        halves: files.halves.clone(),
        cached: source != "rendered",
        source: source.to_string(),
        render_s: Some(side.render_s).filter(|t| t.is_finite()),
        spp: c.gt_spp,
        seed: c.gt_seed,
        half_spp: c.gt_half_spp(),
        half_seeds: c.gt_half_seeds(),
    };
    let gt = images.average;
    output::write_png(&c.output.join("ground-truth.png"), c.width, c.height, &gt, 0.0, output::ToneMap::Aces)?;

    let mut rows = Vec::new();
    let mut builds = Vec::new();
    let mut finals: Vec<(BenchMethod, Vec<bcsdf::Rgb>)> = Vec::new();
    let top_spp = *c.spp.last().expect("validated: --spp is not empty");
    for &m in &c.methods {
        let t = Instant::now();
        let mut scene = pool.install(|| Scene::build_lod(&loaded.spec, &loaded.name, &loaded.base_dir, Default::default(), m.lod(c)))?;
        if let Some(path) = &c.fit_table {
            let table = crate::network::read_fit_table(path)?;
            scene.set_fit_table(&table).map_err(|req| crate::network::missing_fits(path, &req))?;
        }
        let build_s = t.elapsed().as_secs_f64();
        let levels = (m.lod(c).method == Method::Lod).then(|| scene.levels().report());
        builds.push((m, build_s, scene.strand_count(), scene.source_strands(), scene.strands().segments.len() as u64, scene.geometry_bytes() as u64, levels));
        for &spp in &c.spp {
            let (json, exr) = render_cache_paths(c, &loaded.name, &loaded.spec, m, spp);
            // A cached render's errors are recomputed from its image: the cached row may have
            // been measured against another ground truth (the render key does not cover it).
            let (mut row, pixels) = match cached_render(c, &json, &exr)? {
                Some((row, px)) => (row, as_stored(&px)),
                None => {
                    let img = render_on(&pool, &scene, &settings(spp, c.seed), cancel, tick);
                    if img.interrupted {
                        bail!("{}", interrupted_message(c, rows.len()));
                    }
                    // Compared as stored (f32), like a cached render.
                    let pixels = as_stored(&img.pixels);
                    let met = output::metrics(&pixels, &gt);
                    let k = img.counters;
                    let row = Row {
                        method: m,
                        spp,
                        seconds: img.render_s,
                        rel_mse: met.rel_mse,
                        rel_mse_corrected: corrected_rel_mse(met.rel_mse, noise),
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
                    output::write_exr(&exr, img.width, img.height, &pixels)?;
                    (row, pixels)
                }
            };
            let met = output::metrics(&pixels, &gt);
            (row.rel_mse, row.mse) = (met.rel_mse, met.mse);
            row.rel_mse_corrected = corrected_rel_mse(row.rel_mse, noise);
            log(&format!(
                "{:<13} {:>4} spp: {:>7.2} s, relMSE {:.4e} measured, {:.4e} corrected, {:.2} bounces/path{}",
                m.name(),
                spp,
                row.seconds,
                row.rel_mse,
                row.rel_mse_corrected,
                row.bounces_per_path,
                if row.resumed { " (cached)" } else { "" }
            ));
            rows.push(row);
            if spp == top_spp {
                finals.push((m, pixels));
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

    // Speed-ups, fits and plots: on the corrected errors.
    let curve = |m: BenchMethod| -> Vec<(f64, f64)> { rows.iter().filter(|r| r.method == m).map(|r| (r.seconds, r.rel_mse_corrected)).collect() };
    let reference = curve(BenchMethod::Reference);
    let target = reference.last().copied();
    let mut methods = Vec::new();
    for (m, build_s, strands, source_strands, segments, geometry_bytes, levels) in builds {
        let pts = curve(m);
        let spp_err: Vec<(u32, f64)> = rows.iter().filter(|r| r.method == m).map(|r| (r.spp, r.rel_mse_corrected)).collect();
        let floor = bias_floor(&spp_err);
        let (reach, speedup, at_ref, ratio, eq_text, et_text) = match target {
            Some((t_ref, e_ref)) => {
                let last = rows.iter().rfind(|r| r.method == m).map(|r| (r.spp, r.seconds));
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
                let (reference_seconds, reference_fitted) = reference_time_for(&reference, r.rel_mse_corrected)?;
                (r.seconds > 0.0).then(|| PaperPoint { spp: r.spp, seconds: r.seconds, rel_mse: r.rel_mse_corrected, reference_seconds, reference_fitted, speedup: reference_seconds / r.seconds })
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
    // How much of the smallest measured error is the ground truth's own noise.
    let smallest = rows.iter().map(|r| r.rel_mse).filter(|e| e.is_finite() && *e > 0.0).fold(f64::INFINITY, f64::min);
    let noise_ratio = if smallest.is_finite() { noise / smallest } else { 0.0 };
    if noise_ratio > 0.1 {
        log(&format!(
            "WARNING: the ground truth's noise ({noise:.3e}) is {noise_ratio:.2} of the smallest measured relMSE ({smallest:.3e}), above 1/10: raise --gt-spp"
        ));
    }
    let summary = Summary {
        config: c.clone(),
        ground_truth,
        target_rel_mse: target.map(|t| t.1),
        target_seconds: target.map(|t| t.0),
        default_lod_rule: LodRule::default(),
        model: ModelInfo::of(&crate::network::default_model(), None),
        ground_truth_noise: noise,
        ground_truth_noise_ratio: noise_ratio,
        ground_truth_noise_high: noise_ratio > 0.1,
        corrected_floor: corrected_floor(noise),
        reference_floor: {
            let spp_err: Vec<(u32, f64)> = rows.iter().filter(|r| r.method == BenchMethod::Reference).map(|r| (r.spp, r.rel_mse_corrected)).collect();
            (!spp_err.is_empty()).then(|| bias_floor(&spp_err))
        },
        diff_scale,
        rows,
        methods,
    };
    write_outputs(&summary)?;
    Ok(summary)
}

