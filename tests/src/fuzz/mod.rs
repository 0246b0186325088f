//! Fuzzing of every reader on stable Rust: a seeded, structure-aware mutator (no cargo-fuzz, no
//! nightly). Each reader starts from valid inputs (its [`Reader::seeds`]) and mutates them
//! ([`mutate`]): byte flips, truncation, splicing, number replacement (NaN, ±∞, 1e308, 1e-320,
//! −0, huge integers), TOML value swaps, safetensors headers with wrong shapes / dtypes / offsets
//! / declared sizes, EXR headers with wrong windows, sizes and offset tables, and CLI flag values.
//!
//! Input `i` of a reader is a pure function of `(seed, reader, i)`, so any finding replays from
//! three numbers (`fuzz --reader R --seed S --index I --dump FILE`) whatever the thread count.
//! Every input runs under [`std::panic::catch_unwind`] with its wall time measured, and (when the
//! binary installs [`alloc::Counting`] as its global allocator) with its largest single allocation
//! recorded. An input fails the run when it
//!
//! - panics (the panic message is kept),
//! - takes longer than the reader's time limit (a hang; a watchdog aborts the whole run with the
//!   input's replay line when an input exceeds 30 × the limit),
//! - allocates more than [`alloc_limit`] bytes in one allocation (a declared size trusted before
//!   checking it against the file),
//! - is rejected with an empty message, or
//! - is accepted but then violates what acceptance promises (an accepted model giving non-finite
//!   outputs, an image whose pixel count is not width × height, …): reported as a panic.
//!
//! Readers ([`readers`], [`cli`]): `scene` (TOML parse, then `Scene::build` when cheap), `obj`,
//! `weights`, `shard`, `medulla`, `exr`, `cli`.

pub mod alloc;
pub mod cli;
pub mod mutate;
pub mod readers;

use bcsdf::sampling::Rng;
use rayon::prelude::*;
use std::cell::RefCell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// What a reader did with one input.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Verdict {
    Accepted,
    /// Refused, with the reader's error message.
    Rejected(String),
}

/// A reader under test.
pub trait Reader: Sync {
    /// Short name used in the table and on the command line.
    fn name(&self) -> &'static str;
    /// Per-input time limit.
    fn time_limit(&self) -> Duration {
        Duration::from_secs(1)
    }
    /// Produces input `rng`-th: a mutation of one (or two) of the valid seeds.
    fn generate(&self, rng: &mut Rng) -> Vec<u8>;
    /// Reads one input. Panics (or a violated acceptance promise, reported by panicking) are
    /// caught by the harness.
    fn run(&self, input: &[u8]) -> Verdict;
}

/// One failing input.
#[derive(Clone, Debug)]
pub struct Finding {
    pub reader: &'static str,
    pub index: u64,
    pub kind: &'static str,
    pub detail: String,
    pub input: Vec<u8>,
}

/// A reader's counts over one run.
#[derive(Clone, Debug, Default)]
pub struct Report {
    pub reader: &'static str,
    pub inputs: u64,
    pub accepted: u64,
    pub rejected: u64,
    pub panics: u64,
    pub hangs: u64,
    pub blowups: u64,
    pub unclear: u64,
    pub max_time: Duration,
    pub max_alloc: usize,
    pub wall: Duration,
    /// The first few failing inputs of each kind.
    pub findings: Vec<Finding>,
    /// A few rejection messages, for the eye.
    pub sample_rejections: Vec<String>,
}

impl Report {
    pub fn failures(&self) -> u64 {
        self.panics + self.hangs + self.blowups + self.unclear
    }
}

/// Largest single allocation an input may make: 64 MiB plus 64 bytes per input byte.
pub fn alloc_limit(input_len: usize) -> usize {
    (64 << 20) + 64 * input_len
}

/// The random stream of input `index` of `reader` in a run with `seed`.
pub fn input_rng(seed: u64, reader: &str, index: u64) -> Rng {
    let h = reader.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3));
    Rng::for_stream(seed ^ h, index)
}

/// Input `index` of `reader` in a run with `seed`.
pub fn input_at(reader: &dyn Reader, seed: u64, index: u64) -> Vec<u8> {
    reader.generate(&mut input_rng(seed, reader.name(), index))
}

thread_local! {
    static LAST_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// Installs (once) a panic hook that stores the message for the harness instead of printing it
/// while a fuzz input runs; other panics print as usual.
fn install_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if IN_FUZZ.with(|f| *f.borrow()) {
                let loc = info.location().map(|l| format!(" at {}:{}", l.file(), l.line())).unwrap_or_default();
                let msg = info
                    .payload()
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| info.payload().downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "non-string panic payload".into());
                LAST_PANIC.with(|p| *p.borrow_mut() = Some(format!("{msg}{loc}")));
            } else {
                default(info);
            }
        }));
    });
}

thread_local! {
    static IN_FUZZ: RefCell<bool> = const { RefCell::new(false) };
}

/// What one input did.
#[derive(Clone, Debug)]
pub struct Outcome {
    pub verdict: Result<Verdict, String>,
    pub time: Duration,
    pub largest_alloc: usize,
}

/// Runs one input through a reader with the panic, time and allocation checks.
pub fn run_one(reader: &dyn Reader, input: &[u8]) -> Outcome {
    install_hook();
    IN_FUZZ.with(|f| *f.borrow_mut() = true);
    alloc::reset_largest();
    let t0 = Instant::now();
    let r = catch_unwind(AssertUnwindSafe(|| reader.run(input)));
    let time = t0.elapsed();
    let largest_alloc = alloc::largest();
    IN_FUZZ.with(|f| *f.borrow_mut() = false);
    let verdict = r.map_err(|_| LAST_PANIC.with(|p| p.borrow_mut().take()).unwrap_or_else(|| "panic".into()));
    Outcome { verdict, time, largest_alloc }
}

/// Inputs in flight, for the watchdog: (start, reader, index).
static IN_FLIGHT: Mutex<Vec<(u64, Instant, &'static str, u64, Duration)>> = Mutex::new(Vec::new());
static NEXT_SLOT: AtomicU64 = AtomicU64::new(0);

fn watchdog(seed: u64) {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        std::thread::spawn(move || loop {
            std::thread::sleep(Duration::from_millis(500));
            let v = IN_FLIGHT.lock().unwrap_or_else(|e| e.into_inner());
            for &(_, start, reader, index, limit) in v.iter() {
                if start.elapsed() > limit * 30 {
                    eprintln!(
                        "fuzz watchdog: reader `{reader}` input {index} (seed {seed}) has run {:.1} s, over 30 × its limit of {:?}; \
                         replay with `cargo run --release -p tests --bin fuzz -- --reader {reader} --seed {seed} --index {index} --dump input.bin`",
                        start.elapsed().as_secs_f64(),
                        limit
                    );
                    std::process::exit(3);
                }
            }
        });
    });
}

/// Runs `count` inputs of `reader` from `seed` on the current rayon pool.
pub fn run_reader(reader: &dyn Reader, count: u64, seed: u64) -> Report {
    watchdog(seed);
    let t0 = Instant::now();
    let name = reader.name();
    let limit = reader.time_limit();
    let report = Mutex::new(Report { reader: name, ..Default::default() });
    const CHUNK: u64 = 64;
    let chunks = count.div_ceil(CHUNK);
    (0..chunks).into_par_iter().for_each(|c| {
        let mut local = Report { reader: name, ..Default::default() };
        let mut finds = Vec::new();
        for index in c * CHUNK..((c + 1) * CHUNK).min(count) {
            let input = input_at(reader, seed, index);
            let slot = NEXT_SLOT.fetch_add(1, Ordering::Relaxed);
            IN_FLIGHT.lock().unwrap_or_else(|e| e.into_inner()).push((slot, Instant::now(), name, index, limit));
            let o = run_one(reader, &input);
            IN_FLIGHT.lock().unwrap_or_else(|e| e.into_inner()).retain(|e| e.0 != slot);
            local.inputs += 1;
            local.max_time = local.max_time.max(o.time);
            local.max_alloc = local.max_alloc.max(o.largest_alloc);
            let mut find = |kind: &'static str, detail: String| {
                finds.push(Finding { reader: name, index, kind, detail, input: input.clone() });
            };
            match &o.verdict {
                Ok(Verdict::Accepted) => local.accepted += 1,
                Ok(Verdict::Rejected(m)) => {
                    local.rejected += 1;
                    if m.trim().is_empty() {
                        local.unclear += 1;
                        find("unclear", "rejected with an empty message".into());
                    } else if local.sample_rejections.len() < 3 && index % 97 == 0 {
                        local.sample_rejections.push(m.clone());
                    }
                }
                Err(m) => {
                    local.panics += 1;
                    find("panic", m.clone());
                }
            }
            if o.time > limit {
                local.hangs += 1;
                find("hang", format!("took {:.3} s (limit {:?})", o.time.as_secs_f64(), limit));
            }
            if o.largest_alloc > alloc_limit(input.len()) {
                local.blowups += 1;
                find("blow-up", format!("one allocation of {} bytes for a {}-byte input", o.largest_alloc, input.len()));
            }
        }
        let mut r = report.lock().unwrap_or_else(|e| e.into_inner());
        r.inputs += local.inputs;
        r.accepted += local.accepted;
        r.rejected += local.rejected;
        r.panics += local.panics;
        r.hangs += local.hangs;
        r.blowups += local.blowups;
        r.unclear += local.unclear;
        r.max_time = r.max_time.max(local.max_time);
        r.max_alloc = r.max_alloc.max(local.max_alloc);
        for f in finds {
            if r.findings.iter().filter(|g| g.kind == f.kind).count() < 5 {
                r.findings.push(f);
            }
        }
        if r.sample_rejections.len() < 3 {
            r.sample_rejections.extend(local.sample_rejections);
        }
    });
    let mut r = report.into_inner().unwrap_or_else(|e| e.into_inner());
    r.findings.sort_by_key(|f| f.index);
    r.wall = t0.elapsed();
    r
}

/// Every reader, in table order. `dir` is a scratch folder (scene meshes, CLI outputs).
pub fn all_readers(dir: &std::path::Path) -> Vec<Box<dyn Reader>> {
    let mut v: Vec<Box<dyn Reader>> = vec![
        Box::new(readers::SceneReader::new(dir)),
        Box::new(readers::ObjReader::new(dir)),
        Box::new(readers::WeightsReader::new()),
        Box::new(readers::ShardReader::new()),
        Box::new(readers::MedullaReader::new()),
        Box::new(readers::ExrReader::new(dir)),
    ];
    v.push(Box::new(cli::CliReader::new(dir)));
    v
}

/// The names [`all_readers`] answers to.
pub const READER_NAMES: [&str; 7] = ["scene", "obj", "weights", "shard", "medulla", "exr", "cli"];

/// The Markdown table of a run.
pub fn table(reports: &[Report]) -> String {
    let mut s = String::from(
        "| reader | inputs | accepted | rejected | panics | hangs | blow-ups | unclear | max time / input | largest allocation | wall |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in reports {
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {:.1} ms | {} | {:.1} s |\n",
            r.reader,
            r.inputs,
            r.accepted,
            r.rejected,
            r.panics,
            r.hangs,
            r.blowups,
            r.unclear,
            r.max_time.as_secs_f64() * 1e3,
            if alloc::active() { human_bytes(r.max_alloc) } else { "n/a".into() },
            r.wall.as_secs_f64()
        );
    }
    s
}

fn human_bytes(b: usize) -> String {
    if b >= 1 << 20 {
        format!("{:.1} MiB", b as f64 / (1u64 << 20) as f64)
    } else if b >= 1 << 10 {
        format!("{:.1} KiB", b as f64 / 1024.0)
    } else {
        format!("{b} B")
    }
}
