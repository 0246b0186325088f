//! The file readers under fuzz: scene TOML (parse, then build), OBJ meshes (parse, then a scene
//! with fur grown on the mesh), network weights, dataset shards, medulla tables and EXR images.
//! Each starts from valid inputs and checks that what it accepts is usable.

use super::mutate::{self, pick};
use super::{Reader, Verdict};
use bcsdf::sampling::Rng;
use bcsdf::Vec3;
use std::path::{Path, PathBuf};

/// `k` mutations (1–3) of a seed, structure-aware with probability `p_struct`.
fn mutate_with(rng: &mut Rng, seeds: &[Vec<u8>], p_struct: f64, structured: impl Fn(&mut Rng, &[u8], &[u8]) -> Vec<u8>) -> Vec<u8> {
    let s = pick(rng, seeds.len());
    let other = &seeds[pick(rng, seeds.len())];
    let mut b = seeds[s].clone();
    for _ in 0..1 + pick(rng, 3) {
        if rng.uniform() < p_struct {
            b = structured(rng, &b, other);
        } else {
            mutate::byte_mutation(rng, &mut b, other);
        }
    }
    b
}

fn utf8(input: &[u8], what: &str) -> Result<String, Verdict> {
    String::from_utf8(input.to_vec()).map_err(|e| Verdict::Rejected(format!("{what} is not valid UTF-8: {e}")))
}

// ---------------------------------------------------------------------------------------------

/// Most segments a fuzzed scene may grow for the harness to build it (the parse is checked for
/// every input; the build only where it is cheap: a valid scene of 10⁹ strands is a long job,
/// not a bug).
pub const SCENE_BUILD_SEGMENTS: u64 = 20_000;

/// Scene files: every built-in (fur counts cut to ≤ 24 strands so builds take milliseconds), plus
/// a scene with fur on an OBJ mesh.
#[derive(Debug)]
pub struct SceneReader {
    seeds: Vec<Vec<u8>>,
    dir: PathBuf,
}

/// A cube of edge 1 centred on the origin, quads fanned into triangles by the loader.
pub const CUBE_OBJ: &str = "# cube\nv -0.5 -0.5 -0.5\nv 0.5 -0.5 -0.5\nv 0.5 0.5 -0.5\nv -0.5 0.5 -0.5\n\
v -0.5 -0.5 0.5\nv 0.5 -0.5 0.5\nv 0.5 0.5 0.5\nv -0.5 0.5 0.5\n\
f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n";

const MESH_SCENE: &str = r#"[render]
width = 32
height = 32
spp = 1

[camera]
from = [0, 1, 4]
to = [0, 0, 0]
fov = 30

[environment]
top = [1, 1, 1]
bottom = 0.2
up = [0, 1, 0]

[[mesh]]
name = "cube"
obj = "cube.obj"
scale = 1.0
translate = [0, 0, 0]
albedo = 0.5

[[fur]]
on = "cube"
count = 16
segments = 6
length = 0.3
radius = 0.004
wave_amplitude = 0.01
wave_frequency = 3
curl_radius = 0.01
curl_turns = 1
droop = 0.1
preset = "example-b"

[fur.fiber]
kappa = 0.4
sigma_ca = [0.1, 0.2, 0.4]
"#;

/// Cuts every `count = N` of a scene to at most 24.
fn shrink_counts(toml: &str) -> String {
    toml.lines()
        .map(|l| {
            let t = l.trim_start();
            if let Some(v) = t.strip_prefix("count = ") {
                if let Ok(n) = v.trim().parse::<u64>() {
                    return format!("count = {}", n.min(24));
                }
            }
            // A few strands per cm² of the built-in surfaces (a few cm across).
            if let Some(v) = t.strip_prefix("density = ") {
                if let Ok(d) = v.trim().parse::<f64>() {
                    return format!("density = {}", d.min(2.0));
                }
            }
            l.to_string()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

impl SceneReader {
    pub fn new(dir: &Path) -> Self {
        std::fs::create_dir_all(dir).expect("scratch folder");
        std::fs::write(dir.join("cube.obj"), CUBE_OBJ).expect("write cube.obj");
        let mut seeds: Vec<Vec<u8>> = renderer::builtins::BUILTIN_NAMES
            .iter()
            .map(|n| shrink_counts(&renderer::builtins::builtin(n).expect("built-in")).into_bytes())
            .collect();
        seeds.push(MESH_SCENE.as_bytes().to_vec());
        Self { seeds, dir: dir.to_path_buf() }
    }
    pub fn seeds(&self) -> &[Vec<u8>] {
        &self.seeds
    }
}

/// Strands a `[[fur]]` asset would grow: its count, or its density times the area of the named
/// sphere or finite plane it grows on (u64::MAX when the area is unknown here: a mesh).
fn fur_strands(spec: &renderer::SceneSpec, f: &renderer::spec::FurSpec) -> u64 {
    use renderer::spec::StrandCount;
    match (f.count, spec.growth_area(f)) {
        (StrandCount::Total(n), _) => n as u64,
        (StrandCount::PerCm2(_), Some(a)) => f.count.on_area(a).min(u64::MAX as f64) as u64,
        (StrandCount::PerCm2(_), None) => u64::MAX,
    }
}

/// Segments a scene would grow (fur and blocks).
pub fn scene_segments(spec: &renderer::SceneSpec) -> u64 {
    let fur: u64 = spec.fur.iter().map(|f| fur_strands(spec, f).saturating_mul(f.segments as u64)).fold(0, u64::saturating_add);
    let blocks: u64 = spec.block.iter().map(|b| b.count as u64 * b.segments as u64).sum();
    fur.saturating_add(blocks)
}

/// Parses a scene and, when it grows at most [`SCENE_BUILD_SEGMENTS`], builds it.
pub fn read_scene(text: &str, dir: &Path) -> Verdict {
    let spec = match renderer::parse(text, "fuzz.toml") {
        Ok(s) => s,
        Err(e) => return Verdict::Rejected(e.to_string()),
    };
    if scene_segments(&spec) > SCENE_BUILD_SEGMENTS {
        return Verdict::Accepted;
    }
    match renderer::Scene::build(&spec, "fuzz", dir) {
        Ok(_) => Verdict::Accepted,
        Err(e) => Verdict::Rejected(e.to_string()),
    }
}

impl Reader for SceneReader {
    fn name(&self) -> &'static str {
        "scene"
    }
    fn generate(&self, rng: &mut Rng) -> Vec<u8> {
        mutate_with(rng, &self.seeds, 0.85, |rng, b, o| {
            let (t, o) = (String::from_utf8_lossy(b), String::from_utf8_lossy(o));
            mutate::toml_mutation(rng, &t, &o).into_bytes()
        })
    }
    fn run(&self, input: &[u8]) -> Verdict {
        match utf8(input, "scene file") {
            Ok(t) => read_scene(&t, &self.dir),
            Err(v) => v,
        }
    }
}

// ---------------------------------------------------------------------------------------------

/// OBJ meshes: parsed, and (when small) a scene grows fur on the mesh and builds.
#[derive(Debug)]
pub struct ObjReader {
    seeds: Vec<Vec<u8>>,
    dir: PathBuf,
}

const OBJ_NUMBERS: [&str; 12] = ["0", "-1", "-9", "9", "-999999999999", "99999999999999999999", "1/2/3", "1//1", "/", "-0", "1e400", "0x10"];

impl ObjReader {
    pub fn new(dir: &Path) -> Self {
        std::fs::create_dir_all(dir).expect("scratch folder");
        let seeds = [
            CUBE_OBJ,
            "# quad with texture and normal indices\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3/1/1 4/1/1\n",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf -4 -3 -2\nf -4 -2 -1\nf 1 3 4\nf 2 4 3 # tetrahedron\n",
            "o tri\ng g\ns off\nusemtl m\nv 0.25 0 -1e-3\nv 1.5e0 0.0 0\nv 0 2 0.5\nf 1// 2// 3//\n",
        ];
        Self { seeds: seeds.iter().map(|s| s.as_bytes().to_vec()).collect(), dir: dir.to_path_buf() }
    }
}

fn obj_line_mutation(rng: &mut Rng, text: &str) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    if lines.is_empty() {
        return "v 0 0 0\n".into();
    }
    let i = pick(rng, lines.len());
    match pick(rng, 6) {
        0 => {
            lines.remove(i);
        }
        1 => {
            let l = lines[i].clone();
            lines.insert(pick(rng, lines.len() + 1), l);
        }
        2 => lines[i] = format!("f {} {} {}", mutate::choose(rng, &OBJ_NUMBERS), mutate::choose(rng, &OBJ_NUMBERS), pick(rng, 12)),
        3 => lines[i] = format!("v {} {} {}", mutate::choose(rng, &mutate::NUMBERS), mutate::choose(rng, &mutate::NUMBERS), mutate::choose(rng, &mutate::NUMBERS)),
        4 => {
            let l = &lines[i];
            let cut = pick(rng, l.len() + 1);
            let cut = (0..=cut).rev().find(|&c| l.is_char_boundary(c)).unwrap_or(0);
            lines[i] = l[..cut].to_string();
        }
        _ => lines.push(format!("f {}", (0..pick(rng, 6)).map(|_| format!("{}", pick(rng, 10) as i64 - 4)).collect::<Vec<_>>().join(" "))),
    }
    lines.join("\n") + "\n"
}

impl Reader for ObjReader {
    fn name(&self) -> &'static str {
        "obj"
    }
    fn generate(&self, rng: &mut Rng) -> Vec<u8> {
        mutate_with(rng, &self.seeds, 0.85, |rng, b, _| {
            let t = String::from_utf8_lossy(b);
            if rng.uniform() < 0.5 { mutate::replace_numbers(rng, &t, &OBJ_NUMBERS) } else { obj_line_mutation(rng, &t) }.into_bytes()
        })
    }
    fn run(&self, input: &[u8]) -> Verdict {
        let text = match utf8(input, "OBJ file") {
            Ok(t) => t,
            Err(v) => return v,
        };
        let tris = match renderer::obj::load_obj(&text, 1.0, Vec3::ZERO) {
            Ok(t) => t,
            Err(e) => return Verdict::Rejected(e),
        };
        if tris.len() > 64 {
            return Verdict::Accepted;
        }
        // What a scene does with the mesh: grow fur on it and build the BVH.
        let id = format!("{:?}", std::thread::current().id()).replace(|c: char| !c.is_ascii_alphanumeric(), "");
        let path = self.dir.join(format!("fuzz-{id}.obj"));
        std::fs::write(&path, &text).expect("write the fuzzed mesh");
        let scene = MESH_SCENE.replace("cube.obj", &path.file_name().expect("a file name").to_string_lossy());
        read_scene(&scene, &self.dir)
    }
}

// ---------------------------------------------------------------------------------------------

/// Network weights: the embedded default model, mutated; an accepted model must give finite
/// outputs on the domain, at its edges and for NaN inputs.
#[derive(Debug)]
pub struct WeightsReader {
    seeds: Vec<Vec<u8>>,
}

impl WeightsReader {
    pub fn new() -> Self {
        Self { seeds: vec![inference::DEFAULT_MODEL_BYTES.to_vec()] }
    }
}

impl Default for WeightsReader {
    fn default() -> Self {
        Self::new()
    }
}

impl Reader for WeightsReader {
    fn name(&self) -> &'static str {
        "weights"
    }
    fn generate(&self, rng: &mut Rng) -> Vec<u8> {
        mutate_with(rng, &self.seeds, 0.7, |rng, b, _| mutate::safetensors_mutation(rng, b))
    }
    fn run(&self, input: &[u8]) -> Verdict {
        let m = match inference::Mlp::from_bytes(input) {
            Ok(m) => m,
            Err(e) => return Verdict::Rejected(e.to_string()),
        };
        let d = m.domain();
        let probes: [[f32; 13]; 4] = [d.map(|(a, b)| 0.5 * (a + b)), d.map(|p| p.0), d.map(|p| p.1), [f32::NAN; 13]];
        for x in &probes {
            let y = m.forward(x);
            assert!(y.iter().all(|v| v.is_finite()), "accepted weights give non-finite outputs {y:?} for {x:?}");
        }
        Verdict::Accepted
    }
}

// ---------------------------------------------------------------------------------------------

/// Dataset shards: a small synthetic shard without maps (version 1), the same with maps
/// (version 2), and the smallest shipped one.
#[derive(Debug)]
pub struct ShardReader {
    seeds: Vec<Vec<u8>>,
}

impl ShardReader {
    pub fn new() -> Self {
        let dir = std::env::temp_dir().join(format!("furlod-fuzz-shard-{}", std::process::id()));
        let path = dir.join("synthetic.safetensors");
        bcsdf::shard::write_shard(&path, &bcsdf::synthetic::synthetic_shard(6, 1, "fuzz seed")).expect("write a synthetic shard");
        let mut seeds = vec![std::fs::read(&path).expect("read it back")];
        let mut with_maps = bcsdf::synthetic::synthetic_shard(6, 2, "fuzz seed with maps");
        let mut rng = Rng::new(5);
        let data = (0..6 * 4 * 4).map(|_| rng.uniform() as f32).collect();
        with_maps.maps = Some(bcsdf::shard::ShardMaps { n_theta: 4, n_phi: 8, data });
        bcsdf::shard::write_shard(&path, &with_maps).expect("write a shard with maps");
        seeds.push(std::fs::read(&path).expect("read it back"));
        let _ = std::fs::remove_dir_all(&dir);
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/dataset-v2/train-00000.safetensors");
        if let Ok(b) = std::fs::read(shipped) {
            if b.len() < 128 << 10 {
                seeds.push(b);
            }
        }
        Self { seeds }
    }
}

impl Default for ShardReader {
    fn default() -> Self {
        Self::new()
    }
}

impl Reader for ShardReader {
    fn name(&self) -> &'static str {
        "shard"
    }
    fn generate(&self, rng: &mut Rng) -> Vec<u8> {
        mutate_with(rng, &self.seeds, 0.7, |rng, b, _| mutate::safetensors_mutation(rng, b))
    }
    fn run(&self, input: &[u8]) -> Verdict {
        match bcsdf::shard::parse_shard(Path::new("fuzz.safetensors"), input) {
            Ok(s) => {
                assert!(s.len() == s.targets.len() && s.len() == s.fit_error.len() && !s.is_empty(), "accepted shard is inconsistent");
                if let Some(m) = &s.maps {
                    assert!(m.data.len() == s.len() * m.bins() && m.data.iter().all(|x| x.is_finite() && *x >= 0.0), "accepted maps are inconsistent");
                }
                Verdict::Accepted
            }
            Err(e) => Verdict::Rejected(e.to_string()),
        }
    }
}

// ---------------------------------------------------------------------------------------------

/// Medulla tables: a small-grid table file (fast to mutate and parse) and, for one input in 64,
/// the shipped 5.6 MB file; an accepted table must give finite, non-negative lookups.
#[derive(Debug)]
pub struct MedullaReader {
    small: Vec<u8>,
    full: &'static [u8],
}

/// A valid medulla table file on a 3 × 3 × 2 × 2 grid with 8 φ × 2 impact-parameter, 4 sin θ and
/// 2 × 2 exit bins.
pub fn small_medulla_file() -> Vec<u8> {
    let full = mutate::Safetensors::parse(bcsdf::medulla::EMBEDDED_BYTES).expect("the embedded tables parse");
    let mut meta = full.header.get("__metadata__").cloned().expect("metadata");
    let grid = r#"{"n_sigma":3,"sigma_max":32,"n_h":3,"n_g":2,"g_max":0.95,"n_theta_in":2,"theta_max":1.4835298641951802,"n_phi":8,"n_theta_out":4,"n_exit":2,"n_impact":2,"n_absorption":3,"absorption_max":16}"#;
    meta["grid"] = serde_json::Value::from(grid);
    let shapes: [(&str, Vec<usize>); 6] = [
        ("cn_impact", vec![3, 3, 2, 16]),
        ("cm_back", vec![3, 2, 2, 4]),
        ("cm_fwd", vec![3, 2, 2, 4]),
        ("path", vec![3, 3, 2]),
        ("exit", vec![3, 2, 2, 4]),
        ("absorption", vec![3, 3, 2, 3]),
    ];
    let mut header = serde_json::Map::new();
    header.insert("__metadata__".into(), meta);
    let mut data = Vec::new();
    let mut rng = Rng::new(3);
    for (name, shape) in shapes {
        let n: usize = shape.iter().product();
        let start = data.len();
        for _ in 0..n {
            // Transmissions must lie in [0, 1]; the other tables take any non-negative value.
            let x = rng.uniform() as f32 * if name == "absorption" { 0.99 } else { 1.0 } + 0.01;
            data.extend_from_slice(&x.to_le_bytes());
        }
        header.insert(name.into(), serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [start, data.len()]}));
    }
    mutate::Safetensors { header, data }.to_bytes()
}

impl MedullaReader {
    pub fn new() -> Self {
        Self { small: small_medulla_file(), full: bcsdf::medulla::EMBEDDED_BYTES }
    }
}

impl Default for MedullaReader {
    fn default() -> Self {
        Self::new()
    }
}

/// Lookups an accepted table must answer with finite, non-negative values.
pub fn probe_medulla(p: &bcsdf::MedullaProfiles) {
    for &(sigma, h, g, theta) in &[(0.0, 0.0, 0.0, 0.0), (1.0, 0.5, 0.3, 0.7), (40.0, 1.0, 0.99, 1.5), (1e6, 2.0, -1.0, -2.0)] {
        let c = p.azimuthal_corners(sigma, h, g);
        let l = p.longitudinal_corners(sigma, g, theta);
        let path = p.mean_path(sigma, h, g);
        assert!(path.is_finite() && path >= 0.0, "mean path {path} at σ {sigma}, h {h}, g {g}");
        for s in [0.0, 0.5, 1e3, f64::NAN] {
            let t = p.transmission_in(&p.slice(sigma, g), h, s);
            assert!((0.0..=1.0).contains(&t), "transmission {t} at σ {sigma}, h {h}, g {g}, s {s}");
        }
        let exits = p.exit_distribution(sigma, g, theta);
        let total: f64 = exits.iter().sum();
        assert!(exits.iter().all(|x| x.is_finite() && *x >= 0.0) && (total - 1.0).abs() < 1e-5, "exit distribution sums to {total}");
        for u in [0.0, 0.3, 0.999_999] {
            for mirrored in [false, true] {
                let phi = p.sample_azimuthal(&c, u, mirrored);
                let pdf = p.azimuthal_pdf(&c, phi, mirrored);
                assert!(phi.is_finite() && pdf.is_finite() && pdf >= 0.0, "azimuthal sample {phi} pdf {pdf}");
            }
            let s = p.sample_longitudinal(&l, u, 0.5);
            let pdf = p.longitudinal_pdf(&l, s, 0.5);
            assert!(s.is_finite() && pdf.is_finite() && pdf >= 0.0, "longitudinal sample {s} pdf {pdf}");
        }
    }
}

impl Reader for MedullaReader {
    fn name(&self) -> &'static str {
        "medulla"
    }
    fn generate(&self, rng: &mut Rng) -> Vec<u8> {
        let seed = if rng.below(64) == 0 { self.full.to_vec() } else { self.small.clone() };
        mutate_with(rng, &[seed], 0.75, |rng, b, _| mutate::safetensors_mutation(rng, b))
    }
    fn run(&self, input: &[u8]) -> Verdict {
        match bcsdf::MedullaProfiles::from_bytes(input) {
            Ok(p) => {
                probe_medulla(&p);
                Verdict::Accepted
            }
            Err(e) => Verdict::Rejected(e.to_string()),
        }
    }
}

// ---------------------------------------------------------------------------------------------

/// EXR images as `compare` reads them: small files written by `renderer::output::write_exr`.
#[derive(Debug)]
pub struct ExrReader {
    seeds: Vec<Vec<u8>>,
}

impl ExrReader {
    pub fn new(dir: &Path) -> Self {
        std::fs::create_dir_all(dir).expect("scratch folder");
        let mut seeds = Vec::new();
        let mut rng = Rng::new(9);
        for (k, (w, h)) in [(1u32, 1u32), (4, 3), (17, 5), (2, 40)].into_iter().enumerate() {
            let px: Vec<bcsdf::Rgb> = (0..w * h).map(|_| bcsdf::Rgb::new(rng.uniform(), 10.0 * rng.uniform(), rng.uniform() * 1e-3)).collect();
            let path = dir.join(format!("seed-{k}.exr"));
            renderer::output::write_exr(&path, w, h, &px).expect("write a seed EXR");
            seeds.push(std::fs::read(&path).expect("read it back"));
        }
        Self { seeds }
    }
}

impl Reader for ExrReader {
    fn name(&self) -> &'static str {
        "exr"
    }
    fn generate(&self, rng: &mut Rng) -> Vec<u8> {
        mutate_with(rng, &self.seeds, 0.6, |rng, b, _| mutate::exr_mutation(rng, b))
    }
    fn run(&self, input: &[u8]) -> Verdict {
        match renderer::output::read_exr_bytes(input) {
            Ok((w, h, px)) => {
                assert_eq!(px.len(), w as usize * h as usize, "accepted EXR has {} pixels for {w} × {h}", px.len());
                Verdict::Accepted
            }
            Err(e) => Verdict::Rejected(format!("{e:#}")),
        }
    }
}
