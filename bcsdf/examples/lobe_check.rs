//! Diagnostic: per-lobe ∫ eval dω versus the lobe energies for one configuration.
use bcsdf::math::{PI, TAU};
use bcsdf::{FiberParams, FurBcsdf, Rgb, Vec3};

fn main() {
    let a: Vec<f64> = std::env::args().skip(1).map(|x| x.parse().unwrap()).collect();
    let (k, s, g, bm, bn, sin_o, res) = (a[0], a[1], a[2], a[3], a[4], a[5], a[6] as usize);
    let p = FiberParams::new(k, 1.55, 0.035, bm, bn, Rgb::ZERO, 0.0, s, g, 1.0).unwrap();
    let f = FurBcsdf::new(p);
    let c = (1.0 - sin_o * sin_o as f64).sqrt();
    let frame = f.prepare(Vec3::new(sin_o, c * 0.3f64.cos(), c * 0.3f64.sin()));
    let (ns, np) = (res, 2 * res);
    let mut acc = [0.0; 6];
    for i in 0..ns {
        for j in 0..np {
            let st = -1.0 + (i as f64 + 0.5) * 2.0 / ns as f64;
            let ph = -PI + (j as f64 + 0.5) * TAU / np as f64;
            let ct = (1.0 - st * st).sqrt();
            let b = frame.lobes(Vec3::new(st, ct * ph.cos(), ct * ph.sin()));
            for l in 0..6 {
                acc[l] += b.value[l].0[0] * 2.0 / ns as f64 * TAU / np as f64;
            }
        }
    }
    let e = frame.lobe_energies();
    for l in 0..6 {
        println!("{:>8}: integral {:.5} energy {:.5}", bcsdf::Lobe::ALL[l].name(), acc[l], e[l].0[0]);
    }
    println!("nodes {}", f.node_count());
}
