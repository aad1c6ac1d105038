//! `cfm._cfm`: the Python module over the cfm library (PyO3). The Python package `cfm`
//! (pysrc/cfm/__init__.py) wraps these functions: it converts the arrays to the dtypes and
//! layouts taken here and documents the conventions.
//!
//! Every function releases the GIL while it computes. Errors are raised with the library's
//! own messages: `ValueError` for invalid meshes and parameters, `OSError` for unreadable
//! files, `RuntimeError` for a computation that failed.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use cfm::mesh::{MeshError, MeshOptions, TriMesh};
use cfm::pipeline::{self, Descriptors, MatchError, MatchOptions, Method, Refinement};

/// A mesh from an (n, 3) float64 vertex array and an (m, 3) int64 face array.
fn mesh_of(
    verts: &PyReadonlyArray2<'_, f64>,
    faces: &PyReadonlyArray2<'_, i64>,
    what: &str,
) -> PyResult<TriMesh> {
    let (v, f) = (verts.as_array(), faces.as_array());
    if v.ncols() != 3 || f.ncols() != 3 {
        return Err(PyValueError::new_err(format!(
            "{what}: vertices must be (n, 3) and faces (m, 3); got ({}, {}) and ({}, {})",
            v.nrows(),
            v.ncols(),
            f.nrows(),
            f.ncols()
        )));
    }
    let vertices: Vec<[f64; 3]> = v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect();
    let mut tris = Vec::with_capacity(f.nrows());
    for (i, r) in f.rows().into_iter().enumerate() {
        let mut t = [0u32; 3];
        for (slot, &x) in t.iter_mut().zip(r.iter()) {
            *slot = u32::try_from(x).map_err(|_| {
                PyValueError::new_err(format!("{what}: face {i} has the vertex index {x}"))
            })?;
        }
        tris.push(t);
    }
    TriMesh::try_new(vertices, tris, &MeshOptions::default()).map_err(|e| mesh_error(what, e))
}

fn mesh_error(what: &str, e: MeshError) -> PyErr {
    match e {
        MeshError::Io { .. } => PyOSError::new_err(e.to_string()),
        e => PyValueError::new_err(format!("{what}: {e}")),
    }
}

fn match_error(e: MatchError) -> PyErr {
    match e {
        MatchError::InvalidK { .. }
        | MatchError::LandmarkOutOfRange { .. }
        | MatchError::NoLandmarks
        | MatchError::UserDescriptors { .. }
        | MatchError::Descriptor(_)
        | MatchError::Operator { .. } => PyValueError::new_err(e.to_string()),
        e => PyRuntimeError::new_err(e.to_string()),
    }
}

/// Reads a mesh file (OFF, PLY, OBJ): `(vertices (n, 3) float64, faces (m, 3) int64)`.
#[pyfunction]
fn read_mesh<'py>(
    py: Python<'py>,
    path: std::path::PathBuf,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let m = py
        .detach(|| cfm::mesh::read(&path, None, &MeshOptions::default()))
        .map_err(|e| mesh_error(&path.display().to_string(), e))?;
    let v = Array2::from_shape_fn((m.n_vertices(), 3), |(i, j)| m.vertices()[i][j]);
    let f = Array2::from_shape_fn((m.n_faces(), 3), |(i, j)| i64::from(m.faces()[i][j]));
    Ok((v.into_pyarray(py).into_any(), f.into_pyarray(py).into_any()))
}

/// The first `k` eigenpairs of `S φ = λ D φ` (cotangent stiffness, lumped mass, as
/// `cfm spectrum`): a dict with `eigenvalues` (k,), `eigenvectors` (n, k), D-orthonormal,
/// and `mass` (n,), the diagonal of D.
#[pyfunction]
fn spectrum<'py>(
    py: Python<'py>,
    verts: PyReadonlyArray2<'py, f64>,
    faces: PyReadonlyArray2<'py, i64>,
    k: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let mesh = mesh_of(&verts, &faces, "mesh")?;
    let b = py.detach(|| pipeline::basis(&mesh, k, "mesh", None)).map_err(match_error)?;
    let phi = &b.eigenvectors;
    let vecs = Array2::from_shape_fn((phi.nrows(), phi.ncols()), |(i, j)| phi[(i, j)]);
    let d = PyDict::new(py);
    d.set_item("eigenvalues", PyArray1::from_vec(py, b.eigenvalues.clone()))?;
    d.set_item("eigenvectors", vecs.into_pyarray(py))?;
    d.set_item("mass", PyArray1::from_vec(py, b.mass.clone()))?;
    Ok(d)
}

/// The pipeline options from the keyword arguments of `match`.
fn options(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<(MatchOptions, Option<usize>)> {
    let mut o = MatchOptions::default();
    let mut threads = None;
    let Some(kw) = kwargs else { return Ok((o, threads)) };
    for (key, value) in kw.iter() {
        let key: String = key.extract()?;
        let text = |v: &Bound<'_, PyAny>| v.extract::<String>();
        let bad = |what: &str| PyValueError::new_err(format!("{key}: {what}"));
        match key.as_str() {
            "k" => o.k = value.extract()?,
            "k_init" => o.k_init = value.extract()?,
            "method" => {
                o.method = match text(&value)?.as_str() {
                    "fm" => Method::Fm,
                    "fm-reg" => Method::FmReg,
                    "cfm" => Method::Cfm,
                    "fmn" => Method::Fmn,
                    _ => return Err(bad("one of fm, fm-reg, cfm, fmn")),
                }
            }
            "descriptors" => {
                o.descriptors.family = match text(&value)?.as_str() {
                    "wks" => Descriptors::Wks,
                    "hks" => Descriptors::Hks,
                    "landmarks" => Descriptors::Landmarks,
                    "shot" => Descriptors::Shot,
                    _ => return Err(bad("one of wks, hks, landmarks, shot")),
                }
            }
            "refine" => {
                o.refine = match text(&value)?.as_str() {
                    "zoomout" => Refinement::ZoomOut(Default::default()),
                    "icp" => Refinement::Icp(Default::default()),
                    "none" => Refinement::None,
                    _ => return Err(bad("one of zoomout, icp, none")),
                }
            }
            "landmarks" => {
                let pairs: Vec<(usize, usize)> = value.extract()?;
                o.landmarks = pairs;
            }
            "retry_below" => {
                let t: f64 = value.extract()?;
                o.retry_below = Some(t);
            }
            "threads" => threads = Some(value.extract()?),
            _ => {
                return Err(PyTypeError::new_err(format!(
                    "match() got an unexpected keyword argument '{key}' (k, k_init, method, \
                     descriptors, refine, landmarks, retry_below, threads)"
                )));
            }
        }
    }
    Ok((o, threads))
}

/// Matches the source X (`verts_x`, `faces_x`) to the target Y: a dict with
/// `target_to_source` (n_Y,) int64 (the source vertex of each target vertex),
/// `source_to_target` (n_X,), `c1` (k_Y, k_X: source coefficients to target coefficients),
/// `c2` (k_X, k_Y) and `diagnostics` (a dict, as `cfm match` prints it).
#[pyfunction]
#[pyo3(name = "match_shapes", signature = (verts_x, faces_x, verts_y, faces_y, **kwargs))]
fn match_shapes<'py>(
    py: Python<'py>,
    verts_x: PyReadonlyArray2<'py, f64>,
    faces_x: PyReadonlyArray2<'py, i64>,
    verts_y: PyReadonlyArray2<'py, f64>,
    faces_y: PyReadonlyArray2<'py, i64>,
    kwargs: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let x = mesh_of(&verts_x, &faces_x, "source")?;
    let y = mesh_of(&verts_y, &faces_y, "target")?;
    let (opts, threads) = options(kwargs)?;
    if let Some(n) = threads {
        let n = if n == 0 {
            std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
        } else {
            n
        };
        faer::set_global_parallelism(if n <= 1 { faer::Par::Seq } else { faer::Par::rayon(n) });
    }
    let r = py.detach(|| pipeline::match_shapes(&x, &y, &opts, None)).map_err(match_error)?;
    let t2s: Vec<i64> = r.target_to_source.iter().map(|&v| i64::from(v)).collect();
    let s2t: Vec<i64> = r.source_to_target.iter().map(|&v| i64::from(v)).collect();
    let mat =
        |m: &faer::Mat<f64>| Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]);
    let (c1, c2) = (mat(&r.c1), mat(&r.c2));
    let report = pipeline::report::MatchReport::new("source", "target", &opts, r, &[]);
    let diagnostics = serde_json::to_string(&report.diagnostics)
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    let d = PyDict::new(py);
    d.set_item("target_to_source", PyArray1::from_vec(py, t2s))?;
    d.set_item("source_to_target", PyArray1::from_vec(py, s2t))?;
    d.set_item("c1", c1.into_pyarray(py))?;
    d.set_item("c2", c2.into_pyarray(py))?;
    d.set_item("diagnostics", py.import("json")?.call_method1("loads", (diagnostics,))?)?;
    Ok(d)
}

#[pymodule]
fn _cfm(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_mesh, m)?)?;
    m.add_function(wrap_pyfunction!(spectrum, m)?)?;
    m.add_function(wrap_pyfunction!(match_shapes, m)?)?;
    Ok(())
}
