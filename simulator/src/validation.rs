//! The held-out validation RDMs of a dataset: reading them back with the inputs they were
//! simulated from (re-created from the dataset's sampling sequence and checked against the file),
//! and refitting them (`simulator refit`), which measures the fitter on real maps without
//! re-simulating.

use crate::dataset::{map_point_with, sequence, Absorption, SamplePoint};
use crate::rdm::Rdm;
use anyhow::{bail, Context, Result};
use ndarray::{Array2, Array3};
use safetensors::tensor::Dtype;
use safetensors::SafeTensors;
use std::path::{Path, PathBuf};

/// One validation RDM with the inputs it was simulated from.
#[derive(Clone, Debug)]
pub struct ValidationRdm {
    pub path: PathBuf,
    pub sample: u64,
    pub point: SamplePoint,
    pub rdm: Rdm,
}

/// Reads an RDM written by `simulator::rdm::write` and re-creates its sample's inputs from the
/// dataset sequence with `seed`; the `point` recorded in the file must match.
pub fn read_rdm(path: &Path, seed: u64) -> Result<ValidationRdm> {
    let name = path.display();
    let bytes = std::fs::read(path).with_context(|| format!("RDM {name}: cannot read"))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| anyhow::anyhow!("RDM {name}: not a safetensors file ({e})"))?;
    let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| anyhow::anyhow!("RDM {name}: {e}"))?;
    let meta = header.metadata().clone().unwrap_or_default();
    match meta.get("format").map(String::as_str) {
        Some("furlod-rdm") => {}
        other => bail!("RDM {name}: metadata `format` is {other:?}, expected `furlod-rdm`"),
    }
    if meta.get("version").map(String::as_str) != Some("1") {
        bail!("RDM {name}: metadata `version` is {:?}, expected `1`", meta.get("version"));
    }
    let info: serde_json::Value = serde_json::from_str(meta.get("info").map(String::as_str).unwrap_or(""))
        .with_context(|| format!("RDM {name}: metadata `info` is missing or not JSON"))?;
    let sample = info["sample"].as_u64().with_context(|| format!("RDM {name}: `info.sample` is missing"))?;
    let a_d = info["a_d"].as_f64().with_context(|| format!("RDM {name}: `info.a_d` is missing"))?;
    let rays = info["rays"].as_u64().unwrap_or(0);
    let t = st.tensor("rdm").map_err(|_| anyhow::anyhow!("RDM {name}: tensor `rdm` is missing"))?;
    if t.dtype() != Dtype::F32 || t.shape().len() != 3 || t.shape()[0] != 3 {
        bail!("RDM {name}: tensor `rdm` is {:?} {:?}, expected F32 [3, n_theta, n_phi]", t.dtype(), t.shape());
    }
    let (nt, np) = (t.shape()[1], t.shape()[2]);
    if nt == 0 || np == 0 {
        bail!("RDM {name}: tensor `rdm` is empty");
    }
    let vals: Vec<f64> =
        t.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64).collect();
    if let Some(i) = vals.iter().position(|v| !v.is_finite() || *v < 0.0) {
        bail!("RDM {name}: value {} at flat index {i} is not a finite non-negative energy", vals[i]);
    }
    let data = Array3::from_shape_vec((3, nt, np), vals).expect("shape checked above");
    let std_err = match st.tensor("std_err") {
        Ok(s) if s.dtype() == Dtype::F32 && s.shape() == [nt, np] => Array2::from_shape_vec(
            (nt, np),
            s.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64).collect(),
        )
        .expect("shape checked above"),
        _ => Array2::zeros((nt, np)),
    };
    let absorption = match info["absorption"].as_str() {
        None | Some("uniform") => Absorption::Uniform,
        Some("cubic") => Absorption::Cubic,
        Some(other) => bail!("RDM {name}: `info.absorption` is `{other}`, expected `uniform` or `cubic`"),
    };
    let point = map_point_with(&sequence(sample, seed), absorption);
    let recorded = info["point"].as_str().with_context(|| format!("RDM {name}: `info.point` is missing"))?;
    if recorded != format!("{point:?}") {
        bail!(
            "RDM {name}: sample {sample} re-created with seed {seed} is {point:?}, but the file records {recorded} \
             (wrong --rdm-seed?)"
        );
    }
    let rdm = Rdm { data, std_err, a_d, rays, interactions: 0, dropped: 0, theta_i: point.theta_i };
    Ok(ValidationRdm { path: path.to_path_buf(), sample, point, rdm })
}

/// The `sample-*.safetensors` files of a directory, sorted (partial files are skipped).
pub fn list_rdms(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read RDM directory {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            n.starts_with("sample-") && n.ends_with(".safetensors")
        })
        .collect();
    v.sort();
    if v.is_empty() {
        bail!("no sample-*.safetensors RDMs in {}", dir.display());
    }
    Ok(v)
}

/// Median and mean of a list (NaN for an empty one).
pub fn median_mean(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len();
    let median = if m % 2 == 1 { s[m / 2] } else { 0.5 * (s[m / 2 - 1] + s[m / 2]) };
    (median, s.iter().sum::<f64>() / m as f64)
}


/// Relative L2 error that Monte Carlo noise alone gives a perfect model: the bins' standard
/// errors against the map (pass the symmetrised map to match what the fitter sees), weighted by solid angle like [`crate::fit::Fit::rel_l2`]. A fit error
/// near this floor cannot be improved by the fitter, only by more photons.
pub fn noise_floor(rdm: &Rdm) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for it in 0..rdm.n_theta() {
        let w = rdm.bin_solid_angle(it);
        for ip in 0..rdm.n_phi() {
            let d = |c: usize| rdm.data[[c, it, ip]];
            num += w * rdm.std_err[[it, ip]].powi(2);
            den += w * (d(0) + d(1) + d(2)).powi(2) / 9.0;
        }
    }
    (num / den.max(1e-300)).sqrt()
}

/// The fitter's result on one validation RDM.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Refit {
    pub sample: u64,
    pub n: usize,
    pub rho: f64,
    pub theta_i: f64,
    pub rel_l2: [f64; 3],
    pub noise_floor: f64,
    pub seconds: f64,
}

/// Refits every RDM of `dir` (in parallel, results in file order) with the current fitter.
pub fn refit_dir(dir: &Path, seed: u64, limit: usize, on_done: &(dyn Fn() + Sync)) -> Result<Vec<Refit>> {
    use rayon::prelude::*;
    let mut files = list_rdms(dir)?;
    files.truncate(limit);
    // Every file is refit before the results are combined, so an error names the first bad
    // file in file order whatever the scheduling.
    let results: Vec<Result<Refit>> = files
        .par_iter()
        .map(|path| {
            let v = read_rdm(path, seed)?;
            let start = std::time::Instant::now();
            let f = crate::fit::fit(&bcsdf::FurBcsdf::new(v.point.fiber), &v.rdm);
            on_done();
            Ok(Refit {
                sample: v.sample,
                n: v.point.n,
                rho: v.point.rho,
                theta_i: v.point.theta_i,
                rel_l2: f.rel_l2,
                noise_floor: noise_floor(&v.rdm.symmetrised()),
                seconds: start.elapsed().as_secs_f64(),
            })
        })
        .collect();
    results.into_iter().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bundle::Placement;
    use crate::dataset::{run_shard, DatasetSettings, SampleBudget};

    #[test]
    fn validation_rdms_are_refit_with_their_absorption_mode() {
        let dir = std::env::temp_dir().join(format!("furlod-refit-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let s = DatasetSettings {
            samples: 20, shard_size: 20,
            budget: SampleBudget { rays: 3000, max_interactions: 30_000, n_theta: 8, n_phi: 16, realisations: 2, placement: Placement::Clumped },
            absorption: Absorption::Cubic, seed: 6, max_fit_error: 10.0, command: "test".into(),
        };
        run_shard(&dir, 0, &s, &|| {}).unwrap();
        let rdms = dir.join("validation-rdm");
        let fits = refit_dir(&rdms, 6, usize::MAX, &|| {}).unwrap();
        assert_eq!(fits.iter().map(|f| f.sample).collect::<Vec<_>>(), vec![9, 19]);
        for f in &fits {
            assert!(f.rel_l2.iter().all(|e| e.is_finite() && *e >= 0.0) && f.noise_floor.is_finite(), "{f:?}");
        }
        // The wrong seed re-creates other inputs: refused, naming the file and the cause.
        let e = refit_dir(&rdms, 7, usize::MAX, &|| {}).unwrap_err().to_string();
        assert!(e.contains("sample-000009.safetensors") && e.contains("wrong --rdm-seed?"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_noise_floor_of_an_exact_map_is_zero() {
        let rdm = Rdm { data: Array3::ones((3, 2, 4)), rays: 1, ..Rdm::zeros(2, 4, 0.0) };
        assert_eq!(noise_floor(&rdm), 0.0);
        let noisy = Rdm { std_err: Array2::from_elem((2, 4), 0.1), ..rdm };
        assert!((noise_floor(&noisy) - 0.1).abs() < 1e-12);
    }
}
