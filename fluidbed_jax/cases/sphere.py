"""An isolated fixed sphere in a periodic box: drag coefficient at a given Reynolds number.

``Re = rho U d / mu`` with ``U`` the box-mean velocity (held fixed along x), ``C_D = F / (rho U^2 pi d^2
/ 8)`` with ``F`` the total IB force. Reference: Schiller & Naumann (1933), ``C_D = 24/Re (1 + 0.15
Re^0.687)`` (within ~5 % of measurements for Re < 800).

Domain-size effect: the periodic box (``box`` d wide, ``length`` d along the flow, default a cube) is
a dilute array of volume fraction ``phi = pi / (6 box^2 length)``, and two effects of its images act
in opposite directions. The wake of the upstream image re-enters and lowers the approach velocity
(C_D below Schiller–Naumann in short boxes); the lateral images confine the flow and raise the drag
(in Stokes flow Hasimoto's (1959) factor ``1 / (1 - 1.7601 phi^(1/3) + phi)`` for a cube, reported as
``reference.confinement_factor_stokes``; None for an elongated box). A box long along the flow
removes the first, a wide one the second (benchmarks/RESULTS.md, the sphere's domain study), so
``error`` compares with Schiller–Naumann and the box is part of the result, not a tolerance.
"""

from __future__ import annotations

import math

from ._arrays import steady_periodic
from ._common import ib_options, require_precision, resolve_retraction, result, time_step_options
from .sc_array import check_ib_options

OPTIONS = [
    ("re", float, 50.0, "Reynolds number rho U d / mu (0 < Re <= 300)"),
    ("d_over_dx", float, 8.0, "sphere diameter in grid spacings"),
    ("box", float, 6.0, "periodic box side in diameters"),
    ("length", float, 0.0, "box length along the flow (x) in diameters; 0: the same as --box"),
] + ib_options("float32", 3, 1e-4) + time_step_options("0.1 (CFL 0.3)")


def schiller_naumann(re):
    return 24.0 / re * (1.0 + 0.15 * re**0.687)


def sphere(re=50.0, d_over_dx=8.0, box=6.0, kernel="roma3", scheme="carried", retraction=-1.0, mdf=3, precision="float32", tol=1e-4,
           length=0.0, u_dt_over_h=0.0, viscous="explicit"):
    if not 0.0 < re <= 300.0:
        raise ValueError(f"--re {re}: must be in (0, 300] (steady or weakly unsteady wake)")
    if not 2.0 <= box <= 40.0:
        raise ValueError(f"--box {box}: must be in [2, 40] diameters")
    length = length or box
    if not 2.0 <= length <= 80.0:
        raise ValueError(f"--length {length}: must be in [2, 80] diameters (0: --box)")
    check_ib_options(d_over_dx, kernel, retraction, mdf, scheme)
    require_precision(precision)
    d, rho, U = 1.0, 1.0, 1.0
    mu = rho * U * d / re
    L, Lx = box * d, length * d
    n, nx = round(d_over_dx * box), round(d_over_dx * length)
    retraction = resolve_retraction(retraction, n / box, kernel, scheme)
    r = steady_periodic(
        [[Lx / 2, L / 2, L / 2]], d / 2, (Lx, L, L), (nx, n, n), density=rho, viscosity=mu, velocity=U, kernel=kernel,
        retraction=retraction, iterations=mdf, scheme=scheme, dtype=precision, tol=tol, cfl=0.3,
        u_dt_over_h=u_dt_over_h or None, viscous=viscous,
    )
    cd = r["force_mean"] / (0.5 * rho * U * U * math.pi * d * d / 4.0)
    ref = schiller_naumann(re)
    phi = math.pi / (6.0 * box * box * length)
    # Hasimoto's factor is for cubic arrays; an elongated box has none of that form
    conf = 1.0 / (1.0 - 1.7601 * phi ** (1.0 / 3.0) + phi) if length == box else None
    return result(
        "sphere",
        {"re": re, "d_over_dx": r["d_over_dx"], "box_over_d": box, "length_over_d": length, "cells": [nx, n, n], "kernel": kernel, "scheme": scheme, **r["time_step"], "retraction": retraction,
         "mdf": mdf, "precision": precision, "steps": r["steps"], "dt": r["dt"], "converged": r["converged"],
         "compile_s": r["compile_s"]},
        {"cd": cd},
        {"cd_schiller_naumann": ref, "confinement_factor_stokes": conf,
         "note": "periodic box: images raise the drag (Hasimoto factor at Re -> 0 given)"},
        {"cd_relative": cd / ref - 1.0},
        r["wall_s"],
    )
