//! Intel Embree 3 as the scene's acceleration structure (`--bvh embree`, cargo feature `embree`).
//!
//! Fur segments become Embree's cone curves (`RTC_GEOMETRY_TYPE_CONE_LINEAR_CURVE`, one curve
//! per segment, both neighbour flags set: the side of a truncated cone without caps, which is
//! what [`Segment`] is). Triangles and spheres become one user geometry whose boxes are ours
//! and whose intersection callback calls our own test.
//!
//! The queries keep the callback contract of the Rust backends ([`Accel::closest`] and
//! [`Accel::any`]): the caller's closure tests a primitive in f64 and decides. Embree only finds
//! the candidates: its f32 curve test reports a root, an intersection filter hands the primitive
//! to the closure, and the filter narrows the ray to the closure's answer. So the skip rules, the
//! exact f64 distances and the shadow walk's root buffer all stay ours, and Embree's BVH and
//! curve test replace the box traversal. The filter can only shorten the ray to a distance at
//! or before the candidate it was handed, so a candidate beyond the best distance found so far
//! is accepted with the ray shortened to that distance: that is how the walk's buffer
//! (`scene::transmittance`) narrows the traversal. Where Embree's f32 roots and ours disagree
//! (a grazing ray, a distance within 1e-5 relative of another root) the result can differ from
//! the Rust backends; `embree_agrees_with_the_rust_backends` measures how often.
//!
//! [`Accel::closest`]: super::Accel::closest
//! [`Accel::any`]: super::Accel::any

use super::BuildRef;
use crate::geometry::{Ray, Segment};
use embree::sys;
use std::os::raw::{c_int, c_uint, c_void};
use std::sync::OnceLock;

/// Relative slack within which our root may lie beyond Embree's and still narrow the ray to
/// Embree's (f32 rounding of the same root).
const SAME_ROOT: f64 = 1e-5;

struct Device(sys::RTCDevice);
// SAFETY: an Embree device is thread-safe; it is created once and never released.
unsafe impl Send for Device {}
unsafe impl Sync for Device {}

/// The process's Embree device (one for every BVH: each device would start its own build
/// threads).
fn device() -> sys::RTCDevice {
    static DEVICE: OnceLock<Device> = OnceLock::new();
    DEVICE
        .get_or_init(|| {
            // SAFETY: a null config selects Embree's defaults.
            let d = unsafe { sys::rtcNewDevice(std::ptr::null()) };
            assert!(!d.is_null(), "Embree could not create a device (is libembree3 installed and is the CPU supported?)");
            Device(d)
        })
        .0
}

/// A committed Embree scene over a set of our primitive ids.
pub struct EmbreeBvh {
    scene: sys::RTCScene,
    /// Our id of each curve primitive, then of each user primitive (leaf order for
    /// [`super::Accel::prims_mut`]).
    ids: Vec<u32>,
    /// How many of `ids` are curves.
    curves: u32,
    /// The user primitives' boxes (read by Embree's build through the geometry's user data).
    boxes: Vec<sys::RTCBounds>,
}

impl std::fmt::Debug for EmbreeBvh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EmbreeBvh").field("curves", &self.curves).field("prims", &self.ids.len()).finish()
    }
}

// SAFETY: a committed Embree scene may be queried from any number of threads; nothing mutates
// it after `build`.
unsafe impl Send for EmbreeBvh {}
unsafe impl Sync for EmbreeBvh {}

impl Drop for EmbreeBvh {
    fn drop(&mut self) {
        // SAFETY: the scene was created by `build` and is released once.
        unsafe { sys::rtcReleaseScene(self.scene) }
    }
}

impl EmbreeBvh {
    /// Builds over `refs`: ids below `segments.len()` are fur segments (`segments[id]`), the
    /// others user primitives with the refs' boxes.
    pub fn build(refs: &[BuildRef], segments: &[Segment]) -> EmbreeBvh {
        let nseg = segments.len() as u32;
        let (mut curve_refs, user_refs): (Vec<&BuildRef>, Vec<&BuildRef>) = refs.iter().partition(|r| r.id < nseg);
        // Curves in Morton order of their centres: `prims_mut` reports this order, so the
        // segments are re-stored in it (`Strands::reorder_in_leaf_order`) and our test of a
        // candidate reads memory near the previous candidate's, as Embree's leaves are.
        let centres: Vec<bcsdf::Vec3> = curve_refs.iter().map(|r| (crate::geometry::v3(r.min) + crate::geometry::v3(r.max)) * 0.5).collect();
        curve_refs = crate::lod::group_by_root(&centres, 1).into_iter().map(|g| curve_refs[g[0] as usize]).collect();
        let dev = device();
        let mut boxes: Vec<sys::RTCBounds> = user_refs
            .iter()
            .map(|r| sys::RTCBounds { lower_x: r.min[0], lower_y: r.min[1], lower_z: r.min[2], align0: 0.0, upper_x: r.max[0], upper_y: r.max[1], upper_z: r.max[2], align1: 0.0 })
            .collect();
        // SAFETY: every buffer is sized to the counts given to Embree and filled before the
        // geometry is committed; geometries are released after they are attached (the scene
        // keeps its reference).
        let scene = unsafe {
            let scene = sys::rtcNewScene(dev);
            sys::rtcSetSceneBuildQuality(scene, sys::RTCBuildQuality::MEDIUM);
            if !curve_refs.is_empty() {
                let n = curve_refs.len();
                let g = sys::rtcNewGeometry(dev, sys::RTCGeometryType::CONE_LINEAR_CURVE);
                // A padding vertex at each end: the neighbour flags say every segment has
                // neighbours, so Embree may read the vertex before the first and after the last.
                let nv = 2 * n + 2;
                let v = sys::rtcSetNewGeometryBuffer(g, sys::RTCBufferType::VERTEX, 0, sys::RTCFormat::FLOAT4, 16, nv) as *mut [f32; 4];
                let idx = sys::rtcSetNewGeometryBuffer(g, sys::RTCBufferType::INDEX, 0, sys::RTCFormat::UINT, 4, n) as *mut u32;
                let flags = sys::rtcSetNewGeometryBuffer(g, sys::RTCBufferType::FLAGS, 0, sys::RTCFormat::UCHAR, 1, n) as *mut u8;
                assert!(!v.is_null() && !idx.is_null() && !flags.is_null(), "Embree could not allocate the buffers of {n} curves: {:?}", sys::rtcGetDeviceError(dev));
                let verts = std::slice::from_raw_parts_mut(v, nv);
                let both = (sys::RTCCurveFlags::NEIGHBOR_LEFT.0 | sys::RTCCurveFlags::NEIGHBOR_RIGHT.0) as u8;
                for (j, r) in curve_refs.iter().enumerate() {
                    let s = &segments[r.id as usize];
                    verts[1 + 2 * j] = [s.p0[0], s.p0[1], s.p0[2], s.r0];
                    verts[2 + 2 * j] = [s.p1[0], s.p1[1], s.p1[2], s.r1];
                    *idx.add(j) = (1 + 2 * j) as u32;
                    *flags.add(j) = both;
                }
                verts[0] = verts[1];
                verts[nv - 1] = verts[nv - 2];
                sys::rtcSetGeometryIntersectFilterFunction(g, Some(curve_filter));
                sys::rtcSetGeometryOccludedFilterFunction(g, Some(curve_filter));
                sys::rtcCommitGeometry(g);
                sys::rtcAttachGeometry(scene, g);
                sys::rtcReleaseGeometry(g);
            }
            if !boxes.is_empty() {
                let g = sys::rtcNewGeometry(dev, sys::RTCGeometryType::USER);
                sys::rtcSetGeometryUserPrimitiveCount(g, boxes.len() as c_uint);
                sys::rtcSetGeometryUserData(g, boxes.as_mut_ptr() as *mut c_void);
                sys::rtcSetGeometryBoundsFunction(g, Some(user_bounds), std::ptr::null_mut());
                sys::rtcSetGeometryIntersectFunction(g, Some(user_intersect));
                sys::rtcSetGeometryOccludedFunction(g, Some(user_occluded));
                sys::rtcCommitGeometry(g);
                sys::rtcAttachGeometry(scene, g);
                sys::rtcReleaseGeometry(g);
            }
            sys::rtcCommitScene(scene);
            let err = sys::rtcGetDeviceError(dev);
            assert!(err == sys::RTCError::NONE, "Embree failed to build the scene: {err:?}");
            scene
        };
        let ids = curve_refs.iter().chain(user_refs.iter()).map(|r| r.id).collect();
        EmbreeBvh { scene, ids, curves: curve_refs.len() as u32, boxes }
    }

    pub fn prims_mut(&mut self) -> &mut Vec<u32> {
        &mut self.ids
    }

    /// Heap bytes we hold (Embree's own nodes are not reported by its API).
    pub fn bytes(&self) -> usize {
        self.ids.len() * 4 + self.boxes.len() * std::mem::size_of::<sys::RTCBounds>()
    }

    /// Closest hit under the contract of [`super::Accel::closest`].
    pub fn closest<F: FnMut(u32, f64) -> Option<f64>>(&self, ray: &Ray, tmax: &mut f64, hit: F) -> Option<u32> {
        let mut visit = Closest { hit, best_t: *tmax, best: None, last: u32::MAX };
        let mut rh = sys::RTCRayHit { ray: rtc_ray(ray, *tmax), hit: no_hit() };
        let mut ctx = Context::new(self, &mut visit);
        // SAFETY: `ctx` starts with the intersect context Embree expects and outlives the call.
        unsafe { sys::rtcIntersect1(self.scene, &mut ctx.base, &mut rh) };
        *tmax = visit.best_t;
        visit.best
    }

    /// Any hit under the contract of [`super::Accel::any`].
    pub fn any<F: FnMut(u32) -> bool>(&self, ray: &Ray, tmax: f64, hit: F) -> bool {
        let mut visit = Any { hit, found: false, last: u32::MAX };
        let mut r = rtc_ray(ray, tmax);
        let mut ctx = Context::new(self, &mut visit);
        // SAFETY: as in `closest`.
        unsafe { sys::rtcOccluded1(self.scene, &mut ctx.base, &mut r) };
        visit.found
    }

    /// Embree's own closest hit on the same rays with no test of ours (its curve roots
    /// accepted as they come, from `tnear` on; user primitives ignored): the figure the wrapped
    /// queries are compared with in `renderer bench-bvh`. Returns the hit distance.
    pub fn closest_raw(&self, ray: &Ray, tnear: f32) -> Option<f32> {
        let mut rh = sys::RTCRayHit { ray: rtc_ray(ray, f64::INFINITY), hit: no_hit() };
        rh.ray.tnear = tnear;
        let mut raw = RawContext { base: sys::RTCIntersectContext { flags: sys::RTCIntersectContextFlags::INCOHERENT, filter: None, instID: [u32::MAX] }, raw: true };
        // SAFETY: `raw` starts with the intersect context Embree expects and marks it for the
        // callbacks.
        unsafe { sys::rtcIntersect1(self.scene, &mut raw.base, &mut rh) };
        (rh.hit.geomID != u32::MAX).then_some(rh.ray.tfar)
    }
}

fn rtc_ray(ray: &Ray, tmax: f64) -> sys::RTCRay {
    sys::RTCRay {
        org_x: ray.o.x as f32,
        org_y: ray.o.y as f32,
        org_z: ray.o.z as f32,
        tnear: 0.0,
        dir_x: ray.d.x as f32,
        dir_y: ray.d.y as f32,
        dir_z: ray.d.z as f32,
        time: 0.0,
        tfar: if tmax.is_finite() { tmax as f32 } else { f32::INFINITY },
        mask: u32::MAX,
        id: 0,
        flags: 0,
    }
}

fn no_hit() -> sys::RTCHit {
    sys::RTCHit { Ng_x: 0.0, Ng_y: 0.0, Ng_z: 0.0, u: 0.0, v: 0.0, primID: u32::MAX, geomID: u32::MAX, instID: [u32::MAX] }
}

/// What a query does with the candidates Embree finds.
trait Visit {
    /// A root of curve primitive `id` at Embree's distance `t`: the distance to shorten the ray
    /// to (at most `t`) to accept it, or `None` to reject it.
    fn curve(&mut self, id: u32, t: f32) -> Option<f32>;
    /// A user primitive whose box the ray meets before `tfar`: the new `tfar` if it hit.
    fn user(&mut self, id: u32, tfar: f32) -> Option<f32>;
}

struct Closest<F> {
    hit: F,
    best_t: f64,
    best: Option<u32>,
    /// The last curve handed to the closure: Embree offers a curve's second root after its
    /// first is rejected, and the closure has already judged the primitive.
    last: u32,
}

impl<F: FnMut(u32, f64) -> Option<f64>> Visit for Closest<F> {
    fn curve(&mut self, id: u32, t: f32) -> Option<f32> {
        let c = t as f64;
        if c > self.best_t {
            // Beyond what is already decided: shorten the ray to it (the filter may only
            // shorten to at most `t`, and best_t < c).
            return Some(self.best_t as f32);
        }
        if id == self.last {
            return None;
        }
        self.last = id;
        if let Some(tn) = (self.hit)(id, self.best_t) {
            if tn < self.best_t {
                self.best_t = tn;
                self.best = Some(id);
            }
        }
        if self.best_t <= c {
            Some(self.best_t as f32)
        } else if self.best_t <= c * (1.0 + SAME_ROOT) {
            Some(t)
        } else {
            None
        }
    }

    fn user(&mut self, id: u32, tfar: f32) -> Option<f32> {
        let tn = (self.hit)(id, self.best_t)?;
        if tn < self.best_t {
            self.best_t = tn;
            self.best = Some(id);
        }
        Some(tfar.min(self.best_t as f32))
    }
}

struct Any<F> {
    hit: F,
    found: bool,
    last: u32,
}

impl<F: FnMut(u32) -> bool> Visit for Any<F> {
    // Embree may go on offering the other curves of a leaf after one was accepted.
    fn curve(&mut self, id: u32, t: f32) -> Option<f32> {
        if self.found {
            return Some(t);
        }
        if id == self.last {
            return None;
        }
        self.last = id;
        self.found = (self.hit)(id);
        self.found.then_some(t)
    }

    fn user(&mut self, id: u32, _tfar: f32) -> Option<f32> {
        self.found = self.found || (self.hit)(id);
        self.found.then_some(f32::NEG_INFINITY)
    }
}

/// The intersect context handed to Embree, with what the callbacks need after it.
#[repr(C)]
struct Context<'a> {
    base: sys::RTCIntersectContext,
    raw: bool,
    ids: &'a [u32],
    curves: u32,
    visit: &'a mut dyn Visit,
}

/// The context of [`EmbreeBvh::closest_raw`]: the same prefix, no visitor.
#[repr(C)]
struct RawContext {
    base: sys::RTCIntersectContext,
    raw: bool,
}

impl<'a> Context<'a> {
    fn new(bvh: &'a EmbreeBvh, visit: &'a mut dyn Visit) -> Self {
        Context {
            base: sys::RTCIntersectContext { flags: sys::RTCIntersectContextFlags::INCOHERENT, filter: None, instID: [u32::MAX] },
            raw: false,
            ids: &bvh.ids,
            curves: bvh.curves,
            visit,
        }
    }
}

/// The context behind Embree's pointer, or `None` for a raw query.
///
/// # Safety
/// `ctx` must be the `base` of a live [`Context`] or [`RawContext`].
unsafe fn context<'a>(ctx: *mut sys::RTCIntersectContext) -> Option<&'a mut Context<'a>> {
    // SAFETY: both context types start with `base` then `raw` (repr(C)).
    unsafe {
        if (*(ctx as *const RawContext)).raw {
            return None;
        }
        Some(&mut *(ctx as *mut Context<'a>))
    }
}

unsafe extern "C" fn curve_filter(args: *const sys::RTCFilterFunctionNArguments) {
    // SAFETY: Embree passes N rays and hits in SoA layout (tfar at float 8N + i of the ray, the
    // primitive id at word 5N + i of the hit) and a context we created.
    unsafe {
        let a = &*args;
        let Some(ctx) = context(a.context) else { return };
        let n = a.N as usize;
        for i in 0..n {
            let valid = a.valid.add(i);
            if *valid == 0 {
                continue;
            }
            let tfar = (a.ray as *mut f32).add(8 * n + i);
            let prim = *(a.hit as *const u32).add(5 * n + i);
            let id = ctx.ids[prim as usize];
            match ctx.visit.curve(id, *tfar) {
                Some(t) => *tfar = t.min(*tfar),
                None => *valid = 0 as c_int,
            }
        }
    }
}

unsafe extern "C" fn user_bounds(args: *const sys::RTCBoundsFunctionArguments) {
    // SAFETY: the user data is the boxes vector, indexed by primitive.
    unsafe {
        let a = &*args;
        *a.bounds_o = *(a.geometryUserPtr as *const sys::RTCBounds).add(a.primID as usize);
    }
}

unsafe extern "C" fn user_intersect(args: *const sys::RTCIntersectFunctionNArguments) {
    // SAFETY: `rtcIntersect1` passes one ray-hit (N = 1, the plain RTCRayHit layout).
    unsafe {
        let a = &*args;
        if a.N != 1 || *a.valid == 0 {
            return;
        }
        let rh = &mut *(a.rayhit as *mut sys::RTCRayHit);
        let Some(ctx) = context(a.context) else { return };
        let id = ctx.ids[(ctx.curves + a.primID) as usize];
        if let Some(t) = ctx.visit.user(id, rh.ray.tfar) {
            rh.ray.tfar = t;
            rh.hit.primID = a.primID;
            rh.hit.geomID = a.geomID;
        }
    }
}

unsafe extern "C" fn user_occluded(args: *const sys::RTCOccludedFunctionNArguments) {
    // SAFETY: `rtcOccluded1` passes one ray (N = 1, the plain RTCRay layout).
    unsafe {
        let a = &*args;
        if a.N != 1 || *a.valid == 0 {
            return;
        }
        let r = &mut *(a.ray as *mut sys::RTCRay);
        let Some(ctx) = context(a.context) else { return };
        let id = ctx.ids[(ctx.curves + a.primID) as usize];
        if let Some(t) = ctx.visit.user(id, r.tfar) {
            r.tfar = t;
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::accel::BvhKind;
    use crate::geometry::Ray;
    use crate::lod::{ConeState, LodOptions, Method};
    use crate::scene::{Scene, Skip};
    use bcsdf::sampling::Rng;
    use bcsdf::Vec3;

    fn build(name: &str, kind: BvhKind, method: Method) -> Scene {
        let l = crate::load::load(name).unwrap();
        Scene::build_lod(&l.spec, &l.name, &l.base_dir, kind, LodOptions { method, ..LodOptions::default() }).unwrap()
    }

    /// Camera rays, and rays from inside the fur in random directions.
    fn rays(scene: &Scene, n: usize) -> Vec<Ray> {
        let mut rng = Rng::new(4);
        let (lo, hi) = (Vec3::new(-0.06, 0.0, -0.06), Vec3::new(0.06, 0.12, 0.06));
        (0..n)
            .map(|i| {
                if i % 2 == 0 {
                    scene.camera().ray(rng.uniform(), rng.uniform(), 1.0)
                } else {
                    let o = Vec3::new(lo.x + (hi.x - lo.x) * rng.uniform(), lo.y + (hi.y - lo.y) * rng.uniform(), lo.z + (hi.z - lo.z) * rng.uniform());
                    Ray::new(o, bcsdf::sampling::uniform_sphere(rng.uniform(), rng.uniform()))
                }
            })
            .collect()
    }

    /// Embree's candidates decided by our f64 tests give the Rust backends' closest hits, any
    /// hits and shadow-walk estimates, but for rays where an f32 root and an f64 root fall on
    /// different sides of a silhouette or of another root (measured: see the asserts).
    #[test]
    fn embree_agrees_with_the_rust_backends() {
        for (name, method) in [("furball", Method::Reference), ("furball-dense", Method::Aggregated), ("critters", Method::Lod)] {
            let a = build(name, BvhKind::Obvhs, method);
            let e = build(name, BvhKind::Embree, method);
            assert_eq!(e.bvh().kind(), BvhKind::Embree);
            let rays = rays(&a, 4000);
            let (mut hits, mut closest_diff, mut any_diff, mut walk_diff) = (0, 0, 0, 0);
            for (i, ray) in rays.iter().enumerate() {
                let ha = a.intersect(ray, &Skip::NONE);
                let he = e.intersect(ray, &Skip::NONE);
                hits += ha.is_some() as usize;
                let same = match (ha, he) {
                    // Segment ids differ (each backend stores segments in its own leaf order).
                    (Some(x), Some(y)) => x.kind == y.kind && x.t == y.t,
                    (None, None) => true,
                    _ => false,
                };
                closest_diff += !same as usize;
                if !same && closest_diff < 6 {
                    eprintln!("ray {i}: {:?} vs {:?}", ha.map(|h| (h.kind, h.t)), he.map(|h| (h.kind, h.t)));
                }
                let (skip, tmax) = match ha {
                    Some(h) => (a.fiber_skip(&h), f64::INFINITY),
                    None => (Skip::NONE, 1.0),
                };
                // From the hit onwards: secondary and shadow rays leave a fiber under its skip.
                let next = ha.map_or(*ray, |h| Ray::new(h.p, bcsdf::sampling::uniform_sphere((i as f64 * 0.618) % 1.0, (i as f64 * 0.414) % 1.0)));
                let (oa, oe) = (a.occluded(&next, tmax, &skip), e.occluded(&next, tmax, &skip));
                any_diff += (oa != oe) as usize;
                if oa != oe && any_diff < 6 {
                    eprintln!("any {i}: rust {oa} embree {oe}; rust closest {:?}, embree {:?}", a.intersect(&next, &skip).map(|h| (h.kind, h.t)), e.intersect(&next, &skip).map(|h| (h.kind, h.t)));
                }
                let (mut ra, mut re) = (Rng::for_stream(9, i as u64), Rng::for_stream(9, i as u64));
                let ta = a.transmittance_walk(&next, 10.0, &skip, ConeState::default(), &mut ra);
                let te = e.transmittance_walk(&next, 10.0, &skip, ConeState::default(), &mut re);
                walk_diff += (ta != te) as usize;
            }
            let n = rays.len();
            eprintln!("{name}: {hits} hits of {n}; differ: closest {closest_diff}, any {any_diff}, walk {walk_diff}");
            assert!(hits > n / 4, "{name}: {hits} hits");
            assert!(closest_diff * 500 <= n, "{name}: closest hits differ on {closest_diff} of {n} rays");
            assert!(any_diff * 500 <= n, "{name}: any hits differ on {any_diff} of {n} rays");
            assert!(walk_diff * 200 <= n, "{name}: shadow walks differ on {walk_diff} of {n} rays");
        }
    }

    /// Whole renders through either backend: the same image but for the few paths on which a
    /// query's decision differs.
    #[test]
    fn embree_renders_the_image_of_the_rust_backend() {
        let s = crate::Settings { width: 24, height: 24, spp: 4, seed: 3, ..crate::Settings::default() };
        let stop = std::sync::atomic::AtomicBool::new(false);
        for (name, method) in [("furball", Method::Reference), ("furball-dense", Method::Aggregated)] {
            let a = crate::render(&build(name, BvhKind::Obvhs, method), &s, &stop, &|| {});
            let e = crate::render(&build(name, BvhKind::Embree, method), &s, &stop, &|| {});
            let same = a.pixels.iter().zip(&e.pixels).filter(|(x, y)| x == y).count();
            let mean = |im: &crate::Image| im.pixels.iter().map(|p| p.mean()).sum::<f64>() / im.pixels.len() as f64;
            let (ma, me) = (mean(&a), mean(&e));
            eprintln!("{name}: {same} of {} pixels identical, means {ma} / {me}", a.pixels.len());
            assert!(same * 100 >= a.pixels.len() * 95, "{name}: only {same} pixels identical");
            assert!((ma - me).abs() <= 0.01 * ma, "{name}: means {ma} / {me}");
        }
    }
}
