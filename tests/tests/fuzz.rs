//! The fuzzer in CI: 10⁴ inputs per reader (seed 1), none may panic, hang, blow up an
//! allocation or be refused without a message; then regression tests replaying what the fuzzer
//! found (each fixed at its root), and a sample of rejections that must name the field or tensor.

use std::path::{Path, PathBuf};
use tests::fuzz::{self, readers, Reader, Verdict};

#[global_allocator]
static ALLOC: fuzz::alloc::Counting = fuzz::alloc::Counting;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("furlod-fuzz-test-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

const CI_COUNT: u64 = 10_000;

fn fuzz_reader(name: &str) {
    let dir = scratch(name);
    let reader = fuzz::all_readers(&dir).into_iter().find(|r| r.name() == name).unwrap();
    let r = fuzz::run_reader(reader.as_ref(), CI_COUNT, 1);
    eprint!("{}", fuzz::table(std::slice::from_ref(&r)));
    for f in &r.findings {
        eprintln!("{} {} at input {}: {}\n{}", f.reader, f.kind, f.index, f.detail, String::from_utf8_lossy(&f.input[..f.input.len().min(2000)]));
    }
    assert_eq!(r.inputs, CI_COUNT);
    assert_eq!(r.failures(), 0, "{name}: {} panics, {} hangs, {} blow-ups, {} unclear", r.panics, r.hangs, r.blowups, r.unclear);
    // Both outcomes occur: the mutations reach past the first check, and break things.
    assert!(r.accepted > 0 && r.rejected > 0, "{name}: {} accepted, {} rejected", r.accepted, r.rejected);
    let _ = std::fs::remove_dir_all(&dir);
}

/// All readers one after the other (not as parallel tests: on a 2-core CI machine seven fuzzers
/// at once would inflate the per-input times past the limits).
#[test]
fn fuzz_every_reader() {
    for name in fuzz::READER_NAMES {
        fuzz_reader(name);
    }
}

/// Every seed is valid: what the mutations start from is accepted.
#[test]
fn seeds_are_accepted() {
    let dir = scratch("seeds");
    let scene = readers::SceneReader::new(&dir);
    for (k, s) in scene.seeds().iter().enumerate() {
        assert_eq!(scene.run(s), Verdict::Accepted, "scene seed {k}");
    }
    assert_eq!(readers::ObjReader::new(&dir).run(readers::CUBE_OBJ.as_bytes()), Verdict::Accepted);
    assert_eq!(readers::WeightsReader::new().run(inference::DEFAULT_MODEL_BYTES), Verdict::Accepted);
    assert_eq!(readers::MedullaReader::new().run(&readers::small_medulla_file()), Verdict::Accepted);
    assert_eq!(readers::MedullaReader::new().run(bcsdf::medulla::EMBEDDED_BYTES), Verdict::Accepted);
    let _ = std::fs::remove_dir_all(&dir);
}

fn rejected(v: Verdict) -> String {
    match v {
        Verdict::Rejected(m) => m,
        Verdict::Accepted => panic!("accepted"),
    }
}

fn builtin_with(name: &str, from: &str, to: &str) -> String {
    let t = renderer::builtins::builtin(name).unwrap();
    assert!(t.contains(from), "{name} has no `{from}`");
    t.replacen(from, to, 1)
}

/// The bug of issue 14: `wave_amplitude = 1e308` passed validation and the BVH builder panicked
/// inside obvhs (`ploc/mod.rs`: index out of bounds). Now the build refuses it by name.
#[test]
fn regression_wave_amplitude_1e308() {
    let src = builtin_with("furball", "wave_amplitude = 0.002", "wave_amplitude = 1e308");
    let spec = renderer::parse(&src, "furball.toml").unwrap();
    let e = renderer::Scene::build(&spec, "furball", Path::new(".")).err().expect("refused").to_string();
    assert_eq!(
        e,
        "field `fur[0]`: the geometry has coordinates that overflow or are NaN, beyond the supported ±1e9 m \
         (check `length`, `radius`, `curl_radius`, `curl_turns`, `wave_amplitude`, `wave_frequency`, `droop` and the surface it grows on)"
    );
}

/// A fuzz finding (CI seed 1, scene input 7290): a block of 24 fibers × 16 segments of radius
/// 10⁶ m, all boxes overlapping, built a CWBVH deeper than obvhs's 32-entry traversal stack, which
/// the builder's debug validation asserted on and release traversal would have truncated. The
/// renderer now falls back to its own BVH for such a tree: it builds, and rays find the fibers.
#[test]
fn regression_overlapping_giant_fibers_fall_back_to_our_bvh() {
    let src = builtin_with("block", "radius = 0.0002", "radius = 1e6");
    let src = src.replace("count = 2000", "count = 24").replace("segments = 4", "segments = 16");
    let spec = renderer::parse(&src, "block.toml").unwrap();
    let scene = renderer::Scene::build(&spec, "block", Path::new(".")).expect("builds");
    assert_eq!(scene.bvh().kind(), renderer::accel::BvhKind::Sah4);
    let s = renderer::Settings { width: 8, height: 8, spp: 1, max_depth: 4, ..Default::default() };
    let img = renderer::render(&scene, &s, &std::sync::atomic::AtomicBool::new(false), &|| {});
    assert!(img.pixels.iter().all(|p| p.is_finite()));
}

/// Fuzz findings of the same root (geometry beyond what the f32 BVH builders can bin): NaN strand
/// points from `wave_frequency = 1e308` (sin ∞), a plane of size 1e308, a sphere of radius 1e12,
/// an OBJ vertex at −1e308. All were obvhs panics (ploc index out of bounds, cwbvh index).
#[test]
fn regression_geometry_out_of_range() {
    let dir = scratch("range");
    let build = |src: &str| {
        let spec = renderer::parse(src, "s.toml").unwrap();
        renderer::Scene::build(&spec, "s", &dir).err().expect("refused").to_string()
    };
    let e = build(&builtin_with("furball", "wave_frequency = 1.5", "wave_frequency = 1e308"));
    assert!(e.starts_with("field `fur[0]`: the geometry has coordinates that overflow or are NaN"), "{e}");
    let e = build(&builtin_with("pelt", "size = 0.1", "size = 1e308"));
    assert!(e.starts_with("field `plane[0]`: the geometry has coordinates that overflow or are NaN"), "{e}");
    let e = build(&builtin_with("furball", "radius = 0.04", "radius = 1e12"));
    assert!(e.starts_with("field `sphere[0]`: the geometry reaches 9.99999995904e11 m from the origin, beyond the supported ±1e9 m (check `center` and `radius`)"), "{e}");
    let obj = readers::ObjReader::new(&dir);
    let e = rejected(obj.run(readers::CUBE_OBJ.replace("v -0.5 0.5 -0.5", "v -0.5 -1e308 -0.5").as_bytes()));
    assert!(e.contains("field `mesh[0]`: the geometry has coordinates that overflow or are NaN"), "{e}");
    let e = rejected(obj.run(b"v 0.25 0 -1e-3\nv 1.5e0 1e308 0\nv 0 2 0.5\nf 1// 2// 3//\n"));
    assert!(e.contains("field `mesh[0]`"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Medulla tables whose grid ranges are zero, negative or subnormal were accepted and gave NaN
/// lookups (σ on a log scale divides by ln(1 + σ_max)); now the grid names the bad range.
#[test]
fn regression_medulla_grid_ranges() {
    let base = readers::small_medulla_file();
    let with = |key: &str, value: &str| {
        let mut st = fuzz::mutate::Safetensors::parse(&base).unwrap();
        let g = st.header["__metadata__"]["grid"].as_str().unwrap().to_string();
        let mut grid: serde_json::Value = serde_json::from_str(&g).unwrap();
        grid[key] = serde_json::from_str(value).unwrap();
        st.header.get_mut("__metadata__").unwrap()["grid"] = serde_json::Value::from(grid.to_string());
        bcsdf::MedullaProfiles::from_bytes(&st.to_bytes()).err().expect("refused").to_string()
    };
    assert_eq!(with("sigma_max", "-9223372036854775808"), "medulla profile file: grid `sigma_max` = -9223372036854776000 is not a range in [1e-3, 1e6]");
    let e = with("sigma_max", "1e-320");
    assert!(e.starts_with("medulla profile file: grid `sigma_max` = 0.0000") && e.ends_with(" is not a range in [1e-3, 1e6]"), "{e}");
    assert_eq!(with("g_max", "0"), "medulla profile file: grid `g_max` = 0 is not an anisotropy range in [1e-3, 1]");
    assert_eq!(with("theta_max", "3.0"), "medulla profile file: grid `theta_max` = 3 is not an angle range in [1e-3, pi/2]");
    // The impact-parameter bins of version 3 split at b = 0, where the boundary's turn changes sense.
    assert_eq!(with("n_impact", "3"), "medulla profile file: grid `n_impact` = 3 is odd: its bins must split at b = 0");
    // A version-2 file (no `cn_impact`) is refused with the command that regenerates it.
    let mut st = fuzz::mutate::Safetensors::parse(&base).unwrap();
    st.header.get_mut("__metadata__").unwrap()["version"] = serde_json::Value::from("2");
    let e = bcsdf::MedullaProfiles::from_bytes(&st.to_bytes()).err().expect("refused").to_string();
    assert_eq!(
        e,
        "medulla profile file: version is `2`, this build reads version 4 (version 4 weighted the absorption table by the first flight's absorption, version 3 split the azimuthal table by the exit impact parameter, \
         version 2 added the exit-geometry and absorption tables); regenerate with `cargo run --release -p simulator -- medulla` \
         (data/README.md has the shipped command)"
    );
}

fn bin(name: &'static str) -> Option<PathBuf> {
    fuzz::cli::find_or_build(&[name]).pop().and_then(|b| b.1)
}

/// CLI findings: `renderer --threads 2147483647` spent minutes spawning threads (killed at the
/// time limit); `trainer parity --count 4294967296` aborted allocating 223 GB (SIGABRT).
#[test]
fn regression_cli_sizes() {
    // With a time limit: a binary built before the fix (`cargo test -p tests` does not rebuild
    // the other crates' binaries) would spend minutes spawning threads.
    let run = |b: &Path, args: &[&str]| {
        let err = scratch("cli-err").join(format!("{}.txt", b.file_name().unwrap().to_string_lossy()));
        let mut c = std::process::Command::new(b)
            .args(args)
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(&err).unwrap())
            .spawn()
            .unwrap();
        let t0 = std::time::Instant::now();
        let status = loop {
            if let Some(s) = c.try_wait().unwrap() {
                break s;
            }
            if t0.elapsed().as_secs() > 20 {
                let _ = c.kill();
                panic!("{} {args:?} ran over 20 s: is the binary stale? run `cargo build --bins`", b.display());
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        };
        (status.code(), std::fs::read_to_string(&err).unwrap().trim().to_string())
    };
    if let Some(r) = bin("renderer") {
        let (code, err) = run(&r, &["render", "lambert", "--width", "2", "--height", "2", "--threads", "2147483647", "-q", "-o", &scratch("cli-threads").join("x").to_string_lossy()]);
        assert_eq!((code, err.as_str()), (Some(2), "error: --threads must be in [1, 1024], got 2147483647"));
    }
    if let Some(s) = bin("simulator") {
        let out = scratch("cli-rho").join("rdm.safetensors");
        let (code, err) = run(&s, &["rdm", "--n", "2", "--rho", "1e-320", "--rays", "64", "--out", &out.to_string_lossy()]);
        assert_eq!(code, Some(1), "{err}");
        assert!(err.contains("bundle density ρ = 0.0000") && err.contains("must lie in [0.001, 0.7]"), "{err}");
    }
    if let Some(t) = bin("trainer") {
        let (code, err) = run(&t, &["parity", "--count", "4294967296"]);
        assert_eq!(code, Some(1), "{err}");
        assert!(err.contains("--count must be in [1, 100000000], got 4294967296"), "{err}");
    }
}

/// A sample of rejections must name what was wrong: the tensor, the field, the line.
#[test]
fn rejections_name_what_is_wrong() {
    // Weights: a valid header whose `l2.weight` is F64, or has a wrong shape.
    let w = fuzz::mutate::Safetensors::parse(inference::DEFAULT_MODEL_BYTES).unwrap();
    let mut st = fuzz::mutate::Safetensors { header: w.header.clone(), data: w.data.clone() };
    st.header["l2.weight"]["shape"] = serde_json::json!([25, 100]);
    let e = inference::Mlp::from_bytes(&st.to_bytes()).err().unwrap().to_string();
    assert!(e.contains("l2.weight") && e.contains("shape"), "{e}");
    let mut st = fuzz::mutate::Safetensors { header: w.header.clone(), data: w.data.clone() };
    st.header["l3.bias"]["dtype"] = serde_json::json!("I32");
    let e = inference::Mlp::from_bytes(&st.to_bytes()).err().unwrap().to_string();
    assert!(e.contains("l3.bias") && e.contains("I32"), "{e}");
    // Declared sizes far beyond the file are refused before allocating.
    let mut st = fuzz::mutate::Safetensors { header: w.header.clone(), data: w.data.clone() };
    st.header["l1.weight"]["data_offsets"] = serde_json::json!([0u64, 1u64 << 40]);
    fuzz::alloc::reset_largest();
    let e = inference::Mlp::from_bytes(&st.to_bytes()).err().unwrap().to_string();
    assert!(fuzz::alloc::largest() < 1 << 20, "{} bytes allocated", fuzz::alloc::largest());
    assert!(e.starts_with("weights file: not a safetensors file"), "{e}");
    let mut b = inference::DEFAULT_MODEL_BYTES.to_vec();
    b[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    fuzz::alloc::reset_largest();
    assert!(inference::Mlp::from_bytes(&b).is_err());
    assert!(fuzz::alloc::largest() < 1 << 20);
    // Shard: a tensor with the wrong dtype.
    let shard = readers::ShardReader::new();
    let dir = scratch("names");
    let p = dir.join("s.safetensors");
    bcsdf::shard::write_shard(&p, &bcsdf::synthetic::synthetic_shard(4, 1, "t")).unwrap();
    let mut st = fuzz::mutate::Safetensors::parse(&std::fs::read(&p).unwrap()).unwrap();
    st.header["targets"]["dtype"] = serde_json::json!("F16");
    st.header["targets"]["shape"] = serde_json::json!([4, 30]);
    let e = rejected(shard.run(&st.to_bytes()));
    assert!(e.contains("tensor `targets` has dtype F16"), "{e}");
    // Scene: the field and line.
    let e = rejected(readers::SceneReader::new(&dir).run(builtin_with("furball", "count = ", "count = nan #").as_bytes()));
    assert!(e.starts_with("fuzz.toml:") && e.contains("fur[0].count"), "{e}");
    // EXR: an offset table pointing beyond the file.
    let exr = readers::ExrReader::new(&dir);
    let px = vec![bcsdf::Rgb::splat(0.5); 6];
    renderer::output::write_exr(&dir.join("x.exr"), 3, 2, &px).unwrap();
    let good = std::fs::read(dir.join("x.exr")).unwrap();
    assert_eq!(exr.run(&good), Verdict::Accepted);
    let (_, end) = fuzz::mutate::exr_attributes(&good);
    let mut bad = good.clone();
    bad[end + 1..end + 9].copy_from_slice(&(1u64 << 40).to_le_bytes());
    assert!(!rejected(exr.run(&bad)).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The two EXR findings of issue 14 (seed 1, inputs 36134 and 173249): a 1 × 1 tiled image whose
/// header declares 2²⁶-pixel tiles made `exr` allocate 128–192 MiB before refusing the file. The
/// declared block size is now checked against what the file could hold, before `exr` reads it.
#[test]
fn regression_exr_huge_tiles_are_refused_before_allocating() {
    let dir = scratch("exr-tiles");
    let exr = readers::ExrReader::new(&dir);
    for index in [36134, 173249] {
        let input = fuzz::input_at(&exr, 1, index);
        fuzz::alloc::reset_largest();
        let e = rejected(exr.run(&input));
        assert!(fuzz::alloc::largest() < 1 << 20, "input {index}: {} bytes allocated", fuzz::alloc::largest());
        assert!(e.starts_with("the header declares blocks of ") && e.contains("far more than a"), "input {index}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
