//! The RDM-space term of the training loss: per pair, the relative L2 error (squared) of the map
//! the network's decoded outputs predict against the pair's simulated map
//! ([`simulator::map_loss::PairLoss`], the physics in one place). burn never sees the map: the
//! term's gradient with respect to the decoded outputs comes from `PairLoss` on the host, is
//! carried back through the decoding (logistic, angle, exp, as the kernel decodes) and the output
//! standardisation, and enters the graph as a constant upstream gradient: the surrogate
//! Σ raw ⊙ g has exactly that gradient with respect to the network's raw outputs.

use crate::encode::{OutputNorm, decode_slope};
use anyhow::{Result, bail};
use bcsdf::aggregated::{AggregatedOutputs, INPUT_COUNT, OUTPUT_COUNT};
use bcsdf::shard::Shard;
use bcsdf::{FiberParams, FurBcsdf};
use rayon::prelude::*;
use simulator::map_loss::{HalfGrid, PairLoss};

/// The per-pair losses of a dataset, built once (the fiber's tables and its map F per pair).
#[derive(Debug)]
pub struct MapTerm {
    pub weight: f64,
    pairs: Vec<PairLoss>,
}

impl MapTerm {
    /// The term for every row of `data`, which must carry maps (simulator shards).
    pub fn new(weight: f64, data: &Shard) -> Result<Self> {
        let Some(maps) = &data.maps else {
            bail!(
                "--map-weight needs the simulated maps that `simulator dataset` stores in its shards, and these shards \
                 have none (synthetic shards never do); make them with `simulator dataset` (data/README.md)"
            );
        };
        let grid = HalfGrid::new(maps.n_theta, maps.n_phi);
        let pairs = (0..data.len())
            .into_par_iter()
            .map(|r| {
                let x = &data.inputs[r];
                let fiber = FiberParams::from_array(std::array::from_fn(|k| x[k] as f64))
                    .map_err(|e| anyhow::anyhow!("row {r}: the inputs are not a fiber: {e}"))?;
                Ok(PairLoss::new(&FurBcsdf::new(fiber), 0, x[INPUT_COUNT - 1] as f64, &grid, maps.row(r)))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { weight, pairs })
    }

    /// Decoded outputs of one row of raw network outputs, and the slope of each decode.
    fn decoded(norm: &OutputNorm, raw: &[f32]) -> (AggregatedOutputs, [f64; OUTPUT_COUNT]) {
        let slope = std::array::from_fn(|k| decode_slope(k, raw[k] as f64 * norm.std[k] as f64 + norm.mean[k] as f64) * norm.std[k] as f64);
        (AggregatedOutputs::from_array(norm.decode(raw)), slope)
    }

    /// Mean loss over `rows` of a batch of raw outputs (`raw[i]` for `rows[i]`) and the gradient of
    /// that mean with respect to the raw outputs, row-major like `raw`.
    pub fn batch(&self, norm: &OutputNorm, rows: &[usize], raw: &[f32]) -> (f64, Vec<f32>) {
        let n = rows.len().max(1) as f64;
        let per_row: Vec<(f64, [f32; OUTPUT_COUNT])> = rows
            .par_iter()
            .enumerate()
            .map(|(i, &r)| {
                let (o, slope) = Self::decoded(norm, &raw[i * OUTPUT_COUNT..(i + 1) * OUTPUT_COUNT]);
                let (loss, grad) = self.pairs[r].gradient(&o);
                (loss, std::array::from_fn(|k| (grad[k] * slope[k] / n) as f32))
            })
            .collect();
        let loss = per_row.iter().map(|p| p.0).sum::<f64>() / n;
        (loss, per_row.iter().flat_map(|p| p.1).collect())
    }

    /// Mean loss over `rows` (`raw[i]` for `rows[i]`), no gradient.
    pub fn mean(&self, norm: &OutputNorm, rows: &[usize], raw: &[f32]) -> f64 {
        let sum: f64 = rows
            .par_iter()
            .enumerate()
            .map(|(i, &r)| self.pairs[r].loss(&Self::decoded(norm, &raw[i * OUTPUT_COUNT..(i + 1) * OUTPUT_COUNT]).0))
            .sum();
        sum / rows.len().max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{TrainConfig, train};
    use bcsdf::shard::ShardMaps;
    use bcsdf::synthetic::synthetic_shard;

    /// A synthetic shard whose maps are the maps its own targets predict, on an 8 × 16 grid.
    fn with_maps(n: usize, seed: u64) -> Shard {
        let mut data = synthetic_shard(n, seed, "map term test");
        let grid = HalfGrid::new(8, 16);
        let maps = (0..n)
            .flat_map(|r| {
                let x = &data.inputs[r];
                let fiber = FurBcsdf::new(FiberParams::from_array(std::array::from_fn(|k| x[k] as f64)).unwrap());
                let pair = PairLoss::new(&fiber, 0, x[INPUT_COUNT - 1] as f64, &grid, &vec![0.0; grid.bins()]);
                let o = AggregatedOutputs::from_array(data.targets[r].map(|v| v as f64));
                pair.predicted(&o).into_iter().map(|v| half::f16::from_f64(v).to_f32()).collect::<Vec<_>>()
            })
            .collect();
        data.maps = Some(ShardMaps { n_theta: 8, n_phi: 16, data: maps });
        data
    }

    #[test]
    fn the_map_term_needs_shards_with_maps() {
        let err = MapTerm::new(1.0, &synthetic_shard(8, 1, "no maps")).unwrap_err().to_string();
        assert_eq!(
            err,
            "--map-weight needs the simulated maps that `simulator dataset` stores in its shards, and these shards \
             have none (synthetic shards never do); make them with `simulator dataset` (data/README.md)"
        );
    }

    #[test]
    fn training_on_the_map_term_lowers_the_map_error() {
        let data = with_maps(192, 4);
        let term = MapTerm::new(1.0, &data).unwrap();
        let rows: Vec<usize> = (0..data.len()).collect();
        let map_error = |cfg: &TrainConfig| {
            let res = train(&data, cfg).unwrap();
            let kernel = inference::Mlp::from_weights(&res.weights);
            rows.iter()
                .map(|&r| {
                    let x: [f64; INPUT_COUNT] = std::array::from_fn(|k| data.inputs[r][k] as f64);
                    term.pairs[r].loss(&kernel.predict(&x).unwrap())
                })
                .sum::<f64>()
                / rows.len() as f64
        };
        let base = TrainConfig { max_epochs: 8, batch_size: 32, progress: false, seed: 3, energy_weight: 0.0, ..TrainConfig::default() };
        let without = map_error(&base);
        let with = map_error(&TrainConfig { map_weight: 10.0, ..base.clone() });
        assert!(with.is_finite() && with < 0.9 * without, "map error with the term {with}, without {without}");
    }
}
