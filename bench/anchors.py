"""Runs the accuracy anchors on one pair: pyFM's two presets and Discrete Optimization.

Usage (inside the bench venv, see bench/setup_venv.sh; the DiscreteOpt package of a clone of
RobinMagnet/SmoothFunctionalMaps, MIT, must be importable, e.g. its folder on PYTHONPATH):

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONPATH=SFM_DIR \\
        python bench/anchors.py SOURCE.off TARGET.off OUT_PREFIX \\
            [--configs pyfm_standard,pyfm_readme,discreteop_bij] [--force]

SOURCE is mesh1 (X), TARGET is mesh2 (Y); both are loaded as bench/pyfm_match.py loads them
(`TriMesh.load(path, area_normalize=True, center=True)`), with one BLAS / OpenMP thread (set
here when absent) and every nearest-neighbour query of DiscreteOpt at n_jobs = 1. Each
configuration writes OUT_PREFIX.CONFIG.json in the layout of `cfm match`:
{"target_to_source": [...], "source_to_target": [...] (DiscreteOpt only), "seconds":
{"total": s, ...parts}, "tool": ..., "config": ...}, so that `cfm eval SOURCE TRUTH MAP.json`
scores it. An existing output is kept and its configuration skipped (cache) unless --force.
Prints one line per configuration: `anchor CONFIG seconds S` (or `anchor CONFIG cached`).

Configurations:
  pyfm_standard   bench/pyfm_match.py --config standard (pyFM 1.3.1: WKS 20 of 100
                  descriptors, K = 20 fit with w_orient = 1, ZoomOut 20 -> 100 step 1,
                  k_process = 100), same code (load_pair, fit, refine imported from there).
  pyfm_readme     bench/pyfm_match.py --config readme (K = 30, ZoomOut 30 -> 110 step 5).
  discreteop_bij  Discrete Optimization (Ren et al. 2021), SmoothFunctionalMaps'
                  `DiscreteOpt.DiscreteOptimization(m1, m2)` with
                  `set_params("bijective_zoomout")` (couple_weight 1, bij_weight 1,
                  orth_coupling, k 20 -> 100 in 16 steps of 5, one inner iteration), then
                  `solve_from_p2p(p2p_21=..., p2p_12=..., n_jobs=1)`; the result is
                  `opt.p2p_21` (and `opt.p2p_12` as source_to_target). Initial maps: the
                  pyfm_standard fit (same meshes, k_process = 100, so eigenvectors up to
                  k = 100 for the schedule) before ZoomOut, i.e. the K = 20 map
                  C12 = model.FM_12 (20 x 20, mesh1 -> mesh2 functions):
                    p2p_21 = model.get_p2p(C12, n_jobs=1)
                           = spectral.FM_to_p2p(C12, Phi1, Phi2): nearest row of Phi1 C12^T for
                             each row of Phi2 (pyFM's default, use_adj=False);
                    p2p_12 = spectral.FM_to_p2p(C12.T, Phi2, Phi1): C12^T used as the map
                             mesh2 -> mesh1 (the adjoint of C12 in these area-orthonormal
                             bases), i.e. nearest row of Phi2 C12 for each row of Phi1.
                  The init point map p2p_21 alone is also written, to
                  OUT_PREFIX.discreteop_bij_init.json, for diagnosis.

Seconds cover everything after the imports. pyfm_readme is timed alone (its own loading and
k_process = 110 spectra). pyfm_standard and discreteop_bij share one loading, spectra and fit
when both run in the same call; that shared part ("load_fit") counts fully in the total of
each, next to "refine" (ZoomOut and point map) or "init" + "solve" (the two initial maps and
DiscreteOpt).
"""

import argparse
import json
import os
import sys
import time

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import pyFM.spectral as spectral  # noqa: E402

from pyfm_match import fit, load_pair, refine  # noqa: E402

CONFIGS = ("pyfm_standard", "pyfm_readme", "discreteop_bij")


def write(path, p2p_21, seconds, tool, config, p2p_12=None):
    d = {"target_to_source": [int(v) for v in p2p_21]}
    if p2p_12 is not None:
        d["source_to_target"] = [int(v) for v in p2p_12]
    d.update({"seconds": seconds, "tool": tool, "config": config})
    with open(path, "w") as fh:
        json.dump(d, fh)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("source")
    ap.add_argument("target")
    ap.add_argument("out_prefix")
    ap.add_argument("--configs", default=",".join(CONFIGS),
                    help="comma-separated subset of " + ", ".join(CONFIGS))
    ap.add_argument("--force", action="store_true", help="rerun configurations already written")
    a = ap.parse_args()
    wanted = [c for c in a.configs.split(",") if c]
    bad = [c for c in wanted if c not in CONFIGS]
    if bad:
        sys.exit(f"unknown configuration(s) {bad}; choose from {CONFIGS}")
    out = {c: f"{a.out_prefix}.{c}.json" for c in CONFIGS}
    todo = []
    for c in CONFIGS:
        if c not in wanted:
            continue
        if os.path.exists(out[c]) and not a.force:
            print(f"anchor {c} cached", flush=True)
        else:
            todo.append(c)

    if "pyfm_readme" in todo:
        t0 = time.perf_counter()
        m1, m2 = load_pair(a.source, a.target)
        p2p = refine(fit(m1, m2, "readme"), "readme")
        secs = time.perf_counter() - t0
        write(out["pyfm_readme"], p2p, {"total": secs}, "pyFM 1.3.1", "readme")
        print(f"anchor pyfm_readme seconds {secs:.3f}", flush=True)

    if "pyfm_standard" in todo or "discreteop_bij" in todo:
        t0 = time.perf_counter()
        m1, m2 = load_pair(a.source, a.target)
        model = fit(m1, m2, "standard")
        load_fit = time.perf_counter() - t0
        c12 = model.FM_12.copy()  # K = 20 fit, before ZoomOut

        if "pyfm_standard" in todo:
            t1 = time.perf_counter()
            p2p = refine(model, "standard")
            ref = time.perf_counter() - t1
            secs = {"total": load_fit + ref, "load_fit": load_fit, "refine": ref}
            write(out["pyfm_standard"], p2p, secs, "pyFM 1.3.1", "standard")
            print(f"anchor pyfm_standard seconds {secs['total']:.3f}", flush=True)

        if "discreteop_bij" in todo:
            from DiscreteOpt import DiscreteOptimization

            t1 = time.perf_counter()
            mesh1, mesh2 = model.mesh1, model.mesh2
            p2p_21 = model.get_p2p(c12, n_jobs=1)
            p2p_12 = spectral.FM_to_p2p(c12.T, mesh2.eigenvectors, mesh1.eigenvectors, n_jobs=1)
            t2 = time.perf_counter()
            init = t2 - t1
            write(f"{a.out_prefix}.discreteop_bij_init.json", p2p_21,
                  {"total": load_fit + init, "load_fit": load_fit, "init": init},
                  "pyFM 1.3.1", "standard fit K=20, no ZoomOut (discreteop_bij init)", p2p_12)
            opt = DiscreteOptimization(mesh1, mesh2)
            opt.set_params("bijective_zoomout")
            opt.solve_from_p2p(p2p_21=p2p_21, p2p_12=p2p_12, n_jobs=1)
            solve = time.perf_counter() - t2
            secs = {"total": load_fit + init + solve, "load_fit": load_fit, "init": init,
                    "solve": solve}
            write(out["discreteop_bij"], opt.p2p_21, secs,
                  "SmoothFunctionalMaps DiscreteOpt + pyFM 1.3.1",
                  "bijective_zoomout from pyFM standard K=20 fit", opt.p2p_12)
            print(f"anchor discreteop_bij seconds {secs['total']:.3f}", flush=True)


if __name__ == "__main__":
    main()
