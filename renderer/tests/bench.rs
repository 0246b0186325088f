//! `renderer bench`: outputs, the ground-truth cache and flag errors.

use std::path::Path;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_renderer"))
}

/// A tiny bench (12 × 10, spp 1,2 unless `extra` names `--spp`).
fn bench(dir: &Path, extra: &[&str]) -> std::process::Output {
    let mut c = bin();
    c.args(["bench", "furball", "--width", "12", "--height", "10", "--gt-spp", "4", "--max-depth", "16", "--threads", "2", "-q", "-o"]).arg(dir).args(extra);
    if !extra.contains(&"--spp") {
        c.args(["--spp", "1,2"]);
    }
    c.output().unwrap()
}

#[test]
fn bench_writes_every_row_and_reuses_the_ground_truth() {
    let dir = std::env::temp_dir().join(format!("furlod-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = bench(&dir, &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(dir.join("bench.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next().unwrap(), "method,spp,seconds,rel_mse,mse,bounces_per_path,strands,segments,network_calls");
    let rows: Vec<Vec<String>> = lines.map(|l| l.split(',').map(str::to_string).collect()).collect();
    let methods = ["reference", "naive", "aggregated", "lod-footprint", "lod-bounce"];
    assert_eq!(rows.len(), methods.len() * 2);
    for m in methods {
        for spp in ["1", "2"] {
            let r = rows.iter().find(|r| r[0] == m && r[1] == spp).unwrap_or_else(|| panic!("no row {m} {spp}"));
            let rel: f64 = r[3].parse().unwrap();
            let secs: f64 = r[2].parse().unwrap();
            let bounces: f64 = r[5].parse().unwrap();
            assert!(rel.is_finite() && rel >= 0.0, "{r:?}");
            assert!(secs.is_finite() && secs >= 0.0 && bounces.is_finite() && bounces >= 0.0, "{r:?}");
            assert!(r[6].parse::<u64>().unwrap() > 0);
        }
    }
    let table = std::fs::read_to_string(dir.join("table.md")).unwrap();
    assert_eq!(table.lines().filter(|l| l.starts_with("| ")).count(), 1 + methods.len(), "{table}");
    assert!(table.contains("| lod-bounce | "), "{table}");
    for f in ["bench.svg", "index.html", "ground-truth.png", "reference.png", "lod-bounce-diff.png"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let svg = std::fs::read_to_string(dir.join("bench.svg")).unwrap();
    assert_eq!(svg.matches("<polyline").count(), methods.len());
    let speedup = std::fs::read_to_string(dir.join("speedup.svg")).unwrap();
    assert_eq!(speedup.matches("<polyline").count(), methods.len());
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["ground_truth"]["cached"], false);
    assert_eq!(summary["methods"].as_array().unwrap().len(), methods.len());
    // The paper's metric: every render gets the reference's time to its error over its own time;
    // the reference's own points are its curve, so their speed-up is 1 where interpolated.
    for m in summary["methods"].as_array().unwrap() {
        let paper = m["paper"].as_array().unwrap();
        assert_eq!(paper.len(), 2, "{m}");
        for p in paper {
            let s = p["speedup"].as_f64().unwrap();
            assert!(s.is_finite() && s > 0.0, "{p}");
            if m["method"] == "reference" && p["reference_fitted"] == false {
                assert!((s - 1.0).abs() < 1e-9, "{p}");
            }
        }
    }
    assert!(summary["ground_truth_noise"].as_f64().is_some_and(|n| n >= 0.0));
    let levels = summary["methods"][4]["levels"].as_array().unwrap();
    assert_eq!(levels.len(), 4);
    assert!(levels.iter().all(|l| l["bytes"].as_u64().is_some() && l["built"].is_boolean()));
    assert!(summary["config"]["command"].as_str().unwrap().starts_with("renderer bench furball --width 12 --height 10 --spp 1,2 --gt-spp 4"));
    // Second run: the ground truth comes from the cache, untouched.
    let gt = std::path::PathBuf::from(summary["ground_truth"]["path"].as_str().unwrap());
    let before = std::fs::metadata(&gt).unwrap().modified().unwrap();
    let out = bench(&dir, &["--methods", "reference"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["ground_truth"]["cached"], true);
    assert!(summary["ground_truth"]["render_s"].as_f64().unwrap() >= 0.0);
    assert_eq!(std::fs::metadata(&gt).unwrap().modified().unwrap(), before);
    // The same reference render against the same ground truth gives the same error.
    let csv2 = std::fs::read_to_string(dir.join("bench.csv")).unwrap();
    let rel = |csv: &str| csv.lines().find(|l| l.starts_with("reference,2,")).unwrap().split(',').nth(3).unwrap().to_string();
    assert_eq!(rel(&csv), rel(&csv2));
    // No temporary files are left.
    let tmp = std::fs::read_dir(&dir).unwrap().filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().ends_with(".tmp")).count();
    assert_eq!(tmp, 0);
    // A ground truth of another single-fiber model is not reused: its sidecar's fingerprint
    // differs, so the next run renders the ground truth again.
    // (Both stored copies: the cache's and the one next to the report.)
    for sidecar in [gt.with_extension("json"), dir.join("ground-truth.json")] {
        let mut stored: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&sidecar).unwrap()).unwrap();
        assert_eq!(stored["key"]["fiber_model"].as_str().unwrap(), bcsdf::fur::model_fingerprint());
        stored["key"]["fiber_model"] = serde_json::json!("0123456789abcdef");
        std::fs::write(&sidecar, serde_json::to_string(&stored).unwrap()).unwrap();
    }
    let out = bench(&dir, &["--methods", "reference"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["ground_truth"]["cached"], false);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_bench_flags_are_named_errors() {
    let dir = std::env::temp_dir().join(format!("furlod-bench-bad-{}", std::process::id()));
    let cases: [(&[&str], &str); 7] = [
        (&["--methods", "naive,reference,naive"], "error: --methods names `naive` twice\n"),
        (&["--lod-bounce-k", "1"], "error: --lod-bounce-k must be one of the aggregated levels 8, 64, 512, got 1\n"),
        (&["--spp", "4,2"], "error: --spp must be strictly increasing, got [4, 2]\n"),
        (&["--spp", "0,2"], "error: --spp must be a comma-separated list of integers >= 1\n"),
        (&["--seed", "0"], "error: --seed and --gt-seed must differ (the ground truth's noise would be correlated with the methods'), both are 0\n"),
        (&["--lod-fraction", "0"], "error: --lod-fraction must be a finite number > 0, got 0\n"),
        (&["--group-size", "0"], "error: --group-size must be in [1, 1000] (the network's N domain), got 0\n"),
    ];
    for (flags, msg) in cases {
        let out = bench(&dir, flags);
        assert_eq!(out.status.code(), Some(2), "{flags:?}");
        assert_eq!(String::from_utf8_lossy(&out.stderr), msg, "{flags:?}");
    }
    let out = bench(&dir, &["--methods", "fast"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("invalid value 'fast' for '--methods"), "{}", String::from_utf8_lossy(&out.stderr));
    let out = bin().args(["render", "furball", "--method", "lod", "--lod-fraction", "-1", "-q"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(String::from_utf8_lossy(&out.stderr), "error: --lod-fraction must be a finite number > 0, got -1\n");
    assert!(!dir.join("bench.csv").exists());
    let out = bin().args(["render", "furball", "--method", "aggregated", "--inference", "table:", "-q"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("`table:` is not inline, cached or table:FILE"), "{}", String::from_utf8_lossy(&out.stderr));
    // A fit table that does not exist yet: the request for the scene's pairs is written next to
    // it and the error says how to make the table.
    std::fs::create_dir_all(&dir).unwrap();
    let table = dir.join("t.json");
    let out = bin().args(["render", "furball", "--method", "aggregated", "--width", "8", "--height", "8", "--spp", "1", "-q", "--inference"]).arg(format!("table:{}", table.display())).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let req = dir.join("t.request.json");
    assert_eq!(
        String::from_utf8_lossy(&out.stderr),
        format!(
            "error: --inference table:{}: there is no table yet, it needs the fits of 1 (fiber, N) pair(s) of this scene; wrote them to {}: make the table with\n    cargo run --release -p simulator -- fit-table --request {} --out {}\n",
            table.display(),
            req.display(),
            req.display(),
            table.display()
        )
    );
    let pairs = bcsdf::fit_table::FitRequest::parse(&std::fs::read_to_string(&req).unwrap(), "request").unwrap();
    assert_eq!(pairs, vec![(bcsdf::FiberParams::preset("red-fox").unwrap(), 8)]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// An interrupted bench keeps its finished renders, says so, and the next run resumes: it
/// renders only what is missing, reuses the rest bit for bit, and `--fresh` re-renders all.
#[test]
fn interrupted_bench_resumes_from_its_cached_renders() {
    use renderer::bench::{run, BenchConfig, BenchMethod};
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
    let dir = std::env::temp_dir().join(format!("furlod-bench-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cfg = BenchConfig {
        scene: "furball".into(),
        width: 16,
        height: 16,
        spp: vec![1, 2],
        gt_spp: 2,
        gt_seed: 0,
        seed: 1,
        max_depth: 8,
        threads: 1,
        group_size: 8,
        fraction: 1.0,
        bounce_k: 64,
        inference: renderer::lod::InferenceMode::Inline,
        fit_table: None,
        methods: vec![BenchMethod::Reference, BenchMethod::Naive],
        output: dir.clone(),
        fresh: false,
        command: "test".into(),
    };
    // 16 × 16 in 16-pixel tiles: one tile per render. Cancel once the ground truth and the
    // first two method renders are done: the third render is stopped before its tile.
    let tiles = AtomicU64::new(0);
    let cancel = AtomicBool::new(false);
    let tick = || {
        if tiles.fetch_add(1, Ordering::SeqCst) + 1 == 3 {
            cancel.store(true, Ordering::SeqCst);
        }
    };
    let err = run(&cfg, &cancel, &tick, &|_| {}).unwrap_err().to_string();
    assert_eq!(err, format!("interrupted: 2 of 4 method renders are done and cached in {}; run the same command again to resume", dir.join("cache").display()));
    assert!(!dir.join("bench.csv").exists(), "an interrupted run writes no report");
    let loaded = renderer::load("furball").unwrap();
    assert_eq!(renderer::bench::total_tiles(&cfg, &loaded.name, &loaded.spec), 2, "two renders left");

    let tiles_after = AtomicU64::new(0);
    let s = run(&cfg, &AtomicBool::new(false), &|| { tiles_after.fetch_add(1, Ordering::SeqCst); }, &|_| {}).unwrap();
    assert_eq!(tiles_after.load(Ordering::SeqCst), 2, "only the missing renders are rendered");
    assert!(s.ground_truth.cached);
    let resumed: Vec<(BenchMethod, u32, bool)> = s.rows.iter().map(|r| (r.method, r.spp, r.resumed)).collect();
    assert_eq!(resumed, [(BenchMethod::Reference, 1, true), (BenchMethod::Reference, 2, true), (BenchMethod::Naive, 1, false), (BenchMethod::Naive, 2, false)]);
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["rows"][0]["resumed"], true);

    // A fresh run renders everything again; renders are deterministic, so the errors agree (to
    // the JSON round trip of the cached rows).
    let all = AtomicU64::new(0);
    let fresh = BenchConfig { fresh: true, ..cfg.clone() };
    let f = run(&fresh, &AtomicBool::new(false), &|| { all.fetch_add(1, Ordering::SeqCst); }, &|_| {}).unwrap();
    assert_eq!(all.load(Ordering::SeqCst), 5);
    assert!(!f.ground_truth.cached && f.rows.iter().all(|r| !r.resumed));
    for (a, b) in s.rows.iter().zip(&f.rows) {
        assert!((a.rel_mse - b.rel_mse).abs() <= 1e-12 * b.rel_mse, "{:?} {}: {} vs {}", a.method, a.spp, a.rel_mse, b.rel_mse);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
