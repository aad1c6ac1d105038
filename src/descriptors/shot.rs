//! SHOT descriptors (Signatures of Histograms of OrienTations; Tombari, Salti, Di Stefano,
//! ECCV 2010), as specified in docs/MATH.md §3.5.
//!
//! For every vertex `p`, with `R = radius_rel·√area` (mesh units) and the neighbours
//! `N(p) = {q : 0 < ‖q − p‖ ≤ R}` found with a k-d tree (kiddo):
//!
//! 1. **Local reference frame.** `M = Σ w_q (q − p)(q − p)ᵀ / Σ w_q` with `w_q = R − ‖q − p‖`
//!    (centred on `p`). Its eigenvectors by decreasing eigenvalue are `x`, ·, `z`. The sign of
//!    `x` is flipped when fewer than half of the neighbours have `(q − p)·x ≥ 0`, the same for
//!    `z` (a tie in the counts is broken by the sign of `Σ w_q (q − p)·axis`, so that the
//!    frame stays equivariant), and `y = z × x` (a right-handed frame).
//! 2. **Grid.** 32 volumes in frame coordinates: 8 azimuth sectors of 45° (sector 0 starts at
//!    −180°), 2 elevations (`z > 0` and `z ≤ 0`), 2 radial shells split at `R/2`. Volume
//!    index `(sector·2 + elevation)·2 + shell`, elevation 0 = upper.
//! 3. **Histogram** per volume of `cos θ_q = n_q · z_p` (area-weighted vertex normals of the
//!    faces wound consistently outward, [`outward_vertex_normals`]), with
//!    `t = (1 + cos θ)·nb/2 ∈ [0, nb]` rounded to the nearest integer: `nb + 1` bins, so the
//!    descriptor has `32·(nb + 1)` entries (nb = 9 → 320, nb = 10 → 352, as in the paper).
//!    Entry `volume·(nb + 1) + bin`.
//! 4. **Interpolation.** Each neighbour votes, for each of the four coordinates (cosine,
//!    radius, elevation angle, azimuth), with its offset `δ ∈ [−½, ½]` from the centre of its
//!    cell measured in cell widths: weight `1 − |δ|` to its own cell and `|δ|` to the adjacent
//!    cell on that side, the other three coordinates unchanged. Its own cell thus receives
//!    `Σ (1 − |δ_d|)`. As in the authors' reference implementation, the radial vote to the
//!    other shell happens only between `R/4` and `3R/4` and the elevation vote only between
//!    45° and 135° (outside, the own-cell weight still drops by `|δ|`); the azimuth wraps
//!    around, and so does the cosine bin (modulo `nb`, as the reference code does).
//!    Angles come from an atan2 accurate to 1e−5 rad (the libm calls were a quarter of the
//!    cost), so interpolation weights differ from exact ones by about 1e−5.
//! 5. The vector is scaled to unit L2 norm. A vertex with fewer than `min_neighbors`
//!    neighbours gets the zero vector.
//!
//! Extrinsic: invariant to rigid motions, uniform scale (R follows √area), vertex order and
//! the faces' windings; not to reflections (a mirror image flips the frame's handedness),
//! which is what lets SHOT tell left from right.
//!
//! Output: |V|×32(nb + 1), row `v` is vertex `v` (the layout of every descriptor field in
//! [`crate::descriptors`]).

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use faer::Mat;
use thiserror::Error;

use crate::geometry::v3::{cross, dot, norm, sub};
use crate::mesh::TriMesh;

/// Options of [`shot`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShotOptions {
    /// Support radius relative to √(total area). Default 0.05 (docs/MATH.md §3.5).
    pub radius_rel: f64,
    /// Number `nb` of cosine bins (the histogram has `nb + 1`). Default 10 (q = 352).
    pub bins: usize,
    /// Fewer neighbours than this give a zero descriptor. Default 3.
    pub min_neighbors: usize,
    /// Threads (0 = all cores). The result does not depend on it.
    pub threads: usize,
}

impl Default for ShotOptions {
    fn default() -> Self {
        Self { radius_rel: 0.05, bins: 10, min_neighbors: 3, threads: 0 }
    }
}

impl ShotOptions {
    /// Length of one descriptor: `32·(bins + 1)`.
    pub fn len(&self) -> usize {
        32 * (self.bins + 1)
    }
    /// Never true (kept for clippy's `len_without_is_empty`).
    pub fn is_empty(&self) -> bool {
        false
    }
}

/// Errors of [`shot`].
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ShotError {
    /// An option is out of range.
    #[error("invalid SHOT option {field} = {value}: {reason}")]
    InvalidOption {
        /// Field name.
        field: &'static str,
        /// Value given.
        value: f64,
        /// What is allowed.
        reason: &'static str,
    },
    /// The mesh has zero total area.
    #[error("the mesh has zero area")]
    ZeroArea,
}

/// Area-weighted unit vertex normals (sum of the faces' area vectors, normalised; a vertex
/// whose area vectors cancel gets the zero vector). Orientation follows the faces' winding as
/// the file has it; [`outward_vertex_normals`] does not depend on it.
pub fn vertex_normals(mesh: &TriMesh) -> Vec<[f64; 3]> {
    normals_of_faces(mesh.vertices(), mesh.faces())
}

/// [`vertex_normals`] of the faces wound consistently and outward per component
/// ([`TriMesh::outward_orientation`]): the same whatever the file's windings. SHOT uses these.
pub fn outward_vertex_normals(mesh: &TriMesh) -> Vec<[f64; 3]> {
    normals_of_faces(mesh.vertices(), &mesh.outward_orientation().faces)
}

/// [`vertex_normals`] of `faces` (triangles of indices into `v`), |V| entries.
pub(crate) fn normals_of_faces(v: &[[f64; 3]], faces: &[[u32; 3]]) -> Vec<[f64; 3]> {
    let mut n = vec![[0.0f64; 3]; v.len()];
    for f in faces {
        let [a, b, c] = f.map(|i| v[i as usize]);
        let e1 = sub(b, a);
        let e2 = sub(c, a);
        // |e1 × e2| is twice the area: the cross product is already area-weighted.
        let w = cross(e1, e2);
        for &i in f {
            for d in 0..3 {
                n[i as usize][d] += w[d];
            }
        }
    }
    for x in &mut n {
        let l = norm(*x);
        if l > 0.0 {
            *x = x.map(|c| c / l);
        }
    }
    n
}

/// SHOT descriptors of every vertex of `mesh` (module docs): |V|×32(nb + 1).
pub fn shot(mesh: &TriMesh, opts: &ShotOptions) -> Result<Mat<f64>, ShotError> {
    if !(opts.radius_rel > 0.0 && opts.radius_rel.is_finite()) {
        return Err(ShotError::InvalidOption {
            field: "radius_rel",
            value: opts.radius_rel,
            reason: "must be positive and finite",
        });
    }
    if opts.bins < 1 || opts.bins > 64 {
        return Err(ShotError::InvalidOption {
            field: "bins",
            value: opts.bins as f64,
            reason: "must be in 1..=64",
        });
    }
    let area = mesh.total_area();
    if !(area > 0.0) {
        return Err(ShotError::ZeroArea);
    }
    let radius = opts.radius_rel * area.sqrt();
    let pts = mesh.vertices();
    let normals = outward_vertex_normals(mesh);
    let n = pts.len();
    let len = opts.len();

    use kiddo::ImmutableKdTree;
    // Validated meshes have finite coordinates and at least one vertex, so construction
    // cannot fail; answer zeros rather than panic if it ever does.
    let Ok(tree) = ImmutableKdTree::<f64, 3>::new_from_slice(pts) else {
        return Ok(Mat::zeros(n, len));
    };
    // Rows are independent: split the vertices into contiguous ranges, one per thread, each
    // filling its own row-major block (written to the column-major output at the end).
    let threads = if opts.threads == 0 {
        std::thread::available_parallelism().map(|t| t.get()).unwrap_or(1)
    } else {
        opts.threads
    }
    .clamp(1, n.div_ceil(256).max(1));
    let chunk = n.div_ceil(threads);
    let mut rows = vec![0.0f64; n * len];
    std::thread::scope(|scope| {
        for (c, block) in rows.chunks_mut(chunk * len).enumerate() {
            let tree = &tree;
            let normals = &normals;
            scope.spawn(move || {
                let first = c * chunk;
                let mut nbrs = Vec::new();
                for (r, desc) in block.chunks_mut(len).enumerate() {
                    describe(first + r, pts, normals, tree, radius, opts, desc, &mut nbrs);
                }
            });
        }
    });
    Ok(faer::MatRef::from_row_major_slice(&rows, n, len).to_owned())
}

/// Fills `desc` (zeroed, length 32(nb + 1)) with the unit-norm SHOT descriptor of vertex `p`,
/// or leaves it zero when `p` has too few neighbours. `nbrs` is scratch space.
#[allow(clippy::too_many_arguments)]
fn describe(
    p: usize,
    pts: &[[f64; 3]],
    normals: &[[f64; 3]],
    tree: &kiddo::ImmutableKdTree<f64, 3>,
    radius: f64,
    opts: &ShotOptions,
    desc: &mut [f64],
    nbrs: &mut Vec<(usize, [f64; 3], f64)>,
) {
    use kiddo::SquaredEuclidean;
    let c = pts[p];
    let found =
        tree.query(&c).within::<SquaredEuclidean<f64>>(radius * radius).unsorted().execute();
    nbrs.clear();
    for nb in found {
        let q = nb.item as usize;
        let d = sub(pts[q], c);
        let dist = norm(d);
        // Skip p itself and exact duplicates: they have no direction.
        if dist > 1e-12 * radius && dist <= radius {
            nbrs.push((q, d, dist));
        }
    }
    if nbrs.len() < opts.min_neighbors.max(1) {
        return;
    }
    let Some(frame) = local_frame(nbrs, radius) else {
        return;
    };
    for &(q, d, dist) in nbrs.iter() {
        vote(desc, &frame, d, dist, radius, normals[q], opts.bins);
    }
    let l = desc.iter().map(|x| x * x).sum::<f64>().sqrt();
    if l > 0.0 {
        for x in desc.iter_mut() {
            *x /= l;
        }
    }
}

/// The disambiguated local frame `[x, y, z]` of a neighbourhood (module docs, step 1), or
/// `None` when the scatter matrix is degenerate (all neighbours at distance R).
fn local_frame(nbrs: &[(usize, [f64; 3], f64)], radius: f64) -> Option<[[f64; 3]; 3]> {
    let mut m = [[0.0f64; 3]; 3];
    let mut wsum = 0.0;
    for &(_, d, dist) in nbrs {
        let w = radius - dist;
        wsum += w;
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += w * d[i] * d[j];
            }
        }
    }
    if !(wsum > 0.0) {
        return None;
    }
    for row in &mut m {
        for x in row.iter_mut() {
            *x /= wsum;
        }
    }
    let (vals, vecs) = sym3_eigen(m);
    // Order by decreasing eigenvalue.
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| vals[b].total_cmp(&vals[a]));
    let mut x = vecs[order[0]];
    let mut z = vecs[order[2]];
    for axis in [&mut x, &mut z] {
        let positive = nbrs.iter().filter(|(_, d, _)| dot(*d, *axis) >= 0.0).count();
        let negative = nbrs.len() - positive;
        // A tie in the counts would leave the sign to the eigen-solver (not equivariant):
        // break it by the sign of the weighted first moment along the axis.
        let flip = match positive.cmp(&negative) {
            std::cmp::Ordering::Less => true,
            std::cmp::Ordering::Greater => false,
            std::cmp::Ordering::Equal => {
                nbrs.iter().map(|&(_, d, dist)| (radius - dist) * dot(d, *axis)).sum::<f64>() < 0.0
            }
        };
        if flip {
            *axis = axis.map(|c| -c);
        }
    }
    let y = cross(z, x);
    Some([x, y, z])
}

/// Adds the interpolated votes of one neighbour to `desc` (module docs, steps 2–4).
fn vote(
    desc: &mut [f64],
    frame: &[[f64; 3]; 3],
    d: [f64; 3],
    dist: f64,
    radius: f64,
    normal: [f64; 3],
    nb: usize,
) {
    let bins = nb + 1;
    let (lx, ly, lz) = (dot(d, frame[0]), dot(d, frame[1]), dot(d, frame[2]));
    // Cosine bin.
    let cos = dot(normal, frame[2]).clamp(-1.0, 1.0);
    let t = (1.0 + cos) * nb as f64 / 2.0;
    // t ≥ 0: adding ½ and truncating is `round` (half away from zero) without the libm call.
    let bin = ((t + 0.5) as usize).min(nb);
    let db = t - bin as f64;
    // Radial shell.
    let shell = usize::from(dist > radius / 2.0);
    let dr = if shell == 0 {
        (dist - radius / 4.0) / (radius / 2.0)
    } else {
        (dist - 0.75 * radius) / (radius / 2.0)
    };
    // Elevation: upper half (z > 0) is 0.
    let elev = usize::from(lz <= 0.0);
    // Inclination from +z: acos(lz/dist) = π/2 − atan2(lz, ρ).
    let rho = (lx * lx + ly * ly).sqrt();
    let incl = FRAC_PI_2 - fast_atan2(lz, rho);
    let de = if elev == 0 {
        (incl - FRAC_PI_4) / FRAC_PI_2
    } else {
        (incl - 3.0 * FRAC_PI_4) / FRAC_PI_2
    };
    // Azimuth sector (undefined on the z axis: then no azimuth vote).
    let has_azimuth = lx != 0.0 || ly != 0.0;
    let az = if has_azimuth { fast_atan2(ly, lx) } else { 0.0 };
    // az + π ≥ 0 up to rounding: truncation is `floor` there (and the clamp covers −0).
    let sector = (((az + PI) / FRAC_PI_4) as isize).clamp(0, 7) as usize;
    let da = if has_azimuth {
        ((az - (-PI + (sector as f64 + 0.5) * FRAC_PI_4)) / FRAC_PI_4).clamp(-0.5, 0.5)
    } else {
        0.0
    };

    let cell = |sector: usize, elev: usize, shell: usize, bin: usize| {
        ((sector * 2 + elev) * 2 + shell) * bins + bin
    };
    let mut own = 0.0;
    // Cosine: the neighbouring bin wraps modulo nb (reference behaviour).
    own += 1.0 - db.abs();
    let other_bin = if db > 0.0 { (bin + 1) % nb } else { (bin + nb - 1) % nb };
    desc[cell(sector, elev, shell, other_bin)] += db.abs();
    // Radius: vote into the other shell only between R/4 and 3R/4.
    own += 1.0 - dr.abs();
    if (shell == 0 && dr > 0.0) || (shell == 1 && dr < 0.0) {
        desc[cell(sector, elev, 1 - shell, bin)] += dr.abs();
    }
    // Elevation: vote into the other half only between 45° and 135°.
    own += 1.0 - de.abs();
    if (elev == 0 && de > 0.0) || (elev == 1 && de < 0.0) {
        desc[cell(sector, 1 - elev, shell, bin)] += de.abs();
    }
    // Azimuth: always into the adjacent sector on the side of the offset (wrapping).
    if has_azimuth {
        own += 1.0 - da.abs();
        let other = if da > 0.0 { (sector + 1) % 8 } else { (sector + 7) % 8 };
        desc[cell(other, elev, shell, bin)] += da.abs();
    }
    desc[cell(sector, elev, shell, bin)] += own;
}

/// `atan2(y, x)` in (−π, π] to within 1e−5 rad (Abramowitz & Stegun 4.4.49 on the octant,
/// then the exact octant symmetries); about 3× faster than the libm call, which dominated
/// the descriptor's cost. `fast_atan2(0, 0) = 0`.
fn fast_atan2(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    let (num, den) = if ay <= ax { (ay, ax) } else { (ax, ay) };
    if den == 0.0 {
        return 0.0;
    }
    let t = num / den;
    let t2 = t * t;
    let mut a = t
        * (0.999_866_0
            + t2 * (-0.330_299_5 + t2 * (0.180_141_0 + t2 * (-0.085_133_0 + t2 * 0.020_835_1))));
    if ay > ax {
        a = FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    if y < 0.0 { -a } else { a }
}

/// Eigen-decomposition of a symmetric 3×3 matrix by cyclic Jacobi rotations:
/// (eigenvalues, unit eigenvectors) in matching order, unsorted.
fn sym3_eigen(mut a: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..50 {
        let off = a[0][1].powi(2) + a[0][2].powi(2) + a[1][2].powi(2);
        let diag = a[0][0].powi(2) + a[1][1].powi(2) + a[2][2].powi(2);
        if off <= 1e-30 * diag || off == 0.0 {
            break;
        }
        for (p, q) in [(0usize, 1usize), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // A ← Jᵀ A J with J the rotation in the (p, q) plane.
            for k in 0..3 {
                let akp = a[k][p];
                let akq = a[k][q];
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let apk = a[p][k];
                let aqk = a[q][k];
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            // Columns of V are the eigenvectors.
            for row in &mut v {
                let vp = row[p];
                let vq = row[q];
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let vals = [a[0][0], a[1][1], a[2][2]];
    let vecs = [0, 1, 2].map(|j| [v[0][j], v[1][j], v[2][j]]);
    (vals, vecs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_atan2_is_accurate() {
        let mut worst = 0.0f64;
        for i in 0..2000 {
            let t = i as f64 * 0.0031416 - PI;
            for r in [1e-3, 1.0, 7.0] {
                let (y, x) = (r * t.sin(), r * t.cos());
                worst = worst.max((fast_atan2(y, x) - y.atan2(x)).abs());
            }
        }
        assert!(worst < 2e-5, "worst error {worst}");
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
        assert!((fast_atan2(0.0, -1.0) - PI).abs() < 1e-12);
    }

    #[test]
    fn jacobi_diagonalises() {
        let a = [[4.0, 1.0, 0.5], [1.0, 3.0, -0.2], [0.5, -0.2, 1.0]];
        let (vals, vecs) = sym3_eigen(a);
        for j in 0..3 {
            let v = vecs[j];
            let av = [dot(a[0], v), dot(a[1], v), dot(a[2], v)];
            for i in 0..3 {
                assert!((av[i] - vals[j] * v[i]).abs() < 1e-12, "residual {j}");
            }
            assert!((norm(v) - 1.0).abs() < 1e-12);
        }
        assert!((vals.iter().sum::<f64>() - 8.0).abs() < 1e-12);
        // Already diagonal.
        let (vals, _) = sym3_eigen([[2.0, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, 1.0]]);
        assert_eq!(vals, [2.0, 5.0, 1.0]);
    }
}
