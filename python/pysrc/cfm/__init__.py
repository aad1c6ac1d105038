"""cfm: dense correspondences between deformable 3D shapes with (coupled) functional maps.

The Rust library behind the `cfm` command and service, as a Python module. Every function
releases the GIL while it computes and raises the library's own messages: ValueError for an
invalid mesh or parameter, OSError for a file that cannot be read, RuntimeError for a
computation that failed.

Conventions (and how they relate to pyFM's):

* ``target_to_source[y]`` is the source vertex matched to target vertex ``y``; an array of
  length n_Y. pyFM's ``p2p_21`` (from mesh 2 to mesh 1, with mesh 1 the source) is the same
  thing; pyFM's ``FM.get_p2p()`` returns it by default.
* ``source_to_target[x]`` is the target vertex of source vertex ``x`` (pyFM's ``p2p_12``).
* ``c1`` is k_Y x k_X and maps the coefficients of a function on the source to those of its
  image on the target (``c1 @ a = b``) -- pyFM's ``FM`` (its ``FM_12``). ``c2`` goes back.
  Both are in the unit-area eigenbases (each mesh's basis scaled as if its area were 1), so
  they do not depend on the meshes' units; pyFM's are in the bases of the meshes as given.
"""

import numpy as _np

from . import _cfm

__all__ = ["match", "spectrum", "read_mesh"]


def _mesh(verts, faces):
    v = _np.ascontiguousarray(verts, dtype=_np.float64)
    f = _np.ascontiguousarray(faces, dtype=_np.int64)
    return v, f


def read_mesh(path):
    """Reads an OFF, PLY or OBJ file: ``(vertices (n, 3) float64, faces (m, 3) int64)``."""
    return _cfm.read_mesh(str(path))


def spectrum(verts, faces, k=100):
    """The first ``k`` eigenpairs of ``S phi = lambda D phi`` (cotangent stiffness S, lumped
    mass D), as ``cfm spectrum`` computes them.

    Returns a dict: ``eigenvalues`` (k,) ascending, ``eigenvectors`` (n, k) with
    ``eigenvectors.T @ (mass[:, None] * eigenvectors) = I``, and ``mass`` (n,), the diagonal
    of D.
    """
    v, f = _mesh(verts, faces)
    return _cfm.spectrum(v, f, int(k))


def match(verts_x, faces_x, verts_y, faces_y, **options):
    """Matches the source X to the target Y with the default pipeline of ``cfm match``.

    Options (the defaults of ``cfm match``): ``k`` (100), ``k_init`` (20), ``method``
    ("fm", "fm-reg", "cfm", "fmn"), ``descriptors`` ("wks", "hks", "landmarks", "shot"),
    ``refine`` ("zoomout", "icp", "none"), ``landmarks`` (pairs ``(source_vertex,
    target_vertex)``), ``retry_below`` (0.5; -1 turns the orientation retry off), ``threads``
    (threads of the dense kernels; 1 gives the maps of ``cfm match --threads 1``).

    Returns a dict: ``target_to_source`` (n_Y,) int64, ``source_to_target`` (n_X,) int64,
    ``c1`` (k_Y, k_X), ``c2`` (k_X, k_Y) and ``diagnostics`` (a dict, as ``cfm match``
    prints it). See the module docstring for the directions.
    """
    vx, fx = _mesh(verts_x, faces_x)
    vy, fy = _mesh(verts_y, faces_y)
    return _cfm.match_shapes(vx, fx, vy, fy, **options)
