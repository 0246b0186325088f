//! `simulator`: Monte Carlo light transport inside fibers.

use anyhow::{Context, bail};
use bcsdf::medulla::ProfileGrid;
use clap::{Parser, Subcommand};
use simulator::bundle::{Bundle, Placement};
use bcsdf::io::write_atomic;
use simulator::medulla::{MedullaSettings, compute};
use simulator::rdm::{RdmSettings, simulate};
use simulator::{cli, direct};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(name = "simulator", version, about = "Monte Carlo light transport inside fur fibers")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The bundle and simulation settings shared by `rdm` and `fit`.
#[derive(clap::Args, Debug)]
struct BundleArgs {
    /// Fiber preset.
    #[arg(long, default_value = "red-fox")]
    preset: String,
    /// Overrides, e.g. `kappa=0.5,sigma_ca=0.1/0.2/0.4`.
    #[arg(long)]
    fiber: Option<String>,
    /// Fibers in the bundle.
    #[arg(long, default_value_t = 100)]
    n: usize,
    /// Density ρ = N r²/R².
    #[arg(long, default_value_t = 0.3)]
    rho: f64,
    /// Incident longitudinal angle θ_i (radians).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    theta_i: f64,
    #[arg(long, value_enum, default_value_t = Placement::Clumped)]
    placement: Placement,
    /// Path budget.
    #[arg(long, default_value_t = 1 << 20)]
    rays: u64,
    /// Stop when the energy-weighted relative standard error of the bins is below this.
    #[arg(long, default_value_t = 0.02)]
    noise: f64,
    /// Independent random placements the photons are spread over.
    #[arg(long, default_value_t = 16)]
    realisations: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Runs the bundle simulation of `a` with a progress bar; returns the fiber model, the map and its
/// metadata.
fn run_rdm(a: &BundleArgs) -> anyhow::Result<(bcsdf::FurBcsdf, simulator::rdm::Rdm, serde_json::Value)> {
    let params = cli::fiber_params(&a.preset, a.fiber.as_deref())?;
    if !(a.theta_i.abs() <= std::f64::consts::FRAC_PI_2) {
        bail!("--theta-i = {} must lie in [-π/2, π/2] (radians)", a.theta_i);
    }
    if !(a.noise >= 0.0) || a.rays == 0 {
        bail!("--noise must be ≥ 0 and --rays ≥ 1");
    }
    if a.realisations == 0 {
        bail!("--realisations must be at least 1");
    }
    let bundles: Vec<Bundle> = (0..a.realisations)
        .map(|k| Bundle::generate(a.n, a.rho, a.placement, a.seed.wrapping_mul(1_000_003).wrapping_add(k)))
        .collect::<Result<_, _>>()?;
    let fiber_model = bcsdf::FurBcsdf::new(params);
    let settings = RdmSettings { max_rays: a.rays, noise_target: a.noise, seed: a.seed, ..Default::default() };
    let bar = indicatif::ProgressBar::new(a.rays);
    bar.set_style(
        indicatif::ProgressStyle::with_template("rdm [{elapsed_precise}] {wide_bar} {pos}/{len} rays {msg} (ETA {eta})")
            .expect("template"),
    );
    let start = Instant::now();
    let rdm = simulate(&fiber_model, &bundles, a.theta_i, &settings, |done, nz| {
        bar.set_position(done);
        bar.set_message(format!("noise {nz:.4}"));
    });
    bar.finish();
    let secs = start.elapsed().as_secs_f64();
    let threads = rayon::current_num_threads() as f64;
    let meta = serde_json::json!({
        "fiber": cli::fiber_json(&params), "n": a.n, "rho": a.rho, "theta_i": a.theta_i,
        "placement": format!("{:?}", a.placement).to_lowercase(), "realisations": a.realisations, "seed": a.seed,
        "rays": rdm.rays, "interactions": rdm.interactions, "dropped": rdm.dropped, "a_d": rdm.a_d,
        "noise": rdm.noise(), "seconds": secs,
    });
    let e = rdm.energy();
    println!(
        "{} rays, {:.2} interactions/ray, A_d {:.4}, exitant energy {:.4} {:.4} {:.4}, noise {:.4}",
        rdm.rays,
        rdm.interactions as f64 / rdm.rays as f64,
        rdm.a_d,
        e.0[0],
        e.0[1],
        e.0[2],
        rdm.noise()
    );
    println!("{secs:.2} s, {:.3e} fiber interactions per second per core ({threads} threads)", rdm.interactions as f64 / secs / threads);
    Ok((fiber_model, rdm, meta))
}

/// Writes an SVG line chart (linear y from zero; `log_x`: x on a log axis).
fn write_chart(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[plot::Series], log_x: bool) -> anyhow::Result<()> {
    let chart = plot::Chart { x_axis: if log_x { plot::Axis::Log } else { plot::Axis::Linear }, ..plot::Chart::new(title, x_label, y_label) };
    Ok(write_atomic(path, plot::line_chart_svg(&chart, series).as_bytes())?)
}

fn channel_mean_rgb(m: &[bcsdf::Rgb]) -> Vec<f64> {
    m.iter().map(|v| v.mean()).collect()
}

fn channel_mean(m: &ndarray::Array3<f64>) -> Vec<f64> {
    simulator::rdm::channel_mean(m).into_iter().collect()
}

/// Roughness of the fiber comparison (`simulator fiber --roughness`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Roughness {
    Preset,
    Min,
}

/// Where the model of an absorption-free fiber sends the light its tilted boundary guides along
/// it (`simulator fiber --guided`, [`bcsdf::GuidedLight`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Guided {
    /// Lost, as in the ground truth's infinitely long fiber (the model at vanishing absorption).
    Lost,
    /// Let out with the scattered light, as renders do (a lossless fiber's albedo is 1).
    Returned,
}

impl Guided {
    fn model(self) -> bcsdf::GuidedLight {
        match self {
            Guided::Lost => bcsdf::GuidedLight::Lost,
            Guided::Returned => bcsdf::GuidedLight::Returned,
        }
    }
}

/// A comma-separated list of numbers.
fn number_list(flag: &str, s: &str) -> anyhow::Result<Vec<f64>> {
    s.split(',')
        .map(str::trim)
        .filter(|v| !v.is_empty())
        .map(|v| v.parse::<f64>().with_context(|| format!("{flag}: `{v}` is not a number")))
        .collect()
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Tabulate the medulla scattering profiles the fur BCSDF embeds.
    Medulla {
        /// Output file.
        #[arg(long, default_value = "data/medulla_profiles.safetensors")]
        out: PathBuf,
        /// Photons per table cell.
        #[arg(long, default_value_t = 100_000)]
        paths: u64,
        /// Random seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Worker threads (0 = all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// Simulate the Radiance Distribution Map of one bundle (safetensors + heat-map PNG).
    Rdm {
        #[command(flatten)]
        bundle: BundleArgs,
        /// Output file (.safetensors); the PNG goes beside it.
        #[arg(long, default_value = "out/rdm.safetensors")]
        out: PathBuf,
    },
    /// Simulate an RDM, fit the aggregated model's 15 outputs to it, and plot both (Fig. 7/8 style).
    Fit {
        #[command(flatten)]
        bundle: BundleArgs,
        /// Output prefix: writes PREFIX.safetensors (RDM), PREFIX_maps.png, PREFIX_theta.svg,
        /// PREFIX_phi.svg and PREFIX_fit.json.
        #[arg(long, default_value = "out/fit")]
        out: PathBuf,
    },
    /// Generate the training set: sample the input domain, simulate, fit, write shards (resumable).
    Dataset {
        /// Output folder.
        #[arg(long, default_value = "data/dataset-v2")]
        out: PathBuf,
        /// Bundle simulations (each gives three pairs, one per colour channel).
        #[arg(long, default_value_t = 20_000)]
        samples: u64,
        /// Samples per shard file.
        #[arg(long, default_value_t = 50)]
        shard_size: u64,
        /// Process only shards j with j mod n = i, written as `i/n`.
        #[arg(long, default_value = "0/1")]
        shard: String,
        /// Photons per RDM.
        #[arg(long, default_value_t = 65_536)]
        rays: u64,
        /// Fiber interactions per RDM at most (bounds dense, large bundles).
        #[arg(long, default_value_t = 400_000)]
        max_interactions: u64,
        #[arg(long, default_value_t = 18)]
        n_theta: usize,
        #[arg(long, default_value_t = 36)]
        n_phi: usize,
        #[arg(long, default_value_t = 8)]
        realisations: u64,
        #[arg(long, value_enum, default_value_t = Placement::Clumped)]
        placement: Placement,
        /// How σ_c,a and σ_m,a are drawn (`cubic`: dense near 0, the low-absorption supplement).
        #[arg(long, value_enum, default_value_t = simulator::dataset::Absorption::Uniform)]
        absorption: simulator::dataset::Absorption,
        /// Fits with a larger relative L2 error are dropped.
        #[arg(long, default_value_t = 0.5)]
        max_fit_error: f64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Fit simulated bundles over a (ρ, θ_i) grid for the (fiber, N) pairs of a request (which
    /// `renderer --inference table:FILE` writes when FILE lacks them): the oracle table that shades
    /// aggregated hits without the network (docs/formats.md, "Fit tables").
    FitTable {
        /// The request (JSON, `furlod-fit-table-request`).
        #[arg(long)]
        request: PathBuf,
        /// The table to write (JSON, `furlod-fit-table`).
        #[arg(long)]
        out: PathBuf,
        /// Density nodes, log-spaced over the network's ρ domain [0.05, 0.6].
        #[arg(long, default_value_t = 6)]
        rho_nodes: usize,
        /// Incidence nodes, uniform over [−π/2, π/2].
        #[arg(long, default_value_t = 13)]
        theta_nodes: usize,
        /// Photons per node (the dataset's budget).
        #[arg(long, default_value_t = 65_536)]
        rays: u64,
        #[arg(long, default_value_t = 200_000)]
        max_interactions: u64,
        #[arg(long, default_value_t = 8)]
        realisations: u64,
        #[arg(long, value_enum, default_value_t = Placement::Clumped)]
        placement: Placement,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Refit the held-out validation RDMs of a dataset with the current fitter (no simulation):
    /// prints the median fit error and the Monte Carlo noise floor, writes a JSON per sample.
    Refit {
        /// Folder of `sample-*.safetensors` RDMs (a dataset's `validation-rdm/`).
        #[arg(long, default_value = "data/dataset-v2/validation-rdm")]
        rdm_dir: PathBuf,
        /// The dataset's seed (re-creates each sample's inputs; checked against the file).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Refit at most this many RDMs (in file order).
        #[arg(long, default_value_t = usize::MAX)]
        limit: usize,
        /// JSON output (per-sample errors and the summary).
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Brute-force ground truth of one fiber (3D Monte Carlo of a smooth double cylinder) against
    /// the fur BCSDF: relative L2 error over the sphere, energies and noise per case.
    Fiber {
        /// Presets, comma separated.
        #[arg(long, default_value = "red-fox,example-b,dark,light,lossless")]
        presets: String,
        /// Overrides applied to every preset, e.g. `sigma_ma=2`.
        #[arg(long)]
        fiber: Option<String>,
        /// Medulla radii to run instead of each preset's own (comma separated).
        #[arg(long)]
        kappa: Option<String>,
        /// Incident longitudinal angles θ_i (radians, comma separated); default 0°, 30°, 60°, 80°.
        #[arg(long, default_value = "0,0.5235987755982988,1.0471975511965976,1.3962634015954636", allow_hyphen_values = true)]
        theta_i: String,
        /// Photons per case.
        #[arg(long, default_value_t = 1 << 21)]
        photons: u64,
        /// Bins uniform in sin θ_r.
        #[arg(long, default_value_t = 40)]
        n_sin: usize,
        /// Bins uniform in φ.
        #[arg(long, default_value_t = 72)]
        n_phi: usize,
        /// Model evaluations per bin and axis.
        #[arg(long, default_value_t = 4)]
        sub: usize,
        /// `preset`: the preset's β_m, β_n; `min`: both at the smallest accepted roughness, on the
        /// model and in the ground truth's blur alike.
        #[arg(long, value_enum, default_value_t = Roughness::Preset)]
        roughness: Roughness,
        #[arg(long, value_enum, default_value_t = simulator::fiber::Boundary::Cuticle)]
        boundary: simulator::fiber::Boundary,
        /// Do not convolve the simulated unscattered lobes with the model's roughness kernels.
        #[arg(long)]
        no_blur: bool,
        /// The model's form: `tables` (what renders use) or `quadrature` (what they are built
        /// from, without the tabulation error).
        #[arg(long, value_enum, default_value_t = simulator::fiber::compare::ModelForm::Tables)]
        model: simulator::fiber::compare::ModelForm,
        /// Where the model of a fiber without absorption sends the light the tilted boundary
        /// guides along it for good: `lost`, as in the simulated infinite fiber, or `returned`,
        /// as renders do. Absorbing fibers are the same model either way.
        #[arg(long, value_enum, default_value_t = Guided::Lost)]
        guided: Guided,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Worker threads (0 = all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Output folder: report.json, table.md and a PNG per case (simulated | model, log scale).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Measure direct transmission A_d over N × ρ, refit the seed's formula, plot both.
    Direct {
        /// Output folder (CSV, SVG plot, JSON coefficients).
        #[arg(long, default_value = "docs/direct")]
        out: PathBuf,
        #[arg(long, value_enum, default_value_t = Placement::Uniform)]
        placement: Placement,
        /// Random bundles per grid point.
        #[arg(long, default_value_t = 8)]
        bundles: u32,
        /// Rays per bundle.
        #[arg(long, default_value_t = 20_000)]
        rays: u32,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Medulla { out, paths, seed, threads } => {
            if paths == 0 {
                bail!("--paths must be at least 1");
            }
            if threads > 1024 {
                anyhow::bail!("--threads must be in [0, 1024] (0 = all cores), got {threads}");
            }
            if threads > 0 {
                rayon::ThreadPoolBuilder::new().num_threads(threads).build_global().context("thread pool")?;
            }
            let start = Instant::now();
            // The output path does not change the content, so it is not part of the recorded command.
            let command = format!("simulator medulla --paths {paths} --seed {seed}");
            let mut md = HashMap::new();
            md.insert("command".to_string(), command);
            md.insert("seed".to_string(), seed.to_string());
            md.insert("paths_per_cell".to_string(), paths.to_string());
            md.insert("threads".to_string(), rayon::current_num_threads().to_string());
            let settings = MedullaSettings { grid: ProfileGrid::DEFAULT, paths, seed };
            let mut profiles = compute(&settings, md, true)?;
            let secs = start.elapsed().as_secs_f64();
            profiles.metadata.insert("generation_seconds".to_string(), format!("{secs:.1}"));
            let bytes = profiles.to_bytes()?;
            write_atomic(&out, &bytes)?;
            println!("wrote {} ({} bytes) in {secs:.1} s", out.display(), bytes.len());
        }
        Command::Rdm { bundle, out } => {
            let (_, rdm, meta) = run_rdm(&bundle)?;
            simulator::rdm::write(&out, &rdm, &meta)?;
            let png = out.with_extension("png");
            write_atomic(&png, &plot::heatmap_png(&channel_mean(&rdm.data), rdm.n_theta(), rdm.n_phi(), 4.0, 8)?)?;
            println!("wrote {} and {}", out.display(), png.display());
        }
        Command::Fit { bundle, out } => {
            let (fiber_model, rdm, meta) = run_rdm(&bundle)?;
            let with = |suffix: &str| {
                let mut s = out.as_os_str().to_owned();
                s.push(suffix);
                PathBuf::from(s)
            };
            simulator::rdm::write(&with(".safetensors"), &rdm, &meta)?;
            let start = Instant::now();
            let fit = simulator::fit::fit(&fiber_model, &rdm);
            let fit_secs = start.elapsed().as_secs_f64();
            // Side by side on one log scale: simulated | fitted.
            let (sim, model) = (channel_mean(&rdm.data), channel_mean(&fit.model));
            let (nt, np) = (rdm.n_theta(), rdm.n_phi());
            let mut both = vec![0.0; nt * (2 * np + 2)];
            for it in 0..nt {
                for ip in 0..np {
                    both[it * (2 * np + 2) + ip] = sim[it * np + ip];
                    both[it * (2 * np + 2) + np + 2 + ip] = model[it * np + ip];
                }
            }
            write_atomic(&with("_maps.png"), &plot::heatmap_png(&both, nt, 2 * np + 2, 4.0, 8)?)?;
            let dt = std::f64::consts::PI / nt as f64;
            let dp = std::f64::consts::TAU / np as f64;
            // 1D profiles: over θ (integrated over φ) and over φ (integrated over θ with cos θ).
            let theta_profile = |m: &[f64]| -> Vec<(f64, f64)> {
                (0..nt).map(|it| (rdm.bin_centre(it, 0).0.to_degrees(), (0..np).map(|ip| m[it * np + ip]).sum::<f64>() * dp)).collect()
            };
            let phi_profile = |m: &[f64]| -> Vec<(f64, f64)> {
                (0..np)
                    .map(|ip| (rdm.bin_centre(0, ip).1.to_degrees(), (0..nt).map(|it| m[it * np + ip] * rdm.bin_centre(it, ip).0.cos()).sum::<f64>() * dt))
                    .collect()
            };
            let series = |a: Vec<(f64, f64)>, b: Vec<(f64, f64)>| {
                vec![
                    plot::Series { label: "simulated".into(), points: a, colour: "#333", style: plot::Style::Markers },
                    plot::Series { label: "fitted".into(), points: b, colour: "#1f77b4", style: plot::Style::Line },
                ]
            };
            write_chart(&with("_theta.svg"), "RDM over θ_r (integrated over φ)", "θ_r (degrees)", "energy per unit θ·cos", &series(theta_profile(&sim), theta_profile(&model)), false)?;
            write_chart(&with("_phi.svg"), "RDM over φ (integrated over θ_r)", "φ (degrees, 0 = back)", "energy per radian", &series(phi_profile(&sim), phi_profile(&model)), false)?;
            let json = serde_json::json!({
                "rdm": meta,
                "outputs": fit.outputs.iter().map(|o| bcsdf::aggregated::OUTPUT_NAMES.iter().zip(o.to_array()).map(|(k, v)| (k.to_string(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>()).collect::<Vec<_>>(),
                "rel_l2": fit.rel_l2,
                "regions": fit.regions.iter().map(|(k, v)| (k.clone(), serde_json::json!(v))).collect::<serde_json::Map<_, _>>(),
                "fit_seconds": fit_secs,
            });
            write_atomic(&with("_fit.json"), serde_json::to_string_pretty(&json)?.as_bytes())?;
            println!("fit in {fit_secs:.1} s: relative L2 error per channel {:.4} {:.4} {:.4}", fit.rel_l2[0], fit.rel_l2[1], fit.rel_l2[2]);
            for (k, v) in &fit.regions {
                println!("  {k}: {v:.4}");
            }
            println!("wrote {}_maps.png, _theta.svg, _phi.svg, _fit.json, .safetensors", out.display());
        }
        Command::Refit { rdm_dir, seed, limit, json } => {
            let start = Instant::now();
            let total = simulator::validation::list_rdms(&rdm_dir)?.len().min(limit);
            let bar = indicatif::ProgressBar::new(total as u64);
            bar.set_style(
                indicatif::ProgressStyle::with_template("refit {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}]")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            let fits = simulator::validation::refit_dir(&rdm_dir, seed, limit, &|| bar.inc(1))?;
            bar.finish_and_clear();
            let errors: Vec<f64> = fits.iter().flat_map(|f| f.rel_l2).collect();
            let floors: Vec<f64> = fits.iter().map(|f| f.noise_floor).collect();
            // The part of each error that noise does not explain: √(max(0, e² − floor²)).
            let excess: Vec<f64> = fits.iter().flat_map(|f| f.rel_l2.map(|e| (e * e - f.noise_floor * f.noise_floor).max(0.0).sqrt())).collect();
            let (med, mean) = simulator::validation::median_mean(&errors);
            let (fmed, _) = simulator::validation::median_mean(&floors);
            let (xmed, _) = simulator::validation::median_mean(&excess);
            let secs = start.elapsed().as_secs_f64();
            println!(
                "{} RDMs refit in {secs:.1} s: fit error (rel L2) median {med:.4}, mean {mean:.4}; noise floor median {fmed:.4}; \
                 error beyond noise median {xmed:.4}",
                fits.len()
            );
            if let Some(path) = json {
                let doc = serde_json::json!({
                    "rdm_dir": rdm_dir, "seed": seed, "seconds": secs,
                    "median": med, "mean": mean, "noise_floor_median": fmed, "beyond_noise_median": xmed,
                    "samples": fits,
                });
                write_atomic(&path, serde_json::to_string_pretty(&doc)?.as_bytes())?;
                println!("wrote {}", path.display());
            }
        }
        Command::Dataset { out, samples, shard_size, shard, rays, max_interactions, n_theta, n_phi, realisations, placement, absorption, max_fit_error, seed } => {
            let (i, n) = shard
                .split_once('/')
                .and_then(|(a, b)| Some((a.trim().parse::<u64>().ok()?, b.trim().parse::<u64>().ok()?)))
                .filter(|&(i, n)| n > 0 && i < n)
                .with_context(|| format!("--shard `{shard}` must be i/n with 0 ≤ i < n"))?;
            if samples == 0 || shard_size == 0 || rays == 0 || n_theta < 2 || n_phi < 2 || realisations == 0 {
                bail!("--samples, --shard-size, --rays, --realisations must be ≥ 1 and --n-theta, --n-phi ≥ 2");
            }
            let command = format!(
                "simulator dataset --samples {samples} --shard-size {shard_size} --rays {rays} --max-interactions {max_interactions} --n-theta {n_theta} --n-phi {n_phi} --realisations {realisations} --placement {} --absorption {} --max-fit-error {max_fit_error} --seed {seed}",
                format!("{placement:?}").to_lowercase(),
                absorption.name()
            );
            let budget = simulator::dataset::SampleBudget { rays, max_interactions, n_theta, n_phi, realisations, placement };
            let settings = simulator::dataset::DatasetSettings { samples, shard_size, budget, absorption, seed, max_fit_error, command };
            let shards: Vec<u64> = (0..samples.div_ceil(shard_size)).filter(|j| j % n == i).collect();
            let todo: Vec<u64> = shards.iter().copied().filter(|&j| {
                let (a, b) = simulator::dataset::shard_paths(&out, j);
                !(a.exists() && b.exists())
            }).collect();
            let todo_samples: u64 = todo.iter().map(|&j| ((j + 1) * shard_size).min(samples) - j * shard_size).sum();
            println!("{} of {} shards to do ({} already complete), {todo_samples} samples", todo.len(), shards.len(), shards.len() - todo.len());
            let bar = indicatif::ProgressBar::new(todo_samples);
            bar.set_style(indicatif::ProgressStyle::with_template("dataset [{elapsed_precise}] {wide_bar} {pos}/{len} samples (ETA {eta}) {msg}").expect("template"));
            if n_phi % 2 != 0 {
                bail!("--n-phi must be even (shards store the φ ≥ 0 half of each symmetrised map), got {n_phi}");
            }
            let start = Instant::now();
            let mut total = simulator::dataset::ShardStats::default();
            for j in todo {
                if let Some(st) = simulator::dataset::run_shard(&out, j, &settings, &|| bar.inc(1))? {
                    total.add(&st);
                    bar.set_message(format!("{} pairs, {} fits dropped", total.pairs, total.dropped));
                }
            }
            bar.finish();
            let secs = start.elapsed().as_secs_f64();
            let t = &total;
            println!(
                "wrote {} pairs in {secs:.0} s ({} fits dropped, {} samples failed to place)",
                t.pairs, t.dropped, t.failed_samples
            );
            if t.samples > 0 {
                let per = |x: f64| x / t.samples as f64;
                println!(
                    "throughput: {} samples on {} threads; per sample {:.2} s simulating ({:.0} fiber interactions, {:.2} M interactions/s per thread) + {:.2} s fitting ({:.0} % of the thread time)",
                    t.samples,
                    rayon::current_num_threads(),
                    per(t.simulation_seconds),
                    per(t.interactions as f64),
                    t.interactions as f64 / t.simulation_seconds.max(1e-9) / 1e6,
                    per(t.fit_seconds),
                    100.0 * t.fit_seconds / (t.simulation_seconds + t.fit_seconds).max(1e-9)
                );
            }
        }
        Command::FitTable { request, out, rho_nodes, theta_nodes, rays, max_interactions, realisations, placement, seed } => {
            if rays == 0 || realisations == 0 {
                bail!("--rays and --realisations must be at least 1");
            }
            let text = std::fs::read_to_string(&request).with_context(|| format!("cannot read {}", request.display()))?;
            let pairs = bcsdf::fit_table::FitRequest::parse(&text, &request.display().to_string()).map_err(anyhow::Error::msg)?;
            let budget = simulator::dataset::SampleBudget { rays, max_interactions, realisations, placement, ..simulator::dataset::SampleBudget::SHIPPED };
            let s = simulator::fit_table::FitTableSettings { rho_nodes, theta_nodes, budget, seed };
            let command = format!(
                "simulator fit-table --request {} --out {} --rho-nodes {rho_nodes} --theta-nodes {theta_nodes} --rays {rays} --max-interactions {max_interactions} --realisations {realisations} --placement {} --seed {seed}",
                request.display(),
                out.display(),
                format!("{placement:?}").to_lowercase()
            );
            let total = (pairs.len() * rho_nodes * theta_nodes) as u64;
            println!("{} (fiber, N) pairs × {rho_nodes} × {theta_nodes} nodes: {total} bundles to simulate and fit", pairs.len());
            let bar = indicatif::ProgressBar::new(total);
            bar.set_style(indicatif::ProgressStyle::with_template("fit-table [{elapsed_precise}] {wide_bar} {pos}/{len} nodes (ETA {eta})").expect("template"));
            let table = simulator::fit_table::make_table(&pairs, &s, &command, &|| bar.inc(1))?;
            bar.finish();
            let borrowed: usize = table.entries.iter().map(|e| e.borrowed.len()).sum();
            let mut errs: Vec<f64> = table.entries.iter().flat_map(|e| e.fit_error.iter().flatten().copied()).collect();
            errs.sort_by(f64::total_cmp);
            write_atomic(&out, serde_json::to_string(&table)?.as_bytes())?;
            println!(
                "wrote {} in {:.0} s: fit error median {:.3}, max {:.3}; {borrowed} nodes could not be simulated and hold their nearest ρ neighbour's fit",
                out.display(),
                table.generation_seconds,
                errs.get(errs.len() / 2).copied().unwrap_or(0.0),
                errs.last().copied().unwrap_or(0.0)
            );
        }
        Command::Fiber { presets, fiber, kappa, theta_i, photons, n_sin, n_phi, sub, roughness, boundary, no_blur, model: form, guided, seed, threads, out } => {
            use simulator::fiber::{FiberSettings, compare};
            if threads > 1024 {
                bail!("--threads must be in [0, 1024] (0 = all cores), got {threads}");
            }
            if threads > 0 {
                rayon::ThreadPoolBuilder::new().num_threads(threads).build_global().context("thread pool")?;
            }
            if !(1..=64).contains(&sub) {
                bail!("--sub must be in [1, 64], got {sub}");
            }
            let thetas = number_list("--theta-i", &theta_i)?;
            let kappas = kappa.as_deref().map(|k| number_list("--kappa", k)).transpose()?;
            let mut cases = Vec::new();
            for name in presets.split(',').map(str::trim).filter(|n| !n.is_empty()) {
                let mut p = cli::fiber_params(name, fiber.as_deref())?;
                if roughness == Roughness::Min {
                    p.beta_m = bcsdf::params::MIN_ROUGHNESS;
                    p.beta_n = bcsdf::params::MIN_ROUGHNESS;
                }
                for k in kappas.clone().unwrap_or_else(|| vec![p.kappa]) {
                    let q = bcsdf::FiberParams { kappa: k, ..p };
                    q.validate()?;
                    for &t in &thetas {
                        cases.push((name.to_string(), q, t));
                    }
                }
            }
            let command = format!(
                "simulator fiber --presets {presets}{} {}--theta-i={theta_i} --photons {photons} --n-sin {n_sin} --n-phi {n_phi} --sub {sub} --roughness {} --boundary {}{}{} --guided {} --seed {seed}",
                fiber.as_ref().map(|f| format!(" --fiber {f}")).unwrap_or_default(),
                kappa.as_ref().map(|k| format!("--kappa {k} ")).unwrap_or_default(),
                format!("{roughness:?}").to_lowercase(),
                format!("{boundary:?}").to_lowercase(),
                if no_blur { " --no-blur" } else { "" },
                if form == compare::ModelForm::Quadrature { " --model quadrature" } else { "" },
                format!("{guided:?}").to_lowercase(),
            );
            println!("{command}");
            let bar = indicatif::ProgressBar::new(cases.len() as u64);
            bar.set_style(indicatif::ProgressStyle::with_template("fiber [{elapsed_precise}] {wide_bar} {pos}/{len} cases (ETA {eta})").expect("template"));
            let start = Instant::now();
            let f3 = |v: bcsdf::Rgb| format!("{:.4} {:.4} {:.4}", v.0[0], v.0[1], v.0[2]);
            let mut table = String::from(
                "| preset | κ | θ_i | rel-L2 (R G B) | shape only | noise | beyond noise | energy simulated (± 1 s.e.) | energy model | s |\n|---|---:|---:|---|---|---|---|---|---|---:|\n",
            );
            let mut lobes_table = String::from("| preset | κ | θ_i | lobe energies (green) simulated / model: R, TT, TRT, TT^s, TRT^s, residual |\n|---|---:|---:|---|\n");
            let mut where_table = String::from(
                "| preset | κ | θ_i | rel-L2 (G) of the lobe groups' maps: unscattered (R, TT, TRT), scattered (TT^s, TRT^s), residual | shape of the scattered marginals (G): sin θ, φ |\n|---|---:|---:|---|---|\n",
            );
            let mut reports = Vec::new();
            for (k, (name, p, t)) in cases.iter().enumerate() {
                let case_start = Instant::now();
                let settings = FiberSettings {
                    theta_i: *t,
                    photons,
                    seed: seed.wrapping_mul(1_000_003).wrapping_add(k as u64),
                    n_sin,
                    n_phi,
                    boundary,
                    blur: !no_blur,
                };
                let sim = simulator::fiber::simulate(p, &settings)?;
                let model = compare::model_map_of(&bcsdf::FurBcsdf::with_guided_light(*p, guided.model()), form, *t, n_sin, n_phi, sub);
                let c = compare::compare(&sim, &model);
                let secs = case_start.elapsed().as_secs_f64();
                let deg = t.to_degrees();
                let row = format!(
                    "| {name} | {:.2} | {deg:.0}° | {} | {} | {} | {} | {} (± {:.4}) | {} | {secs:.1} |\n",
                    p.kappa,
                    f3(c.rel_l2),
                    f3(c.rel_l2_shape),
                    f3(c.noise),
                    f3(c.beyond_noise),
                    f3(c.energy_sim),
                    c.energy_noise.max_channel(),
                    f3(c.energy_model)
                );
                let lobes: Vec<String> = (0..6).map(|j| format!("{:.4}/{:.4}", c.lobes_sim[j].0[1], c.lobes_model[j].0[1])).collect();
                lobes_table.push_str(&format!("| {name} | {:.2} | {deg:.0}° | {} |\n", p.kappa, lobes.join(", ")));
                where_table.push_str(&format!(
                    "| {name} | {:.2} | {deg:.0}° | {:.3}, {:.3}, {:.3} | {:.3}, {:.3} |\n",
                    p.kappa,
                    c.group_rel_l2[0].0[1],
                    c.group_rel_l2[1].0[1],
                    c.group_rel_l2[2].0[1],
                    c.scattered_marginals[0].0[1],
                    c.scattered_marginals[1].0[1]
                ));
                bar.suspend(|| println!("{} [dropped {:.2e}, fixups {}]", row.trim_end(), sim.dropped.max_channel(), sim.fixups));
                table.push_str(&row);
                let mut json = c.to_json();
                json["preset"] = serde_json::json!(name);
                json["fiber"] = cli::fiber_json(p);
                json["theta_i"] = serde_json::json!(t);
                json["seed"] = serde_json::json!(settings.seed);
                json["photons"] = serde_json::json!(photons);
                json["dropped"] = compare::rgb_json(sim.dropped);
                json["guided"] = serde_json::json!(format!("{guided:?}").to_lowercase());
                json["fixups"] = serde_json::json!(sim.fixups);
                if out.is_some() {
                    // Green-channel bin energies, row-major [sin θ][φ], for plots and checks.
                    json["map_sim"] = serde_json::json!(sim.energy().iter().map(|v| v.0[1]).collect::<Vec<_>>());
                    json["map_model"] = serde_json::json!(model.energy.iter().map(|v| v.0[1]).collect::<Vec<_>>());
                }
                json["seconds"] = serde_json::json!(secs);
                reports.push(json);
                if let Some(dir) = &out {
                    let a = channel_mean_rgb(&sim.energy());
                    let b = channel_mean_rgb(&model.energy);
                    let mut both = vec![0.0; n_sin * (2 * n_phi + 2)];
                    for i in 0..n_sin {
                        for j in 0..n_phi {
                            // Rows from sin θ = 1 at the top.
                            let r = n_sin - 1 - i;
                            both[r * (2 * n_phi + 2) + j] = a[i * n_phi + j];
                            both[r * (2 * n_phi + 2) + n_phi + 2 + j] = b[i * n_phi + j];
                        }
                    }
                    let file = dir.join(format!("{name}_kappa{:.2}_theta{deg:.0}.png", p.kappa));
                    write_atomic(&file, &plot::heatmap_png(&both, n_sin, 2 * n_phi + 2, 4.0, 6)?)?;
                }
                bar.inc(1);
            }
            bar.finish();
            let secs = start.elapsed().as_secs_f64();
            println!("{}\n{lobes_table}\n{where_table}", table.trim_end());
            println!("{} cases in {secs:.1} s on {} threads", cases.len(), rayon::current_num_threads());
            if let Some(dir) = &out {
                let doc = serde_json::json!({ "command": command, "seconds": secs, "threads": rayon::current_num_threads(), "cases": reports });
                write_atomic(&dir.join("report.json"), serde_json::to_string_pretty(&doc)?.as_bytes())?;
                write_atomic(&dir.join("table.md"), format!("`{command}`\n\n{table}\n{lobes_table}\n{where_table}").as_bytes())?;
                println!("wrote {}/report.json, table.md and the maps", dir.display());
            }
        }
        Command::Direct { out, placement, bundles, rays, seed } => {
            if bundles == 0 || rays == 0 {
                bail!("--bundles and --rays must be at least 1");
            }
            let ns = [2usize, 5, 10, 20, 50, 100, 200, 500, 1000];
            let rhos = [0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6];
            let bar = indicatif::ProgressBar::new((ns.len() * rhos.len()) as u64);
            let mut rows = Vec::new();
            for &n in &ns {
                for &rho in &rhos {
                    match direct::measure(n, rho, placement, bundles, rays, seed) {
                        Ok((a, se)) => rows.push((n, rho, a, se)),
                        Err(e) => bar.println(format!("skipped N = {n}, ρ = {rho}: {e}")),
                    }
                    bar.inc(1);
                }
            }
            bar.finish();
            let pts: Vec<(f64, f64)> = rows.iter().map(|r| (r.0 as f64 * r.1, r.2)).collect();
            let (coef, rms) = direct::fit(&pts, direct::SEED_COEFFICIENTS);
            let seed_rms = (pts.iter().map(|p| (direct::model(&direct::SEED_COEFFICIENTS, p.0) - p.1).powi(2)).sum::<f64>() / pts.len() as f64).sqrt();
            std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
            let mut csv = String::from("n,rho,n_rho,a_d,std_err,fit,seed_formula\n");
            for r in &rows {
                let x = r.0 as f64 * r.1;
                csv.push_str(&format!("{},{},{},{:.6},{:.6},{:.6},{:.6}\n", r.0, r.1, x, r.2, r.3, direct::model(&coef, x), direct::model(&direct::SEED_COEFFICIENTS, x)));
            }
            write_atomic(&out.join("direct_transmission.csv"), csv.as_bytes())?;
            let curve = |c: [f64; 4]| (0..=100).map(|k| 10f64.powf(-1.0 + 3.8 * k as f64 / 100.0)).map(|x| (x, direct::model(&c, x))).collect::<Vec<_>>();
            write_chart(
                &out.join("direct_transmission.svg"),
                &format!("Direct transmission A_d ({placement:?} placement)"),
                "N · ρ",
                "A_d",
                &[
                    plot::Series { label: "measured".into(), points: pts.clone(), colour: "#333", style: plot::Style::Markers },
                    plot::Series { label: format!("refit ({:.3}+{:.3}x)^{:.3}{:+.3}", coef[0], coef[1], coef[2], coef[3]), points: curve(coef), colour: "#1f77b4", style: plot::Style::Line },
                    plot::Series { label: "seed (1.216+0.331x)^-0.623-0.038".into(), points: curve(direct::SEED_COEFFICIENTS), colour: "#d62728", style: plot::Style::Line },
                ],
                true,
            )?;
            let json = serde_json::json!({
                "form": "A_d = max(0, (a + b*N*rho)^c + d)", "coefficients": coef, "rms": rms,
                "seed_coefficients": direct::SEED_COEFFICIENTS, "seed_rms_on_our_data": seed_rms,
                "placement": format!("{placement:?}").to_lowercase(), "bundles": bundles, "rays": rays, "seed": seed,
            });
            write_atomic(&out.join("direct_fit.json"), serde_json::to_string_pretty(&json)?.as_bytes())?;
            println!("refit: a {:.4} b {:.4} c {:.4} d {:.4} (rms {rms:.4}); seed formula rms on our data {seed_rms:.4}", coef[0], coef[1], coef[2], coef[3]);
            println!("at N = 100, ρ = 0.3: measured fit {:.4}, seed {:.4}", direct::model(&coef, 30.0), direct::model(&direct::SEED_COEFFICIENTS, 30.0));
        }
    }
    Ok(())
}
