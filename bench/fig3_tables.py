#!/usr/bin/env python3
"""Compact Markdown tables from the fig3.json files written by `cfm experiment fig3 --out DIR`.

Usage: fig3_tables.py DIR/fig3.json [...]. Per pair and sigma: AUC (methods x k), then one
cell per method x k with coverage of pi_YX / ||C2C1 - I||_F/sqrt(k) / iterations.
"""
import json
import sys

for path in sys.argv[1:]:
    doc = json.load(open(path))
    print(f"\n<!-- {doc['command']} -->")
    for p in doc["pairs"]:
        recs = p["records"]
        sigmas = sorted({r["sigma"] for r in recs})
        ks = sorted({r["k"] for r in recs})
        methods = []
        for r in recs:
            if r["method"] not in methods:
                methods.append(r["method"])
        for s in sigmas:
            cell = {(r["method"], r["k"]): r for r in recs if r["sigma"] == s}
            print(f"\n**{p['pair']}** (n_X = {p['n_x']}, n_Y = {p['n_y']}), sigma_b = {s}: "
                  "AUC, then coverage(pi_YX) / ||C2C1-I||_F/sqrt(k) / iterations\n")
            print("| method | " + " | ".join(f"k={k}" for k in ks) + " | "
                  + " | ".join(f"k={k} diag" for k in ks) + " |")
            print("|---" * (1 + 2 * len(ks)) + "|")
            for m in methods:
                a = [f"{cell[(m, k)]['auc']:.3f}" if (m, k) in cell else "-" for k in ks]
                d = [f"{cell[(m, k)]['coverage_yx']:.2f} / {cell[(m, k)]['coupling_residual_rel']:.1e}"
                     f" / {cell[(m, k)]['iterations']}" if (m, k) in cell else "-" for k in ks]
                print(f"| {m} | " + " | ".join(a) + " | " + " | ".join(d) + " |")
