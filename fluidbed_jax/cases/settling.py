"""A single sphere settling from rest in a closed box (walls on all six faces).

Nondimensional set-up: d = 1, rho_f = 1, g = 1; ``rho_ratio = rho_p / rho_f`` and the Galileo number
``Ga = sqrt((rho_ratio - 1) g d^3) / nu`` fix the flow. The sphere starts 2 d below the lid of a
``box x box x height`` (diameters) box and falls; ``measured.re_terminal`` is ``|w| d / nu`` when its
centre passes 4 d above the floor (steady by then for the defaults), ``measured.t95`` the time at
which it first reaches 95 % of that (in units of ``d / U_g``, ``U_g = sqrt((rho_ratio - 1) g d)``).

Reference: the terminal Reynolds number of the Schiller–Naumann drag balance
``(rho_p - rho_f) g V_p = C_D(Re) rho_f U^2 pi d^2 / 8`` for an unbounded fluid. Confinement: the walls
slow the sphere; for Stokes flow in a tube of diameter ``D = box d`` Haberman & Sayre (1958) give the drag
factor ``(1 - 0.75857 l^5) / (1 - 2.1050 l + 2.0865 l^3 - 1.7068 l^5 + 0.72603 l^6)``, ``l = d / D``,
reported as ``reference.confinement_factor_stokes`` (1.52 for a 6 d box); at Re ~ 10 the effect is
smaller (the wall's influence shrinks with the viscous length ``d / Re``).
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..coupled import BedParams, init_bed_state, make_bed_step
from ..driver import rollout
from ..fluid.step import FluidParams, zero_state
from ..grid import Grid
from ..ib import IBScene, MarkerLayout, auto_marker_count
from ..particles import ParticleParams, faces_from_bc, init_state, particle_scene
from ._common import ib_options, require_precision, result
from .sc_array import check_ib_options

OPTIONS = [
    ("d_over_dx", float, 8.0, "sphere diameter in grid spacings"),
    ("rho_ratio", float, 4.0, "rho_p / rho_f (> 1.2 for the rigid-body inner-fluid estimate)"),
    ("ga", float, 20.0, "Galileo number sqrt((rho_p/rho_f - 1) g d^3) / nu"),
    ("box", float, 6.0, "box width in diameters"),
    ("height", float, 14.0, "box height in diameters"),
] + ib_options("float64", 2, None)


def schiller_naumann_terminal_re(rho_ratio, ga):
    """Re_t solving (R - 1) g V = C_D rho U^2 pi d^2 / 8 with C_D = 24/Re (1 + 0.15 Re^0.687):
    Ga^2 = (3/4) C_D(Re) Re^2, solved by bisection."""
    f = lambda re: 0.75 * 24.0 / re * (1.0 + 0.15 * re**0.687) * re * re - ga * ga  # noqa: E731
    lo, hi = 1e-8, 1e5
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return math.sqrt(lo * hi)


def haberman_sayre(l):
    return (1 - 0.75857 * l**5) / (1 - 2.1050 * l + 2.0865 * l**3 - 1.7068 * l**5 + 0.72603 * l**6)


def settling(d_over_dx=8.0, rho_ratio=4.0, ga=20.0, box=6.0, height=14.0, kernel="roma3", retraction=0.3, mdf=2,
             precision="float64"):
    if not 1.2 <= rho_ratio <= 1e4:
        raise ValueError(f"--rho-ratio {rho_ratio}: must be in [1.2, 1e4] (rigid-body inner-fluid estimate)")
    if not 0.1 <= ga <= 200.0:
        raise ValueError(f"--ga {ga}: must be in [0.1, 200] (steady vertical wake)")
    if not 3.0 <= box <= 20.0 or not 8.0 <= height <= 60.0:
        raise ValueError(f"--box {box} / --height {height}: need 3 <= box <= 20 and 8 <= height <= 60 diameters")
    check_ib_options(d_over_dx, kernel, retraction, mdf)
    require_precision(precision)
    dtype = jnp.dtype(precision)
    d, rho, grav = 1.0, 1.0, 1.0
    ug = math.sqrt((rho_ratio - 1.0) * grav * d)
    nu = ug * d / ga
    cells = (round(box * d_over_dx), round(box * d_over_dx), round(height * d_over_dx))
    h = box / cells[0]
    g = Grid(cells, (box, box, cells[2] * h), (("wall", "wall"),) * 3)
    H = g.size[2]
    re_sn = schiller_naumann_terminal_re(rho_ratio, ga)
    u_est = re_sn * nu / d
    dt = min(0.2 * h / u_est, 0.2 * h * h / (3.0 * nu))
    ib = IBScene(1, MarkerLayout(auto_marker_count(0.5, h, retraction), retraction), kernel, mdf, "fixed")
    x0 = [[box / 2, box / 2, H - 2.0]]
    ps = particle_scene(1, g.size, faces_from_bc(g.bc), 0.5, x0)
    st = init_bed_state(zero_state(g, dtype), init_state(ps, jnp.asarray(x0, dtype)))
    params = BedParams(
        FluidParams(*(jnp.asarray(v, dtype) for v in (rho, nu * rho, dt, np.zeros(3), 0.0))),
        ParticleParams(0.5, rho_ratio * rho, gravity=(0.0, 0.0, -grav)),
    )
    step = make_bed_step(g, dtype, ib, ps)
    chunk = 50
    # samples after each step: sample k is the state at time (k + 1) dt
    roll = rollout(step, chunk, lambda s: (s.particles.vel[0, 2], s.particles.pos[0, 2]))
    run = jax.jit(lambda s: roll(s, params))
    t0 = time.perf_counter()
    compiled = run.lower(st).compile()
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    w_hist, z_hist = [], []
    max_steps = int(4 * H / (0.2 * u_est) / dt) + chunk
    while len(w_hist) < max_steps:
        st, (w, z) = compiled(st)
        w_hist.extend(np.asarray(w).tolist())
        z_hist.extend(np.asarray(z).tolist())
        if z_hist[-1] < 4.0:
            break
    wall = time.perf_counter() - t0
    w_hist, z_hist = np.asarray(w_hist), np.asarray(z_hist)
    if not np.all(np.isfinite(w_hist)):
        raise RuntimeError("settling: non-finite sphere velocity")
    reached = z_hist < 4.0
    if not reached.any():
        raise RuntimeError(f"settling: the sphere did not reach 4 d above the floor in {len(w_hist)} steps")
    k = int(np.argmax(reached))
    re_hist = -w_hist * d / nu
    re_t = float(re_hist[k])
    k95 = int(np.argmax(re_hist >= 0.95 * re_t))
    # steadiness: relative change of Re over the last 2 d of fall before the measuring point
    dz = np.abs(z_hist - (z_hist[k] + 2.0))
    k_before = int(np.argmin(np.where(np.arange(len(z_hist)) <= k, dz, np.inf)))
    return result(
        "settling",
        {"d_over_dx": d_over_dx, "rho_ratio": rho_ratio, "ga": ga, "box": box, "height": H, "cells": list(cells),
         "kernel": kernel, "retraction": retraction, "mdf": mdf, "precision": precision, "dt": dt, "steps": len(w_hist),
         "compile_s": compile_s},
        {"re_terminal": re_t, "t95": (k95 + 1) * dt * ug / d, "re_change_last_2d": float(re_t / re_hist[k_before] - 1.0)},
        {"re_terminal_schiller_naumann_unbounded": re_sn, "confinement_factor_stokes": haberman_sayre(1.0 / box),
         "note": "walls slow the sphere: expect re_terminal below the unbounded value"},
        {"re_terminal_relative_unbounded": re_t / re_sn - 1.0},
        wall,
    )
