"""Tests of the Python module against closed forms, the `cfm` command and pyFM's loader.

CFM_BIN names the `cfm` binary to compare with (python/ci.sh passes the release build); the
tests that need it skip when it is absent.
"""

import json
import os
import subprocess
import threading
import time

import numpy as np
import pytest

import cfm

BIN = os.environ.get("CFM_BIN", "")


def need_bin():
    if not (BIN and os.access(BIN, os.X_OK)):
        pytest.skip("CFM_BIN is not an executable cfm binary")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo pair of `cfm demo` (2562 vertices each, a known correspondence)."""
    need_bin()
    out = tmp_path_factory.mktemp("demo")
    subprocess.run([BIN, "demo", "--out", str(out)], check=True, capture_output=True)
    return out


def octahedron():
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                  [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return v, f


def test_spectrum_is_d_orthonormal_with_a_zero_first_eigenvalue(demo):
    v, f = cfm.read_mesh(demo / "source.off")
    assert v.shape == (2562, 3) and f.shape == (5120, 3) and f.dtype == np.int64
    s = cfm.spectrum(v, f, k=30)
    lam, phi, mass = s["eigenvalues"], s["eigenvectors"], s["mass"]
    assert lam.shape == (30,) and phi.shape == (2562, 30) and mass.shape == (2562,)
    assert abs(lam[0]) < 1e-8 and np.all(np.diff(lam) >= -1e-12)
    gram = phi.T @ (mass[:, None] * phi)
    assert np.abs(gram - np.eye(30)).max() < 1e-8
    # The lumped mass sums to the area; the residual of S phi = lambda D phi is not
    # available here, the CLI's eigenvalues are.
    out = subprocess.run([BIN, "spectrum", str(demo / "source.off"), "--k", "30"],
                         check=True, capture_output=True)
    cli = json.loads(out.stdout)
    np.testing.assert_allclose(lam, cli["eigenvalues"], rtol=1e-9, atol=1e-12)


def test_scaling_a_mesh_scales_its_eigenvalues(demo):
    v, f = cfm.read_mesh(demo / "source.off")
    a = cfm.spectrum(v, f, k=12)["eigenvalues"]
    b = cfm.spectrum(2.0 * v, f, k=12)["eigenvalues"]
    np.testing.assert_allclose(b[1:], a[1:] / 4.0, rtol=1e-8)


def test_match_equals_the_command_bit_for_bit(demo):
    src, tgt = demo / "source.off", demo / "target.off"
    vx, fx = cfm.read_mesh(src)
    vy, fy = cfm.read_mesh(tgt)
    r = cfm.match(vx, fx, vy, fy, k=40, k_init=12, threads=1)
    out = subprocess.run([BIN, "match", str(src), str(tgt), "--k", "40", "--k-init", "12",
                          "--threads", "1"], check=True, capture_output=True)
    cli = json.loads(out.stdout)
    assert r["target_to_source"].dtype == np.int64
    assert r["target_to_source"].tolist() == cli["target_to_source"]
    assert r["source_to_target"].tolist() == cli["source_to_target"]
    assert r["c1"].shape == (40, 40)
    assert r["c1"].ravel().tolist() == cli["c1"]["data"]
    assert r["c2"].ravel().tolist() == cli["c2"]["data"]
    assert r["diagnostics"]["orientation"] == cli["diagnostics"]["orientation"]
    # And the map is right: the truth file of the demo, target vertex -> source vertex.
    truth = np.loadtxt(demo / "truth.txt", dtype=np.int64)
    t2s = r["target_to_source"]
    vx_t, vx_p = vx[truth[:, 1]], vx[t2s[truth[:, 0]]]
    scale = np.sqrt((vx.max(0) - vx.min(0)).prod() ** (2 / 3))
    assert np.linalg.norm(vx_t - vx_p, axis=1).mean() / scale < 0.05


def test_pyfm_loader_output_gives_the_same_map(demo):
    mesh = pytest.importorskip("pyFM.mesh")
    src, tgt = demo / "source.off", demo / "target.off"
    m1, m2 = mesh.TriMesh.load(str(src)), mesh.TriMesh.load(str(tgt))
    r = cfm.match(m1.vertices, m1.faces, m2.vertices, m2.faces, k=40, k_init=12, threads=1)
    out = subprocess.run([BIN, "match", str(src), str(tgt), "--k", "40", "--k-init", "12",
                          "--threads", "1"], check=True, capture_output=True)
    cli = json.loads(out.stdout)
    assert r["target_to_source"].tolist() == cli["target_to_source"]
    assert r["c1"].ravel().tolist() == cli["c1"]["data"]


def test_errors_carry_the_library_messages():
    v, f = octahedron()
    with pytest.raises(ValueError, match=r"vertices must be \(n, 3\)"):
        cfm.spectrum(v[:, :2], f, k=3)
    bad = f.copy()
    bad[3, 1] = 17
    with pytest.raises(ValueError, match="17"):
        cfm.spectrum(v, bad, k=3)
    with pytest.raises(ValueError, match="face 2 has the vertex index -1"):
        cfm.spectrum(v, np.where(np.arange(24).reshape(8, 3) == 7, -1, f), k=3)
    with pytest.raises(ValueError, match="k"):
        cfm.match(v, f, v, f, k=50)
    with pytest.raises(TypeError, match="unexpected keyword argument 'kk'"):
        cfm.match(v, f, v, f, kk=3)
    with pytest.raises(ValueError, match="method: one of"):
        cfm.match(v, f, v, f, method="magic")
    with pytest.raises(OSError):
        cfm.read_mesh("/nonexistent/mesh.off")


def test_the_gil_is_released_while_matching(demo):
    vx, fx = cfm.read_mesh(demo / "source.off")
    vy, fy = cfm.read_mesh(demo / "target.off")
    ticks = [0]
    done = threading.Event()

    def count():
        while not done.is_set():
            ticks[0] += 1
            time.sleep(0.001)

    t = threading.Thread(target=count)
    t.start()
    t0 = time.perf_counter()
    cfm.match(vx, fx, vy, fy, k=40, k_init=12)
    seconds = time.perf_counter() - t0
    done.set()
    t.join()
    # With the GIL held the counter would stand still for the whole call.
    assert ticks[0] > 0.3 * seconds / 0.0012, (ticks[0], seconds)
