//! The initial maps of the pipeline: descriptor fields, their unit-area coefficients
//! ([`descriptors::coefficients`]) and the functional maps at size `k_init` by
//! [`MatchOptions::method`].

use std::time::Instant;

use faer::{Mat, MatRef};

use super::options::{DescriptorOptions, Descriptors, MatchError, MatchOptions, Method};
use crate::descriptors::shot::{self};
use crate::descriptors::{self, Coefficients, HksOptions, WksOptions};
use crate::fmap;
use crate::fmap::fm::{PyFmOptions, PyFmProblem};
use crate::mesh::TriMesh;
use crate::pointmap;
use crate::spectral::{SpectralBasis, UnitAreaBasis};

/// The initial maps (C1 k_init×k_init, X → Y; C2 the other way) and their solver figures.
pub(crate) struct InitialMaps {
    pub c1: Mat<f64>,
    pub c2: Mat<f64>,
    pub iterations: usize,
    pub objective: f64,
    pub descriptors: usize,
}

/// The shapes and the coefficients the initial-map solvers work on, at size `k`.
struct Problem<'a> {
    source: &'a TriMesh,
    target: &'a TriMesh,
    ux: &'a UnitAreaBasis,
    uy: &'a UnitAreaBasis,
    coef: &'a Coefficients,
    k: usize,
}

/// The initial maps of a given correspondence `t2s` (one source vertex per target vertex):
/// `C1 = Ψ_kᵀ D_Y Φ_k[t2s, :]` at `k = opts.k_init` in the unit-area bases, `C2 = C1ᵀ`.
pub(crate) fn from_start_map(
    ux: &UnitAreaBasis,
    uy: &UnitAreaBasis,
    t2s: &[u32],
    opts: &MatchOptions,
) -> InitialMaps {
    let ki = opts.k_init;
    let c1 = pointmap::fmap_from_pointmap(ux.phi(ki), uy.phi(ki), &uy.mass, t2s);
    let c2 = c1.transpose().to_owned();
    InitialMaps { c1, c2, iterations: 0, objective: f64::NAN, descriptors: 0 }
}

/// Descriptors, their coefficients and the initial maps (k_init×k_init) by `opts.method`,
/// from the bases `bx`, `by` of the meshes and their unit-area copies; pushes the
/// "descriptors" and "initial_maps" stage times.
pub(crate) fn initial_maps(
    (source, target): (&TriMesh, &TriMesh),
    (bx, by): (&SpectralBasis, &SpectralBasis),
    (ux, uy): (&UnitAreaBasis, &UnitAreaBasis),
    opts: &MatchOptions,
    seconds: &mut Vec<(&'static str, f64)>,
    cancel: &dyn Fn() -> bool,
) -> Result<InitialMaps, MatchError> {
    let t = Instant::now();
    crate::util::progress::stage("descriptors");
    let (f, g) = descriptor_fields(source, target, bx, by, opts)?;
    let coef = descriptors::coefficients(ux, uy, f, g, opts.k_init)?;
    seconds.push(("descriptors", t.elapsed().as_secs_f64()));

    let t = Instant::now();
    crate::util::progress::stage("initial functional maps");
    let p = Problem { source, target, ux, uy, coef: &coef, k: opts.k_init };
    let (c1, c2, iterations, objective) = match opts.method {
        Method::Fm => {
            let (c1, c2, it) = oriented_fm(&p, opts, false, cancel)?;
            (c1, c2, it, f64::NAN)
        }
        Method::FmReg => {
            let (ex, ey) = (&ux.eigenvalues[..p.k], &uy.eigenvalues[..p.k]);
            let (a, b) = (coef.a.as_ref(), coef.b.as_ref());
            let m1 = fmap::funnel::laplacian_mask(ex, ey)?;
            let m2 = fmap::funnel::laplacian_mask(ey, ex)?;
            let c1 = fmap::fm::fm_regularized(a, b, m1.as_ref(), opts.fm_mu)?;
            let c2 = fmap::fm::fm_regularized(b, a, m2.as_ref(), opts.fm_mu)?;
            (c1, c2, 0, f64::NAN)
        }
        Method::Cfm => coupled(&p, opts, cancel)?,
        Method::Fmn => {
            let fo = fmap::fmn::FmnOptions::default();
            let r = fmap::fmn::fmn(coef.a.as_ref(), coef.b.as_ref(), &fo)?;
            (r.c1, r.c2, r.iterations, f64::NAN)
        }
    };
    seconds.push(("initial_maps", t.elapsed().as_secs_f64()));
    Ok(InitialMaps { c1, c2, iterations, objective, descriptors: coef.q() })
}

/// The pyFM-style FM of `p` (descriptor preservation and commutativity, Laplacian
/// commutativity, orientation term): C1 and, when `both`, C2 solved on its own (else
/// C2 = C1ᵀ); returns both and the total L-BFGS iterations.
fn oriented_fm(
    p: &Problem<'_>,
    opts: &MatchOptions,
    both: bool,
    cancel: &dyn Fn() -> bool,
) -> Result<(Mat<f64>, Mat<f64>, usize), MatchError> {
    let k = p.k;
    let (phi, psi) = (p.ux.phi(k), p.uy.phi(k));
    let (ex, ey) = (&p.ux.eigenvalues[..k], &p.uy.eigenvalues[..k]);
    // The descriptor-commutativity and orientation operators of one shape; the two shapes'
    // run on two threads.
    let w = opts.pyfm.w_orient;
    let (ops_x, ops_y) = crate::util::join::join(
        || fm_operators(p.source, phi, &p.ux.mass, p.coef.f.as_ref(), w),
        || fm_operators(p.target, psi, &p.uy.mass, p.coef.g.as_ref(), w),
    );
    let ((dox, rox), (doy, roy)) = (ops_x?, ops_y?);
    let po = PyFmOptions { c00: (phi[(0, 0)] * psi[(0, 0)]).signum(), ..opts.pyfm.clone() };
    let (a, b) = (p.coef.a.as_ref(), p.coef.b.as_ref());
    let p1 = PyFmProblem {
        a,
        b,
        evals_x: ex,
        evals_y: ey,
        descr_ops_x: &dox,
        descr_ops_y: &doy,
        orient_ops_x: &rox,
        orient_ops_y: &roy,
    };
    let r1 = fmap::fm::fm_pyfm(p1, &po, cancel)?;
    if !both {
        let c2 = r1.c.transpose().to_owned();
        return Ok((r1.c, c2, r1.report.iterations));
    }
    let p2 = PyFmProblem {
        a: b,
        b: a,
        evals_x: ey,
        evals_y: ex,
        descr_ops_x: &doy,
        descr_ops_y: &dox,
        orient_ops_x: &roy,
        orient_ops_y: &rox,
    };
    let r2 = fmap::fm::fm_pyfm(p2, &po, cancel)?;
    if cancel() {
        return Err(MatchError::Cancelled);
    }
    Ok((r1.c, r2.c, r1.report.iterations + r2.report.iterations))
}

/// CFM (paper eq. 10) of `p`, started from the oriented FM maps (both directions) when
/// `opts.cfm_init_oriented`, else from `opts.cfm.init`: (C1, C2, iterations, objective).
fn coupled(
    p: &Problem<'_>,
    opts: &MatchOptions,
    cancel: &dyn Fn() -> bool,
) -> Result<(Mat<f64>, Mat<f64>, usize, f64), MatchError> {
    let mut co = opts.cfm.clone();
    let mut it0 = 0;
    if opts.cfm_init_oriented {
        let (c1, c2, it) = oriented_fm(p, opts, true, cancel)?;
        it0 = it;
        co.init = fmap::coupled::CfmInit::Given { c1, c2 };
    }
    let r = fmap::coupled::cfm(p.coef.a.as_ref(), p.coef.b.as_ref(), &co, cancel)?;
    if cancel() {
        return Err(MatchError::Cancelled);
    }
    Ok((r.c1, r.c2, it0 + r.iterations, r.objective))
}

/// The descriptor fields F (n_X×q) and G (n_Y×q) of `opts.descriptors`: the family's fields
/// (every `step`-th WKS/HKS column on the first `band` eigenpairs, or every SHOT column), plus
/// the landmark kernels when there are landmarks (only those for
/// [`Descriptors::Landmarks`]), plus the user fields.
fn descriptor_fields(
    source: &TriMesh,
    target: &TriMesh,
    bx: &SpectralBasis,
    by: &SpectralBasis,
    opts: &MatchOptions,
) -> Result<(Mat<f64>, Mat<f64>), MatchError> {
    let d = &opts.descriptors;
    let k = bx.k().min(by.k());
    let band = d.band(k);
    let (tx, ty);
    let (bx, by) = if band < k {
        tx = bx.truncated(band);
        ty = by.truncated(band);
        (&tx, &ty)
    } else {
        (bx, by)
    };
    let mut fields = match d.family {
        Descriptors::Wks | Descriptors::Hks => {
            // The two shapes' signatures on two threads.
            let (f, g) =
                crate::util::join::join(|| spectral_signature(bx, d), || spectral_signature(by, d));
            match (f?, g?) {
                (Some(f), Some(g)) => Some((f, g)),
                _ => None,
            }
        }
        Descriptors::Landmarks if opts.landmarks.is_empty() => {
            return Err(MatchError::NoLandmarks);
        }
        Descriptors::Landmarks => None,
        Descriptors::Shot => {
            // shot() splits its rows over every core itself.
            let fx = shot::shot(source, &d.shot)
                .map_err(|source| MatchError::Shot { which: "source", source })?;
            let fy = shot::shot(target, &d.shot)
                .map_err(|source| MatchError::Shot { which: "target", source })?;
            Some((fx, fy))
        }
    };
    if !opts.landmarks.is_empty() {
        let (lf, lg) = landmark_fields(bx, by, opts)?;
        fields = Some(append(fields, (&lf, &lg)));
    }
    if let Some((uf, ug)) = &d.user_fields {
        fields = Some(append(fields, (uf, ug)));
    }
    fields.ok_or(MatchError::NoLandmarks)
}

/// The landmark kernels of `opts.landmarks` on both shapes: heat kernels with HKS, wave
/// kernels otherwise ([`HksOptions::landmarks`], [`WksOptions::landmarks`]).
fn landmark_fields(
    bx: &SpectralBasis,
    by: &SpectralBasis,
    opts: &MatchOptions,
) -> Result<(Mat<f64>, Mat<f64>), MatchError> {
    let lx: Vec<usize> = opts.landmarks.iter().map(|p| p.0).collect();
    let ly: Vec<usize> = opts.landmarks.iter().map(|p| p.1).collect();
    Ok(match opts.descriptors.family {
        Descriptors::Hks => (
            descriptors::landmark_hks(bx, &lx, &HksOptions::landmarks())?,
            descriptors::landmark_hks(by, &ly, &HksOptions::landmarks())?,
        ),
        _ => (
            descriptors::landmark_wks(bx, &lx, &WksOptions::landmarks())?,
            descriptors::landmark_wks(by, &ly, &WksOptions::landmarks())?,
        ),
    })
}

/// The WKS or HKS of `d.family` on every eigenpair of `b` (the caller truncates it to the
/// band), every `d.step`-th column (n×q); `None` for the other families.
pub(crate) fn spectral_signature(
    b: &SpectralBasis,
    d: &DescriptorOptions,
) -> Result<Option<Mat<f64>>, MatchError> {
    let step = d.step.max(1);
    Ok(Some(match d.family {
        Descriptors::Wks => descriptors::wks_every(b, &WksOptions::default(), step)?,
        Descriptors::Hks => descriptors::hks_every(b, &HksOptions::default(), step)?,
        _ => return Ok(None),
    }))
}

/// One k×k operator per descriptor column.
pub(crate) type Operators = Vec<Mat<f64>>;

/// The descriptor-commutativity operators of one shape and, when `w_orient > 0`, its
/// orientation operators (on the faces rewound consistently and outward per component,
/// [`TriMesh::outward_orientation`], whatever the file's windings), for `fields`
/// (n×q) in `basis` (n×k, D-orthonormal in `mass`): the shape half of a [`PyFmProblem`].
pub(crate) fn fm_operators(
    mesh: &TriMesh,
    basis: MatRef<'_, f64>,
    mass: &[f64],
    fields: MatRef<'_, f64>,
    w_orient: f64,
) -> Result<(Operators, Operators), MatchError> {
    let dops = descriptors::multiplication_operators(basis, mass, fields)?;
    let rops = if w_orient > 0.0 {
        let faces = mesh.outward_orientation().faces;
        descriptors::orientation_operators(mesh.vertices(), &faces, basis, fields, 1.0)?
    } else {
        Vec::new()
    };
    Ok((dops, rops))
}

/// `fields` with `more` appended column-wise on each shape (or `more` alone).
fn append(
    fields: Option<(Mat<f64>, Mat<f64>)>,
    more: (&Mat<f64>, &Mat<f64>),
) -> (Mat<f64>, Mat<f64>) {
    match fields {
        Some((f, g)) => (hstack(&f, more.0), hstack(&g, more.1)),
        None => (more.0.clone(), more.1.clone()),
    }
}

fn hstack(a: &Mat<f64>, b: &Mat<f64>) -> Mat<f64> {
    let ka = a.ncols();
    Mat::from_fn(a.nrows(), ka + b.ncols(), |i, j| if j < ka { a[(i, j)] } else { b[(i, j - ka)] })
}
