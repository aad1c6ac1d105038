//! Large meshes through proxies ([`ProxyPlan`]): a mesh with more vertices than the plan's
//! threshold is replaced by a coarse proxy ([`crate::mesh::simplify`], its vertices a subset
//! of the mesh's), the pipeline runs on the proxies, and the two point maps are lifted back
//! to every vertex ([`lift_pointmap`]). The functional maps stay those of the proxies' bases.

use std::time::Instant;

use super::MatchResult;
use super::options::{MatchError, MatchOptions};
use crate::mesh::TriMesh;
use crate::mesh::simplify::{self, Proxy, closest_on_triangle};
use crate::pointmap::nearest_3d;

/// When the pipeline matches through proxies. The rule: a mesh with more than `above`
/// vertices is simplified to `vertices` vertices; the other mesh of the pair keeps its own
/// resolution unless it is above the threshold too.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProxyPlan {
    /// Meshes with more vertices than this are matched through a proxy (`usize::MAX`: never).
    pub above: usize,
    /// Vertices of a proxy (at least 4; at most `above`).
    pub vertices: usize,
}

impl Default for ProxyPlan {
    /// Proxies above 60 000 vertices (every mesh of the development data, up to 52 565
    /// vertices, is matched at full resolution), of 30 000 vertices (bench/MATCH.md, "Large
    /// meshes").
    fn default() -> Self {
        Self { above: 60_000, vertices: 30_000 }
    }
}

impl ProxyPlan {
    /// Whether a mesh of `n` vertices gets a proxy.
    pub fn applies(&self, n: usize) -> bool {
        n > self.above && self.vertices < n
    }
}

/// The proxies of a pair, `None` for a mesh matched as it is.
#[derive(Debug, Clone, Default)]
pub struct Proxies {
    /// The source's proxy.
    pub source: Option<Proxy>,
    /// The target's proxy.
    pub target: Option<Proxy>,
}

impl Proxies {
    /// The proxies `plan` calls for, built on two threads.
    ///
    /// # Errors
    /// [`MatchError::Proxy`] when a simplification fails.
    pub fn new(source: &TriMesh, target: &TriMesh, plan: &ProxyPlan) -> Result<Self, MatchError> {
        let build = |m: &TriMesh, which: &'static str| {
            plan.applies(m.n_vertices())
                .then(|| {
                    simplify::simplify(m, plan.vertices)
                        .map_err(|source| MatchError::Proxy { which, source })
                })
                .transpose()
        };
        let (s, t) =
            crate::util::join::join(|| build(source, "source"), || build(target, "target"));
        Ok(Self { source: s?, target: t? })
    }

    /// Whether either mesh has a proxy.
    pub fn any(&self) -> bool {
        self.source.is_some() || self.target.is_some()
    }

    /// The meshes the pipeline works on: each proxy, or the mesh itself.
    pub fn working<'a>(
        &'a self,
        source: &'a TriMesh,
        target: &'a TriMesh,
    ) -> (&'a TriMesh, &'a TriMesh) {
        (
            self.source.as_ref().map_or(source, |p| &p.mesh),
            self.target.as_ref().map_or(target, |p| &p.mesh),
        )
    }

    /// `opts` for the working meshes: landmarks moved to the nearest proxy vertex, user
    /// descriptor fields restricted to the proxies' rows. The same options when there are no
    /// proxies.
    pub fn working_options(
        &self,
        source: &TriMesh,
        target: &TriMesh,
        opts: &MatchOptions,
    ) -> MatchOptions {
        let mut o = opts.clone();
        if !self.any() {
            return o;
        }
        let to_proxy = |p: &Option<Proxy>, m: &TriMesh, v: Vec<usize>| -> Vec<usize> {
            match p {
                None => v,
                Some(p) => {
                    let q: Vec<[f64; 3]> =
                        v.iter().map(|&i| m.vertices()[i.min(m.n_vertices() - 1)]).collect();
                    nearest_3d(p.mesh.vertices(), &q).into_iter().map(|i| i as usize).collect()
                }
            }
        };
        // Out-of-range landmarks are left to the pipeline's own check on the full meshes,
        // which runs first (`match_shapes`); here they are clamped only to stay in range.
        let (ls, lt): (Vec<usize>, Vec<usize>) = opts.landmarks.iter().copied().unzip();
        let (ls, lt) = (to_proxy(&self.source, source, ls), to_proxy(&self.target, target, lt));
        o.landmarks = ls.into_iter().zip(lt).collect();
        if let Some((f, g)) = &opts.descriptors.user_fields {
            let rows = |p: &Option<Proxy>, m: &faer::Mat<f64>| match p {
                None => m.clone(),
                Some(p) => faer::Mat::from_fn(p.original.len(), m.ncols(), |i, j| {
                    m[(p.original[i] as usize, j)]
                }),
            };
            o.descriptors.user_fields = Some((rows(&self.source, f), rows(&self.target, g)));
        }
        o
    }

    /// The result `r` of the pipeline on the working meshes, lifted to `source` and `target`:
    /// both point maps by [`lift_pointmap`] (C1, C2 and the diagnostics stay those of the
    /// proxies; the diagnostics gain the proxies' sizes), with a `lift` stage in `seconds`.
    pub fn lift(&self, source: &TriMesh, target: &TriMesh, mut r: MatchResult) -> MatchResult {
        if !self.any() {
            return r;
        }
        let t = Instant::now();
        crate::util::progress::stage("lifting the maps to every vertex");
        let (ws, wt) = self.working(source, target);
        let (ps, pt) = (identity_or(&self.source, ws), identity_or(&self.target, wt));
        let (t2s, s2t) = crate::util::join::join(
            || lift_pointmap((target, &pt), (source, &ps), &r.target_to_source),
            || lift_pointmap((source, &ps), (target, &pt), &r.source_to_target),
        );
        r.target_to_source = t2s;
        r.source_to_target = s2t;
        r.diagnostics.proxy = Some((ws.n_vertices(), wt.n_vertices()));
        r.seconds.push(("lift", t.elapsed().as_secs_f64()));
        r
    }
}

/// `p` itself, or the trivial proxy of `mesh` (every vertex its own original).
fn identity_or(p: &Option<Proxy>, mesh: &TriMesh) -> Proxy {
    match p {
        Some(p) => p.clone(),
        None => Proxy { mesh: mesh.clone(), original: (0..mesh.n_vertices() as u32).collect() },
    }
}

/// Lifts a point map between proxies to the full meshes: `map[i]` is, for each vertex `i` of
/// the proxy `from.1`, a vertex of the proxy `to.1`; returns, for each vertex of the full mesh
/// `from.0`, a vertex of the full mesh `to.0`.
///
/// Each full vertex v is projected onto the proxy surface: its nearest proxy vertex p (3D),
/// then the closest point among the faces around p, as barycentric weights on a proxy triangle
/// (a, b, c). The images of the corners, `to.0`'s vertices at `map[a]`, `map[b]`, `map[c]`, are
/// blended with those weights and the blend is snapped to the nearest vertex of `to.0`. Where
/// the corners' images are far apart (more than three mean proxy edges of `to.1`: the map
/// tears there, e.g. at a symmetry seam, and a blend would land between two parts), v takes
/// the image of its heaviest corner instead. A proxy vertex maps exactly to its image. Time
/// O(n log n) for the k-d trees and their queries.
///
/// # Panics
/// If `map` does not have one in-range entry per vertex of `from.1`.
pub fn lift_pointmap(from: (&TriMesh, &Proxy), to: (&TriMesh, &Proxy), map: &[u32]) -> Vec<u32> {
    let ((full_from, proxy_from), (full_to, proxy_to)) = (from, to);
    assert_eq!(map.len(), proxy_from.mesh.n_vertices(), "lift_pointmap: map length");
    let image = |i: u32| full_to.vertices()[proxy_to.original[map[i as usize] as usize] as usize];
    // The faces around every proxy vertex (CSR).
    let pf = proxy_from.mesh.faces();
    let np = proxy_from.mesh.n_vertices();
    let mut start = vec![0usize; np + 1];
    for f in pf {
        for &v in f {
            start[v as usize + 1] += 1;
        }
    }
    for i in 0..np {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut around = vec![0u32; start[np]];
    for (fi, f) in pf.iter().enumerate() {
        for &v in f {
            around[fill[v as usize]] = fi as u32;
            fill[v as usize] += 1;
        }
    }
    let reach = 3.0 * mean_edge(&proxy_to.mesh);
    let pv = proxy_from.mesh.vertices();
    let nearest = nearest_3d(pv, full_from.vertices());
    // Blended positions; a vertex whose corners' images tear gets its heaviest corner's image.
    let mut out = vec![u32::MAX; full_from.n_vertices()];
    let (mut blended, mut queries): (Vec<usize>, Vec<[f64; 3]>) = (Vec::new(), Vec::new());
    for (v, &p) in nearest.iter().enumerate() {
        let x = full_from.vertices()[v];
        let mut best = (f64::INFINITY, [1.0, 0.0, 0.0], [p, p, p]);
        for &fi in &around[start[p as usize]..start[p as usize + 1]] {
            let f = pf[fi as usize];
            let (w, d) = closest_on_triangle(x, f.map(|c| pv[c as usize]));
            if d < best.0 {
                best = (d, w, f);
            }
        }
        let (_, w, f) = best;
        let z = f.map(image);
        let far = |i: usize, j: usize| {
            let d = [0, 1, 2].map(|c| z[i][c] - z[j][c]);
            (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() > reach
        };
        let torn =
            [(0, 1), (0, 2), (1, 2)].iter().any(|&(i, j)| w[i] > 0.0 && w[j] > 0.0 && far(i, j));
        let corners = w.iter().filter(|&&wi| wi > 0.0).count();
        let heavy = (0..3).fold(0, |b, i| if w[i] > w[b] { i } else { b });
        if torn || corners == 1 {
            out[v] = proxy_to.original[map[f[heavy] as usize] as usize];
        } else {
            blended.push(v);
            queries.push([0, 1, 2].map(|c| w[0] * z[0][c] + w[1] * z[1][c] + w[2] * z[2][c]));
        }
    }
    let snapped = nearest_3d(full_to.vertices(), &queries);
    for (&v, &s) in blended.iter().zip(&snapped) {
        out[v] = s;
    }
    out
}

/// The mean edge length of a mesh (each face's three edges, shared edges counted twice).
fn mean_edge(m: &TriMesh) -> f64 {
    let l = crate::geometry::face_edge_lengths(m.vertices(), m.faces());
    l.iter().map(|e| e[0] + e[1] + e[2]).sum::<f64>() / (3 * l.len()).max(1) as f64
}
