#!/usr/bin/env python3
"""Small synthetic triangle meshes as OFF or OBJ text, Python standard library only.

Used by bench/load.py and .ci/schemathesis.sh (no numpy needed, unlike make_big_mesh.py).

    synthmesh.py icosphere --level 3 --out sphere.off       # 10*4^L + 2 vertices (L=3: 642)
    synthmesh.py torus --major 48 --minor 24 --out t.obj     # major*minor vertices, closed
    synthmesh.py torus --major 48 --minor 24 --moved --seed 1 --out t2.off
    synthmesh.py big-obj --vertices 200000 --bytes 60000000 --out big.obj

* `icosphere`: an icosahedron, each triangle split in four L times, projected on the sphere and
  bumped radially (r = 1 + 0.15 sin 3θ cos 2φ + 0.05 cos θ), so it is not symmetric.
* `torus`: a closed genus-1 grid torus (R = 1, r = 0.35) with an off-centre bump.
* `--moved`: the same shape rotated, translated and with its vertices permuted (seeded), so
  that the original and the moved copy form a real correspondence pair.
* `big-obj`: a torus of about `--vertices` vertices written as OBJ whose coordinates carry many
  digits and whose comment lines pad the file to about `--bytes` bytes (a large but valid
  upload). The format of `--out` follows its extension (`.off` or `.obj`).
"""

import argparse
import math
import random
import sys


def icosphere(level):
    t = (1.0 + math.sqrt(5.0)) / 2.0
    verts = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
             (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    verts = [_unit(v) for v in verts]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
             (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
             (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    for _ in range(level):
        mid = {}

        def midpoint(a, b):
            key = (a, b) if a < b else (b, a)
            if key not in mid:
                pa, pb = verts[a], verts[b]
                verts.append(_unit(((pa[0] + pb[0]) / 2, (pa[1] + pb[1]) / 2, (pa[2] + pb[2]) / 2)))
                mid[key] = len(verts) - 1
            return mid[key]

        new = []
        for a, b, c in faces:
            ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
            new += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new
    out = []
    for x, y, z in verts:
        theta = math.acos(max(-1.0, min(1.0, z)))
        phi = math.atan2(y, x)
        r = 1.0 + 0.15 * math.sin(3 * theta) * math.cos(2 * phi) + 0.05 * math.cos(theta)
        out.append((r * x, r * y, r * z))
    return out, faces


def _unit(v):
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    return (v[0] / n, v[1] / n, v[2] / n)


def torus(major, minor, big_r=1.0, small_r=0.35):
    verts = []
    for i in range(major):
        u = 2 * math.pi * i / major
        for j in range(minor):
            v = 2 * math.pi * j / minor
            # an off-centre bump breaks the symmetries of the torus
            d2 = (u - 1.0) ** 2 + (v - 0.5) ** 2
            rr = small_r * (1.0 + 0.4 * math.exp(-d2 / 0.15))
            verts.append(((big_r + rr * math.cos(v)) * math.cos(u),
                          (big_r + rr * math.cos(v)) * math.sin(u),
                          rr * math.sin(v)))
    faces = []
    for i in range(major):
        i2 = (i + 1) % major
        for j in range(minor):
            j2 = (j + 1) % minor
            a, b, c, d = i * minor + j, i2 * minor + j, i2 * minor + j2, i * minor + j2
            faces += [(a, b, c), (a, c, d)]
    return verts, faces


def moved(verts, faces, seed):
    """Rotated, translated, vertex-permuted copy (faces keep their orientation)."""
    rng = random.Random(seed)
    ax = _unit((rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)))
    ang = rng.uniform(0.3, 2.5)
    c, s = math.cos(ang), math.sin(ang)
    x, y, z = ax
    rot = [[c + x * x * (1 - c), x * y * (1 - c) - z * s, x * z * (1 - c) + y * s],
           [y * x * (1 - c) + z * s, c + y * y * (1 - c), y * z * (1 - c) - x * s],
           [z * x * (1 - c) - y * s, z * y * (1 - c) + x * s, c + z * z * (1 - c)]]
    shift = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-2, 2))
    perm = list(range(len(verts)))
    rng.shuffle(perm)  # new index of old vertex i is perm[i]
    out = [None] * len(verts)
    for i, p in enumerate(verts):
        out[perm[i]] = tuple(sum(rot[r][k] * p[k] for k in range(3)) + shift[r] for r in range(3))
    return out, [(perm[a], perm[b], perm[c]) for a, b, c in faces]


def off_text(verts, faces):
    lines = ["OFF", f"{len(verts)} {len(faces)} 0"]
    lines += [f"{x:.9g} {y:.9g} {z:.9g}" for x, y, z in verts]
    lines += [f"3 {a} {b} {c}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def obj_text(verts, faces):
    lines = ["# synthmesh"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in verts]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def write_big_obj(path, vertices, target_bytes):
    """A torus of about `vertices` vertices as OBJ padded to about `target_bytes` bytes.

    Coordinates are printed with 20 decimals followed by zeros (exact same value), and every
    vertex line is followed by a comment line when more padding is needed."""
    minor = max(3, int(math.sqrt(vertices / 2.0)))
    major = max(3, vertices // minor)
    verts, faces = torus(major, minor)
    face_bytes = sum(len(f"f {a + 1} {b + 1} {c + 1}\n") for a, b, c in faces)
    digits = 20
    base_line = len(f"v {0.0:.{digits}f} {0.0:.{digits}f} {0.0:.{digits}f}\n") + 3
    per_vertex = max(0, (target_bytes - face_bytes) // len(verts) - base_line)
    # half of the padding as trailing zeros of the coordinates, the rest as a comment line
    zeros = min(per_vertex // 6, 40)
    comment = max(0, per_vertex - 3 * zeros - 3)
    pad = "0" * zeros
    note = "# " + "x" * max(0, comment - 3) if comment >= 4 else None
    with open(path, "w") as f:
        f.write("# large upload test mesh (synthmesh.py big-obj)\n")
        for x, y, z in verts:
            f.write(f"v {x:.{digits}f}{pad} {y:.{digits}f}{pad} {z:.{digits}f}{pad}\n")
            if note:
                f.write(note + "\n")
        for a, b, c in faces:
            f.write(f"f {a + 1} {b + 1} {c + 1}\n")
    return len(verts), len(faces)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="kind", required=True)
    a = sub.add_parser("icosphere")
    a.add_argument("--level", type=int, default=3)
    b = sub.add_parser("torus")
    b.add_argument("--major", type=int, default=48)
    b.add_argument("--minor", type=int, default=24)
    c = sub.add_parser("big-obj")
    c.add_argument("--vertices", type=int, default=200000)
    c.add_argument("--bytes", type=int, default=60_000_000)
    for p in (a, b):
        p.add_argument("--moved", action="store_true")
        p.add_argument("--seed", type=int, default=1)
    for p in (a, b, c):
        p.add_argument("--out", required=True)
    args = ap.parse_args()
    if args.kind == "big-obj":
        nv, nf = write_big_obj(args.out, args.vertices, args.bytes)
        print(f"{args.out}: {nv} vertices, {nf} faces", file=sys.stderr)
        return
    verts, faces = icosphere(args.level) if args.kind == "icosphere" else torus(args.major, args.minor)
    if args.moved:
        verts, faces = moved(verts, faces, args.seed)
    text = obj_text(verts, faces) if args.out.endswith(".obj") else off_text(verts, faces)
    with open(args.out, "w") as f:
        f.write(text)
    print(f"{args.out}: {len(verts)} vertices, {len(faces)} faces", file=sys.stderr)


if __name__ == "__main__":
    main()
