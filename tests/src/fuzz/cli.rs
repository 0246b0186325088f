//! CLI flag values: the `renderer`, `simulator` and `trainer` binaries run (as child processes,
//! in a scratch folder) on small valid command lines with one or two flag values replaced by
//! NaN, ±∞, overflowing integers, empty strings, garbage, or flags dropped, repeated or unknown.
//! A run must exit 0, or non-zero with a message on stderr; a panic (exit code 101) or a signal
//! is a failure, and so is a run over the time limit (the child is killed).
//!
//! Output paths (`-o`, `--out`, `--diff`) are never mutated, so nothing is written outside the
//! scratch folder; work sizes get small or invalid values only and are never dropped (a valid
//! 10¹² rays, or the default 10⁶, is a long job, not a bug), but image sizes and thread counts
//! get huge ones, which must be refused or run.

use super::mutate::{choose, pick, NUMBERS};
use super::{Reader, Verdict};
use bcsdf::sampling::Rng;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The command lines mutated: binary, then arguments (`{dir}` is the scratch folder).
const TEMPLATES: [(&str, &[&str]); 8] = [
    ("renderer", &["render", "lambert", "--width", "4", "--height", "3", "--spp", "1", "--max-depth", "4", "--seed", "1", "--threads", "1", "--exposure", "0", "--tonemap", "aces", "--tile", "8", "--bvh", "obvhs", "-q", "-o", "{dir}/r"]),
    ("renderer", &["render", "{dir}/tiny.toml", "--width", "4", "--height", "4", "--spp", "1", "--method", "aggregated", "--group-size", "8", "--inference", "cached", "--threads", "1", "-q", "-o", "{dir}/a"]),
    ("renderer", &["render", "{dir}/tiny.toml", "--width", "3", "--height", "3", "--spp", "1", "--method", "lod", "--lod-rule", "bounce", "--lod-fraction", "1", "--lod-bounce-k", "64", "--threads", "1", "-q", "-o", "{dir}/l"]),
    ("renderer", &["compare", "{dir}/a.exr", "{dir}/b.exr", "--scale", "0.1", "--diff", "{dir}/d.png", "--json"]),
    ("renderer", &["show", "furball"]),
    ("simulator", &["rdm", "--preset", "red-fox", "--fiber", "kappa=0.5,sigma_ca=0.1/0.2/0.4", "--n", "2", "--rho", "0.3", "--theta-i", "0", "--placement", "clumped", "--rays", "64", "--noise", "0.02", "--realisations", "1", "--seed", "1", "--out", "{dir}/rdm.safetensors"]),
    ("trainer", &["parity", "--model", "{model}", "--count", "16", "--seed", "7"]),
    ("trainer", &["eval", "--model", "{model}", "--data", "{dir}/shard.safetensors", "--max-fit-error", "0.5"]),
];

/// Flags whose value is an output path (never mutated).
const OUTPUTS: [&str; 4] = ["-o", "--out", "--diff", "--json-out"];
/// Flags whose value is an amount of work: only small or invalid replacements.
const WORK: [&str; 6] = ["--spp", "--rays", "--count", "--realisations", "--max-depth", "--n"];
/// Input-path flags and positionals: missing, empty, a folder, garbage, /dev/null.
const PATHS: [&str; 6] = ["", "{dir}/missing.exr", "{dir}", "/dev/null", "{dir}/garbage.bin", "{dir}/tiny.toml"];
/// Other replacements.
const WORDS: [&str; 18] = [
    "", " ", "abc", "-", "--", "é", "1,2", "kappa=nan", "kappa=1e308,eta=0", "sigma_ca=1/2", "=", "red-fox,", "none", "1/0",
    "0/0", "3/2", "-1/2", "no-such-scene",
];

#[derive(Debug)]
pub struct CliReader {
    dir: PathBuf,
    bins: Vec<(&'static str, Option<PathBuf>)>,
    model: PathBuf,
}

/// Where the workspace's binaries of the current profile are: next to this executable (or its
/// parent, for test executables under `deps/`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("current exe");
    let mut d = exe.parent().expect("exe folder").to_path_buf();
    if d.ends_with("deps") {
        d.pop();
    }
    d
}

/// The binaries of the current profile that exist (`cargo test --workspace` builds them; for the
/// `fuzz` command run `cargo build --release --bins` first). Cargo is not invoked from here: under
/// `cargo test` it would wait forever on the build folder's lock.
pub fn find_or_build(names: &[&'static str]) -> Vec<(&'static str, Option<PathBuf>)> {
    let d = bin_dir();
    names.iter().map(|&n| (n, Some(d.join(n)).filter(|p| p.exists()))).collect()
}

const TINY_SCENE: &str = r#"[camera]
from = [0, 0.3, 3]
to = [0, 0, 0]
fov = 30

[environment]
radiance = 1.0

[[sphere]]
name = "ball"
center = [0, 0, 0]
radius = 0.5

[[fur]]
on = "ball"
count = 64
segments = 4
length = 0.2
radius = 0.004
"#;

impl CliReader {
    pub fn new(dir: &Path) -> Self {
        let dir = dir.join("cli");
        std::fs::create_dir_all(&dir).expect("scratch folder");
        std::fs::write(dir.join("tiny.toml"), TINY_SCENE).expect("write tiny.toml");
        std::fs::write(dir.join("garbage.bin"), b"\x00\xffnot a file of any kind\n").expect("write garbage");
        let px: Vec<bcsdf::Rgb> = (0..12).map(|i| bcsdf::Rgb::splat(i as f64 * 0.1)).collect();
        renderer::output::write_exr(&dir.join("a.exr"), 4, 3, &px).expect("a.exr");
        renderer::output::write_exr(&dir.join("b.exr"), 4, 3, &px.iter().map(|p| *p * 1.1).collect::<Vec<_>>()).expect("b.exr");
        bcsdf::shard::write_shard(&dir.join("shard.safetensors"), &bcsdf::synthetic::synthetic_shard(8, 2, "fuzz")).expect("shard");
        let model = dir.join("model.safetensors");
        std::fs::write(&model, inference::DEFAULT_MODEL_BYTES).expect("model");
        let bins = find_or_build(&["renderer", "simulator", "trainer"]);
        Self { dir, bins, model }
    }

    /// The binaries found (or built), for the report.
    pub fn binaries(&self) -> Vec<(&'static str, Option<PathBuf>)> {
        self.bins.clone()
    }

    fn subst(&self, s: &str) -> String {
        s.replace("{dir}", &self.dir.to_string_lossy()).replace("{model}", &self.model.to_string_lossy())
    }
}

/// Input encoding: the template index, then the arguments, NUL-separated.
fn encode(t: usize, args: &[String]) -> Vec<u8> {
    let mut v = vec![t as u8];
    for a in args {
        v.push(0);
        v.extend_from_slice(a.as_bytes());
    }
    v
}

fn decode(b: &[u8]) -> Option<(usize, Vec<String>)> {
    let (&t, rest) = b.split_first()?;
    let args = if rest.is_empty() { vec![] } else { rest[1..].split(|&c| c == 0).map(|s| String::from_utf8_lossy(s).into_owned()).collect() };
    Some((t as usize % TEMPLATES.len(), args))
}

impl Reader for CliReader {
    fn name(&self) -> &'static str {
        "cli"
    }
    fn time_limit(&self) -> Duration {
        Duration::from_secs(10)
    }
    fn generate(&self, rng: &mut Rng) -> Vec<u8> {
        let t = pick(rng, TEMPLATES.len());
        let mut args: Vec<String> = TEMPLATES[t].1.iter().map(|s| s.to_string()).collect();
        for _ in 0..1 + pick(rng, 2) {
            // Value positions: arguments after a flag that is not an output, and positionals.
            let values: Vec<usize> = (1..args.len())
                .filter(|&i| {
                    let (prev, cur) = (&args[i - 1], &args[i]);
                    let is_flag = (cur.starts_with("--") && cur.len() > 2) || cur == "-q" || cur == "-o";
                    !is_flag && !OUTPUTS.contains(&prev.as_str())
                })
                .collect();
            match pick(rng, 10) {
                0..=6 if !values.is_empty() => {
                    let i = *choose(rng, &values);
                    let flag = args[i - 1].clone();
                    let is_path = args[i].contains("{dir}") || args[i].contains("{model}");
                    args[i] = if is_path {
                        choose(rng, &PATHS).to_string()
                    } else if WORK.contains(&flag.as_str()) {
                        choose(rng, &["0", "-1", "nan", "1e308", "abc", "", "18446744073709551616", "2", "-0"]).to_string()
                    } else if rng.uniform() < 0.7 {
                        choose(rng, &NUMBERS).to_string()
                    } else {
                        choose(rng, &WORDS).to_string()
                    };
                }
                7 if args.len() > 2 => {
                    // Drop a flag with its value (never an output flag, nor a work size: its
                    // default is a full-size job).
                    let flags: Vec<usize> = (1..args.len())
                        .filter(|&i| args[i].starts_with("--") && !OUTPUTS.contains(&args[i].as_str()) && !WORK.contains(&args[i].as_str()))
                        .collect();
                    if !flags.is_empty() {
                        let i = *choose(rng, &flags);
                        let n = if i + 1 < args.len() && !args[i + 1].starts_with('-') { 2 } else { 1 };
                        args.drain(i..i + n);
                    }
                }
                8 => {
                    // Repeat a flag with another value.
                    let flags: Vec<usize> = (1..args.len() - 1).filter(|&i| args[i].starts_with("--") && !OUTPUTS.contains(&args[i].as_str())).collect();
                    if !flags.is_empty() {
                        let i = *choose(rng, &flags);
                        let f = args[i].clone();
                        args.push(f);
                        args.push(choose(rng, &NUMBERS).to_string());
                    }
                }
                _ => {
                    let at = 1 + pick(rng, args.len());
                    args.insert(at.min(args.len()), choose(rng, &["--bogus", "-x", "--width=", "--", "--threads=0", "--spp=-1"]).to_string());
                }
            }
        }
        encode(t, &args)
    }
    fn run(&self, input: &[u8]) -> Verdict {
        let Some((t, args)) = decode(input) else { return Verdict::Rejected("empty CLI input".into()) };
        let bin = TEMPLATES[t].0;
        let Some(path) = self.bins.iter().find(|b| b.0 == bin).and_then(|b| b.1.clone()) else {
            return Verdict::Rejected(format!("binary `{bin}` not built"));
        };
        let args: Vec<String> = args.iter().map(|a| self.subst(a)).collect();
        let id = format!("{:?}", std::thread::current().id()).replace(|c: char| !c.is_ascii_alphanumeric(), "");
        let err_path = self.dir.join(format!("stderr-{id}.txt"));
        let err_file = std::fs::File::create(&err_path).expect("stderr file");
        let mut child = Command::new(&path)
            .args(&args)
            .current_dir(&self.dir)
            .env("RAYON_NUM_THREADS", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::from(err_file))
            .spawn()
            .expect("spawn the binary");
        let deadline = Instant::now() + self.time_limit();
        let status = loop {
            if let Some(s) = child.try_wait().expect("wait") {
                break Some(s);
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            std::thread::sleep(Duration::from_millis(1));
        };
        let stderr = std::fs::read_to_string(&err_path).unwrap_or_default();
        let line = format!("{bin} {}", args.join(" "));
        match status {
            None => Verdict::Rejected(format!("timed out: {line}")),
            Some(s) if s.success() => Verdict::Accepted,
            Some(s) => match s.code() {
                Some(101) => panic!("`{line}` panicked: {}", stderr.trim()),
                None => panic!("`{line}` was killed by a signal ({s}): {}", stderr.trim()),
                Some(_) => Verdict::Rejected(stderr.trim().lines().next().unwrap_or("").to_string()),
            },
        }
    }
}
