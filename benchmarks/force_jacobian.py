"""How a neighbour's position changes a sphere's drag: the force Jacobian dF_i/dx_j of a static random array.

    python benchmarks/force_jacobian.py [--phi 0.437] [--re 33.3] [--d-over-dx 6.5] [--spheres 32]
        [--seed 0] [--mdf 1] [--fd-step 1e-3] [--out benchmarks/results/force_jacobian.json]
        [--figure benchmarks/figures/force_jacobian.png]

The array is run to steady state (float64), then six tangent directions are carried together by
forward-mode AD (``cases._arrays.steady_force_jvp``): sphere 0 moved along x, y and z (three
columns of the Jacobian: dF_i/dx_0 for every sphere i), and all spheres moved together along x, y
and z (the sum over j of dF_i/dx_j, zero for a translation-invariant method: what it is here measures
the grid's locking of the immersed boundary). The three columns are checked against central
differences of steady states (sphere 0 moved by +-``--fd-step`` d). Forces are in units of
3 pi mu d U per sphere diameter. The figure shows |dF_i/dx_0| against the distance |x_i - x_0|.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import numpy as np  # noqa: E402

from fluidbed_jax.cases._arrays import steady_force_jvp, steady_periodic  # noqa: E402
from fluidbed_jax.cases.random_array import random_array_positions  # noqa: E402

D, RHO, U = 1.0, 1.0, 1.0


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--phi", type=float, default=0.437)
    ap.add_argument("--re", type=float, default=33.3)
    ap.add_argument("--d-over-dx", type=float, default=6.5)
    ap.add_argument("--spheres", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mdf", type=int, default=1)
    ap.add_argument("--fd-step", type=float, default=1e-3)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "force_jacobian.json"))
    ap.add_argument("--figure", default=str(Path(__file__).parent / "figures" / "force_jacobian.png"))
    a = ap.parse_args()
    x, L = random_array_positions(a.spheres, a.phi, a.seed, D)
    n = max(8, round(a.d_over_dx * L / D))
    mu = RHO * U * D / a.re
    kw = dict(density=RHO, viscosity=mu, velocity=U, kernel="roma3", retraction=0.3, iterations=a.mdf,
              dtype="float64", tol=1e-8, cfl=0.25)
    t0 = time.perf_counter()
    r = steady_periodic(x, D / 2, (L,) * 3, (n,) * 3, **kw)
    t_primal = time.perf_counter() - t0
    N = a.spheres
    dirs = np.zeros((6, N, 3))
    for c in range(3):
        dirs[c, 0, c] = 1.0
        dirs[3 + c, :, c] = 1.0
    j = steady_force_jvp(r, d_positions=dirs, tol=1e-7)
    norm = 3 * math.pi * mu * D * U / D  # force per unit displacement, in 3 pi mu d U per d
    col = j["force"][:3] / norm  # (3 directions, N, 3 force components)
    trans = j["force"][3:] / norm
    t0 = time.perf_counter()
    fd = np.zeros_like(col)
    h = a.fd_step * D
    for c in range(3):
        f = []
        for s in (1, -1):
            xs = x.copy()
            xs[0, c] += s * h
            f.append(steady_periodic(xs, D / 2, (L,) * 3, (n,) * 3, chunk=r["chunk"], **kw)["force"])
        # steady_periodic reports the x-force per sphere; the Jacobian rows checked are dF_x
        fd[c, :, 0] = (f[0] - f[1]) / (2 * h) / norm
    t_fd = time.perf_counter() - t0
    dx = x - x[0]
    dx -= L * np.round(dx / L)
    dist = np.linalg.norm(dx, axis=1) / D
    ad_x = col[:, :, 0]
    err = np.abs(ad_x - fd[:, :, 0])
    scale = np.max(np.abs(ad_x))
    out = {"phi": a.phi, "re": a.re, "d_over_dx": D * n / L, "cells": n, "spheres": N, "seed": a.seed, "mdf": a.mdf,
           "force_scale": "3 pi mu d U per d", "distance_over_d": dist.tolist(),
           "dFx_i_dx0": ad_x.T.tolist(),  # (N, 3): row i = d F_x,i / d (x0, y0, z0)
           "dF_i_dx0_full": col.transpose(1, 2, 0).tolist(),  # (N, 3 force comps, 3 directions)
           "fd_dFx_i_dx0": fd[:, :, 0].T.tolist(), "fd_step_over_d": a.fd_step,
           "ad_minus_fd_max_over_max": float(err.max() / scale),
           "self_dFx0_dx0": float(ad_x[0, 0]), "self_dFx0_dy0": float(ad_x[1, 0]), "self_dFx0_dz0": float(ad_x[2, 0]),
           "neighbours_sum_dFx_dx0": float(ad_x[0, 1:].sum()),
           "translation_dF_max_over_self": float(np.max(np.abs(trans)) / abs(ad_x[0, 0])),
           "translation_dFx_mean": trans[:, :, 0].mean(axis=1).tolist(),
           "primal_s": t_primal, "tangent_s": j["wall_s"], "tangent_compile_s": j["compile_s"], "tangent_steps": j["steps"],
           "fd_s": t_fd}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))
    print(json.dumps({k: v for k, v in out.items() if not isinstance(v, list)}, indent=1))
    order = np.argsort(dist)
    print(" i   |x_i-x_0|/d   dFx_i/dx0   dFx_i/dy0   dFx_i/dz0   (FD dFx_i/dx0)")
    for i in order[:12]:
        print(f"{i:3d}  {dist[i]:8.3f}   {ad_x[0, i]:+10.4f}  {ad_x[1, i]:+10.4f}  {ad_x[2, i]:+10.4f}   ({fd[0, i, 0]:+10.4f})")
    if a.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5.5, 3.8))
        mag = np.linalg.norm(col.transpose(1, 2, 0), axis=(1, 2))  # Frobenius norm of each 3x3 block
        ax.semilogy(dist[1:], mag[1:], "o", ms=4, label=r"$\|\partial F_i/\partial x_0\|$, neighbours (AD)")
        ax.semilogy([0], [mag[0]], "s", color="C3", label="self")
        ax.set_xlabel(r"$|x_i - x_0| / d$")
        ax.set_ylabel(r"$3\pi\mu d U$ per $d$")
        ax.set_title(f"force Jacobian, phi = {a.phi}, Re = {a.re}, d/dx = {D * n / L:.2f}", fontsize=9)
        ax.legend(fontsize=8)
        fig.tight_layout()
        Path(a.figure).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(a.figure, dpi=120)


if __name__ == "__main__":
    main()
