//! Wavefront OBJ meshes: the `v` and `f` records, triangulated as fans.

use crate::geometry::Triangle;
use bcsdf::Vec3;

/// Parses the `v` and `f` records of a Wavefront OBJ file.
pub fn load_obj(text: &str, scale: f64, translate: Vec3) -> Result<Vec<Triangle>, String> {
    let mut verts: Vec<Vec3> = Vec::new();
    let mut tris = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f64> = it.take(3).map(|s| s.parse::<f64>()).collect::<Result<_, _>>().map_err(|e| format!("line {}: bad vertex: {e}", ln + 1))?;
                if c.len() != 3 || c.iter().any(|x| !x.is_finite()) {
                    return Err(format!("line {}: a vertex needs three finite coordinates", ln + 1));
                }
                verts.push(Vec3::new(c[0], c[1], c[2]) * scale + translate);
            }
            Some("f") => {
                let mut idx = Vec::new();
                for tok in it {
                    let first = tok.split('/').next().unwrap_or("");
                    let i: i64 = first.parse().map_err(|_| format!("line {}: bad face index `{tok}`", ln + 1))?;
                    let n = verts.len() as i64;
                    let k = if i > 0 { i - 1 } else { n + i };
                    if i == 0 || k < 0 || k >= n {
                        return Err(format!("line {}: face index {i} out of range (1..={n})", ln + 1));
                    }
                    idx.push(k as usize);
                }
                if idx.len() < 3 {
                    return Err(format!("line {}: a face needs at least three vertices", ln + 1));
                }
                for j in 1..idx.len() - 1 {
                    let t = Triangle::new(verts[idx[0]], verts[idx[j]], verts[idx[j + 1]]);
                    if t.area() > 0.0 {
                        tris.push(t);
                    }
                }
            }
            _ => {}
        }
    }
    if tris.is_empty() {
        return Err("no triangles in the file".into());
    }
    Ok(tris)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn obj_parsing() {
        let obj = "# quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1/1/1 2/2/2 3 4\n";
        let tris = load_obj(obj, 2.0, Vec3::new(0.0, 0.0, 1.0)).unwrap();
        assert_eq!(tris.len(), 2);
        assert_eq!(tris[0].v[2], [2.0, 2.0, 1.0]);
        let e = load_obj("v 0 0 0\nf 1 2 3\n", 1.0, Vec3::ZERO).unwrap_err();
        assert_eq!(e, "line 2: face index 2 out of range (1..=1)");
        let tris = load_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n", 1.0, Vec3::ZERO).unwrap();
        assert_eq!(tris.len(), 1);
    }
}
