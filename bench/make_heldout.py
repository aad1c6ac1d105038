"""Builds held-out pairs from the development data, for checking rules picked on the five pairs.

    python bench/make_heldout.py DATA_DIR OUT_DATA_DIR

Writes OUT_DATA_DIR/pairs.tsv, meshes and ground truth in the layout of DATA_DIR (same
conventions: ground truth from B to A, 0-based), so that `bench/permute_pair.py OUT_DATA_DIR
PAIR OUT` permutes, rotates and scales them like the development pairs. Nothing goes into the
repository (the data is research-licensed). The pairs were fixed before any result on them was
looked at:

* `faust_000_021k`, `faust_012_001k`: a FAUST registration (6890 vertices) against a BCICP 5K
  remeshing of another subject (different connectivity, subject and pose). Ground truth via
  `corres/sampleID.vts` (template vertex behind each reference point; all registrations share
  the template numbering) and the 5K shape's `.vts`.
* `lion_cat`: the cat/lion pair reversed (source lion, target cat); the ground truth is the
  lion -> cat file read backwards, so it covers only the 2318 cat vertices it hits.
* `wolf_stretch`: wolf 0 against wolf 1 stretched 1.3x along its first principal axis and
  0.8x along its third (a global non-isometric deformation). Identity ground truth.
* `horse_taper`: horse 0 against horse 7 whose cross-section is scaled linearly from 0.7x to
  1.3x along its first principal axis (a smooth, non-uniform, non-isometric deformation).
* `cat_taper`: the cat against a tapered copy of itself (0.75x to 1.25x along the first
  principal axis). Identity ground truth; same connectivity.
"""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from offmesh import read_off, write_off  # noqa: E402


def vts(path):
    return np.loadtxt(path, dtype=np.int64) - 1


def principal_frame(v):
    c = v.mean(axis=0)
    _, _, vt = np.linalg.svd(v - c, full_matrices=False)
    return c, vt  # rows of vt: axes by decreasing extent


def stretch(v, s1, s2, s3):
    c, ax = principal_frame(v)
    local = (v - c) @ ax.T
    local *= np.array([s1, s2, s3])
    return c + local @ ax


def taper(v, lo, hi):
    c, ax = principal_frame(v)
    local = (v - c) @ ax.T
    t = local[:, 0]
    t = (t - t.min()) / (t.max() - t.min())
    s = lo + (hi - lo) * t
    local[:, 1] *= s
    local[:, 2] *= s
    return c + local @ ax


def main():
    data, out = sys.argv[1], sys.argv[2]
    os.makedirs(os.path.join(out, "gt"), exist_ok=True)
    rows = []

    def save_mesh(name, v, f):
        path = os.path.join(out, name)
        write_off(path, v, f)
        return name

    def add(pair, a_name, b_name, gt, fmt, na, nb):
        gt_name = f"gt/{pair}.txt"
        np.savetxt(os.path.join(out, gt_name), gt, fmt="%d")
        rows.append([pair, a_name, b_name, gt_name, fmt, str(na), str(nb)])

    sample = vts(os.path.join(data, "faust_5k_remeshed/corres/sampleID.vts"))
    for a_id, b_id in [("000", "021"), ("012", "001")]:
        va, fa = read_off(os.path.join(data, f"faust/tr_reg_{a_id}.off"))
        vb, fb = read_off(os.path.join(data, f"faust_5k_remeshed/tr_reg_{b_id}.off"))
        b_rows = vts(os.path.join(data, f"faust_5k_remeshed/corres/tr_reg_{b_id}.vts"))
        pair = f"faust_{a_id}_{b_id}k"
        an = save_mesh(f"{pair}.A.off", va, fa)
        bn = save_mesh(f"{pair}.B.off", vb, fb)
        add(pair, an, bn, np.column_stack([b_rows, sample]), "pairs", len(va), len(vb))

    cat, fcat = read_off(os.path.join(data, "nonisometric_pyfm/cat-00.off"))
    lion, flion = read_off(os.path.join(data, "nonisometric_pyfm/lion-00.off"))
    lion2cat = np.loadtxt(os.path.join(data, "nonisometric_pyfm/lion2cat"), dtype=np.int64)
    an = save_mesh("lion_cat.A.off", lion, flion)
    bn = save_mesh("lion_cat.B.off", cat, fcat)
    add("lion_cat", an, bn, np.column_stack([lion2cat, np.arange(len(lion))]), "pairs",
        len(lion), len(cat))

    w0, fw0 = read_off(os.path.join(data, "tosca/wolf0.off"))
    w1, fw1 = read_off(os.path.join(data, "tosca/wolf1.off"))
    an = save_mesh("wolf_stretch.A.off", w0, fw0)
    bn = save_mesh("wolf_stretch.B.off", stretch(w1, 1.3, 1.0, 0.8), fw1)
    add("wolf_stretch", an, bn, np.arange(len(w1)), "dense", len(w0), len(w1))

    h0, fh0 = read_off(os.path.join(data, "tosca/horse0.off"))
    h7, fh7 = read_off(os.path.join(data, "tosca/horse7.off"))
    an = save_mesh("horse_taper.A.off", h0, fh0)
    bn = save_mesh("horse_taper.B.off", taper(h7, 0.7, 1.3), fh7)
    add("horse_taper", an, bn, np.arange(len(h7)), "dense", len(h0), len(h7))

    an = save_mesh("cat_taper.A.off", cat, fcat)
    bn = save_mesh("cat_taper.B.off", taper(cat, 0.75, 1.25), fcat)
    add("cat_taper", an, bn, np.arange(len(cat)), "dense", len(cat), len(cat))

    with open(os.path.join(out, "pairs.tsv"), "w") as fh:
        fh.write("pair_id\tshape_A\tshape_B\tgt_file\tgt_format\tnv_A\tnv_B\n")
        for r in rows:
            fh.write("\t".join(r) + "\n")
    for r in rows:
        print(r[0], r[5], r[6])


if __name__ == "__main__":
    main()
