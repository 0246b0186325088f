//! RDM-space error: the aggregated BCSDF with the network's outputs against the simulated RDMs of
//! the held-out validation samples, next to the fit's own error on the same maps.
//!
//! For validation sample k the exact inputs are re-created from the dataset's sampling sequence
//! (`simulator::dataset::map_point(&sequence(k, seed))`) and checked against the `point` the file
//! records. The network predicts the 15 outputs per colour channel (channel c with σ_c,a[c]); the
//! aggregated BCSDF `AggregatedBcsdf::new(fiber, ρ, N, A_d)` is prepared for the light direction
//! and averaged over 4×4 sub-samples per bin, exactly like `simulator::fit`. The RDM excludes the
//! direct transmission, so the direct component is left out of the model map (A_d still enters the
//! repair rule's energy budget, as in the renderer). The error is the relative L2 over the sphere
//! weighted by bin solid angle against the φ-symmetrised map: the `rel_l2` of `simulator::fit::fit`.

use anyhow::{Context, Result};
use bcsdf::aggregated::AggregatedOutputs;
use bcsdf::math::{Vec3, FRAC_PI_2, PI, TAU};
use bcsdf::{AggregatedBcsdf, FurBcsdf, Rgb};
use inference::Mlp;
use ndarray::Array3;
pub use simulator::validation::{list_rdms, median_mean, read_rdm, ValidationRdm};
use simulator::rdm::Rdm;
use std::path::Path;

/// Sub-samples per bin and axis (as `simulator::fit`).
pub const SUB: usize = 4;

/// Light direction in the bundle frame (axis z), as in `simulator::rdm`.
pub fn world_light(theta_i: f64) -> Vec3 {
    Vec3::new(theta_i.cos(), 0.0, theta_i.sin())
}

/// Exit direction of (θ, φ) in the bundle frame; φ = 0 is back toward the light.
pub fn world_exit(theta: f64, phi: f64) -> Vec3 {
    Vec3::new(theta.cos() * phi.cos(), theta.cos() * phi.sin(), theta.sin())
}

/// Bundle frame (axis z) → fiber frame (tangent +x).
pub fn to_local(d: Vec3) -> Vec3 {
    Vec3::new(d.z, d.x, d.y)
}

/// Bin-averaged map ([channel, θ, φ] like [`Rdm::data`]) of the aggregated BCSDF with `outputs`,
/// lit from θ_i, direct component excluded.
pub fn model_map(
    agg: &AggregatedBcsdf,
    outputs: &[AggregatedOutputs; 3],
    theta_i: f64,
    n_theta: usize,
    n_phi: usize,
) -> Array3<f64> {
    let frame = agg.prepare(to_local(world_light(theta_i)), outputs);
    let (dt, dp) = (PI / n_theta as f64, TAU / n_phi as f64);
    let mut m = Array3::zeros((3, n_theta, n_phi));
    for it in 0..n_theta {
        for ip in 0..n_phi {
            let mut acc = Rgb::ZERO;
            for s in 0..SUB * SUB {
                let (a, b) = (s / SUB, s % SUB);
                let t = -FRAC_PI_2 + (it as f64 + (a as f64 + 0.5) / SUB as f64) * dt;
                let p = -PI + (ip as f64 + (b as f64 + 0.5) / SUB as f64) * dp;
                let c = frame.components(to_local(world_exit(t, p)));
                acc += c[0] + c[1] + c[2] + c[3];
            }
            for ch in 0..3 {
                m[[ch, it, ip]] = acc.0[ch] / (SUB * SUB) as f64;
            }
        }
    }
    m
}

/// Relative L2 error per channel over the sphere, weighted by bin solid angle; `model` has the
/// map's shape.
pub fn rel_l2(rdm: &Rdm, model: &Array3<f64>) -> [f64; 3] {
    assert_eq!(model.dim(), rdm.data.dim(), "model and RDM shapes differ");
    std::array::from_fn(|c| {
        let (mut num, mut den) = (0.0, 0.0);
        for it in 0..rdm.n_theta() {
            let w = rdm.bin_solid_angle(it);
            for ip in 0..rdm.n_phi() {
                let d = rdm.data[[c, it, ip]];
                num += w * (model[[c, it, ip]] - d).powi(2);
                den += w * d.powi(2);
            }
        }
        (num / den.max(1e-300)).sqrt()
    })
}

/// RDM-space error of `outputs` for a validation RDM, against the φ-symmetrised map (the map
/// `simulator::fit` fits and reports its error against, so network and fit are scored alike).
pub fn outputs_error(v: &ValidationRdm, outputs: &[AggregatedOutputs; 3]) -> [f64; 3] {
    let p = &v.point;
    let agg = AggregatedBcsdf::new(FurBcsdf::new(p.fiber), p.rho, p.n as f64, v.rdm.a_d);
    rel_l2(&v.rdm.symmetrised(), &model_map(&agg, outputs, p.theta_i, v.rdm.n_theta(), v.rdm.n_phi()))
}

/// Errors of one validation sample, per channel.
#[derive(Clone, Debug)]
pub struct SampleError {
    pub sample: u64,
    /// The network's outputs through the aggregated BCSDF.
    pub network: [f64; 3],
    /// `simulator::fit::fit`'s own `rel_l2`.
    pub fit: [f64; 3],
    /// The fit's outputs through the same path as the network's (checks this module against the fit).
    pub fit_via_bcsdf: [f64; 3],
    /// Values the repair rule changed in the network's outputs.
    pub network_repairs: u32,
}

/// Evaluates the network and the fit on one validation RDM.
pub fn evaluate_one(model: &Mlp, v: &ValidationRdm) -> Result<SampleError> {
    let p = &v.point;
    let outputs = model
        .predict_rgb(&p.fiber, p.rho, p.n as f64, p.theta_i)
        .with_context(|| format!("RDM {}: network inputs", v.path.display()))?;
    let agg = AggregatedBcsdf::new(FurBcsdf::new(p.fiber), p.rho, p.n as f64, v.rdm.a_d);
    let r = agg.prepare(to_local(world_light(p.theta_i)), &outputs).repairs();
    let network = outputs_error(v, &outputs);
    let f = simulator::fit::fit(&FurBcsdf::new(p.fiber), &v.rdm);
    let fit_via_bcsdf = outputs_error(v, &f.outputs);
    Ok(SampleError {
        sample: v.sample,
        network,
        fit: f.rel_l2,
        fit_via_bcsdf,
        network_repairs: r.non_finite + r.clamped + r.energy_scaled,
    })
}

/// Evaluates every `sample-*.safetensors` RDM of `dir` (in parallel; results in file order).
pub fn evaluate_dir(model: &Mlp, dir: &Path, seed: u64, max_fit_error: f64) -> Result<RdmReport> {
    use rayon::prelude::*;
    let files = list_rdms(dir)?;
    let bar = indicatif::ProgressBar::new(files.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("RDMs {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}]")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    // All files first, then the first error in file order (not whichever thread failed first).
    let results: Vec<Result<SampleError>> = files
        .par_iter()
        .map(|p| {
            let r = read_rdm(p, seed).and_then(|v| evaluate_one(model, &v));
            bar.inc(1);
            r
        })
        .collect();
    let samples = results.into_iter().collect::<Result<Vec<_>>>()?;
    bar.finish_and_clear();
    Ok(RdmReport { samples, max_fit_error })
}

/// Summary over the validation RDMs.
#[derive(Clone, Debug)]
pub struct RdmReport {
    pub samples: Vec<SampleError>,
    /// Fits above this error were dropped from the dataset (`--max-fit-error`); the subset below it
    /// is what the network was trained to reproduce.
    pub max_fit_error: f64,
}

impl RdmReport {
    /// (network, fit, fit via BCSDF) values over (sample, channel) pairs, optionally only those
    /// whose fit error is at most `max_fit_error`.
    fn columns(&self, kept_only: bool) -> [Vec<f64>; 3] {
        let mut c: [Vec<f64>; 3] = Default::default();
        for s in &self.samples {
            for ch in 0..3 {
                let kept = s.fit[ch] <= self.max_fit_error; // a NaN fit error is not kept
                if kept_only && !kept {
                    continue;
                }
                c[0].push(s.network[ch]);
                c[1].push(s.fit[ch]);
                c[2].push(s.fit_via_bcsdf[ch]);
            }
        }
        c
    }
    /// (median, mean) of the network's and the fit's errors over all (sample, channel) pairs.
    pub fn summary(&self) -> ((f64, f64), (f64, f64)) {
        let c = self.columns(false);
        (median_mean(&c[0]), median_mean(&c[1]))
    }
}

impl std::fmt::Display for RdmReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "RDM-space error (relative L2 over the sphere, solid-angle weighted, direct transmission excluded), \
             {} validation RDMs × 3 channels:",
            self.samples.len()
        )?;
        writeln!(f, "{:<46} {:>6} {:>10} {:>10}", "set / model", "pairs", "median", "mean")?;
        for (kept, label) in [(false, "all".to_string()), (true, format!("fit error ≤ {}", self.max_fit_error))] {
            let c = self.columns(kept);
            for (col, name) in c.iter().zip(["network", "fit (simulator::fit rel_l2)", "fit via aggregated BCSDF"]) {
                let (md, mn) = median_mean(col);
                writeln!(f, "{:<46} {:>6} {:>10.4} {:>10.4}", format!("{label}: {name}"), col.len(), md, mn)?;
            }
        }
        let worse = self.samples.iter().flat_map(|s| (0..3).map(move |c| s.network[c] > s.fit[c])).filter(|&b| b).count();
        let repaired = self.samples.iter().filter(|s| s.network_repairs > 0).count();
        write!(
            f,
            "network worse than the fit on {worse} of {} pairs; repair rule changed the network's outputs on {repaired} of {} RDMs",
            3 * self.samples.len(),
            self.samples.len()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bcsdf::FiberParams;
    use simulator::dataset::{map_point, sequence, SamplePoint};
    use std::path::PathBuf;

    fn truth() -> AggregatedOutputs {
        AggregatedOutputs {
            u: 0.5, theta_t: 1.2, theta_m: 0.05, theta_b: -1.25, beta_t: 0.3, beta_m: 0.7, beta_b: 0.25,
            a_t: 0.08, a_m: 0.15, a_b: 0.06, y: [0.3, 0.4, 0.6, 0.8, 1.0],
        }
    }

    /// A map made by the aggregated model without direct transmission, built with its own
    /// direction code: the (θ, φ) → fiber-frame mapping written out, not via this module.
    fn synthetic_rdm(fiber: &FurBcsdf, o: &AggregatedOutputs, theta_i: f64, nt: usize, np: usize) -> Rdm {
        let agg = AggregatedBcsdf::new(fiber.clone(), 0.3, 100.0, 0.0);
        let frame = agg.prepare(Vec3::new(theta_i.sin(), theta_i.cos(), 0.0), &[*o; 3]);
        let mut rdm = Rdm { rays: 1, ..Rdm::zeros(nt, np, theta_i) };
        for it in 0..nt {
            for ip in 0..np {
                let mut acc = Rgb::ZERO;
                for a in 0..SUB {
                    for b in 0..SUB {
                        let t = -FRAC_PI_2 + (it as f64 + (a as f64 + 0.5) / SUB as f64) * PI / nt as f64;
                        let p = -PI + (ip as f64 + (b as f64 + 0.5) / SUB as f64) * TAU / np as f64;
                        acc += frame.eval(Vec3::new(t.sin(), t.cos() * p.cos(), t.cos() * p.sin()));
                    }
                }
                for c in 0..3 {
                    rdm.data[[c, it, ip]] = acc.0[c] / (SUB * SUB) as f64;
                }
            }
        }
        rdm
    }

    fn validation(rdm: Rdm, fiber: FiberParams, a_d: f64) -> ValidationRdm {
        let theta_i = rdm.theta_i;
        ValidationRdm {
            path: PathBuf::from("synthetic"),
            sample: 0,
            point: SamplePoint { fiber, rho: 0.3, n: 100, theta_i },
            rdm: Rdm { a_d, ..rdm },
        }
    }

    #[test]
    fn exact_outputs_have_zero_rdm_error_and_wrong_ones_do_not() {
        let params = FiberParams::preset("red-fox").unwrap();
        let fiber = FurBcsdf::new(params);
        let rdm = synthetic_rdm(&fiber, &truth(), 0.3, 12, 24);
        // A_d = 0.1 in the evaluator: its direct lobe must be left out (the RDM has none), and the
        // energies (u·E + ΣA + A_d < 1) leave the repair rule nothing to change.
        let v = validation(rdm, params, 0.1);
        let e = outputs_error(&v, &[truth(); 3]);
        assert!(e.iter().all(|&x| x < 1e-9), "{e:?}");
        // Shifting the top lobe or mirroring the light must show up.
        let shifted = AggregatedOutputs { theta_t: 0.6, ..truth() };
        assert!(outputs_error(&v, &[shifted; 3]).iter().all(|&x| x > 0.05));
        let mirrored = ValidationRdm { point: SamplePoint { theta_i: -0.3, ..v.point }, ..v.clone() };
        assert!(outputs_error(&mirrored, &[truth(); 3]).iter().all(|&x| x > 0.05));
    }

    #[test]
    fn fit_error_is_reproduced_through_the_aggregated_bcsdf() {
        let params = FiberParams::preset("red-fox").unwrap();
        let fiber = FurBcsdf::new(params);
        let mut rdm = synthetic_rdm(&fiber, &truth(), -0.5, 10, 20);
        // Some structure the model cannot represent, so the fit's error is not ~0.
        for (b, v) in rdm.data.index_axis_mut(ndarray::Axis(0), 1).iter_mut().enumerate() {
            *v *= 1.0 + 0.3 * ((b % 7) as f64 / 7.0 - 0.5);
        }
        let v = validation(rdm, params, 0.0);
        let f = simulator::fit::fit(&fiber, &v.rdm);
        let via = outputs_error(&v, &f.outputs);
        for c in 0..3 {
            assert!((via[c] - f.rel_l2[c]).abs() < 1e-3 + 1e-2 * f.rel_l2[c], "channel {c}: {via:?} vs {:?}", f.rel_l2);
        }
        assert!(f.rel_l2[1] > 0.01);
    }

    #[test]
    fn rdm_files_round_trip_and_the_point_is_checked() {
        let dir = std::env::temp_dir().join(format!("furlod-trainer-rdm-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let k = 19;
        let point = map_point(&sequence(k, 1));
        let mut rdm = synthetic_rdm(&FurBcsdf::new(point.fiber), &truth(), point.theta_i, 4, 8);
        rdm.a_d = 0.25;
        let info = serde_json::json!({ "sample": k, "a_d": rdm.a_d, "rays": 7, "point": format!("{point:?}") });
        let path = dir.join(format!("sample-{k:06}.safetensors"));
        simulator::rdm::write(&path, &rdm, &info).unwrap();
        std::fs::write(dir.join("sample-000029.safetensors.123.partial"), b"half").unwrap();
        assert_eq!(list_rdms(&dir).unwrap(), vec![path.clone()]);
        let v = read_rdm(&path, 1).unwrap();
        assert_eq!((v.sample, v.point, v.rdm.a_d, v.rdm.rays), (k, point, 0.25, 7));
        assert_eq!((v.rdm.n_theta(), v.rdm.n_phi(), v.rdm.theta_i), (4, 8, point.theta_i));
        assert_eq!(v.rdm.data, rdm.data.mapv(|x| x as f32 as f64));
        let e = read_rdm(&path, 2).unwrap_err().to_string();
        assert!(e.contains("wrong --rdm-seed"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
