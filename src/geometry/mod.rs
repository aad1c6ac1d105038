//! Per-element quantities computed from edge lengths alone ("intrinsic" formulas).
//!
//! Conventions: a face `f = [i, j, k]` has corner `c ∈ {0, 1, 2}` at vertex `f[c]`;
//! the edge *opposite* corner `c` joins the two other corners and has length `l[c]`.
//! So `l[0] = |v_j − v_k|`, `l[1] = |v_k − v_i|`, `l[2] = |v_i − v_j|`.

pub mod sampling;

/// Edge lengths of every face: |F| entries, entry `c` is the length of the edge opposite
/// corner `c` (see the module docs).
pub fn face_edge_lengths(vertices: &[[f64; 3]], faces: &[[u32; 3]]) -> Vec<[f64; 3]> {
    faces
        .iter()
        .map(|f| {
            let p = f.map(|i| vertices[i as usize]);
            [dist(p[1], p[2]), dist(p[2], p[0]), dist(p[0], p[1])]
        })
        .collect()
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// Area of a triangle from its three edge lengths, by Kahan's numerically stable form of
/// Heron's formula. Lengths that violate the triangle inequality give 0 (never NaN).
pub fn triangle_area(l: [f64; 3]) -> f64 {
    let mut s = l;
    s.sort_by(|x, y| y.total_cmp(x));
    let [a, b, c] = s;
    let p = (a + (b + c)) * (c - (a - b)) * (c + (a - b)) * (a + (b - c));
    if p > 0.0 { 0.25 * p.sqrt() } else { 0.0 }
}

/// Cotangents of the three corner angles from edge lengths and the face area:
/// `cot θ_c = (l_a² + l_b² − l_c²) / (4 A)` where `a, b` are the two other corners.
/// The caller guarantees `area > 0`.
pub fn corner_cotangents(l: [f64; 3], area: f64) -> [f64; 3] {
    let sq = l.map(|x| x * x);
    let inv = 0.25 / area;
    [(sq[1] + sq[2] - sq[0]) * inv, (sq[2] + sq[0] - sq[1]) * inv, (sq[0] + sq[1] - sq[2]) * inv]
}

/// Intrinsic mollification (Sharp & Crane 2020): the smallest `ε ≥ 0` such that after adding
/// `ε` to every edge length each face satisfies `l_a + l_b − l_c ≥ δ` for every corner, with
/// `δ = mollify_rel · mean edge length`. Returns `ε` (0 when the mesh already satisfies it).
pub fn mollify_epsilon(lengths: &[[f64; 3]], mollify_rel: f64) -> f64 {
    if lengths.is_empty() {
        return 0.0;
    }
    let mean = lengths.iter().map(|l| l[0] + l[1] + l[2]).sum::<f64>() / (3 * lengths.len()) as f64;
    let delta = mollify_rel * mean;
    // Adding ε to all three lengths raises l_a + l_b − l_c by ε.
    lengths
        .iter()
        .map(|l| {
            let worst = (l[0] + l[1] - l[2]).min(l[1] + l[2] - l[0]).min(l[2] + l[0] - l[1]);
            (delta - worst).max(0.0)
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn right_triangle() {
        let l = [2f64.sqrt(), 1.0, 1.0]; // right angle at corner 0
        let a = triangle_area(l);
        assert!((a - 0.5).abs() < 1e-15);
        let c = corner_cotangents(l, a);
        assert!(c[0].abs() < 1e-15);
        assert!((c[1] - 1.0).abs() < 1e-15 && (c[2] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn needle_area_is_stable_and_never_nan() {
        // Needle with exactly representable sides 1, ½+δ, ½+δ: area = ½·sqrt(δ(1+δ)).
        let d: f64 = 2f64.powi(-40);
        let a = triangle_area([0.5 + d, 1.0, 0.5 + d]);
        let want = 0.5 * (d * (1.0 + d)).sqrt();
        assert!((a - want).abs() <= 1e-12 * want, "area {a} vs {want}");
        assert_eq!(triangle_area([1.0, 0.2, 0.2]), 0.0);
    }

    #[test]
    fn mollify_fixes_flat_face() {
        let lengths = vec![[2.0, 1.0, 1.0], [1.0, 1.0, 1.0]];
        let eps = mollify_epsilon(&lengths, 1e-5);
        assert!(eps > 0.0);
        let l = lengths[0].map(|x| x + eps);
        assert!(triangle_area(l) > 0.0);
        assert_eq!(mollify_epsilon(&[[1.0, 1.0, 1.0]], 1e-5), 0.0);
    }
}

/// Small 3-vector helpers shared by the modules that work on vertex positions and normals.
pub(crate) mod v3 {
    /// `a − b`.
    pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
    }

    /// `a · b`.
    pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }

    /// `a × b`.
    pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    }

    /// `‖a‖`.
    pub(crate) fn norm(a: [f64; 3]) -> f64 {
        dot(a, a).sqrt()
    }
}
