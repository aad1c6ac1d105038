#!/usr/bin/env python3
"""Generate large closed triangle meshes (ASCII OFF) for the eigensolver benchmark.

Two modes:

  Bumpy geodesic sphere (default):
      make_big_mesh.py --target-vertices 100000 --out OUT_DIR/big_sphere.off
    An icosahedron whose faces are each split into nu^2 triangles (class-I geodesic
    subdivision, V = 10 nu^2 + 2, F = 20 nu^2, nu the smallest with V >= target),
    projected on the unit sphere and displaced radially to
        r(theta, phi) = 1 + 0.2 sin(3 theta) cos(2 phi) + 0.05 cos(theta) sin(phi + 0.7)
    (theta polar angle, phi azimuth) so the surface is smooth but not symmetric.

  Midpoint subdivision of an existing mesh:
      make_big_mesh.py --from MESH.off --levels 1 --out OUT_DIR/horse_sub1.off
    Each triangle -> 4, new vertices at the edge midpoints (geometry unchanged,
    V' = V + E per level).

Only numpy is needed.
"""

import argparse
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from offmesh import read_off, write_off  # noqa: E402


def icosahedron():
    t = (1.0 + math.sqrt(5.0)) / 2.0
    V = np.array([
        [-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0],
        [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
        [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1],
    ], dtype=np.float64)
    F = np.array([
        [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
        [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
        [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
        [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
    ], dtype=np.int64)
    return V / np.linalg.norm(V, axis=1, keepdims=True), F


def geodesic_sphere(nu):
    """Class-I geodesic subdivision of the icosahedron with frequency nu (unit sphere)."""
    V0, F0 = icosahedron()
    index = {}   # canonical key -> vertex id (shared edge/corner points get one id)
    points = []

    def vid(face, a, b, c):
        # point = (a*V[f0] + b*V[f1] + c*V[f2]) / nu with a+b+c = nu; the key depends only
        # on the (corner id, weight) pairs with non-zero weight, so it is the same for
        # every face that contains the point.
        key = tuple(sorted((int(v), w) for v, w in zip(face, (a, b, c)) if w))
        i = index.get(key)
        if i is None:
            i = len(points)
            index[key] = i
            p = (a * V0[face[0]] + b * V0[face[1]] + c * V0[face[2]]) / nu
            points.append(p)
        return i

    tris = []
    for face in F0:
        # grid[(i, j)]: point with weights (nu-i-j) on corner 0, i on corner 1, j on corner 2
        grid = {}
        for i in range(nu + 1):
            for j in range(nu + 1 - i):
                grid[i, j] = vid(face, nu - i - j, i, j)
        for i in range(nu):
            for j in range(nu - i):
                tris.append((grid[i, j], grid[i + 1, j], grid[i, j + 1]))
                if i + j < nu - 1:
                    tris.append((grid[i + 1, j], grid[i + 1, j + 1], grid[i, j + 1]))
    V = np.asarray(points)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    return V, np.asarray(tris, dtype=np.int64)


def bump(V):
    x, y, z = V[:, 0], V[:, 1], V[:, 2]
    theta = np.arccos(np.clip(z, -1.0, 1.0))
    phi = np.arctan2(y, x)
    r = 1.0 + 0.2 * np.sin(3 * theta) * np.cos(2 * phi) + 0.05 * np.cos(theta) * np.sin(phi + 0.7)
    return V * r[:, None]


def midpoint_subdivide(V, F):
    """One level of midpoint subdivision: every triangle -> 4 (orientation kept)."""
    n = len(V)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])  # corner order per face
    Es = np.sort(E, axis=1)
    uniq, inv = np.unique(Es, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    m = len(F)
    mid = n + inv  # new vertex id of each (face, edge) slot
    m01, m12, m20 = mid[:m], mid[m:2 * m], mid[2 * m:]
    Vn = np.concatenate([V, 0.5 * (V[uniq[:, 0]] + V[uniq[:, 1]])])
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    Fn = np.concatenate([
        np.column_stack([a, m01, m20]),
        np.column_stack([m01, b, m12]),
        np.column_stack([m20, m12, c]),
        np.column_stack([m01, m12, m20]),
    ])
    return Vn, Fn


def euler_check(V, F):
    E = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    return len(V) - len(E) + len(F), len(E)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="output OFF path")
    p.add_argument("--target-vertices", type=int, default=100000,
                   help="sphere mode: minimum number of vertices (default 100000)")
    p.add_argument("--from", dest="src", metavar="MESH.off", help="midpoint-subdivide this mesh instead")
    p.add_argument("--levels", type=int, default=1, help="subdivision levels for --from (default 1)")
    a = p.parse_args(argv)

    if a.src:
        V, F = read_off(a.src)
        for _ in range(a.levels):
            V, F = midpoint_subdivide(V, F)
        desc = f"{a.src} midpoint-subdivided x{a.levels}"
    else:
        nu = max(1, math.ceil(math.sqrt(max(a.target_vertices - 2, 0) / 10.0)))
        V, F = geodesic_sphere(nu)
        V = bump(V)
        desc = f"bumpy geodesic sphere, frequency {nu}"
    chi, n_edges = euler_check(V, F)
    write_off(a.out, V, F)
    print(f"{a.out}: {desc}: V={len(V)} E={n_edges} F={len(F)} Euler characteristic={chi}",
          file=sys.stderr)


if __name__ == "__main__":
    main()
