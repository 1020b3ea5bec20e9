"""Flow through a random, fixed array of spheres in a periodic box at a given Reynolds number.

``Re = rho d U_s / mu`` with ``U_s`` the superficial slip velocity (box mean, held fixed along x).
``measured.F`` is the mean drag per sphere normalised by ``3 pi mu d U_s`` in the drag-only convention
of Beetstra, van der Hoef & Kuipers (2007): ``F = eps F_total / (3 pi mu d U_s)`` (the IB force is the
total force, drag plus the mean-pressure-gradient part ``V_p (-grad p) = (1 - eps) F_total / ...``;
for a steady periodic array ``F_d = eps F_total``, conventions A/B of :mod:`fluidbed_jax.closures.drag`). ``measured.F_total``
keeps the pressure part. References: Beetstra 2007 (stated accuracy ~10 %), Tenneti et al. 2011 and
Tang et al. 2015 (:mod:`fluidbed_jax.closures`).

Packing: ``M`` spheres start on a face-centred cubic lattice (a random choice of its sites when ``M``
is not ``4 k^3``) and are shaken by hard-sphere Monte Carlo (random displacements, overlaps rejected)
until the lattice has melted (phi < 0.49 is a hard-sphere fluid), so the array is random and never
overlaps; random sequential addition cannot reach phi = 0.4 (it jams near 0.38).
"""

from __future__ import annotations

import math

import numpy as np

from ._arrays import steady_periodic
from ._common import ib_options, require_precision, resolve_retraction, result, time_step_options
from .sc_array import check_ib_options

OPTIONS = [
    ("phi", float, 0.4, "solid volume fraction (0 < phi <= 0.55)"),
    ("re", float, 35.0, "superficial-slip Reynolds number rho d U_s / mu"),
    ("d_over_dx", float, 8.0, "sphere diameter in grid spacings (target; actual reported)"),
    ("seed", int, 0, "random seed of the packing"),
    ("spheres", int, 32, "number of spheres M in the box"),
] + ib_options("float32", 3, 1e-4) + time_step_options("0.083 (CFL 0.25)")


def random_array_positions(m: int, phi: float, seed: int, diameter: float = 1.0, sweeps: int = 400):
    """``(m, 3)`` non-overlapping sphere centres in a periodic cube at volume fraction ``phi``; and ``L``."""
    L = diameter * (m * math.pi / (6.0 * phi)) ** (1.0 / 3.0)
    k = 1
    while 4 * k**3 < m:
        k += 1
    a = L / k
    if a / math.sqrt(2.0) <= diameter * (1 + 1e-9):
        k_ok = [kk for kk in range(1, 20) if 4 * kk**3 == m]
        raise ValueError(
            f"--spheres {m} at --phi {phi}: cannot start from an FCC lattice without overlap; "
            f"use M = 4 k^3 (e.g. {', '.join(str(4 * kk**3) for kk in range(1, 5))})" if not k_ok else "phi too high"
        )
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    cells = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)
    sites = ((cells[:, None, :] + base[None]) .reshape(-1, 3) + 0.25) * a
    rng = np.random.default_rng(seed)
    x = sites[rng.choice(len(sites), m, replace=False)]
    step = 0.25 * diameter
    d2 = diameter * diameter
    for _ in range(sweeps):
        for i in rng.permutation(m):
            trial = (x[i] + rng.uniform(-step, step, 3)) % L
            r = x - trial
            r -= L * np.round(r / L)
            dist2 = np.sum(r * r, axis=1)
            dist2[i] = np.inf
            if np.all(dist2 >= d2):
                x[i] = trial
    return x, L


def random_array(phi=0.4, re=35.0, d_over_dx=8.0, seed=0, spheres=32, kernel="roma3", scheme="carried", retraction=-1.0, mdf=3,
                 precision="float32", tol=1e-4, u_dt_over_h=0.0, viscous="explicit"):
    from ..closures import beetstra, tang, tenneti

    if not 0.0 < phi <= 0.55:
        raise ValueError(f"--phi {phi}: must be in (0, 0.55]")
    if not 0.0 < re <= 500.0:
        raise ValueError(f"--re {re}: must be in (0, 500]")
    if not 1 <= spheres <= 2000:
        raise ValueError(f"--spheres {spheres}: must be in [1, 2000]")
    check_ib_options(d_over_dx, kernel, retraction, mdf, scheme)
    require_precision(precision)
    d, rho, U = 1.0, 1.0, 1.0
    mu = rho * U * d / re
    x, L = random_array_positions(spheres, phi, seed, d)
    n = max(8, round(d_over_dx * L / d))
    retraction = resolve_retraction(retraction, n * d / L, kernel, scheme)
    r = steady_periodic(
        x, d / 2, (L, L, L), (n, n, n), density=rho, viscosity=mu, velocity=U, kernel=kernel,
        retraction=retraction, iterations=mdf, scheme=scheme, dtype=precision, tol=tol, cfl=0.25,
        u_dt_over_h=u_dt_over_h or None, viscous=viscous,
    )
    eps = 1.0 - phi
    norm = 3.0 * math.pi * mu * d * U
    F_total = r["force_mean"] / norm
    F = eps * F_total
    refs = {name: float(fn(eps, re)) for name, fn in (("beetstra", beetstra), ("tenneti", tenneti), ("tang", tang))}
    return result(
        "random-array",
        {"phi": phi, "re": re, "d_over_dx": r["d_over_dx"], "cells": n, "seed": seed, "spheres": spheres, "kernel": kernel, "scheme": scheme, **r["time_step"],
         "retraction": retraction, "mdf": mdf, "markers": r["markers_per_sphere"], "precision": precision,
         "steps": r["steps"], "dt": r["dt"], "converged": r["converged"], "compile_s": r["compile_s"]},
        {"F": F, "F_total": F_total, "F_std_over_spheres": float(np.std(r["force"]) * eps / norm)},
        refs,
        {f"F_relative_{k}": F / v - 1.0 for k, v in refs.items()},
        r["wall_s"],
    )
