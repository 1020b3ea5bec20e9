"""An isolated fixed sphere: drag coefficient at a given Reynolds number, in a periodic or an open box.

``Re = rho U d / mu``, ``C_D = F / (rho U^2 pi d^2 / 8)`` with ``F`` the total IB force. Reference:
the standard drag curve of Clift, Grace & Weber (1978), ``C_D = 24/Re (1 + 0.1935 Re^0.6305)`` for
20 <= Re <= 260 (``error``); Schiller & Naumann (1933) is reported beside it (4.6 % lower at Re 20).

Two boxes (``boundary``):

* ``periodic`` (``box`` d wide, ``length`` d along the flow, default a cube; the box-mean velocity
  held at ``U`` along x): a dilute array of volume fraction ``phi = pi / (6 box^2 length)``. The wake
  of the upstream image re-enters and lowers the approach velocity, by about ``C_D Re d / (32 L)``
  on the axis of a laminar wake, so C_D rises with the length as ``1/L``; the lateral images confine
  the flow and raise the drag (in Stokes flow Hasimoto's (1959) factor ``1 / (1 - 1.7601 phi^(1/3)
  + phi)`` for a cube, reported as ``reference.confinement_factor_stokes``).
* ``inflow``: a uniform inflow of ``U`` through the face x = 0, the sphere ``upstream`` d behind it,
  an outflow face at x = ``length``, periodic sides ``box`` d apart. The wake leaves the box, so what
  is left are the inflow face's distance (an upstream disturbance decaying as ``(d/x)^2``), the outflow
  face's, and the lateral images (a blockage of order ``C_D (pi/8) (d/box)^2``): series in ``length``
  and ``box`` extrapolate C_D to the unbounded sphere (docs/results/ib_accuracy.md, the isolated sphere).

The box is part of the result, not a tolerance.
"""

from __future__ import annotations

import math

from ..references import clift_grace_weber_cd
from ._arrays import steady_periodic
from ._common import ib_options, require_precision, resolve_retraction, result, time_step_options
from .sc_array import check_ib_options

OPTIONS = [
    ("re", float, 50.0, "Reynolds number rho U d / mu (0 < Re <= 300)"),
    ("d_over_dx", float, 8.0, "sphere diameter in grid spacings"),
    ("box", float, 6.0, "periodic box side in diameters"),
    ("length", float, 0.0, "box length along the flow (x) in diameters; 0: the same as --box"),
    ("boundary", str, "periodic", "periodic (box-mean velocity held) or inflow (uniform inflow at x = 0, outflow at "
     "x = length, periodic sides)"),
    ("upstream", float, 0.0, "inflow: distance of the sphere centre from the inflow face in diameters; 0: length / 3"),
] + ib_options("float32", 3, 1e-4) + time_step_options("0.1 (CFL 0.3)")


def schiller_naumann(re):
    return 24.0 / re * (1.0 + 0.15 * re**0.687)


def sphere(re=50.0, d_over_dx=8.0, box=6.0, kernel="roma3", scheme="carried", retraction=-1.0, mdf=3, precision="float32", tol=1e-4,
           length=0.0, u_dt_over_h=0.0, viscous="explicit", boundary="periodic", upstream=0.0):
    if not 0.0 < re <= 300.0:
        raise ValueError(f"--re {re}: must be in (0, 300] (steady or weakly unsteady wake)")
    if not 2.0 <= box <= 40.0:
        raise ValueError(f"--box {box}: must be in [2, 40] diameters")
    length = length or box
    if not 2.0 <= length <= 80.0:
        raise ValueError(f"--length {length}: must be in [2, 80] diameters (0: --box)")
    if boundary not in ("periodic", "inflow"):
        raise ValueError(f"--boundary {boundary!r}: must be periodic or inflow")
    inflow = boundary == "inflow"
    upstream = upstream or length / 3.0
    if inflow and not 1.0 <= upstream <= length - 1.0:
        raise ValueError(f"--upstream {upstream}: must leave a diameter to the inflow and the outflow face, i.e. lie in "
                         f"[1, {length - 1.0:g}] for --length {length:g}")
    check_ib_options(d_over_dx, kernel, retraction, mdf, scheme)
    require_precision(precision)
    d, rho, U = 1.0, 1.0, 1.0
    mu = rho * U * d / re
    n = round(d_over_dx * box)
    L = box * d
    nx = round(length * n / box)  # whole cells of the lateral spacing along the flow
    Lx = nx * L / n
    length = Lx / d
    if not inflow:
        upstream = length / 2.0  # the periodic box's centre
    retraction = resolve_retraction(retraction, n / box, kernel, scheme)
    r = steady_periodic(
        [[upstream * d, L / 2, L / 2]], d / 2, (Lx, L, L), (nx, n, n), density=rho, viscosity=mu, velocity=U, kernel=kernel,
        retraction=retraction, iterations=mdf, scheme=scheme, dtype=precision, tol=tol, cfl=0.3,
        u_dt_over_h=u_dt_over_h or None, viscous=viscous, inflow=inflow,
    )
    cd = r["force_mean"] / (0.5 * rho * U * U * math.pi * d * d / 4.0)
    ref = float(clift_grace_weber_cd(re))
    phi = math.pi / (6.0 * box * box * length)
    # Hasimoto's factor is for cubic periodic arrays; an elongated or open box has none of that form
    conf = 1.0 / (1.0 - 1.7601 * phi ** (1.0 / 3.0) + phi) if (length == box and not inflow) else None
    return result(
        "sphere",
        {"re": re, "d_over_dx": r["d_over_dx"], "boundary": boundary, "box_over_d": box, "length_over_d": length,
         "upstream_over_d": upstream, "cells": [nx, n, n], "kernel": kernel, "scheme": scheme, **r["time_step"], "retraction": retraction,
         "mdf": mdf, "precision": precision, "steps": r["steps"], "dt": r["dt"], "converged": r["converged"],
         "compile_s": r["compile_s"]},
        {"cd": cd},
        {"cd_clift_grace_weber": ref, "cd_schiller_naumann": schiller_naumann(re), "confinement_factor_stokes": conf,
         "note": ("open box: the inflow face, the outflow face and the lateral images remain" if inflow else
                  "periodic box: the upstream image's wake lowers and the lateral images raise the drag")},
        {"cd_relative": cd / ref - 1.0},
        r["wall_s"],
    )
