//! How an absorbing medulla's walks survive, against what the `absorption` table gives: per entry
//! offset, the mean of e^{−s L} over the walks (L their path after the first scattering), the same
//! weighted by each walk's first flight x, Σ e^{−s (x + L)} / Σ e^{−s x} (what the table holds
//! since version 4: the model's chance of scattering already absorbs the first flight), and the
//! table's own reading at (σ, g, s), which interpolates between its nodes.
//! `docs/single-fiber-model.md`, "The escape by entry offset, the walks' absorption and the tilted
//! boundary".
//!
//!     cargo run --release -p simulator --example walk_absorption -- SIGMA G S
//!
//! SIGMA = σ_m,s κ and S = σ_m,a κ (per medulla radius), e.g. `1.72 0.6 0.43` for `dark` with
//! κ = 0.86. 4·10⁵ walks per offset, seed 7.

use bcsdf::MedullaProfiles;
use bcsdf::sampling::Rng;

fn main() -> anyhow::Result<()> {
    let args: Vec<f64> = std::env::args().skip(1).map(|x| x.parse::<f64>()).collect::<Result<_, _>>()?;
    let [sigma, g, s] = args[..] else {
        anyhow::bail!("usage: walk_absorption SIGMA G S");
    };
    let profiles = MedullaProfiles::embedded();
    for h in [0.0, 0.3, 0.5, 0.7, 0.9] {
        let mut rng = Rng::new(7);
        let (mut after, mut full, mut first, mut n) = (0.0, 0.0, 0.0, 0.0);
        for _ in 0..400_000 {
            if let Some(e) = simulator::medulla::walk(sigma, g, h, 0.0, &mut rng) {
                after += (-s * e.path).exp();
                full += (-s * (e.first + e.path)).exp();
                first += (-s * e.first).exp();
                n += 1.0;
            }
        }
        let table = profiles.transmission_in(&profiles.slice(sigma, g), h, s);
        println!("h {h}: mean e^(-sL) {:.4}; given the first flight {:.4}; the table {table:.4}", after / n, full / first);
    }
    Ok(())
}
