"""The DNS drag of static random arrays at the paper's bed-average state, against Beetstra.

    python benchmarks/static_arrays.py [--phi 0.437] [--re 33.3] [--d-over-dx 6.5 8 10 13]
        [--mdf 1 3] [--seeds 5] [--spheres 64] [--out benchmarks/results/static_arrays.jsonl]

Each (d/dx, forcing passes, seed) is one ``fluidbed validate random-array`` run to steady state
(float32, relative force change per chunk < 1e-4), appended to ``--out`` as one JSON line; rows
already in the file are not rerun, so the sweep can be stopped and continued. The table gives, per
resolution and forcing passes, the mean over seeds of F_DNS / F_Beetstra (convention A, the drag
per sphere over 3 pi mu d U_s) with its standard error (standard deviation over seeds / sqrt(n)),
and the trend with d/dx. phi = 0.437 and Re = rho d U0 / mu = 33.3 are the paper's bed average
(porosity 0.563, U0 = 0.5 m/s, air, d = 1 mm).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from fluidbed_jax.cases import random_array


def _key(r):
    p = r["params"]
    return (round(p["phi"], 6), round(p["re"], 6), p["target_d_over_dx"], p["mdf"], p["seed"], p["spheres"])


def table(rows, phi, re, spheres):
    groups = {}
    for r in rows:
        p = r["params"]
        if round(p["phi"], 6) != round(phi, 6) or round(p["re"], 6) != round(re, 6) or p["spheres"] != spheres:
            continue
        groups.setdefault((p["target_d_over_dx"], p["mdf"]), []).append(r)
    out = []
    for (res, mdf), rs in sorted(groups.items()):
        f = np.array([r["measured"]["F"] / r["reference"]["beetstra"] for r in rs])
        se = float(np.std(f, ddof=1) / math.sqrt(len(f))) if len(f) > 1 else math.nan
        out.append({"d_over_dx": rs[0]["params"]["d_over_dx"], "target_d_over_dx": res, "mdf": mdf, "seeds": len(f),
                    "F_over_beetstra": float(np.mean(f)), "standard_error": se,
                    "F": float(np.mean([r["measured"]["F"] for r in rs])), "beetstra": rs[0]["reference"]["beetstra"],
                    "tenneti": rs[0]["reference"]["tenneti"], "tang": rs[0]["reference"]["tang"],
                    "cells": rs[0]["params"]["cells"], "wall_s_median": float(np.median([r["wall_s"] for r in rs]))})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--phi", type=float, default=0.437)
    ap.add_argument("--re", type=float, default=33.3)
    ap.add_argument("--d-over-dx", type=float, nargs="+", default=[6.5, 8.0, 10.0, 13.0])
    ap.add_argument("--mdf", type=int, nargs="+", default=[1, 3])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--spheres", type=int, default=64)
    ap.add_argument("--out", default="benchmarks/results/static_arrays.jsonl")
    ap.add_argument("--table-only", action="store_true", help="print the table of the rows in --out, run nothing")
    a = ap.parse_args(argv)
    out = Path(a.out)
    rows = [json.loads(line) for line in out.read_text().splitlines() if line.strip()] if out.is_file() else []
    done = {_key(r) for r in rows}
    if not a.table_only:
        out.parent.mkdir(parents=True, exist_ok=True)
        for res in a.d_over_dx:
            for mdf in a.mdf:
                for seed in range(a.seeds):
                    key = (round(a.phi, 6), round(a.re, 6), res, mdf, seed, a.spheres)
                    if key in done:
                        continue
                    r = random_array(phi=a.phi, re=a.re, d_over_dx=res, seed=seed, spheres=a.spheres, mdf=mdf)
                    r["params"]["target_d_over_dx"] = res
                    rows.append(r)
                    with out.open("a") as fh:
                        fh.write(json.dumps(r) + "\n")
                    print(f"d/dx {r['params']['d_over_dx']:.2f} mdf {mdf} seed {seed}: F = {r['measured']['F']:.3f}, "
                          f"F/Beetstra = {r['measured']['F'] / r['reference']['beetstra']:.4f} ({r['wall_s']:.0f} s)", flush=True)
    t = table(rows, a.phi, a.re, a.spheres)
    print(f"phi = {a.phi}, Re = {a.re}, {a.spheres} spheres; Beetstra F = {t[0]['beetstra']:.3f}" if t else "no rows")
    print("| d/dx | cells | passes | seeds | F_DNS | F_DNS / F_Beetstra | standard error |")
    print("|---|---|---|---|---|---|---|")
    for r in t:
        print(f"| {r['d_over_dx']:.2f} | {r['cells']}^3 | {r['mdf']} | {r['seeds']} | {r['F']:.2f} | {r['F_over_beetstra']:.3f} | {r['standard_error']:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
