"""Steady drag of static random arrays against resolution, time step, retraction and forcing scheme.

    python benchmarks/ib_convergence.py run [--phi 0.437] [--re 33.3] [--spheres 64] [--seeds 0 1 2]
        [--d-over-dx 8 10 14 20] [--retraction 0.3] [--u-dt-over-h 0.08] [--scheme carried] [--mdf 1]
        [--viscous explicit] [--out benchmarks/results/ib_convergence.jsonl]
    python benchmarks/ib_convergence.py table [--phi 0.437] [--re 33.3] [--out ...]
    python benchmarks/ib_convergence.py calibrate [--reference-retraction 0.3] [--out ...]

``run``: every combination of the listed values is one ``fluidbed validate random-array`` run to a
steady state (float32, relative force change per chunk below ``--tol``, default 3e-5), appended to
``--out`` as one JSON line; combinations already in the file are skipped, so a sweep can be stopped
and continued. ``table``: per (scheme, passes, retraction, U dt/h, d/h) the mean over seeds of
F_DNS / F_Beetstra (convention A) with its standard error over seeds, and for each (scheme,
retraction) series with three or more resolutions the Richardson extrapolation of the seed-mean
drag to h -> 0 from the three finest (apparent order p from the three points, the error bar the
difference between the extrapolated value and the finest point). ``calibrate``: with the
extrapolated drag of the ``--reference-retraction`` series as the converged value, for each d/h
the retraction at which the seed-mean drag equals it (the same seeds at every point; quadratic
through the three retractions nearest the crossing, linear where only two bracket it): the rows of
``fluidbed_jax.ib.retraction.TABLE``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np

from fluidbed_jax.cases.random_array import random_array

KEYS = ("phi", "re", "spheres", "seed", "target_d_over_dx", "retraction", "u_dt_over_h", "scheme", "mdf", "viscous")


def key_of(p):
    p = {**p, "retraction": p.get("retraction_requested", p["retraction"])}  # -1: the calibrated one
    return tuple(round(p[k], 6) if isinstance(p[k], float) else p[k] for k in KEYS)


def load(out: Path):
    return [json.loads(line) for line in out.read_text().splitlines() if line.strip()] if out.is_file() else []


def richardson(h, f):
    """Extrapolation of ``f(h)`` to ``h -> 0`` from three points ``h1 < h2 < h3`` (any ratio).

    Solves ``f = f0 + C h^p`` through the three points (bisection on p in (0.2, 6)); returns
    ``(f0, p)``, or ``(nan, nan)`` when the differences change sign (not monotone)."""
    h, f = np.asarray(h, float), np.asarray(f, float)
    o = np.argsort(h)
    h, f = h[o], f[o]
    d1, d2 = f[1] - f[0], f[2] - f[1]
    if d1 * d2 <= 0:
        return math.nan, math.nan

    def g(p):  # (f2 - f1) / (f1 - f0) against (h3^p - h2^p) / (h2^p - h1^p)
        return (h[2] ** p - h[1] ** p) / (h[1] ** p - h[0] ** p) - d2 / d1

    lo, hi = 0.2, 6.0
    if g(lo) * g(hi) > 0:
        return math.nan, math.nan
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if g(lo) * g(mid) > 0 else (lo, mid)
    p = 0.5 * (lo + hi)
    C = d1 / (h[1] ** p - h[0] ** p)
    return float(f[0] - C * h[0] ** p), float(p)


def groups(rows, phi, re):
    g = {}
    for r in rows:
        p = r["params"]
        if round(p["phi"], 6) != round(phi, 6) or round(p["re"], 6) != round(re, 6):
            continue
        k = (p["scheme"], p["mdf"], p["retraction"], round(p["u_dt_over_h"], 4), p["target_d_over_dx"])
        g.setdefault(k, []).append(r)
    return g


def summary(rs):
    f = np.array([r["measured"]["F"] / r["reference"]["beetstra"] for r in rs])
    se = float(np.std(f, ddof=1) / math.sqrt(len(f))) if len(f) > 1 else math.nan
    return {"d_over_dx": float(np.mean([r["params"]["d_over_dx"] for r in rs])), "seeds": sorted(r["params"]["seed"] for r in rs),
            "F_over_beetstra": float(np.mean(f)), "standard_error": se, "per_seed": f.tolist(),
            "beetstra": rs[0]["reference"]["beetstra"], "tenneti": rs[0]["reference"]["tenneti"], "tang": rs[0]["reference"]["tang"],
            "cells": rs[0]["params"]["cells"], "wall_s_median": float(np.median([r["wall_s"] for r in rs]))}


def table(rows, phi, re):
    g = groups(rows, phi, re)
    lines = [f"phi = {phi}, Re = {re}",
             "| scheme | passes | r_d/h | U dt/h | d/h | cells | seeds | F/F_Beetstra | s.e. | wall s (median) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    series = {}
    for k in sorted(g):
        s = summary(g[k])
        lines.append(f"| {k[0]} | {k[1]} | {k[2]:g} | {k[3]:g} | {s['d_over_dx']:.2f} | {s['cells']}^3 | {len(s['seeds'])} | "
                     f"{s['F_over_beetstra']:.4f} | {s['standard_error']:.4f} | {s['wall_s_median']:.0f} |")
        series.setdefault(k[:4], []).append(s)
    for k, ss in series.items():
        if len(ss) < 3:
            continue
        # the same seeds at every resolution, so that the extrapolation is of one set of packings
        common = sorted(set.intersection(*(set(s["seeds"]) for s in ss)))
        ss = sorted(ss, key=lambda s: -s["d_over_dx"])[:3]
        f = [np.mean([v for sd, v in zip(s["seeds"], s["per_seed"]) if sd in common]) for s in ss]
        h = [1.0 / s["d_over_dx"] for s in ss]
        res = ", ".join(f"{s['d_over_dx']:.1f}" for s in ss)
        f0, p = richardson(h, f)
        lines.append(f"Richardson ({k[0]}, {k[1]} passes, r_d {k[2]:g} h, U dt/h {k[3]:g}; seeds {common}; d/h "
                     f"{res}): F/F_Beetstra -> {f0:.4f}, order {p:.2f}, "
                     f"error bar {abs(f0 - f[0]):.4f}")
    return "\n".join(lines)


def reference(rows, phi, re, retraction, x=0.08, scheme="carried", mdf=1):
    """``(F0, p, error bar, seeds)`` of the Richardson extrapolation of one series (see ``table``)."""
    g = groups(rows, phi, re)
    ss = [summary(v) for k, v in g.items() if k[:4] == (scheme, mdf, retraction, round(x, 4))]
    common = sorted(set.intersection(*(set(s["seeds"]) for s in ss)))
    ss = sorted(ss, key=lambda s: -s["d_over_dx"])[:3]
    f = [np.mean([v for sd, v in zip(s["seeds"], s["per_seed"]) if sd in common]) for s in ss]
    f0, p = richardson([1.0 / s["d_over_dx"] for s in ss], f)
    return f0, p, abs(f0 - f[0]), common


def calibrate(rows, phi, re, f_ref, seeds, x=0.08, scheme="carried", mdf=1):
    """``[(d/h target, d/h, r_d)]``: where the seed-mean drag over ``seeds`` crosses ``f_ref``."""
    g = groups(rows, phi, re)
    by_res = {}
    for k, v in g.items():
        if k[0] == scheme and k[1] == mdf and k[3] == round(x, 4):
            v = [r for r in v if r["params"]["seed"] in seeds]
            if len(v) == len(seeds):
                by_res.setdefault(k[4], []).append((k[2], float(np.mean([r["measured"]["F"] / r["reference"]["beetstra"] for r in v])),
                                                    float(np.mean([r["params"]["d_over_dx"] for r in v]))))
    out = []
    for res, pts in sorted(by_res.items()):
        pts.sort()
        rd = np.array([p[0] for p in pts])
        f = np.array([p[1] for p in pts])
        cross = [i for i in range(len(pts) - 1) if (f[i] - f_ref) * (f[i + 1] - f_ref) <= 0]
        if not cross:
            continue
        i = cross[0]
        if len(pts) >= 3:
            j = min(max(i - (1 if abs(f[i] - f_ref) < abs(f[i + 1] - f_ref) else 0), 0), len(pts) - 3)
            c = np.polyfit(rd[j:j + 3], f[j:j + 3], 2)
            roots = [r.real for r in np.roots(c - np.array([0, 0, f_ref])) if abs(r.imag) < 1e-12 and rd[i] - 1e-9 <= r.real <= rd[i + 1] + 1e-9]
            r_star = float(roots[0]) if roots else float(np.interp(f_ref, f[i:i + 2][::-1], rd[i:i + 2][::-1]))
        else:
            r_star = float(np.interp(f_ref, f[i:i + 2][::-1], rd[i:i + 2][::-1]))
        out.append((res, pts[0][2], r_star, [(float(a), float(b)) for a, b in zip(rd, f)]))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mode", choices=("run", "table", "calibrate"))
    ap.add_argument("--reference-retraction", type=float, default=0.3)
    ap.add_argument("--phi", type=float, default=0.437)
    ap.add_argument("--re", type=float, default=33.3)
    ap.add_argument("--spheres", type=int, default=64)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--d-over-dx", type=float, nargs="+", default=[8.0, 10.0, 14.0, 20.0])
    ap.add_argument("--retraction", type=float, nargs="+", default=[0.3], help="grid spacings; -1: the calibrated default")
    ap.add_argument("--u-dt-over-h", type=float, nargs="+", default=[0.08])
    ap.add_argument("--scheme", nargs="+", default=["carried"])
    ap.add_argument("--mdf", type=int, nargs="+", default=[1])
    ap.add_argument("--viscous", default="explicit")
    ap.add_argument("--tol", type=float, default=3e-5)
    ap.add_argument("--out", default="benchmarks/results/ib_convergence.jsonl")
    a = ap.parse_args(argv)
    out = Path(a.out)
    rows = load(out)
    if a.mode == "run":
        done = {key_of(r["params"]) for r in rows}
        out.parent.mkdir(parents=True, exist_ok=True)
        for res, seed, rd, x, scheme, mdf in itertools.product(a.d_over_dx, a.seeds, a.retraction, a.u_dt_over_h, a.scheme, a.mdf):
            want = {"phi": a.phi, "re": a.re, "spheres": a.spheres, "seed": seed, "target_d_over_dx": res, "retraction": rd,
                    "u_dt_over_h": x, "scheme": scheme, "mdf": mdf, "viscous": a.viscous}
            if key_of(want) in done:
                continue
            r = random_array(phi=a.phi, re=a.re, d_over_dx=res, seed=seed, spheres=a.spheres, scheme=scheme, retraction=rd,
                             mdf=mdf, u_dt_over_h=x, viscous=a.viscous, tol=a.tol)
            r["params"]["target_d_over_dx"] = res
            r["params"]["u_dt_over_h"] = x  # the requested value (the key); dt is in params too
            r["params"]["retraction_requested"] = rd
            rows.append(r)
            with out.open("a") as fh:
                fh.write(json.dumps(r) + "\n")
            print(f"{scheme} p{mdf} r_d {rd:g} X {x:g} d/h {r['params']['d_over_dx']:.2f} seed {seed}: "
                  f"F/Beetstra = {r['measured']['F'] / r['reference']['beetstra']:.4f} ({r['params']['steps']} steps, "
                  f"{r['wall_s']:.0f} s)", flush=True)
    if a.mode == "calibrate":
        f0, p, err, seeds = reference(rows, a.phi, a.re, a.reference_retraction)
        print(f"converged F/F_Beetstra {f0:.4f} (order {p:.2f}, error bar {err:.4f}; seeds {seeds})")
        print("| d/h | r_d / h | seed-mean F/F_Beetstra at the retractions run |")
        print("|---|---|---|")
        for res, dh, r_star, pts in calibrate(rows, a.phi, a.re, f0, seeds):
            print(f"| {dh:.2f} | {r_star:.3f} | {', '.join(f'{r:g}: {v:.4f}' for r, v in pts)} |")
        return 0
    print(table(rows, a.phi, a.re))
    return 0


if __name__ == "__main__":
    sys.exit(main())
