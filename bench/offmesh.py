"""Minimal ASCII OFF reader/writer shared by the benchmark scripts.

Only numpy is needed (imported lazily by the callers' choice of environment).

Reader quirks handled:
  * header ``OFF`` alone on its line or followed by the counts (``OFF 6890 13776 0``);
    ``COFF``/``NOFF``-style prefixes are accepted (extra vertex columns are ignored);
  * the third header count may be the edge count or 0 (it is ignored);
  * ``#`` comments, blank lines, leading/trailing spaces and tabs, CRLF line ends;
  * scientific notation in coordinates;
  * face lines ``3 i j k`` (0-based) and general polygons ``n i0 i1 ... i{n-1}``,
    the latter fan-triangulated as (i0, i_t, i_{t+1}); trailing per-face colour
    values after the indices are ignored.
"""

import numpy as np


def _data_lines(text):
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if line:
            yield line


def read_off(path):
    """Return (V float64 (n,3), F int64 (m,3)) for an ASCII OFF file."""
    with open(path, "r", encoding="ascii", errors="replace") as fh:
        text = fh.read()
    lines = _data_lines(text)
    try:
        first = next(lines)
    except StopIteration:
        raise ValueError(f"{path}: empty file")
    tokens = first.split()
    if not tokens[0].upper().endswith("OFF"):
        raise ValueError(f"{path}: not an OFF file (header {tokens[0]!r})")
    counts = tokens[1:]
    while len(counts) < 2:
        counts += next(lines).split()
    n_vertices, n_faces = int(counts[0]), int(counts[1])

    V = np.empty((n_vertices, 3), dtype=np.float64)
    for i in range(n_vertices):
        parts = next(lines).split()
        V[i, 0] = float(parts[0])
        V[i, 1] = float(parts[1])
        V[i, 2] = float(parts[2])

    tris = []
    append = tris.append
    for _ in range(n_faces):
        parts = next(lines).split()
        nv = int(parts[0])
        if nv < 3:
            raise ValueError(f"{path}: face with {nv} vertices")
        idx = [int(p) for p in parts[1:1 + nv]]
        if len(idx) != nv:
            raise ValueError(f"{path}: truncated face line {parts!r}")
        if nv == 3:
            append(idx)
        else:
            i0 = idx[0]
            for t in range(1, nv - 1):
                append([i0, idx[t], idx[t + 1]])
    F = np.asarray(tris, dtype=np.int64).reshape(-1, 3)
    if F.size and (F.min() < 0 or F.max() >= n_vertices):
        raise ValueError(f"{path}: face index out of range [0, {n_vertices})")
    return V, F


def write_off(path, V, F):
    """Write an ASCII OFF (triangles only). Coordinates with 17 significant digits."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    with open(path, "w", encoding="ascii") as fh:
        fh.write("OFF\n")
        fh.write(f"{len(V)} {len(F)} 0\n")
        np.savetxt(fh, V, fmt="%.17g")
        np.savetxt(fh, np.column_stack([np.full(len(F), 3, dtype=np.int64), F]), fmt="%d")
