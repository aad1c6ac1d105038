"""Runs pyFM's (pyfmaps 1.3.1) standard matching pipeline on one pair and writes the map.

Usage (inside the bench venv, see bench/setup_venv.sh and bench/match_all.sh):

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 \
        python bench/pyfm_match.py SOURCE.off TARGET.off OUT.json --config standard|readme

SOURCE is mesh1 (X), TARGET is mesh2 (Y). OUT.json gets {"target_to_source": [...],
"seconds": ...} in the layout of `cfm match`, so that `cfm eval` scores both tools the same
way. The printed line is `pyfm CONFIG seconds S`. Seconds cover everything after the imports:
reading both meshes, the spectra, descriptors, the fit, ZoomOut and the point map.

Configurations:
  standard  WKS (100 energies, every 5th kept: 20 descriptors), fit with pyFM's default
            weights plus the orientation term (w_orient = 1) at K = 20, ZoomOut 20 -> 100
            with step 1 (80 iterations), k_process = 100.
  readme    the README quickstart: WKS with subsample_step = 2, K = 30, w_descr = 1,
            w_lap = 0.1, w_dcomm = 1, w_orient = 1, ZoomOut nit = 16, step = 5 (30 -> 110),
            k_process = 110.

bench/anchors.py imports load_pair, fit and refine from here (the same two presets).
"""

import argparse
import json
import os
import time

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

from pyFM.functional import FunctionalMapping  # noqa: E402
from pyFM.mesh import TriMesh  # noqa: E402


def load_pair(source, target):
    """Both meshes as pyFM loads them here: area-normalised and centred."""
    m1 = TriMesh.load(source, area_normalize=True, center=True)
    m2 = TriMesh.load(target, area_normalize=True, center=True)
    return m1, m2


def fit(m1, m2, config):
    """Spectra, descriptors and the fitted functional map of a preset (before ZoomOut)."""
    model = FunctionalMapping(m1, m2)
    if config == "standard":
        model.preprocess(n_descr=100, descr_type="WKS", subsample_step=5, k_process=100,
                         k_descr=100)
        model.fit(K=20, w_descr=1e-1, w_lap=1e-3, w_dcomm=1.0, w_orient=1.0)
    else:
        model.preprocess(descr_type="WKS", subsample_step=2, k_process=110, k_descr=110)
        model.fit(K=30, w_descr=1e0, w_lap=1e-1, w_dcomm=1e0, w_orient=1e0)
    return model


def refine(model, config):
    """The preset's ZoomOut from the fitted map, then the point map (target -> source)."""
    if config == "standard":
        fm = model.zoomout_refine(nit=80, step=1)
    else:
        fm = model.zoomout_refine(nit=16, step=5)
    return model.get_p2p(fm)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("source")
    ap.add_argument("target")
    ap.add_argument("out")
    ap.add_argument("--config", choices=["standard", "readme"], default="standard")
    a = ap.parse_args()
    t0 = time.perf_counter()
    m1, m2 = load_pair(a.source, a.target)
    p2p = refine(fit(m1, m2, a.config), a.config)
    secs = time.perf_counter() - t0
    with open(a.out, "w") as fh:
        json.dump({"target_to_source": [int(v) for v in p2p], "seconds": {"total": secs},
                   "tool": "pyFM 1.3.1", "config": a.config}, fh)
    print(f"pyfm {a.config} seconds {secs:.3f}")


if __name__ == "__main__":
    main()
