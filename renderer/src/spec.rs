//! The TOML scene format (documented in the crate README) and its parser.
//!
//! Every error names the field (as a path such as `fur[0].length`) and the line and column in
//! the file: syntax and type errors come from the `toml` crate, value checks from the validating
//! newtypes below, which run during deserialisation so that `toml` attaches the value's position.

use bcsdf::{FiberParams, Rgb};
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;
use std::fmt;

/// A scene-file error: where and what.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{origin}:{line}:{column}: {message}")]
pub struct SpecError {
    /// File name (or `builtin:NAME`).
    pub origin: String,
    /// 1-based line; 0 when unknown.
    pub line: usize,
    /// 1-based column; 0 when unknown.
    pub column: usize,
    /// `field `path`: what is wrong`.
    pub message: String,
}

/// Converts a byte offset into 1-based (line, column).
pub fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(src.len());
    let before = &src[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(offset, |p| offset - p - 1) + 1;
    (line, col)
}

/// Parses scene TOML. `origin` is used in error messages.
pub fn parse(src: &str, origin: &str) -> Result<SceneSpec, SpecError> {
    let de = toml::Deserializer::parse(src).map_err(|e| toml_error(src, origin, "", &e))?;
    match serde_path_to_error::deserialize::<_, SceneSpec>(de) {
        Ok(s) => Ok(s),
        Err(e) => {
            let path = e.path().to_string();
            Err(toml_error(src, origin, &path, e.inner()))
        }
    }
}

fn toml_error(src: &str, origin: &str, path: &str, e: &toml::de::Error) -> SpecError {
    let (line, column) = e.span().map_or((0, 0), |s| line_col(src, s.start));
    let msg = e.message().trim_end();
    let message = if path.is_empty() || path == "." { msg.to_string() } else { format!("field `{path}`: {msg}") };
    SpecError { origin: origin.to_string(), line, column, message }
}

// ---------------------------------------------------------------------------------------------
// Validating value types.

macro_rules! checked_f64 {
    ($name:ident, $doc:literal, $ok:expr, $what:literal) => {
        #[doc = $doc]
        #[derive(Clone, Copy, Debug, PartialEq)]
        pub struct $name(pub f64);
        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let v = f64::deserialize(d)?;
                let ok: fn(f64) -> bool = $ok;
                if v.is_finite() && ok(v) {
                    Ok($name(v))
                } else {
                    Err(de::Error::custom(format!(concat!("must be ", $what, ", got {}"), v)))
                }
            }
        }
    };
}

checked_f64!(Finite, "Any finite number.", |_| true, "a finite number");
checked_f64!(Positive, "A finite number > 0.", |v| v > 0.0, "a finite number > 0");
checked_f64!(NonNeg, "A finite number ≥ 0.", |v| v >= 0.0, "a finite number >= 0");
checked_f64!(Unit, "A number in [0, 1].", |v| (0.0..=1.0).contains(&v), "in [0, 1]");
checked_f64!(Fov, "A field of view in degrees, (0, 180).", |v| v > 0.0 && v < 180.0, "in (0, 180) degrees");

/// A colour: one number (grey) or `[r, g, b]`, each finite and ≥ 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Color(pub Rgb);

impl<'de> Deserialize<'de> for Color {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Color;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a colour: a number or an array [r, g, b] of numbers >= 0")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Color, E> {
                if v.is_finite() && v >= 0.0 {
                    Ok(Color(Rgb::splat(v)))
                } else {
                    Err(E::custom(format!("colour values must be finite and >= 0, got {v}")))
                }
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Color, E> {
                self.visit_f64(v as f64)
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Color, E> {
                self.visit_f64(v as f64)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Color, A::Error> {
                let mut c = [0.0; 3];
                for (i, ci) in c.iter_mut().enumerate() {
                    *ci = seq.next_element::<f64>()?.ok_or_else(|| de::Error::invalid_length(i, &self))?;
                }
                if seq.next_element::<de::IgnoredAny>()?.is_some() {
                    return Err(de::Error::invalid_length(4, &self));
                }
                for v in c {
                    if !(v.is_finite() && v >= 0.0) {
                        return Err(de::Error::custom(format!("colour values must be finite and >= 0, got {v}")));
                    }
                }
                Ok(Color(Rgb(c)))
            }
        }
        d.deserialize_any(V)
    }
}

/// A point `[x, y, z]` of finite numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point(pub [f64; 3]);

impl<'de> Deserialize<'de> for Point {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = <[f64; 3]>::deserialize(d)?;
        if v.iter().all(|x| x.is_finite()) {
            Ok(Point(v))
        } else {
            Err(de::Error::custom(format!("coordinates must be finite, got {v:?}")))
        }
    }
}

/// A non-zero direction `[x, y, z]` (normalised on use).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Direction(pub [f64; 3]);

impl<'de> Deserialize<'de> for Direction {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = <[f64; 3]>::deserialize(d)?;
        let l2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
        if v.iter().all(|x| x.is_finite()) && l2 > 1e-24 {
            Ok(Direction(v))
        } else {
            Err(de::Error::custom(format!("a direction must be finite and non-zero, got {v:?}")))
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The scene.

/// A whole scene file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    #[serde(default)]
    pub render: RenderSpec,
    pub camera: CameraSpec,
    pub environment: Option<EnvSpec>,
    #[serde(default)]
    pub directional: Vec<DirectionalSpec>,
    #[serde(default)]
    pub sphere_light: Vec<SphereLightSpec>,
    #[serde(default)]
    pub sphere: Vec<SphereSpec>,
    #[serde(default)]
    pub plane: Vec<PlaneSpec>,
    #[serde(default)]
    pub mesh: Vec<MeshSpec>,
    #[serde(default)]
    pub fur: Vec<FurSpec>,
    #[serde(default)]
    pub block: Vec<BlockSpec>,
}

impl SceneSpec {
    /// The area (m²) of the named sphere or finite plane `fur` grows on, read from the spec
    /// alone (None for a mesh, whose area needs its OBJ file, or an unknown name).
    pub fn growth_area(&self, fur: &FurSpec) -> Option<f64> {
        let on = Some(fur.on.as_str());
        self.sphere.iter().find(|s| s.name.as_deref() == on).map(|s| 4.0 * std::f64::consts::PI * s.radius.0 * s.radius.0).or_else(|| {
            self.plane.iter().find(|p| p.name.as_deref() == on).and_then(|p| p.size.map(|s| s.0 * s.0))
        })
    }
}

/// Default render settings (command-line flags override them).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderSpec {
    pub width: Option<Count>,
    pub height: Option<Count>,
    pub spp: Option<Count>,
    pub max_depth: Option<Count>,
    pub seed: Option<u64>,
    pub exposure: Option<Finite>,
}

/// A positive integer (≥ 1, ≤ 2^31).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Count(pub u32);

impl<'de> Deserialize<'de> for Count {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = i64::deserialize(d)?;
        if (1..=(1i64 << 31)).contains(&v) {
            Ok(Count(v as u32))
        } else {
            Err(de::Error::custom(format!("must be an integer in [1, 2147483648], got {v}")))
        }
    }
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, try_from = "RawCamera")]
pub struct CameraSpec {
    pub from: [f64; 3],
    pub to: [f64; 3],
    pub up: [f64; 3],
    pub fov: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    from: Point,
    to: Point,
    #[serde(default = "default_up")]
    up: Direction,
    fov: Fov,
}

fn default_up() -> Direction {
    Direction([0.0, 1.0, 0.0])
}

impl TryFrom<RawCamera> for CameraSpec {
    type Error = String;
    fn try_from(r: RawCamera) -> Result<Self, String> {
        let (f, t, u) = (r.from.0, r.to.0, r.up.0);
        let d = [t[0] - f[0], t[1] - f[1], t[2] - f[2]];
        let dl = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if !(dl > 1e-12) {
            return Err("camera `from` and `to` must differ".into());
        }
        let ul = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
        let cross = [d[1] * u[2] - d[2] * u[1], d[2] * u[0] - d[0] * u[2], d[0] * u[1] - d[1] * u[0]];
        let cl = (cross[0] * cross[0] + cross[1] * cross[1] + cross[2] * cross[2]).sqrt();
        if !(cl > 1e-6 * dl * ul) {
            return Err("camera `up` must not be parallel to the viewing direction `to - from`".into());
        }
        Ok(CameraSpec { from: f, to: t, up: u, fov: r.fov.0 })
    }
}

/// The environment: uniform (`radiance`) or a gradient from `bottom` to `top` along `up`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, try_from = "RawEnv")]
pub enum EnvSpec {
    Uniform(Rgb),
    Gradient { top: Rgb, bottom: Rgb, up: [f64; 3] },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEnv {
    radiance: Option<Color>,
    top: Option<Color>,
    bottom: Option<Color>,
    up: Option<Direction>,
}

impl TryFrom<RawEnv> for EnvSpec {
    type Error = String;
    fn try_from(r: RawEnv) -> Result<Self, String> {
        match (r.radiance, r.top, r.bottom) {
            (Some(c), None, None) => {
                if r.up.is_some() {
                    return Err("`up` only applies to a gradient environment (`top` and `bottom`)".into());
                }
                Ok(EnvSpec::Uniform(c.0))
            }
            (None, Some(t), Some(b)) => Ok(EnvSpec::Gradient { top: t.0, bottom: b.0, up: r.up.unwrap_or(default_up()).0 }),
            _ => Err("environment needs either `radiance` (uniform) or both `top` and `bottom` (gradient)".into()),
        }
    }
}

/// A distant light: `direction` points from the scene toward the light; `irradiance` is the
/// irradiance on a surface facing it.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DirectionalSpec {
    pub direction: Direction,
    pub irradiance: Color,
}

/// A spherical area light emitting `radiance` from its surface.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphereLightSpec {
    pub center: Point,
    pub radius: Positive,
    pub radiance: Color,
}

fn default_albedo() -> Color {
    Color(Rgb::splat(0.5))
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SphereSpec {
    pub name: Option<String>,
    pub center: Point,
    pub radius: Positive,
    /// Lambertian albedo, each channel in [0, 1].
    #[serde(default = "default_albedo_a")]
    pub albedo: Albedo,
}

/// A Lambertian albedo: a colour with every channel ≤ 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Albedo(pub Rgb);

impl<'de> Deserialize<'de> for Albedo {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let c = Color::deserialize(d)?;
        if c.0.max_channel() <= 1.0 {
            Ok(Albedo(c.0))
        } else {
            Err(de::Error::custom(format!("an albedo must be in [0, 1], got {:?}", c.0.0)))
        }
    }
}

impl From<Color> for Albedo {
    fn from(c: Color) -> Self {
        Albedo(c.0)
    }
}

impl Default for Albedo {
    fn default() -> Self {
        default_albedo().into()
    }
}

/// A plane through `point` with `normal`; infinite unless `size` (full edge length of a square
/// centred on `point`) is given. Fur can only grow on a finite plane.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlaneSpec {
    pub name: Option<String>,
    pub point: Point,
    pub normal: Direction,
    pub size: Option<Positive>,
    #[serde(default = "default_albedo_a")]
    pub albedo: Albedo,
}

fn default_albedo_a() -> Albedo {
    Albedo::default()
}

/// A triangle mesh from a Wavefront OBJ file (`v` and `f` records; polygons are fanned), scaled
/// then translated. Relative paths are relative to the scene file.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeshSpec {
    pub name: Option<String>,
    pub obj: String,
    #[serde(default = "one")]
    pub scale: Positive,
    #[serde(default = "zero3")]
    pub translate: Point,
    #[serde(default = "default_albedo_a")]
    pub albedo: Albedo,
}

fn one() -> Positive {
    Positive(1.0)
}
fn zero3() -> Point {
    Point([0.0; 3])
}

/// Overrides of single fiber parameters on top of a preset (radians, per-radius coefficients).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FiberOverrides {
    pub kappa: Option<f64>,
    pub eta: Option<f64>,
    pub alpha: Option<f64>,
    pub beta_m: Option<f64>,
    pub beta_n: Option<f64>,
    pub sigma_ca: Option<Color>,
    pub sigma_ma: Option<f64>,
    pub sigma_ms: Option<f64>,
    pub g: Option<f64>,
    pub layers: Option<f64>,
}

/// A fur material: a preset plus overrides, validated by [`FiberParams::validate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FurMaterial(pub FiberParams);

fn fur_material(preset: &str, o: &FiberOverrides) -> Result<FiberParams, String> {
    let mut p = FiberParams::preset(preset).map_err(|e| e.to_string())?;
    if let Some(v) = o.kappa { p.kappa = v; }
    if let Some(v) = o.eta { p.eta = v; }
    if let Some(v) = o.alpha { p.alpha = v; }
    if let Some(v) = o.beta_m { p.beta_m = v; }
    if let Some(v) = o.beta_n { p.beta_n = v; }
    if let Some(v) = o.sigma_ca { p.sigma_ca = v.0; }
    if let Some(v) = o.sigma_ma { p.sigma_ma = v; }
    if let Some(v) = o.sigma_ms { p.sigma_ms = v; }
    if let Some(v) = o.g { p.g = v; }
    if let Some(v) = o.layers { p.layers = v; }
    p.validate().map_err(|e| e.to_string())?;
    Ok(p)
}

fn default_preset() -> String {
    "red-fox".into()
}

/// How many strands a `[[fur]]` asset grows: a number, or a density per cm² of the surface it
/// grows on (resolved when the scene is built and the surface's area is known).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StrandCount {
    Total(u32),
    PerCm2(f64),
}

impl StrandCount {
    /// The strand count on a surface of `area` m² (rounded; at least 1 for any positive area).
    pub fn on_area(self, area: f64) -> f64 {
        match self {
            StrandCount::Total(n) => n as f64,
            StrandCount::PerCm2(d) => (d * area * 1e4).round().max(1.0),
        }
    }
}

/// Clumping (`[fur.clump]`): strands gather around guide strands, one guide per `size` strands
/// on average; a strand's nearest guide is its clump. Each vertex at parameter t (0 at the root,
/// 1 at the tip) moves toward the guide's vertex at the same t by `attraction` · t^`exponent`
/// (Blender's child clumping, Yeti's tip attraction). Clumped strands copy their guide's shape
/// from their own root, scaled to their length; a `stray` fraction of them is not attracted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClumpSpec {
    pub size: u32,
    pub attraction: f64,
    pub exponent: f64,
    pub stray: f64,
}

/// The second population of a `[[fur]]` asset (`[fur.guard]`): guard hairs, longer and
/// thicker than the undercoat, with their own material. `fraction` of the asset's strands are
/// guard hairs; they root among the undercoat and, in a clumped asset, follow the same guides
/// with their own `attraction` (0 by default: guard hairs stand out of the clumps).
#[derive(Clone, Debug, PartialEq)]
pub struct GuardSpec {
    pub fraction: f64,
    pub length: f64,
    pub length_jitter: f64,
    pub radius: f64,
    pub attraction: f64,
    pub material: FiberParams,
}

/// Fur grown on a named surface (a sphere, a finite plane or a mesh).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, try_from = "RawFur")]
pub struct FurSpec {
    pub on: String,
    /// Strands of both populations together.
    pub count: StrandCount,
    pub segments: u32,
    pub length: f64,
    pub length_jitter: f64,
    /// Root radius in metres (from `radius` or `radius_um`).
    pub radius: f64,
    pub taper: f64,
    pub randomness: f64,
    pub curl_radius: f64,
    pub curl_turns: f64,
    pub wave_amplitude: f64,
    pub wave_frequency: f64,
    pub droop: f64,
    pub seed: u64,
    pub material: FiberParams,
    pub clump: Option<ClumpSpec>,
    pub guard: Option<GuardSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFur {
    on: String,
    count: Option<Count>,
    /// Strands per cm² of skin.
    density: Option<Positive>,
    #[serde(default = "default_segments")]
    segments: Count,
    length: Positive,
    #[serde(default = "zero")]
    length_jitter: Unit,
    radius: Option<Positive>,
    radius_um: Option<Positive>,
    #[serde(default = "default_taper")]
    taper: Unit,
    #[serde(default = "default_randomness")]
    randomness: Unit,
    #[serde(default = "zero_nn")]
    curl_radius: NonNeg,
    #[serde(default = "zero_nn")]
    curl_turns: NonNeg,
    #[serde(default = "zero_nn")]
    wave_amplitude: NonNeg,
    #[serde(default = "zero_nn")]
    wave_frequency: NonNeg,
    #[serde(default = "zero_f")]
    droop: Finite,
    #[serde(default = "default_seed")]
    seed: u64,
    #[serde(default = "default_preset")]
    preset: String,
    #[serde(default)]
    fiber: FiberOverrides,
    clump: Option<RawClump>,
    guard: Option<RawGuard>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawClump {
    size: Count,
    #[serde(default = "default_attraction")]
    attraction: Unit,
    #[serde(default = "one")]
    exponent: Positive,
    #[serde(default = "zero")]
    stray: Unit,
}

fn default_attraction() -> Unit {
    Unit(0.8)
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGuard {
    fraction: Unit,
    length: Positive,
    #[serde(default = "zero")]
    length_jitter: Unit,
    radius: Option<Positive>,
    radius_um: Option<Positive>,
    #[serde(default = "zero")]
    attraction: Unit,
    preset: Option<String>,
    #[serde(default)]
    fiber: FiberOverrides,
}

/// `radius` (metres) or `radius_um` (micrometres): exactly one. `what` prefixes the field names
/// (`` or `guard.`).
fn one_radius(radius: Option<Positive>, radius_um: Option<Positive>, what: &str) -> Result<f64, String> {
    match (radius, radius_um) {
        (Some(r), None) => Ok(r.0),
        (None, Some(u)) => Ok(u.0 * 1e-6),
        (Some(_), Some(_)) => Err(format!("give either `{what}radius` (metres) or `{what}radius_um` (micrometres), not both")),
        (None, None) => Err(format!("missing the fiber radius: give `{what}radius` (metres) or `{what}radius_um` (micrometres)")),
    }
}

fn default_segments() -> Count {
    Count(8)
}
fn zero() -> Unit {
    Unit(0.0)
}
fn zero_nn() -> NonNeg {
    NonNeg(0.0)
}
fn zero_f() -> Finite {
    Finite(0.0)
}
fn default_taper() -> Unit {
    Unit(0.3)
}
fn default_randomness() -> Unit {
    Unit(0.15)
}
fn default_seed() -> u64 {
    1
}

/// Most segments one strand may have.
pub const MAX_SEGMENTS: u32 = 1024;

impl TryFrom<RawFur> for FurSpec {
    type Error = String;
    fn try_from(r: RawFur) -> Result<Self, String> {
        if r.segments.0 > MAX_SEGMENTS {
            return Err(format!("`segments` must be at most {MAX_SEGMENTS}, got {}", r.segments.0));
        }
        if r.taper.0 <= 0.0 {
            return Err("`taper` (tip radius / root radius) must be > 0".into());
        }
        let count = match (r.count, r.density) {
            (Some(c), None) => StrandCount::Total(c.0),
            (None, Some(d)) => StrandCount::PerCm2(d.0),
            (Some(_), Some(_)) => return Err("give either `count` (strands) or `density` (strands per cm²), not both".into()),
            (None, None) => return Err("missing the strand count: give `count` (strands) or `density` (strands per cm²)".into()),
        };
        let radius = one_radius(r.radius, r.radius_um, "")?;
        if radius * 2.0 >= r.length.0 {
            return Err(format!("`radius` ({radius}) must be less than half the `length` ({})", r.length.0));
        }
        let material = fur_material(&r.preset, &r.fiber)?;
        let clump = r.clump.map(|c| ClumpSpec { size: c.size.0, attraction: c.attraction.0, exponent: c.exponent.0, stray: c.stray.0 });
        let guard = match r.guard {
            None => None,
            Some(g) => {
                let gr = one_radius(g.radius, g.radius_um, "guard.")?;
                if gr * 2.0 >= g.length.0 {
                    return Err(format!("`guard.radius` ({gr}) must be less than half the `guard.length` ({})", g.length.0));
                }
                let material = fur_material(g.preset.as_deref().unwrap_or(&r.preset), &g.fiber).map_err(|e| format!("guard: {e}"))?;
                Some(GuardSpec { fraction: g.fraction.0, length: g.length.0, length_jitter: g.length_jitter.0, radius: gr, attraction: g.attraction.0, material })
            }
        };
        Ok(FurSpec {
            on: r.on,
            count,
            segments: r.segments.0,
            length: r.length.0,
            length_jitter: r.length_jitter.0,
            radius,
            taper: r.taper.0,
            randomness: r.randomness.0,
            curl_radius: r.curl_radius.0,
            curl_turns: r.curl_turns.0,
            wave_amplitude: r.wave_amplitude.0,
            wave_frequency: r.wave_frequency.0,
            droop: r.droop.0,
            seed: r.seed,
            material,
            clump,
            guard,
        })
    }
}

/// A block of straight parallel fibers filling a box: `count` fibers of `radius` along `axis`,
/// with roots spread uniformly over the `width` × `height` cross-section centred on `center`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, try_from = "RawBlock")]
pub struct BlockSpec {
    pub center: [f64; 3],
    pub axis: [f64; 3],
    pub length: f64,
    pub width: f64,
    pub height: f64,
    pub count: u32,
    pub radius: f64,
    pub segments: u32,
    pub seed: u64,
    pub material: FiberParams,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBlock {
    center: Point,
    axis: Direction,
    length: Positive,
    width: Positive,
    height: Positive,
    count: Count,
    radius: Positive,
    #[serde(default = "one_count")]
    segments: Count,
    #[serde(default = "default_seed")]
    seed: u64,
    #[serde(default = "default_preset")]
    preset: String,
    #[serde(default)]
    fiber: FiberOverrides,
}

fn one_count() -> Count {
    Count(1)
}

impl TryFrom<RawBlock> for BlockSpec {
    type Error = String;
    fn try_from(r: RawBlock) -> Result<Self, String> {
        if r.segments.0 > MAX_SEGMENTS {
            return Err(format!("`segments` must be at most {MAX_SEGMENTS}, got {}", r.segments.0));
        }
        let material = fur_material(&r.preset, &r.fiber)?;
        Ok(BlockSpec {
            center: r.center.0,
            axis: r.axis.0,
            length: r.length.0,
            width: r.width.0,
            height: r.height.0,
            count: r.count.0,
            radius: r.radius.0,
            segments: r.segments.0,
            seed: r.seed,
            material,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[camera]
from = [0, 1, 4]
to = [0, 0, 0]
fov = 30

[environment]
radiance = 1.0

[[sphere]]
name = "ball"
center = [0, 0, 0]
radius = 1

[[fur]]
on = "ball"
count = 100
length = 0.5
radius = 0.01
"#;

    fn err(src: &str) -> String {
        parse(src, "scene.toml").unwrap_err().to_string()
    }

    #[test]
    fn good_scene_parses() {
        let s = parse(GOOD, "scene.toml").unwrap();
        assert_eq!(s.fur[0].count, StrandCount::Total(100));
        assert_eq!(s.fur[0].segments, 8);
        assert_eq!(s.fur[0].material, FiberParams::preset("red-fox").unwrap());
    }

    #[test]
    fn syntax_error_names_the_line() {
        let src = GOOD.replace("fov = 30", "fov = = 30");
        let e = err(&src);
        assert!(e.starts_with("scene.toml:5:7: "), "{e}");
    }

    #[test]
    fn type_error_names_field_and_line() {
        let src = GOOD.replace("fov = 30", "fov = \"wide\"");
        assert_eq!(err(&src), "scene.toml:5:7: field `camera.fov`: invalid type: string \"wide\", expected f64");
    }

    #[test]
    fn impossible_values_name_field_and_line() {
        let src = GOOD.replace("length = 0.5", "length = -0.5");
        assert_eq!(err(&src), "scene.toml:18:10: field `fur[0].length`: must be a finite number > 0, got -0.5");
        let src = GOOD.replace("radius = 1\n", "radius = 0\n");
        assert_eq!(err(&src), "scene.toml:13:10: field `sphere[0].radius`: must be a finite number > 0, got 0");
        let src = GOOD.replace("fov = 30", "fov = 180");
        assert_eq!(err(&src), "scene.toml:5:7: field `camera.fov`: must be in (0, 180) degrees, got 180");
        let src = GOOD.replace("count = 100", "count = -3");
        assert_eq!(err(&src), "scene.toml:17:9: field `fur[0].count`: must be an integer in [1, 2147483648], got -3");
        let src = GOOD.replace("radiance = 1.0", "radiance = [1, -1, 1]");
        assert_eq!(err(&src), "scene.toml:8:12: field `environment.radiance`: colour values must be finite and >= 0, got -1");
    }

    #[test]
    fn unknown_and_missing_fields() {
        let src = GOOD.replace("fov = 30", "fov = 30\nzoom = 2");
        let e = err(&src);
        assert!(e.starts_with("scene.toml:6:1: field `camera.zoom`: unknown field `zoom`"), "{e}");
        let src = GOOD.replace("fov = 30", "");
        let e = err(&src);
        assert!(e.starts_with("scene.toml:2:1: field `camera`: missing field `fov`"), "{e}");
    }

    #[test]
    fn fiber_parameter_errors_name_the_parameter() {
        let src = format!("{GOOD}[fur.fiber]\neta = 0.5\n");
        let e = err(&src);
        assert!(
            e.contains("field `fur[0]`: fiber parameter `eta` = 0.5 is outside its valid range"),
            "{e}"
        );
        let src = GOOD.replace("radius = 0.01", "radius = 0.01\npreset = \"wolf\"");
        let e = err(&src);
        assert!(e.contains("field `fur[0]`: unknown fiber preset `wolf`"), "{e}");
    }

    #[test]
    fn cross_field_checks() {
        let src = GOOD.replace("to = [0, 0, 0]", "to = [0, 1, 4]");
        let e = err(&src);
        assert!(e.contains("field `camera`: camera `from` and `to` must differ"), "{e}");
        let src = GOOD.replace("radiance = 1.0", "top = 1.0");
        let e = err(&src);
        assert!(e.contains("field `environment`: environment needs either"), "{e}");
    }
}
