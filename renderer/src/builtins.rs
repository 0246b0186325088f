//! Built-in scenes, written in the TOML scene format (so `renderer show NAME` prints a working
//! example file). Each has a small size (`NAME`, seconds to render) and a large one
//! (`NAME-large`, millions of segments, thinner fibers at the same coverage).
//!
//! Units: metres. The furball is hamster sized (a 4 cm radius body with 2.5 cm fur).

/// One animal of [`hamsters`]: a body and a head, each a furred sphere.
struct Animal {
    body: ([f64; 3], f64),
    head: ([f64; 3], f64),
}

/// A fur colour of [`hamsters`]: the fiber preset and overrides (TOML lines of `[fur.fiber]`)
/// and the skin's albedo.
struct Coat {
    preset: &'static str,
    fiber: &'static str,
    skin: [f64; 3],
}

/// Cream fur: the `light` preset with a tenth of its absorption, so that light scatters through
/// the pelt many times (the paper's hamsters average 119 bounces a path).
const CREAM: Coat = Coat { preset: "light", fiber: "sigma_ca = [0.003, 0.006, 0.015]\nsigma_ma = 0.002\n", skin: [0.85, 0.8, 0.72] };
const DARK: Coat = Coat { preset: "dark", fiber: "", skin: [0.3, 0.25, 0.22] };

/// The paper's regime (its Fig. 1): two hamster-sized animals filling the frame, about 2.8 M
/// clumped strands of real radius (30 µm undercoat, 40 µm guard hairs), far thinner than a
/// pixel at the bench resolution. Clumps of 512 strands make the coarsest level's aggregates
/// single clumps, and an attraction of 0.6 keeps their tips below the network's ρ ceiling of 0.6
/// (0.8 packed 30–80 % of the K = 64 tips above it): the natural densities then lie inside the
/// network's domain at K = 8, 64 and 512 (`renderer/README.md`, "Grouping follows the groom").
fn hamsters(coat: Coat, what: &str) -> String {
    let animals = [
        Animal { body: ([-0.045, 0.032, -0.005], 0.032), head: ([-0.012, 0.03, 0.03], 0.022) },
        Animal { body: ([0.05, 0.03, -0.02], 0.03), head: ([0.032, 0.027, 0.022], 0.02) },
    ];
    let mut s = format!(
        r#"# Two hamsters, {what}: the paper's regime. Dense clumped fur (8000 strands per cm²) of
# real fiber radius, guard hairs over an undercoat, on a floor under a sky and a lamp.
[render]
width = 128
height = 96
spp = 16

[camera]
from = [0.0, 0.085, 0.2]
to = [0.0, 0.028, 0.0]
fov = 40

[environment]
top = [0.9, 1.0, 1.15]
bottom = [0.25, 0.23, 0.2]

[[sphere_light]]
center = [-0.25, 0.35, 0.3]
radius = 0.06
radiance = 20

[[plane]]
name = "floor"
point = [0, 0, 0]
normal = [0, 1, 0]
albedo = [0.45, 0.42, 0.38]
"#
    );
    for (i, a) in animals.iter().enumerate() {
        for (part, (c, r), len) in [("body", a.body, 0.012), ("head", a.head, 0.007)] {
            s.push_str(&format!(
                r#"
[[sphere]]
name = "hamster{i}-{part}"
center = {c:?}
radius = {r:?}
albedo = {skin:?}

[[fur]]
on = "hamster{i}-{part}"
density = 8000
segments = 6
length = {len:?}
length_jitter = 0.3
radius_um = 30
taper = 0.7
randomness = 0.1
droop = 0.5
seed = {seed}
preset = "{preset}"

[fur.fiber]
{fiber}
[fur.clump]
size = 512
attraction = 0.6
exponent = 0.7
stray = 0.02

[fur.guard]
fraction = 0.05
length = {glen:?}
length_jitter = 0.2
radius_um = 40
attraction = 0.6

[fur.guard.fiber]
{fiber}"#,
                seed = 10 * i + if part == "body" { 1 } else { 2 },
                glen = (len * 1.4f64 * 1e4).round() / 1e4,
                preset = coat.preset,
                fiber = coat.fiber,
                skin = coat.skin,
            ));
        }
    }
    s
}

/// A flat patch of dense clumped white fur (a tenth of `light`'s absorption and less) lit from
/// the side: the longest paths. At 20 000 strands per cm² the roots are already dense, so the
/// clumps attract less than `hamsters`' (0.4: at 0.6, 21 % of the K = 512 vertices lay above ρ = 0.6).
fn pelt_dense() -> String {
    let stage = pelt_stage(
        "# A flat 4 cm patch of dense clumped white fur (20000 strands per cm², 30 µm fibers) lit from\n# the side by a low sun: paths scatter through the pelt many times.",
        (160, 120),
        "[0.0, 0.035, 0.05]",
        "0.04",
        "0.9",
    );
    stage
        + r#"
[[fur]]
on = "skin"
density = 20000
segments = 6
length = 0.02
length_jitter = 0.3
radius_um = 30
taper = 0.7
randomness = 0.25
droop = 0.6
seed = 3
preset = "light"

[fur.fiber]
sigma_ca = [0.0005, 0.001, 0.003]
sigma_ma = 0.0005

[fur.clump]
size = 512
attraction = 0.4
exponent = 0.7
stray = 0.02
"#
}

/// What `pelt` and `pelt-dense` share: a square of skin of edge `skin_size` (TOML number) on a
/// table, a dim sky and a low sun from the side, the camera at `camera_from` looking at the
/// skin's centre. Ends with the table's block (the caller appends the fur).
fn pelt_stage(header: &str, (width, height): (u32, u32), camera_from: &str, skin_size: &str, skin_albedo: &str) -> String {
    format!(
        r#"{header}
[render]
width = {width}
height = {height}
spp = 16

[camera]
from = {camera_from}
to = [0.0, 0.0, 0.0]
fov = 40

[environment]
radiance = 0.1

[[directional]]
direction = [1.0, 0.35, 0.2]
irradiance = 4.0

[[plane]]
name = "skin"
point = [0, 0, 0]
normal = [0, 1, 0]
size = {skin_size}
albedo = {skin_albedo}

[[plane]]
name = "table"
point = [0, -0.001, 0]
normal = [0, 1, 0]
albedo = 0.3
"#
    )
}

/// Names accepted by [`builtin`].
pub const BUILTIN_NAMES: [&str; 15] = [
    "furball",
    "furball-large",
    "furball-dense",
    "pelt",
    "pelt-large",
    "block",
    "block-large",
    "critters",
    "critters-large",
    "critters-dense",
    "hamsters",
    "hamsters-dark",
    "pelt-dense",
    "furnace",
    "lambert",
];

/// The TOML text of a built-in scene, or `None`.
pub fn builtin(name: &str) -> Option<String> {
    match name {
        "hamsters" => return Some(hamsters(CREAM, "cream fur")),
        "hamsters-dark" => return Some(hamsters(DARK, "dark fur: paths are short, level of detail pays less")),
        "pelt-dense" => return Some(pelt_dense()),
        _ => {}
    }
    let (base, large, dense) = if let Some(b) = name.strip_suffix("-large") {
        (b, true, false)
    } else if let Some(b) = name.strip_suffix("-dense").filter(|b| *b == "furball" || *b == "critters") {
        (b, false, true)
    } else {
        (name, false, false)
    };
    // Large variants: `k`× the strands at 1/√k the radius (same projected coverage). Dense
    // variants: 10× the strands at the same radius (10× the coverage: the thick pelts aggregation
    // is meant for, where paths scatter many times).
    let scale = |count: u32, radius: f64, k: u32| -> (u32, f64) {
        if large {
            (count * k, radius / (k as f64).sqrt())
        } else if dense {
            (count * 10, radius)
        } else {
            (count, radius)
        }
    };
    let text = match base {
        "furball" => {
            let (n, r) = scale(3000, 4e-4, 100);
            let seg = if large { 12 } else { 8 };
            format!(
                r#"# A hamster-sized ball of fur on a floor, under a sky and a round lamp.
[render]
width = 256
height = 256
spp = 16

[camera]
from = [0.0, 0.11, 0.30]
to = [0.0, 0.045, 0.0]
fov = 32

[environment]
top = [0.9, 1.0, 1.2]
bottom = [0.25, 0.22, 0.2]

[[sphere_light]]
center = [0.25, 0.4, 0.3]
radius = 0.06
radiance = 20

[[plane]]
name = "floor"
point = [0, 0, 0]
normal = [0, 1, 0]
albedo = 0.4

[[sphere]]
name = "body"
center = [0, 0.045, 0]
radius = 0.04
albedo = [0.6, 0.45, 0.4]

[[fur]]
on = "body"
count = {n}
segments = {seg}
length = 0.025
length_jitter = 0.3
radius = {r:?}
taper = 0.3
randomness = 0.35
droop = 0.6
wave_amplitude = 0.002
wave_frequency = 1.5
seed = 7
preset = "{preset}"
"#,
                // The dense furball is light-coloured, like the paper's hamsters: many bounces.
                preset = if dense { "light" } else { "red-fox" }
            )
        }
        "pelt" => {
            let (n, r) = scale(4000, 3e-4, 100);
            let seg = if large { 8 } else { 6 };
            pelt_stage("# A flat patch of fur lit from the side by a low sun.", (256, 256), "[0.0, 0.07, 0.11]", "0.1", "[0.5, 0.35, 0.3]")
                + &format!(
                    r#"
[[fur]]
on = "skin"
count = {n}
segments = {seg}
length = 0.015
length_jitter = 0.4
radius = {r:?}
taper = 0.25
randomness = 0.3
droop = 0.8
curl_radius = 0.001
curl_turns = 1.0
seed = 3
preset = "example-b"
"#
                )
        }
        "block" => {
            let (n, r) = scale(2000, 2e-4, 100);
            let seg = if large { 16 } else { 4 };
            format!(
                r#"# A block of parallel fibers (cf. the paper's Fig. 11) over a floor, lit by a lamp.
[render]
width = 256
height = 256
spp = 16

[camera]
from = [0.02, 0.04, 0.12]
to = [0.0, 0.0, 0.0]
fov = 45

[environment]
radiance = 0.15

[[sphere_light]]
center = [-0.05, 0.15, 0.1]
radius = 0.03
radiance = 25

[[plane]]
point = [0, -0.02, 0]
normal = [0, 1, 0]
albedo = 0.5

[[block]]
center = [0, 0, 0]
axis = [1, 0, 0]
length = 0.1
width = 0.03
height = 0.03
count = {n}
radius = {r:?}
segments = {seg}
seed = 11
preset = "light"
"#
            )
        }
        "critters" => {
            let (n, r) = scale(1500, 4e-4, 100);
            let seg = if large { 10 } else { 6 };
            let balls = [
                ([-0.11, 0.035, -0.05], 0.03, "red-fox", 1),
                ([0.0, 0.045, -0.1], 0.04, "dark", 2),
                ([0.1, 0.03, -0.03], 0.028, "light", 3),
                ([-0.04, 0.025, 0.05], 0.022, "example-b", 4),
                ([0.06, 0.025, 0.07], 0.02, "red-fox", 5),
            ];
            let mut s = String::from(
                r#"# Several furballs in one view: the case the paper is written for.
[render]
width = 320
height = 200
spp = 16

[camera]
from = [0.0, 0.18, 0.42]
to = [0.0, 0.03, -0.02]
fov = 38

[environment]
top = [0.9, 1.0, 1.15]
bottom = [0.2, 0.2, 0.2]

[[sphere_light]]
center = [-0.3, 0.5, 0.35]
radius = 0.08
radiance = 15

[[plane]]
name = "floor"
point = [0, 0, 0]
normal = [0, 1, 0]
albedo = [0.45, 0.42, 0.38]
"#,
            );
            for (i, (c, rad, preset, seed)) in balls.iter().enumerate() {
                let count = (n as f64 * (rad / 0.03f64).powi(2)).round().max(1.0) as u32;
                s.push_str(&format!(
                    r#"
[[sphere]]
name = "critter{i}"
center = {c:?}
radius = {rad:?}
albedo = 0.5

[[fur]]
on = "critter{i}"
count = {count}
segments = {seg}
length = {len:?}
length_jitter = 0.3
radius = {r:?}
randomness = 0.35
droop = 0.5
seed = {seed}
preset = "{preset}"
"#,
                    len = rad * 0.6
                ));
            }
            s
        }
        // Test scenes (no large size).
        "furnace" if !large => r#"# White furnace: lossless fur on a white Lambertian ball inside a uniform white sky.
# Every pixel converges to exactly 1 (up to paths cut by max_depth).
[render]
width = 32
height = 32
spp = 16

[camera]
from = [0, 0, 0.2]
to = [0, 0, 0]
fov = 30

[environment]
radiance = 1.0

[[sphere]]
name = "ball"
center = [0, 0, 0]
radius = 0.03
albedo = 1.0

[[fur]]
on = "ball"
count = 6000
segments = 4
length = 0.015
radius = 3e-4
randomness = 0.4
preset = "lossless"
"#
        .to_string(),
        "lambert" if !large => r#"# Lambertian check: a coloured ball under a uniform sky. A convex Lambertian object with
# albedo a inside a uniform environment L has radiance a·L everywhere (the sky shows L).
[render]
width = 32
height = 32
spp = 16

[camera]
from = [0, 0, 3]
to = [0, 0, 0]
fov = 30

[environment]
radiance = 2.0

[[sphere]]
center = [0, 0, 0]
radius = 0.6
albedo = [0.2, 0.5, 0.8]
"#
        .to_string(),
        _ => return None,
    };
    Some(text)
}
