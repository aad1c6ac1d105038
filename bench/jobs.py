#!/usr/bin/env python3
"""Durable jobs on NATS JetStream: jobs/s and latency for 1, 2, 3 replicas, and the NATS
tier's overhead against the embedded default (Python 3.11 standard library only).

    bench/jobs.py --bin target/release/cfm SOURCE.off TARGET.off
        [--replicas 1 2 3] [--jobs 24] [--rounds 2] [--json OUT.json]

Starts a private `nats-server -js` (free port, temporary store), then for each replica count
R starts R `BIN serve --nats URL --workers 1` processes (one job at a time each: the machine's
cores are the cap), uploads the pair to the first, warms the bases on every replica (a
`/spectrum` each: the first computes and stores them in the shared bucket, the others load
them), and submits `--jobs` `match` jobs on the pair round-robin to the replicas at once. The
jobs differ only in `retry_below` (0.5 − i·1e-6: distinct job ids, the same computation), so
each is the default `/match` with cached bases. Reports jobs/s (jobs / from the first
submission to the last finish) and p50 / p99 of the job latency (submission to finish, from
the job records). Replica counts are interleaved over `--rounds`.

Overhead: on one replica with `--nats` and one embedded server (no `--nats`), both warmed, the
median of 40 cached `/spectrum` (k = 100) requests and of 5 JSON `/match` requests on the
stored pair, interleaved; and the latency of one job against the synchronous `/match`.
"""

import argparse
import json
import os
import shutil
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


def call(url, body=None, raw=None, timeout=600):
    data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
    req = urllib.request.Request(url, data=data, method="POST" if data is not None else "GET")
    if body is not None:
        req.add_header("content-type", "application/json")
    with urllib.request.urlopen(req, timeout=timeout) as r:
        return json.loads(r.read())


def wait_port(port, secs=30):
    until = time.time() + secs
    while time.time() < until:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise SystemExit(f"nothing listens on {port}")


def wait_ready(base, secs=60):
    until = time.time() + secs
    while time.time() < until:
        try:
            call(base + "/readyz")
            return
        except Exception:
            time.sleep(0.1)
    raise SystemExit(f"{base} never became ready")


class Procs:
    def __init__(self):
        self.procs = []

    def start(self, args, log):
        p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=open(log, "w"))
        self.procs.append(p)
        return p

    def stop(self, p):
        p.terminate()
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
        self.procs.remove(p)

    def stop_all(self):
        for p in list(self.procs):
            self.stop(p)


def serve(procs, binary, tmp, nats=None, prefix="cfm"):
    port = free_port()
    args = [binary, "serve", "--addr", f"127.0.0.1:{port}", "--workers", "1"]
    if nats:
        # Small caps: JetStream reserves each bucket's cap, and every run has its own buckets.
        args += ["--nats", nats, "--nats-prefix", prefix, "--nats-mesh-bytes", str(256 << 20),
                 "--nats-basis-bytes", str(1 << 30), "--nats-result-bytes", str(256 << 20)]
    p = procs.start(args, os.path.join(tmp, f"serve-{port}.log"))
    wait_port(port)
    base = f"http://127.0.0.1:{port}"
    wait_ready(base)
    return p, base


def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))]


def run_jobs(procs, binary, tmp, nats, replicas, n_jobs, src, tgt, tag):
    servers = [serve(procs, binary, tmp, nats, prefix=tag) for _ in range(replicas)]
    bases = [b for _, b in servers]
    ids = [call(bases[0] + "/meshes?format=off", raw=open(p, "rb").read())["id"] for p in (src, tgt)]
    for b in bases:
        for m in ids:
            call(b + "/spectrum", {"mesh": m, "k": 100})
    t0 = time.time()
    jobs = []
    for i in range(n_jobs):
        body = {"kind": "match", "source": ids[0], "target": ids[1],
                "options": {"retry_below": 0.5 - i * 1e-6}}
        jobs.append(call(bases[i % replicas] + "/jobs", body)["id"])
    records = {}
    while len(records) < n_jobs:
        for j in jobs:
            if j in records:
                continue
            r = call(bases[0] + f"/jobs/{j}")
            if r["state"] in ("done", "failed", "cancelled"):
                assert r["state"] == "done", r
                records[j] = r
        time.sleep(0.05)
    last = max(r["finished_at"] for r in records.values())
    first = min(r["submitted_at"] for r in records.values())
    lat = [r["finished_at"] - r["submitted_at"] for r in records.values()]
    by = {}
    for r in records.values():
        by[r["replica"]] = by.get(r["replica"], 0) + 1
    for p, _ in servers:
        procs.stop(p)
    return {
        "replicas": replicas,
        "jobs": n_jobs,
        "jobs_per_s": n_jobs / (last - first),
        "p50": pct(lat, 0.5),
        "p99": pct(lat, 0.99),
        "wall": time.time() - t0,
        "per_replica": sorted(by.values()),
    }


def overhead(procs, binary, tmp, nats, src, tgt, rnd):
    out = {}
    (pn, nb), (pe, eb) = serve(procs, binary, tmp, nats, prefix=f"ovh{rnd}"), serve(procs, binary, tmp)
    ids = {}
    for b in (nb, eb):
        ids[b] = [call(b + "/meshes?format=off", raw=open(p, "rb").read())["id"] for p in (src, tgt)]
        for m in ids[b]:
            call(b + "/spectrum", {"mesh": m, "k": 100})
    spec = {nb: [], eb: []}
    for _ in range(40):
        for b in (nb, eb):
            t = time.perf_counter()
            call(b + "/spectrum", {"mesh": ids[b][0], "k": 100})
            spec[b].append(time.perf_counter() - t)
    match = {nb: [], eb: []}
    for _ in range(5):
        for b in (nb, eb):
            t = time.perf_counter()
            call(b + "/match", {"source": ids[b][0], "target": ids[b][1]})
            match[b].append(time.perf_counter() - t)
    job = []
    for i in range(3):
        t = time.perf_counter()
        j = call(nb + "/jobs", {"kind": "match", "source": ids[nb][0], "target": ids[nb][1],
                                "options": {"retry_below": 0.4 - i * 1e-6}})["id"]
        while call(nb + f"/jobs/{j}")["state"] != "done":
            time.sleep(0.01)
        job.append(time.perf_counter() - t)
    out["spectrum_cached_nats_ms"] = 1e3 * statistics.median(spec[nb])
    out["spectrum_cached_embedded_ms"] = 1e3 * statistics.median(spec[eb])
    out["match_nats_s"] = statistics.median(match[nb])
    out["match_embedded_s"] = statistics.median(match[eb])
    out["job_match_s"] = statistics.median(job)
    procs.stop(pn)
    procs.stop(pe)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("source")
    ap.add_argument("target")
    ap.add_argument("--bin", default="target/release/cfm")
    ap.add_argument("--replicas", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--jobs", type=int, default=24)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--json")
    a = ap.parse_args()
    nats_bin = shutil.which("nats-server") or "/usr/sbin/nats-server"
    tmp = tempfile.mkdtemp(prefix="cfm-jobs-bench-")
    procs = Procs()
    port = free_port()
    procs.start([nats_bin, "-a", "127.0.0.1", "-p", str(port), "-js", "-sd", tmp + "/js"],
                tmp + "/nats.log")
    wait_port(port)
    nats = f"nats://127.0.0.1:{port}"
    results = {"rounds": [], "overhead": []}
    try:
        for rnd in range(a.rounds):
            for r in a.replicas:
                res = run_jobs(procs, a.bin, tmp, nats, r, a.jobs, a.source, a.target,
                               f"b{rnd}r{r}")
                res["round"] = rnd
                results["rounds"].append(res)
                print(f"round {rnd} replicas {r}: {res['jobs_per_s']:.2f} jobs/s, "
                      f"p50 {res['p50']:.2f} s, p99 {res['p99']:.2f} s, jobs per replica "
                      f"{res['per_replica']}", flush=True)
            o = overhead(procs, a.bin, tmp, nats, a.source, a.target, rnd)
            results["overhead"].append(o)
            print("overhead: " + ", ".join(f"{k} {v:.4g}" for k, v in o.items()), flush=True)
    finally:
        procs.stop_all()
        shutil.rmtree(tmp, ignore_errors=True)
    if a.json:
        json.dump(results, open(a.json, "w"), indent=1)


if __name__ == "__main__":
    sys.exit(main())
