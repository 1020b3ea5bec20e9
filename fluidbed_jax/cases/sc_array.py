"""Stokes flow through a simple cubic array of spheres: one sphere in a periodic cube.

``measured.K = F / (6 pi mu a U)`` with ``F`` the total force on the sphere (the IB force, which includes
the mean-pressure-gradient part because the driving acts inside the sphere as well) and ``U`` the
superficial velocity (mean over the whole cell, held fixed). Reference: Zick & Homsy (1982), J. Fluid
Mech. 115, 13, Table 2, interpolated in phi (:func:`fluidbed_jax.references.zick_homsy_sc`).

The cube side ``L`` follows from ``phi = pi d^3 / (6 L^3)``; the number of cells across it is the
nearest integer to ``L / h`` for the requested ``d/h``, and the actual ``d/h`` is reported. The
Reynolds number ``rho U d / mu`` is 0.005 (Stokes flow; the convective term is then ~0.1 % of the
viscous one).

Expected error: the IB smears the surface over the kernel width, so the sphere acts larger than it is
(hydraulic radius ~ R + c h, Breugem 2012): error O(h) without retraction; retraction ``r_d ~ 0.3 h``
removes most of the O(h) term, and multidirect forcing drives the marker slip to zero.
"""

from __future__ import annotations

import math

from ._arrays import steady_periodic
from ._common import ib_options, require_precision, resolve_retraction, result, time_step_options

OPTIONS = [
    ("phi", float, 0.216, "solid volume fraction of the array (0 < phi < pi/6)"),
    ("d_over_dx", float, 8.0, "sphere diameter in grid spacings (target; the actual value is reported)"),
] + ib_options("float64", 3, 1e-6) + time_step_options("the viscous limit, nu dt / h^2 = 0.067")

RE_STOKES = 0.005


def check_ib_options(d_over_dx, kernel, retraction, mdf, scheme="carried"):
    from ..ib import KERNELS
    from ..ib.step import SCHEMES

    if scheme not in SCHEMES:
        raise ValueError(f"--scheme {scheme!r}: must be one of {', '.join(SCHEMES)}")
    if kernel not in KERNELS:
        raise ValueError(f"--kernel {kernel!r}: must be one of {', '.join(KERNELS)}")
    if not 3.0 <= d_over_dx <= 64.0:
        raise ValueError(f"--d-over-dx {d_over_dx}: must be in [3, 64]")
    if not (0.0 <= retraction <= 1.0 or retraction == -1.0):
        raise ValueError(f"--retraction {retraction}: must be in [0, 1] grid spacings, or -1 (calibrated)")
    if not 1 <= mdf <= 20:
        raise ValueError(f"--mdf {mdf}: must be an integer in [1, 20]")


def sc_array(phi=0.216, d_over_dx=8.0, kernel="roma3", scheme="carried", retraction=-1.0, mdf=3, precision="float64", tol=1e-6,
             u_dt_over_h=0.0, viscous="explicit"):
    from ..references import zick_homsy_sc

    if not 0.0 < phi < math.pi / 6:
        raise ValueError(f"--phi {phi}: must be in (0, pi/6 = 0.5236) for a simple cubic array")
    check_ib_options(d_over_dx, kernel, retraction, mdf, scheme)
    require_precision(precision)
    d, mu, rho = 1.0, 1.0, 1.0
    U = RE_STOKES * mu / (rho * d)
    L = d * (math.pi / (6.0 * phi)) ** (1.0 / 3.0)
    n = max(4, round(d_over_dx * L / d))
    retraction = resolve_retraction(retraction, n * d / L, kernel, scheme)
    r = steady_periodic(
        [[L / 2, L / 2, L / 2]], d / 2, (L, L, L), (n, n, n), density=rho, viscosity=mu, velocity=U,
        kernel=kernel, retraction=retraction, iterations=mdf, scheme=scheme, dtype=precision, tol=tol,
        u_dt_over_h=u_dt_over_h or None, viscous=viscous,
    )
    K = r["force_mean"] / (6.0 * math.pi * mu * (d / 2) * U)
    K_ref = float(zick_homsy_sc(phi))
    return result(
        "sc-array",
        {"phi": phi, "d_over_dx": r["d_over_dx"], "cells": n, "kernel": kernel, "scheme": scheme, "retraction": retraction, "mdf": mdf,
         **r["time_step"],
         "markers": r["markers_per_sphere"], "re": RE_STOKES, "precision": precision, "steps": r["steps"], "dt": r["dt"],
         "converged": r["converged"], "compile_s": r["compile_s"]},
        {"K": K},
        {"K": K_ref, "source": "Zick & Homsy (1982) Table 2, interpolated"},
        {"K_relative": K / K_ref - 1.0},
        r["wall_s"],
    )
