#!/usr/bin/env python3
"""Time scipy's eigsh (ARPACK, shift-invert) on the cotangent Laplacian of OFF meshes.

The generalized problem is  S phi = lambda D phi  with
  S  cotangent stiffness (PSD sign): for every triangle f and corner i with opposite
     edge (j, k), w = 0.5 * cot(theta_i), cot(theta_i) = (l_j^2 + l_k^2 - l_i^2) / (4 A_f);
     S[j,k] -= w, S[k,j] -= w, S[j,j] += w, S[k,k] += w;
  D  lumped mass, D[i,i] = one third of the area of the triangles around vertex i.

The timed call is exactly
    scipy.sparse.linalg.eigsh(S, k=k, M=D, sigma=-1e-8*tr(S)/tr(D), which='LM')
(shift-invert mode with tol=0, i.e. machine precision, as in the tools people use).
Only that call is timed; matrix assembly (and OFF reading) is reported separately.

Usage:
  scipy_eigsh.py MESH.off [MESH2.off ...] --k 100 200 [--repeat 3] [--threads 1]
                 [--json out.json] [--check-reference spectra_k200.json]

Output: a JSON list with one record per (mesh, k), on stdout or in --json.
Progress and the reference check go to stderr.
"""

import argparse
import os
import sys


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("meshes", nargs="+", metavar="MESH.off")
    p.add_argument("--k", type=int, nargs="+", default=[100], help="number(s) of eigenpairs")
    p.add_argument("--repeat", type=int, default=1, help="timed eigsh calls per (mesh, k)")
    p.add_argument("--threads", type=int, default=1, help="BLAS/OpenMP threads (default 1)")
    p.add_argument("--json", metavar="OUT", help="write the JSON list here instead of stdout")
    p.add_argument("--check-reference", metavar="PATH",
                   help="reference spectra JSON (e.g. spectra_k200.json); compare the "
                        "eigenvalues of every mesh present in it (matched by SHA-256 or path)")
    p.add_argument("--reference-tol", type=float, default=1e-8,
                   help="max relative eigenvalue difference accepted by --check-reference "
                        "(exit status 3 if exceeded; default 1e-8)")
    p.add_argument("--all-eigenvalues", action="store_true",
                   help="include all k eigenvalues in the output (field 'eigenvalues')")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p.parse_args(argv)


ARGS = parse_args()
# Thread limits must be in the environment before numpy/scipy load their BLAS.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = str(ARGS.threads)

import hashlib  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402
from threadpoolctl import threadpool_info, threadpool_limits  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from offmesh import read_off  # noqa: E402


def log(*a):
    if not ARGS.quiet:
        print(*a, file=sys.stderr, flush=True)


def cotangent_matrices(V, F):
    """Return (S csc, D dia-as-csc, total_area) for a triangle mesh."""
    n = len(V)
    p0, p1, p2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    # Edge opposite corner c: e0 = p2-p1 (opp 0), e1 = p0-p2 (opp 1), e2 = p1-p0 (opp 2).
    e0, e1, e2 = p2 - p1, p0 - p2, p1 - p0
    l0 = np.einsum("ij,ij->i", e0, e0)
    l1 = np.einsum("ij,ij->i", e1, e1)
    l2 = np.einsum("ij,ij->i", e2, e2)
    area = 0.5 * np.linalg.norm(np.cross(e2, -e1), axis=1)  # |(p1-p0) x (p2-p0)| / 2
    if np.any(area <= 0):
        bad = int(np.count_nonzero(area <= 0))
        raise ValueError(f"{bad} degenerate (zero-area) triangles")
    inv4a = 1.0 / (4.0 * area)
    # w_c = 0.5 * cot(theta_c), cot(theta_c) = (l_j^2 + l_k^2 - l_c^2) / (4 A)
    w0 = 0.5 * (l1 + l2 - l0) * inv4a  # corner 0, edge (1,2)
    w1 = 0.5 * (l2 + l0 - l1) * inv4a  # corner 1, edge (2,0)
    w2 = 0.5 * (l0 + l1 - l2) * inv4a  # corner 2, edge (0,1)
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    J = np.concatenate([b, c, c, a, a, b])  # off-diagonal (j,k) and (k,j)
    K = np.concatenate([c, b, a, c, b, a])
    W = np.concatenate([w0, w0, w1, w1, w2, w2])
    rows = np.concatenate([J, J])
    cols = np.concatenate([K, J])
    vals = np.concatenate([-W, W])  # off-diagonals -w, diagonals +w (each (j,k) pair once per side)
    S = sp.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsc()
    S.sum_duplicates()
    mass = np.bincount(F.ravel(), weights=np.repeat(area / 3.0, 3), minlength=n)
    D = sp.diags(mass, 0, shape=(n, n), format="csc")
    return S, D, float(area.sum())


def residuals(S, D, evals, evecs):
    """Max relative residual and D-orthonormality error.

    relative residual of pair i:  ||S phi - lambda D phi||_2 / (||S||_1 + |lambda| ||D||_1) / ||phi||_2
    (backward-error style, well defined for the ~0 first eigenvalue).
    Also returns the max over i >= 1 of ||S phi - lambda D phi|| / (|lambda| ||D phi||).
    """
    SP = S @ evecs
    DP = D @ evecs
    R = SP - DP * evals[None, :]
    rnorm = np.linalg.norm(R, axis=0)
    pnorm = np.linalg.norm(evecs, axis=0)
    s1 = spla.norm(S, 1)
    d1 = spla.norm(D, 1)
    backward = rnorm / ((s1 + np.abs(evals) * d1) * pnorm)
    lam_rel = rnorm[1:] / (np.abs(evals[1:]) * np.linalg.norm(DP[:, 1:], axis=0))
    G = evecs.T @ DP
    orth = np.abs(G - np.eye(G.shape[0])).max()
    return float(backward.max()), float(lam_rel.max()) if lam_rel.size else 0.0, float(orth)


def sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def peak_rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def load_reference(path):
    with open(path) as fh:
        ref = json.load(fh)
    entries = ref["meshes"] if isinstance(ref, dict) else ref
    return entries


def find_reference(entries, mesh_path, digest):
    norm = os.path.abspath(mesh_path).replace(os.sep, "/")
    for e in entries:
        if e.get("sha256") == digest:
            return e
    for e in entries:
        if norm.endswith("/" + e["mesh"]):
            return e
    return None


def compare_eigenvalues(ours, ref):
    """Max relative difference over indices 1..m-1, abs difference of index 0 / lambda_1."""
    m = min(len(ours), len(ref))
    a = np.asarray(ours[:m], dtype=np.float64)
    b = np.asarray(ref[:m], dtype=np.float64)
    rel = np.abs(a[1:] - b[1:]) / np.abs(b[1:])
    worst = int(np.argmax(rel)) + 1 if rel.size else 0
    return {
        "compared": m,
        "max_relative_difference": float(rel.max()) if rel.size else 0.0,
        "worst_index": worst,
        "lambda0_abs_difference_over_lambda1": float(abs(a[0] - b[0]) / abs(b[1])) if m > 1 else 0.0,
    }


def main():
    ref_entries = load_reference(ARGS.check_reference) if ARGS.check_reference else None
    results = []
    ref_failed = False
    with threadpool_limits(limits=ARGS.threads):
        blas = [{"internal_api": i.get("internal_api"), "num_threads": i.get("num_threads"),
                 "version": i.get("version")} for i in threadpool_info()]
        for mesh in ARGS.meshes:
            t0 = time.perf_counter()
            V, F = read_off(mesh)
            t_read = time.perf_counter() - t0
            t0 = time.perf_counter()
            S, D, total_area = cotangent_matrices(V, F)
            sigma = -1e-8 * S.diagonal().sum() / D.diagonal().sum()
            t_assemble = time.perf_counter() - t0
            digest = sha256(mesh)
            log(f"{mesh}: n={len(V)} faces={len(F)} area={total_area:.6g} "
                f"read {t_read:.2f}s assemble {t_assemble:.3f}s sigma={sigma:.3e}")
            for k in ARGS.k:
                times, cpu_times = [], []
                evals = evecs = None
                for r in range(ARGS.repeat):
                    c0 = time.process_time()
                    t0 = time.perf_counter()
                    evals, evecs = spla.eigsh(S, k=k, M=D, sigma=sigma, which="LM")
                    dt = time.perf_counter() - t0
                    dc = time.process_time() - c0
                    times.append(dt)
                    cpu_times.append(dc)
                    log(f"  k={k} run {r + 1}/{ARGS.repeat}: eigsh {dt:.3f}s wall, {dc:.3f}s cpu")
                order = np.argsort(evals)
                evals, evecs = evals[order], evecs[:, order]
                res_backward, res_lambda, orth = residuals(S, D, evals, evecs)
                rec = {
                    "mesh": mesh,
                    "sha256": digest,
                    "n_vertices": int(len(V)),
                    "n_faces": int(len(F)),
                    "total_area": total_area,
                    "k": k,
                    "threads": ARGS.threads,
                    "repeat": ARGS.repeat,
                    "sigma": float(sigma),
                    "seconds": {
                        "read_off": t_read,
                        "assemble": t_assemble,
                        "eigsh_best": min(times),
                        "eigsh_median": statistics.median(times),
                        "eigsh_all": times,
                        "eigsh_cpu_best": min(cpu_times),
                        "eigsh_cpu_all": cpu_times,
                    },
                    "max_relative_residual": res_backward,
                    "max_residual_over_lambda_D_phi": res_lambda,
                    "max_orthonormality_error": orth,
                    "eigenvalues_first5": [float(x) for x in evals[:5]],
                    "peak_rss_mib_so_far": peak_rss_mib(),
                }
                if ARGS.all_eigenvalues:
                    rec["eigenvalues"] = [float(x) for x in evals]
                if ref_entries is not None:
                    ref = find_reference(ref_entries, mesh, digest)
                    if ref is not None:
                        cmp = compare_eigenvalues(evals, ref["eigenvalues"])
                        cmp["reference_mesh"] = ref["mesh"]
                        cmp["sha256_match"] = ref.get("sha256") == digest
                        cmp["ok"] = cmp["max_relative_difference"] <= ARGS.reference_tol
                        rec["reference_check"] = cmp
                        ref_failed |= not cmp["ok"]
                        print(f"reference check {ref['mesh']} k={k}: compared {cmp['compared']} "
                              f"eigenvalues, max relative difference (indices 1..) = "
                              f"{cmp['max_relative_difference']:.3e} at index {cmp['worst_index']}"
                              f" -> {'OK' if cmp['ok'] else 'FAIL'} (tol {ARGS.reference_tol:g})",
                              file=sys.stderr, flush=True)
                    else:
                        print(f"reference check: {mesh} not in {ARGS.check_reference}",
                              file=sys.stderr, flush=True)
                results.append(rec)
                log(f"  k={k}: best {min(times):.3f}s median {statistics.median(times):.3f}s "
                    f"residual {res_backward:.2e} orth {orth:.2e} "
                    f"evals[:5]={[round(float(x), 6) for x in evals[:5]]}")
                del evecs
    meta = {"python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__, "blas": blas, "machine": platform.machine(),
            "cpu_count": os.cpu_count(), "loadavg_at_end": list(os.getloadavg())}
    for rec in results:
        rec["env"] = meta
    text = json.dumps(results, indent=1)
    if ARGS.json:
        with open(ARGS.json, "w") as fh:
            fh.write(text + "\n")
        log(f"wrote {ARGS.json}")
    else:
        print(text)
    return 3 if ref_failed else 0


if __name__ == "__main__":
    sys.exit(main())
