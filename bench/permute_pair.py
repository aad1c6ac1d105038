"""Writes a permuted, rotated, scaled and translated copy of a pair's target and its truth.

    python bench/permute_pair.py DATA_DIR PAIR_ID OUT_DIR [--seed 1] [--subdivide L]

Reads the pair from DATA_DIR/pairs.tsv (shape_A = source X, shape_B = target Y, ground truth
B -> A). Writes OUT_DIR/PAIR_ID.src.off (A as it is), OUT_DIR/PAIR_ID.tgt.off (B with its
vertices randomly permuted, faces remapped, then rotated by a random rotation, scaled by a
random factor in [0.5, 2] and translated) and OUT_DIR/PAIR_ID.truth.txt (lines
`target_vertex source_vertex` in the new target numbering, 0-based). Prints
`PAIR_ID nv_src nv_tgt n_truth_rows`. Deterministic for a given seed. Output goes outside the
repository (the data is research-licensed).

With --subdivide L both shapes are first midpoint-subdivided L times (each triangle into four,
about 4^L times the vertices, the original vertices keeping their numbers, so the truth rows
stay valid), and the files are named PAIR_ID_sL.*: the large pairs of bench/MATCH.md.
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from make_big_mesh import midpoint_subdivide  # noqa: E402
from offmesh import read_off, write_off  # noqa: E402


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("data")
    ap.add_argument("pair")
    ap.add_argument("out")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--subdivide", type=int, default=0)
    a = ap.parse_args()
    rows = [line.rstrip("\n").split("\t") for line in open(os.path.join(a.data, "pairs.tsv"))]
    head, rows = rows[0], rows[1:]
    rec = [dict(zip(head, r)) for r in rows if r[0] == a.pair]
    if not rec:
        sys.exit(f"unknown pair {a.pair}")
    rec = rec[0]
    va, fa = read_off(os.path.join(a.data, rec["shape_A"]))
    vb, fb = read_off(os.path.join(a.data, rec["shape_B"]))
    for _ in range(a.subdivide):
        va, fa = midpoint_subdivide(va, fa)
        vb, fb = midpoint_subdivide(vb, fb)
    name = a.pair if a.subdivide == 0 else f"{a.pair}_s{a.subdivide}"
    gt = np.loadtxt(os.path.join(a.data, rec["gt_file"]), dtype=np.int64)
    if rec["gt_format"] == "dense":
        pairs = np.column_stack([np.arange(len(gt)), gt])
    else:
        pairs = gt.reshape(-1, 2)
    rng = np.random.default_rng(a.seed)
    perm = rng.permutation(len(vb))  # perm[old] = new
    inv = np.argsort(perm)
    vb_new = vb[inv]
    fb_new = perm[fb]
    rot = random_rotation(rng)
    scale = float(np.exp(rng.uniform(np.log(0.5), np.log(2.0))))
    shift = rng.normal(size=3)
    vb_new = scale * vb_new @ rot.T + shift
    os.makedirs(a.out, exist_ok=True)
    write_off(os.path.join(a.out, f"{name}.src.off"), va, fa)
    write_off(os.path.join(a.out, f"{name}.tgt.off"), vb_new, fb_new)
    truth = np.column_stack([perm[pairs[:, 0]], pairs[:, 1]])
    np.savetxt(os.path.join(a.out, f"{name}.truth.txt"), truth, fmt="%d")
    print(name, len(va), len(vb_new), len(truth))


if __name__ == "__main__":
    main()
