//! Grooming: strand counts from densities, radii in micrometres, clumps around guides, the
//! guard-hair population, determinism, and the errors of impossible grooms.

use renderer::geometry::{v3, Sphere};
use renderer::groom::{grow_fur, GrowSurface, GrownFur};
use renderer::Scene;
use bcsdf::Vec3;

fn scene(fur: &str) -> String {
    format!(
        r#"
[camera]
from = [0, 0, 0.1]
to = [0, 0, 0]
fov = 30

[environment]
radiance = 1.0

[[sphere]]
name = "ball"
center = [0, 0, 0]
radius = 0.01

[[fur]]
on = "ball"
length = 0.004
segments = 4
{fur}
"#
    )
}

fn grow(fur: &str) -> Vec<GrownFur> {
    let spec = renderer::parse(&scene(fur), "groom.toml").unwrap();
    let surf = GrowSurface::Sphere(Sphere { center: Vec3::ZERO, radius: 0.01 });
    grow_fur(&spec.fur[0], &surf).unwrap()
}

fn err(fur: &str) -> String {
    match renderer::parse(&scene(fur), "groom.toml") {
        Err(e) => e.to_string(),
        Ok(spec) => Scene::build(&spec, "groom", std::path::Path::new(".")).err().map(|e| e.to_string()).unwrap_or_default(),
    }
}

/// Vertex k of strand s (segments per strand `per`).
fn vertex(g: &GrownFur, per: usize, s: usize, k: usize) -> Vec3 {
    if k == 0 { v3(g.segments[s * per].p0) } else { v3(g.segments[s * per + k - 1].p1) }
}

#[test]
fn density_per_square_centimetre_and_radius_in_micrometres() {
    // 4π (1 cm)² = 12.566 cm².
    let g = grow("density = 100\nradius_um = 20");
    assert_eq!(g.len(), 1);
    assert_eq!(g[0].strands, 1257);
    assert_eq!(g[0].segments.len(), 1257 * 4);
    assert!((g[0].segments[0].r0 as f64 - 20e-6).abs() < 1e-10);
    assert!(g[0].clumps.is_none());
}

#[test]
fn full_attraction_gathers_every_tip_of_a_clump_and_leaves_the_roots() {
    let clumped = grow("count = 2000\nradius = 1e-5\n[fur.clump]\nsize = 50\nattraction = 1.0\nstray = 0.0");
    let free = grow("count = 2000\nradius = 1e-5\n[fur.clump]\nsize = 50\nattraction = 0.0\nstray = 0.0");
    let (c, f) = (&clumped[0], &free[0]);
    let ids = c.clumps.as_ref().unwrap();
    assert_eq!(ids.len(), 2000);
    assert_eq!(ids, f.clumps.as_ref().unwrap());
    let clumps: std::collections::BTreeSet<u32> = ids.iter().copied().collect();
    // 40 guides; a few may own no strand.
    assert!((30..=40).contains(&clumps.len()), "{}", clumps.len());
    for s in 0..2000 {
        assert_eq!(vertex(c, 4, s, 0), vertex(f, 4, s, 0), "roots move");
    }
    // With attraction 1 every tip of a clump is its guide's tip.
    let spread = |g: &GrownFur| -> f64 {
        let mut worst = 0.0f64;
        for &cl in &clumps {
            let tips: Vec<Vec3> = (0..2000).filter(|&s| ids[s] == cl).map(|s| vertex(g, 4, s, 4)).collect();
            let mean = tips.iter().fold(Vec3::ZERO, |a, &b| a + b) / tips.len() as f64;
            worst = worst.max(tips.iter().map(|t| (*t - mean).length()).fold(0.0, f64::max));
        }
        worst
    };
    assert!(spread(c) < 1e-7, "{}", spread(c));
    assert!(spread(f) > 1e-4, "{}", spread(f));
    // Strays are not attracted.
    let strays = grow("count = 2000\nradius = 1e-5\n[fur.clump]\nsize = 50\nattraction = 1.0\nstray = 1.0");
    assert!(spread(&strays[0]) > 1e-4);
    // A stray belongs to no clump, so level of detail keeps it a single fiber.
    assert!(strays[0].clumps.as_ref().unwrap().iter().all(|&c| c == renderer::groom::NO_CLUMP));
    let some = grow("count = 2000\nradius = 1e-5\n[fur.clump]\nsize = 50\nstray = 0.1");
    let n = some[0].clumps.as_ref().unwrap().iter().filter(|&&c| c == renderer::groom::NO_CLUMP).count();
    assert!((150..=250).contains(&n), "{n} strays of 2000 at a fraction of 0.1");
}

#[test]
fn every_strand_joins_its_nearest_guide() {
    // Nearest guide: the clump whose members' roots are nearest on average is never farther
    // than another clump's nearest member by more than the clump size (a loose, geometric check:
    // the exact nearest-guide search is unit-tested against brute force).
    let g = grow("count = 3000\nradius = 1e-5\n[fur.clump]\nsize = 30");
    let ids = g[0].clumps.as_ref().unwrap();
    let roots: Vec<Vec3> = (0..3000).map(|s| vertex(&g[0], 4, s, 0)).collect();
    let mut centre = std::collections::BTreeMap::<u32, (Vec3, usize)>::new();
    for (s, &c) in ids.iter().enumerate() {
        let e = centre.entry(c).or_insert((Vec3::ZERO, 0));
        e.0 += roots[s];
        e.1 += 1;
    }
    let spacing = (4.0 * std::f64::consts::PI * 1e-4 / 100.0f64).sqrt();
    for (s, &c) in ids.iter().enumerate() {
        let (sum, n) = centre[&c];
        assert!((roots[s] - sum / n as f64).length() < 3.0 * spacing, "strand {s} far from its clump");
    }
}

#[test]
fn guard_hairs_are_a_second_population_with_their_own_shape_and_material() {
    let g = grow("count = 4000\nradius_um = 15\npreset = \"light\"\n[fur.clump]\nsize = 40\nattraction = 0.0\n[fur.guard]\nfraction = 0.25\nlength = 0.006\nradius_um = 35\npreset = \"dark\"");
    assert_eq!(g.len(), 2);
    assert_eq!((g[0].strands, g[1].strands), (3000, 1000));
    assert!((g[1].segments[0].r0 as f64 - 35e-6).abs() < 1e-10);
    assert_eq!(g[1].material, bcsdf::FiberParams::preset("dark").unwrap());
    assert_eq!(g[0].material, bcsdf::FiberParams::preset("light").unwrap());
    // Guard hairs follow their guide scaled to their length: 1.5× the undercoat's at most.
    let len = |f: &GrownFur, s: usize| (0..4).map(|k| (vertex(f, 4, s, k + 1) - vertex(f, 4, s, k)).length()).sum::<f64>();
    let under = (0..3000).map(|s| len(&g[0], s)).fold(0.0, f64::max);
    let guard = (0..1000).map(|s| len(&g[1], s)).fold(0.0, f64::max);
    assert!(guard > 1.2 * under, "{guard} vs {under}");
    assert_eq!(g[1].clumps.as_ref().unwrap().len(), 1000);
}

#[test]
fn grooms_are_the_same_for_any_thread_count() {
    let fur = "count = 9000\nradius = 1e-5\n[fur.clump]\nsize = 30\nstray = 0.1\n[fur.guard]\nfraction = 0.1\nlength = 0.005\nradius = 2e-5";
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| grow(fur));
    let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap().install(|| grow(fur));
    for (a, b) in one.iter().zip(&two) {
        assert_eq!(a.segments, b.segments);
        assert_eq!(a.clumps, b.clumps);
    }
}

#[test]
fn impossible_grooms_are_named_errors() {
    let e = err("count = 10\ndensity = 5\nradius = 1e-5");
    assert!(e.ends_with("field `fur[0]`: give either `count` (strands) or `density` (strands per cm²), not both"), "{e}");
    let e = err("radius = 1e-5");
    assert!(e.ends_with("field `fur[0]`: missing the strand count: give `count` (strands) or `density` (strands per cm²)"), "{e}");
    let e = err("count = 10\nradius = 1e-5\nradius_um = 10");
    assert!(e.ends_with("field `fur[0]`: give either `radius` (metres) or `radius_um` (micrometres), not both"), "{e}");
    let e = err("count = 10");
    assert!(e.ends_with("field `fur[0]`: missing the fiber radius: give `radius` (metres) or `radius_um` (micrometres)"), "{e}");
    let e = err("count = 10\nradius = 1e-5\n[fur.guard]\nfraction = 0.1\nlength = 0.01");
    assert!(e.ends_with("field `fur[0]`: missing the fiber radius: give `guard.radius` (metres) or `guard.radius_um` (micrometres)"), "{e}");
    let e = err("count = 10\nradius = 1e-5\n[fur.clump]\nsize = 0");
    assert!(e.contains("field `fur[0].clump.size`: must be an integer in [1, 2147483648], got 0"), "{e}");
    let e = err("density = 1e12\nradius = 1e-5");
    assert_eq!(e, "field `fur[0]`: `density` × the area of `ball` (12.5664 cm²) gives 1.257e13 strands, more than the 2147483648 one asset may have");
    let e = err("count = 10\nradius = 1e-5\n[fur.guard]\nfraction = 0.1\nlength = 0.01\nradius_um = 1\npreset = \"wolf\"");
    assert!(e.contains("guard: unknown fiber preset `wolf`"), "{e}");
}
