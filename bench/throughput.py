#!/usr/bin/env python3
"""Throughput of `POST /match` on one pair (Python 3.11 standard library only).

    bench/throughput.py --bin target/release/cfm SOURCE.off TARGET.off
        [--workers 1 2] [--requests 12] [--concurrency 4] [--json OUT.json]

For each `--workers W` it starts `BIN serve --addr 127.0.0.1:PORT --workers W --queue 64` on a
free loopback port, uploads the pair and sends `--requests` JSON `/match` requests (default
options) from `--concurrency` client threads, twice:

  cached  the stored pair, whose bases are computed once before the timing starts (each
          request: the pipeline after the eigenbases);
  cold    a fresh pair per request: the source and target with every coordinate moved by a
          relative 1e-9 (a new content hash, so both bases are computed; the maps are those of
          the same shapes), uploaded before the timing starts.

Reports pairs per second (requests / wall time of the batch) and the latency p50 / p99 /
max of the 200 answers; a request that is not answered 200 is counted and reported. Several
binaries can be given (`--bin A --bin B`): each is measured in turn, interleaved per
workers setting, so that they see the same machine.
"""

import argparse
import concurrent.futures
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def read_off(path):
    lines = [line.split() for line in open(path) if line.strip() and not line.startswith("#")]
    assert lines[0][0] == "OFF", path
    nv, nf = int(lines[1][0]), int(lines[1][1])
    verts = [[float(x) for x in line[:3]] for line in lines[2 : 2 + nv]]
    faces = [line[1:4] for line in lines[2 + nv : 2 + nv + nf]]
    return verts, faces


def off_text(verts, faces, scale):
    out = ["OFF", f"{len(verts)} {len(faces)} 0"]
    out += [" ".join(repr(c * scale) for c in v) for v in verts]
    out += ["3 " + " ".join(f) for f in faces]
    return "\n".join(out) + "\n"


def request(url, data=None, content_type=None, timeout=600):
    req = urllib.request.Request(url, data=data, method="POST" if data is not None else "GET")
    if content_type:
        req.add_header("Content-Type", content_type)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def upload(base, text):
    status, body = request(base + "/meshes", text.encode(), "model/off")
    assert status == 201, (status, body[:300])
    return json.loads(body)["id"]


def match(base, src, tgt):
    body = json.dumps({"source": src, "target": tgt}).encode()
    t = time.perf_counter()
    status, _ = request(base + "/match", body, "application/json")
    return status, time.perf_counter() - t


def batch(base, pairs, concurrency):
    t = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(concurrency) as ex:
        results = list(ex.map(lambda p: match(base, *p), pairs))
    wall = time.perf_counter() - t
    lat = sorted(s for status, s in results if status == 200)
    bad = [status for status, _ in results if status != 200]

    def q(p):
        return lat[min(len(lat) - 1, int(p * len(lat)))] if lat else float("nan")

    return {
        "pairs_per_s": len(lat) / wall,
        "p50": statistics.median(lat) if lat else float("nan"),
        "p99": q(0.99),
        "max": lat[-1] if lat else float("nan"),
        "ok": len(lat),
        "not_ok": bad,
        "wall": wall,
    }


def run(binary, workers, meshes, n, concurrency):
    port = free_port()
    log = tempfile.NamedTemporaryFile(prefix="cfm-throughput-", suffix=".log", delete=False)
    cmd = [binary, "serve", "--addr", f"127.0.0.1:{port}", "--workers", str(workers),
           "--queue", "64"]
    proc = subprocess.Popen(cmd, stdout=log, stderr=log)
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(200):
            try:
                if request(base + "/readyz", timeout=2)[0] == 200:
                    break
            except OSError:
                pass
            time.sleep(0.05)
        (vs, fs), (vt, ft) = meshes
        src, tgt = upload(base, off_text(vs, fs, 1.0)), upload(base, off_text(vt, ft, 1.0))
        status, _ = match(base, src, tgt)
        assert status == 200, status
        cached = batch(base, [(src, tgt)] * n, concurrency)
        fresh = [
            (upload(base, off_text(vs, fs, 1 + 1e-9 * (i + 1))),
             upload(base, off_text(vt, ft, 1 + 1e-9 * (i + 1))))
            for i in range(n)
        ]
        cold = batch(base, fresh, concurrency)
        return {"cached": cached, "cold": cold}
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        log.close()
        os.unlink(log.name)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("source")
    ap.add_argument("target")
    ap.add_argument("--bin", action="append", required=True)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--requests", type=int, default=12)
    ap.add_argument("--concurrency", type=int, default=4)
    ap.add_argument("--json")
    a = ap.parse_args()
    meshes = (read_off(a.source), read_off(a.target))
    out = []
    print("binary\tworkers\tcase\tpairs_per_s\tp50_s\tp99_s\tmax_s\tnot_200")
    for w in a.workers:
        for b in a.bin:
            r = run(b, w, meshes, a.requests, a.concurrency)
            for case in ("cached", "cold"):
                x = r[case]
                print(f"{b}\t{w}\t{case}\t{x['pairs_per_s']:.2f}\t{x['p50']:.3f}\t{x['p99']:.3f}"
                      f"\t{x['max']:.3f}\t{len(x['not_ok'])}", flush=True)
                out.append({"binary": b, "workers": w, "case": case, **x})
    if a.json:
        json.dump(out, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    sys.exit(main())
