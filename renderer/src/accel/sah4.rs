//! Our own BVH: a binned-SAH binary build (parallel, rayon) collapsed into a 4-wide hierarchy
//! that the renderer traverses for closest-hit and any-hit queries.
//!
//! The binary nodes (32 bytes, depth first, leaves of at most [`MAX_LEAF`] references) exist only
//! as the build's intermediate: [`Bvh4::from_binary`] consumes them. The build partitions a
//! reference array in place; above [`PAR_THRESHOLD`] references the two halves are built on
//! separate rayon tasks into their own node vectors, which the parent concatenates.
//! Invariant: boxes are padded by a relative epsilon, so the f32 traversal never culls a
//! primitive that the f64 intersection would hit.

use crate::geometry::Ray;

/// Largest leaf the builder makes.
pub const MAX_LEAF: usize = 8;
/// Subtrees larger than this are built in parallel.
pub const PAR_THRESHOLD: usize = 16 * 1024;
const BINS: usize = 16;
/// SAH cost of one traversal step relative to one primitive test.
const TRAVERSAL_COST: f32 = 1.0;

/// One node. `b & COUNT_MASK` is the leaf's primitive count (0 for an interior node, whose split
/// axis is `b >> 30`); `a` is the first reference of a leaf or the right child of an interior node.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(32))]
pub struct Node {
    pub min: [f32; 3],
    pub a: u32,
    pub max: [f32; 3],
    pub b: u32,
}

const COUNT_MASK: u32 = 0x3FFF_FFFF;

/// A primitive reference during the build: its bounds and id.
#[derive(Clone, Copy, Debug)]
pub struct BuildRef {
    pub min: [f32; 3],
    pub max: [f32; 3],
    pub id: u32,
}

impl BuildRef {
    fn centroid(&self, k: usize) -> f32 {
        0.5 * (self.min[k] + self.max[k])
    }
}

#[derive(Clone, Copy, Debug)]
struct Aabb {
    min: [f32; 3],
    max: [f32; 3],
}

impl Aabb {
    const EMPTY: Aabb = Aabb { min: [f32::INFINITY; 3], max: [f32::NEG_INFINITY; 3] };
    fn grow(&mut self, lo: &[f32; 3], hi: &[f32; 3]) {
        for k in 0..3 {
            self.min[k] = self.min[k].min(lo[k]);
            self.max[k] = self.max[k].max(hi[k]);
        }
    }
    fn grow_point(&mut self, p: [f32; 3]) {
        self.grow(&p, &p);
    }
    fn union(mut self, o: &Aabb) -> Aabb {
        self.grow(&o.min, &o.max);
        self
    }
    fn half_area(&self) -> f32 {
        let d = [self.max[0] - self.min[0], self.max[1] - self.min[1], self.max[2] - self.min[2]];
        if d[0] < 0.0 {
            return 0.0;
        }
        d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
    }
}

/// The hierarchy: nodes plus the primitive ids in leaf order.
#[derive(Debug, Default)]
pub struct Bvh {
    pub nodes: Vec<Node>,
    pub prims: Vec<u32>,
}

impl Bvh {
    /// Builds over `refs` (consumed), in parallel on the current rayon pool.
    pub fn build(mut refs: Vec<BuildRef>) -> Bvh {
        if refs.is_empty() {
            return Bvh::default();
        }
        // Pad boxes by a relative epsilon so f32 traversal never culls a primitive that the f64
        // intersection would hit.
        for r in refs.iter_mut() {
            for k in 0..3 {
                let pad = 1e-6 * (1.0 + r.min[k].abs().max(r.max[k].abs()));
                r.min[k] -= pad;
                r.max[k] += pad;
            }
        }
        let nodes = build_par(&mut refs, 0, 0);
        let prims = refs.iter().map(|r| r.id).collect();
        Bvh { nodes, prims }
    }

    /// Heap bytes of the hierarchy.
    pub fn bytes(&self) -> usize {
        self.nodes.len() * std::mem::size_of::<Node>() + self.prims.len() * 4
    }

    pub fn depth(&self) -> usize {
        fn rec(n: &[Node], i: usize) -> usize {
            let node = &n[i];
            if node.b & COUNT_MASK != 0 { 1 } else { 1 + rec(n, i + 1).max(rec(n, node.a as usize)) }
        }
        if self.nodes.is_empty() { 0 } else { rec(&self.nodes, 0) }
    }
}

struct TravRay {
    o: [f32; 3],
    inv: [f32; 3],
    neg: [bool; 3],
}

impl TravRay {
    fn new(ray: &Ray) -> Self {
        let d = [ray.d.x as f32, ray.d.y as f32, ray.d.z as f32];
        let mut inv = [0f32; 3];
        for k in 0..3 {
            // A zero component would give 0·∞ = NaN on a slab through the origin.
            let dk = if d[k].abs() < 1e-20 { 1e-20f32.copysign(d[k]) } else { d[k] };
            inv[k] = 1.0 / dk;
        }
        TravRay {
            o: [ray.o.x as f32, ray.o.y as f32, ray.o.z as f32],
            inv,
            neg: [inv[0] < 0.0, inv[1] < 0.0, inv[2] < 0.0],
        }
    }
}

fn bounds_of(refs: &[BuildRef]) -> (Aabb, Aabb) {
    let mut b = Aabb::EMPTY;
    let mut c = Aabb::EMPTY;
    for r in refs {
        b.grow(&r.min, &r.max);
        c.grow_point([r.centroid(0), r.centroid(1), r.centroid(2)]);
    }
    (b, c)
}

fn bounds_par(refs: &[BuildRef]) -> (Aabb, Aabb) {
    if refs.len() < PAR_THRESHOLD {
        return bounds_of(refs);
    }
    let (l, r) = refs.split_at(refs.len() / 2);
    let ((bl, cl), (br, cr)) = rayon::join(|| bounds_par(l), || bounds_par(r));
    (bl.union(&br), cl.union(&cr))
}

/// Chooses a split: `Some((axis, bin boundary position))` or `None` for a leaf.
fn find_split(refs: &[BuildRef], bounds: &Aabb, cbounds: &Aabb) -> Option<(usize, usize, f32, f32)> {
    let n = refs.len();
    let mut best: Option<(usize, usize, f32, f32)> = None; // axis, split bin, cost, scale
    let mut best_cost = f32::INFINITY;
    for axis in 0..3 {
        let lo = cbounds.min[axis];
        let ext = cbounds.max[axis] - lo;
        if !(ext > 0.0) {
            continue;
        }
        let scale = BINS as f32 / ext;
        let mut counts = [0usize; BINS];
        let mut boxes = [Aabb::EMPTY; BINS];
        for r in refs {
            let b = (((r.centroid(axis) - lo) * scale) as usize).min(BINS - 1);
            counts[b] += 1;
            boxes[b].grow(&r.min, &r.max);
        }
        // Sweep from the right, then from the left.
        let mut right_area = [0f32; BINS];
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0;
        let mut right_count = [0usize; BINS];
        for i in (1..BINS).rev() {
            acc = acc.union(&boxes[i]);
            cnt += counts[i];
            right_area[i] = acc.half_area();
            right_count[i] = cnt;
        }
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0;
        for i in 1..BINS {
            acc = acc.union(&boxes[i - 1]);
            cnt += counts[i - 1];
            if cnt == 0 || right_count[i] == 0 {
                continue;
            }
            let cost = acc.half_area() * cnt as f32 + right_area[i] * right_count[i] as f32;
            if cost < best_cost {
                best_cost = cost;
                best = Some((axis, i, lo, scale));
            }
        }
    }
    let parent = bounds.half_area().max(1e-30);
    let leaf_cost = n as f32;
    let split_cost = TRAVERSAL_COST + best_cost / parent;
    match best {
        Some(b) if n > MAX_LEAF || split_cost < leaf_cost => Some(b),
        _ if n > MAX_LEAF => None, // degenerate centroids: caller splits by count
        _ => None,
    }
}

fn make_node(bounds: &Aabb) -> Node {
    Node { min: bounds.min, max: bounds.max, a: 0, b: 0 }
}

/// Splits `refs` in place; returns the left size and the axis.
fn split(refs: &mut [BuildRef], bounds: &Aabb, cbounds: &Aabb) -> Option<(usize, usize)> {
    let n = refs.len();
    if n <= 1 {
        return None;
    }
    match find_split(refs, bounds, cbounds) {
        Some((axis, bin, lo, scale)) => {
            let mut i = 0;
            let mut j = n;
            while i < j {
                let b = (((refs[i].centroid(axis) - lo) * scale) as usize).min(BINS - 1);
                if b < bin {
                    i += 1;
                } else {
                    j -= 1;
                    refs.swap(i, j);
                }
            }
            if i == 0 || i == n {
                Some((n / 2, axis))
            } else {
                Some((i, axis))
            }
        }
        None if n > MAX_LEAF => Some((n / 2, 0)),
        None => None,
    }
}

/// Past this depth the builder splits by count, which bounds the depth by `MAX_SAH_DEPTH` +
/// log2(n) ≤ 80 (the traversal stacks are sized for that).
const MAX_SAH_DEPTH: usize = 48;

fn split_at_depth(refs: &mut [BuildRef], bounds: &Aabb, cbounds: &Aabb, depth: usize) -> Option<(usize, usize)> {
    if depth >= MAX_SAH_DEPTH {
        return if refs.len() > 1 { Some((refs.len() / 2, 0)) } else { None };
    }
    split(refs, bounds, cbounds)
}

fn build_seq(refs: &mut [BuildRef], base: usize, nodes: &mut Vec<Node>, bounds: Aabb, cbounds: Aabb, depth: usize) {
    let me = nodes.len();
    nodes.push(make_node(&bounds));
    match split_at_depth(refs, &bounds, &cbounds, depth) {
        None => {
            nodes[me].a = base as u32;
            nodes[me].b = refs.len() as u32;
        }
        Some((mid, axis)) => {
            let (l, r) = refs.split_at_mut(mid);
            let (bl, cl) = bounds_of(l);
            build_seq(l, base, nodes, bl, cl, depth + 1);
            nodes[me].a = nodes.len() as u32;
            nodes[me].b = (axis as u32) << 30;
            let (br, cr) = bounds_of(r);
            build_seq(r, base + mid, nodes, br, cr, depth + 1);
        }
    }
}

/// Builds the subtree over `refs` (which start at `base` in the global reference array) and
/// returns its nodes with indices relative to the returned vector.
fn build_par(refs: &mut [BuildRef], base: usize, depth: usize) -> Vec<Node> {
    let (bounds, cbounds) = bounds_par(refs);
    if refs.len() < PAR_THRESHOLD {
        let mut nodes = Vec::with_capacity(refs.len() / 2 + 1);
        build_seq(refs, base, &mut nodes, bounds, cbounds, depth);
        return nodes;
    }
    let mut root = make_node(&bounds);
    match split_at_depth(refs, &bounds, &cbounds, depth) {
        None => {
            root.a = base as u32;
            root.b = refs.len() as u32;
            vec![root]
        }
        Some((mid, axis)) => {
            let (l, r) = refs.split_at_mut(mid);
            let (left, right) = rayon::join(|| build_par(l, base, depth + 1), || build_par(r, base + mid, depth + 1));
            let mut nodes = Vec::with_capacity(1 + left.len() + right.len());
            root.a = (1 + left.len()) as u32;
            root.b = (axis as u32) << 30;
            nodes.push(root);
            append_shifted(&mut nodes, &left, 1);
            append_shifted(&mut nodes, &right, 1 + left.len() as u32);
            nodes
        }
    }
}

fn append_shifted(dst: &mut Vec<Node>, src: &[Node], shift: u32) {
    dst.extend(src.iter().map(|n| {
        let mut n = *n;
        if n.b & COUNT_MASK == 0 {
            n.a += shift;
        }
        n
    }));
}

#[cfg(test)]
mod tests {
    use super::*;
    use bcsdf::sampling::Rng;
    use bcsdf::Vec3;
    use crate::geometry::Sphere;

    /// The closest sphere hit by `ray` and its distance (∞ if none), by testing every sphere:
    /// the reference for both BVHs.
    pub(super) fn brute_closest(spheres: &[Sphere], ray: &Ray) -> (Option<u32>, f64) {
        let mut bt = f64::INFINITY;
        let mut bp = None;
        for (i, s) in spheres.iter().enumerate() {
            if let Some(t) = s.intersect(ray, 0.0, bt) {
                bt = t;
                bp = Some(i as u32);
            }
        }
        (bp, bt)
    }

    #[test]
    fn binary_build_covers_every_reference_once() {
        let mut rng = Rng::new(3);
        let spheres: Vec<Sphere> = (0..40_000)
            .map(|_| Sphere {
                center: Vec3::new(rng.uniform() * 10.0, rng.uniform() * 10.0, rng.uniform() * 10.0),
                radius: 0.01 + 0.05 * rng.uniform(),
            })
            .collect();
        let refs = spheres
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let (min, max) = s.bounds();
                BuildRef { min, max, id: i as u32 }
            })
            .collect();
        let bvh = Bvh::build(refs);
        assert!(bvh.depth() < 64);
        let mut seen = bvh.prims.clone();
        seen.sort_unstable();
        assert!(seen.iter().enumerate().all(|(i, &p)| i as u32 == p));
    }
}

/// A 4-wide BVH collapsed from the binary one: each node holds the boxes of up to four children
/// in structure-of-arrays form (128 bytes, two cache lines), so one node fetch tests four boxes.
/// Collapsing repeatedly opens the child with the largest surface area (as in Embree's BVH4).
#[derive(Debug, Default)]
pub struct Bvh4 {
    pub nodes: Vec<Node4>,
    /// Primitive ids in leaf order (the binary BVH's array, unchanged).
    pub prims: Vec<u32>,
}

/// `meta[i]`: 0 for an empty slot, `INTERIOR | node` for an inner child, else the leaf's count
/// (with `child[i]` its first reference).
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
pub struct Node4 {
    pub lo: [[f32; 4]; 3],
    pub hi: [[f32; 4]; 3],
    pub child: [u32; 4],
    pub meta: [u32; 4],
}

const INTERIOR: u32 = 0x8000_0000;

impl Node4 {
    const EMPTY: Node4 = Node4 { lo: [[f32::INFINITY; 4]; 3], hi: [[f32::NEG_INFINITY; 4]; 3], child: [0; 4], meta: [0; 4] };
}

fn node_half_area(n: &Node) -> f32 {
    Aabb { min: n.min, max: n.max }.half_area()
}

impl Bvh4 {
    pub fn from_binary(b: Bvh) -> Bvh4 {
        let mut nodes = Vec::with_capacity(b.nodes.len() / 3 + 1);
        if !b.nodes.is_empty() {
            collapse(&b.nodes, 0, &mut nodes);
        }
        Bvh4 { nodes, prims: b.prims }
    }

    pub fn bytes(&self) -> usize {
        self.nodes.len() * std::mem::size_of::<Node4>() + self.prims.len() * 4
    }

    pub fn depth(&self) -> usize {
        fn rec(n: &[Node4], i: usize) -> usize {
            1 + (0..4).filter(|&k| n[i].meta[k] & INTERIOR != 0).map(|k| rec(n, n[i].child[k] as usize)).max().unwrap_or(0)
        }
        if self.nodes.is_empty() { 0 } else { rec(&self.nodes, 0) }
    }

    /// Entry distances of the four children (NaN-free; `f32::INFINITY` for a miss).
    #[inline(always)]
    fn test4(tr: &TravRay, n: &Node4, tmax: f32) -> [f32; 4] {
        let mut t0 = [0f32; 4];
        let mut t1 = [tmax; 4];
        for k in 0..3 {
            let (near, far) = if tr.neg[k] { (&n.hi[k], &n.lo[k]) } else { (&n.lo[k], &n.hi[k]) };
            for i in 0..4 {
                let a = (near[i] - tr.o[k]) * tr.inv[k];
                let b = (far[i] - tr.o[k]) * tr.inv[k];
                t0[i] = t0[i].max(a);
                t1[i] = t1[i].min(b);
            }
        }
        let mut out = [f32::INFINITY; 4];
        for i in 0..4 {
            if t0[i] <= t1[i] * (1.0 + 4.0 * f32::EPSILON) {
                out[i] = t0[i];
            }
        }
        out
    }

    /// Closest hit: `hit(prim, tmax)` tests one primitive and returns its distance if it is
    /// nearer than `tmax`; the traversal shrinks `tmax` accordingly. Returns the winning primitive
    /// and how many nodes were visited and primitives tested (what [`Self::closest`] runs).
    #[inline]
    pub fn closest_counted<F: FnMut(u32, f64) -> Option<f64>>(&self, ray: &Ray, tmax: &mut f64, mut hit: F) -> (Option<u32>, u64, u64) {
        let (mut nv, mut np) = (0u64, 0u64);
        if self.nodes.is_empty() {
            return (None, 0, 0);
        }
        let tr = TravRay::new(ray);
        let mut best = None;
        let mut stack = [(0u32, 0f32); 256];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let (idx, tnear) = stack[sp];
            if tnear > *tmax as f32 {
                continue;
            }
            nv += 1;
            let n = &self.nodes[idx as usize];
            let t = Self::test4(&tr, n, *tmax as f32);
            // Inner children sorted far to near, so the nearest is popped first.
            let mut inner = [(0u32, 0f32); 4];
            let mut ni = 0;
            for i in 0..4 {
                if t[i] == f32::INFINITY || n.meta[i] == 0 {
                    continue;
                }
                if n.meta[i] & INTERIOR != 0 {
                    inner[ni] = (n.child[i], t[i]);
                    ni += 1;
                } else {
                    let first = n.child[i] as usize;
                    for &p in &self.prims[first..first + n.meta[i] as usize] {
                        np += 1;
                        if let Some(th) = hit(p, *tmax) {
                            if th < *tmax {
                                *tmax = th;
                                best = Some(p);
                            }
                        }
                    }
                }
            }
            let inner = &mut inner[..ni];
            inner.sort_unstable_by(|a, b| b.1.total_cmp(&a.1));
            for &c in inner.iter() {
                stack[sp] = c;
                sp += 1;
            }
        }
        (best, nv, np)
    }

    #[inline]
    pub fn closest<F: FnMut(u32, f64) -> Option<f64>>(&self, ray: &Ray, tmax: &mut f64, hit: F) -> Option<u32> {
        self.closest_counted(ray, tmax, hit).0
    }

    /// Any hit before `tmax`.
    #[inline]
    pub fn any<F: FnMut(u32) -> bool>(&self, ray: &Ray, tmax: f64, mut hit: F) -> bool {
        if self.nodes.is_empty() {
            return false;
        }
        let tr = TravRay::new(ray);
        let tm = tmax as f32;
        let mut stack = [0u32; 256];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let n = &self.nodes[stack[sp] as usize];
            let t = Self::test4(&tr, n, tm);
            for i in 0..4 {
                if t[i] == f32::INFINITY || n.meta[i] == 0 {
                    continue;
                }
                if n.meta[i] & INTERIOR != 0 {
                    stack[sp] = n.child[i];
                    sp += 1;
                } else {
                    let first = n.child[i] as usize;
                    for &p in &self.prims[first..first + n.meta[i] as usize] {
                        if hit(p) {
                            return true;
                        }
                    }
                }
            }
        }
        false
    }
}

/// Appends the 4-wide node for binary node `root` (and its subtree) and returns its index.
fn collapse(bin: &[Node], root: u32, out: &mut Vec<Node4>) -> u32 {
    let me = out.len();
    out.push(Node4::EMPTY);
    let r = &bin[root as usize];
    let mut kids: Vec<u32> = Vec::with_capacity(4);
    if r.b & COUNT_MASK != 0 {
        kids.push(root); // a single leaf (tiny scenes)
    } else {
        kids.push(root + 1);
        kids.push(r.a);
        while kids.len() < 4 {
            let mut pick = None;
            let mut best = -1.0f32;
            for (j, &k) in kids.iter().enumerate() {
                let n = &bin[k as usize];
                if n.b & COUNT_MASK == 0 && node_half_area(n) > best {
                    best = node_half_area(n);
                    pick = Some(j);
                }
            }
            let Some(j) = pick else { break };
            let k = kids.swap_remove(j);
            kids.push(k + 1);
            kids.push(bin[k as usize].a);
        }
    }
    for (i, &k) in kids.iter().enumerate() {
        let n = bin[k as usize];
        let (child, meta) = if n.b & COUNT_MASK != 0 {
            (n.a, n.b & COUNT_MASK)
        } else {
            let c = collapse(bin, k, out);
            (c, INTERIOR)
        };
        let node = &mut out[me];
        for a in 0..3 {
            node.lo[a][i] = n.min[a];
            node.hi[a][i] = n.max[a];
        }
        node.child[i] = child;
        node.meta[i] = meta;
    }
    me as u32
}

#[cfg(test)]
mod tests4 {
    use super::tests::brute_closest;
    use super::*;
    use crate::geometry::Sphere;
    use bcsdf::sampling::Rng;
    use bcsdf::Vec3;

    #[test]
    fn bvh4_matches_brute_force() {
        for count in [1usize, 3, 9, 30_000] {
            let mut rng = Rng::new(count as u64);
            let spheres: Vec<Sphere> = (0..count)
                .map(|_| Sphere {
                    center: Vec3::new(rng.uniform() * 10.0, rng.uniform() * 10.0, rng.uniform() * 10.0),
                    radius: 0.02 + 0.3 * rng.uniform() / (count as f64).cbrt(),
                })
                .collect();
            let refs = spheres.iter().enumerate().map(|(i, s)| {
                let (min, max) = s.bounds();
                BuildRef { min, max, id: i as u32 }
            }).collect();
            let bvh = Bvh4::from_binary(Bvh::build(refs));
            assert!(bvh.depth() < 40);
            let mut hits = 0;
            for _ in 0..400 {
                let o = Vec3::new(rng.uniform() * 10.0, rng.uniform() * 10.0, -1.0);
                let d = Vec3::new(rng.uniform() - 0.5, rng.uniform() - 0.5, 1.0).normalized();
                let ray = Ray::new(o, d);
                let mut tmax = f64::INFINITY;
                let got = bvh.closest(&ray, &mut tmax, |p, tm| spheres[p as usize].intersect(&ray, 0.0, tm));
                let (bp, bt) = brute_closest(&spheres, &ray);
                assert_eq!(got, bp);
                hits += bp.is_some() as usize;
                let any = bvh.any(&ray, f64::INFINITY, |p| spheres[p as usize].intersect(&ray, 0.0, 1e30).is_some());
                assert_eq!(any, bp.is_some());
                if bp.is_some() {
                    // Nothing is hit before the closest hit.
                    assert!(!bvh.any(&ray, bt * 0.999, |p| spheres[p as usize].intersect(&ray, 0.0, bt * 0.999).is_some()));
                }
            }
            assert!(count < 30_000 || hits > 50, "{hits}");
        }
    }
}
