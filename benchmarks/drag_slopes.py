"""Slopes of the DNS drag of static random arrays, dF/dRe and dF/dphi, by forward-mode AD, against Beetstra's.

    python benchmarks/drag_slopes.py [--phi 0.437] [--re 33.3] [--d-over-dx 8] [--mdf 1] [--seeds 5]
        [--spheres 64] [--fd-seeds 1] [--out benchmarks/results/drag_slopes.jsonl]

Per seed: the array is run to steady state (float64, relative force change per chunk < 1e-7), then
the tangent of the flow is carried from zero at the steady state (``cases._arrays.steady_force_jvp``)
along two directions at once (``vmap``):

* ``re``: the viscosity alone (d mu = 1), so Re = rho d U / mu moves at fixed phi;
* ``phi``: radius and viscosity together (d R / R = d mu / mu = 1), so phi = N pi d^3 / (6 L^3)
  moves (d phi = 3 phi) at fixed Re. The grid is fixed, so d / dx moves with the radius
  (d ln(d/dx) = 1): the slope holds that resolution effect, ``dF/dln(d/dx) / (3 phi)``.

F = eps F_total / (3 pi mu d U), the drag per sphere of Beetstra et al. (2007) (convention A), is
differentiated through its normalisation: ``dF = (d eps F_total + eps dF_total) / norm - F (d mu /
mu + d R / R)``. For ``--fd-seeds`` seeds the AD slopes are checked against central differences of
steady states (Re and phi moved by +-0.5 %, the same compiled chunk). Rows already in ``--out`` are
not rerun. Beetstra's slopes are ``jax.grad`` of :func:`fluidbed_jax.closures.beetstra`.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from fluidbed_jax.cases._arrays import steady_force_jvp, steady_periodic  # noqa: E402
from fluidbed_jax.cases.random_array import random_array_positions  # noqa: E402
from fluidbed_jax.closures import beetstra  # noqa: E402

D, RHO, U = 1.0, 1.0, 1.0


def _steady(x, L, n, mu, radius, mdf, tol, chunk=None):
    return steady_periodic(x, radius, (L,) * 3, (n,) * 3, density=RHO, viscosity=mu, velocity=U, kernel="roma3",
                           retraction=0.3, iterations=mdf, dtype="float64", tol=tol, cfl=0.25, chunk=chunk)


def _F(force_total, mu, radius, L, spheres):
    """Beetstra's normalised drag per sphere from the mean total force."""
    phi = spheres * math.pi * (2 * radius) ** 3 / (6 * L**3)
    return (1 - phi) * force_total / (3 * math.pi * mu * 2 * radius * U), phi


def one_seed(phi, re, d_over_dx, mdf, seed, spheres, fd, tol=1e-7):
    x, L = random_array_positions(spheres, phi, seed, D)
    n = max(8, round(d_over_dx * L / D))
    mu = RHO * U * D / re
    R = D / 2
    t0 = time.perf_counter()
    r = _steady(x, L, n, mu, R, mdf, tol)
    Ft = r["force_mean"]
    F, phi_a = _F(Ft, mu, R, L, spheres)
    j = steady_force_jvp(r, d_radius=np.array([0.0, R]), d_viscosity=np.array([1.0, mu]), tol=1e-6)
    dFt = j["force"][:, :, 0].mean(axis=1)  # d(mean total x-force) along each direction
    norm = 3 * math.pi * mu * D * U
    eps = 1 - phi_a
    dF_dmu = eps * dFt[0] / norm - F / mu
    dF_dre = dF_dmu / (-re / mu)
    dF_dir2 = (-3 * phi_a * Ft + eps * dFt[1]) / norm - 2 * F
    dF_dphi = dF_dir2 / (3 * phi_a)
    row = {"phi": phi, "re": re, "target_d_over_dx": d_over_dx, "d_over_dx": D * n / L, "cells": n, "mdf": mdf,
           "seed": seed, "spheres": spheres, "F": F, "dF_dRe": dF_dre, "dF_dphi": dF_dphi,
           "primal_steps": r["steps"], "tangent_steps": j["steps"], "tangent_converged": j["converged"],
           "wall_s": time.perf_counter() - t0, "tangent_compile_s": j["compile_s"]}
    if fd:
        h = 5e-3
        f = {}
        for k, s in (("re+", 1 + h), ("re-", 1 - h)):
            f[k] = _F(_steady(x, L, n, mu / s, R, mdf, tol, r["chunk"])["force_mean"], mu / s, R, L, spheres)[0]
        for k, s in (("phi+", 1 + h), ("phi-", 1 - h)):
            # radius and viscosity scaled together by (1 +- h): phi by (1 +- h)^3, Re fixed
            f[k] = _F(_steady(x, L, n, mu * s, R * s, mdf, tol, r["chunk"])["force_mean"], mu * s, R * s, L, spheres)[0]
        row["fd_dF_dRe"] = (f["re+"] - f["re-"]) / (2 * h * re)
        row["fd_dF_dphi"] = (f["phi+"] - f["phi-"]) / (phi_a * ((1 + h) ** 3 - (1 - h) ** 3))
        row["fd_step"] = h
    return row


def summary(rows, phi, re):
    eps = 1 - phi
    gB = jax.grad(lambda e, r: beetstra(e, r), argnums=(0, 1))(jnp.asarray(eps), jnp.asarray(re))
    ref = {"F": float(beetstra(eps, re)), "dF_dphi": -float(gB[0]), "dF_dRe": float(gB[1])}
    out = {"beetstra": ref, "seeds": len(rows)}
    for k in ("F", "dF_dRe", "dF_dphi"):
        v = np.array([r[k] for r in rows])
        out[k] = {"mean": float(v.mean()), "standard_error": float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else None,
                  "over_beetstra": float(v.mean() / ref[k])}
    fd = [r for r in rows if "fd_dF_dRe" in r]
    out["ad_minus_fd_relative"] = [{"seed": r["seed"], "dF_dRe": r["dF_dRe"] / r["fd_dF_dRe"] - 1,
                                    "dF_dphi": r["dF_dphi"] / r["fd_dF_dphi"] - 1} for r in fd]
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--phi", type=float, default=0.437)
    ap.add_argument("--re", type=float, default=33.3)
    ap.add_argument("--d-over-dx", type=float, default=8.0)
    ap.add_argument("--mdf", type=int, default=1)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--spheres", type=int, default=64)
    ap.add_argument("--fd-seeds", type=int, default=1)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "drag_slopes.jsonl"))
    ap.add_argument("--figure", default=None, help="PNG: F(phi) of the static arrays in --arrays (seed means), "
                    "Beetstra's curve and the AD tangents of --out at this phi, Re, d/dx, mdf")
    ap.add_argument("--arrays", default=str(Path(__file__).parent / "results" / "static_arrays.jsonl"))
    ap.add_argument("--array-spheres", type=int, default=108)
    a = ap.parse_args()
    out = Path(a.out)
    rows = [json.loads(line) for line in out.read_text().splitlines()] if out.exists() else []
    key = lambda r: (r["phi"], r["re"], r["target_d_over_dx"], r["mdf"], r["spheres"], r["seed"])  # noqa: E731
    done = {key(r) for r in rows}
    for seed in range(a.seeds):
        k = (a.phi, a.re, a.d_over_dx, a.mdf, a.spheres, seed)
        if k in done:
            continue
        row = one_seed(a.phi, a.re, a.d_over_dx, a.mdf, seed, a.spheres, fd=seed < a.fd_seeds)
        print(json.dumps(row), flush=True)
        with out.open("a") as f:
            f.write(json.dumps(row) + "\n")
        rows.append(row)
    sel = [r for r in rows if key(r)[:5] == (a.phi, a.re, a.d_over_dx, a.mdf, a.spheres)]
    summ = summary(sel, a.phi, a.re)
    print(json.dumps(summ, indent=1))
    if a.figure:
        figure(a, summ)


def figure(a, summ):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in Path(a.arrays).read_text().splitlines()]
    pts = {}
    for r in rows:
        p = r["params"]
        if (p["target_d_over_dx"] == a.d_over_dx and p["mdf"] == a.mdf and p["spheres"] == a.array_spheres
                and abs(p["re"] - a.re) < 1e-9):
            pts.setdefault(p["phi"], []).append(r["measured"]["F"])
    phis = np.array(sorted(pts))
    mean = np.array([np.mean(pts[p]) for p in phis])
    se = np.array([np.std(pts[p], ddof=1) / math.sqrt(len(pts[p])) for p in phis])
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    grid = np.linspace(0.38, 0.49, 50)
    ax.plot(grid, [float(beetstra(1 - g, a.re)) for g in grid], "k-", lw=1, label="Beetstra et al. (2007)")
    ax.errorbar(phis, mean, yerr=se, fmt="o", color="C0", label=f"DNS, {a.array_spheres} spheres, seed means")
    F0, s0 = summ["F"]["mean"], summ["dF_dphi"]["mean"]
    t = np.array([a.phi - 0.03, a.phi + 0.03])
    ax.plot(t, F0 + s0 * (t - a.phi), "C3--", label=f"AD: spheres grown in place, dF/dphi = {s0:.1f}")
    ax.set_xlabel("solid fraction phi")
    ax.set_ylabel("F = drag / (3 pi mu d U)")
    ax.set_title(f"static random arrays, Re = {a.re}, d/dx = {a.d_over_dx:g}, {a.mdf} forcing pass(es)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    Path(a.figure).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.figure, dpi=120)


if __name__ == "__main__":
    main()
