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

from ..coupled import INNER_FLUID, BedParams, init_bed_state, make_bed_step
from ..config import MIN_FREE_DENSITY_RATIO
from ..driver import rollout
from ..fluid.step import FluidParams, zero_state
from ..grid import Grid
from ..ib import IBScene, MarkerLayout, auto_marker_count
from ..particles import ParticleParams, faces_from_bc, init_state, particle_scene
from ..references import clift_grace_weber_cd
from ._common import ib_options, require_precision, resolve_retraction, result
from .sc_array import check_ib_options

OPTIONS = [
    ("d_over_dx", float, 8.0, "sphere diameter in grid spacings"),
    ("rho_ratio", float, 4.0, "rho_p / rho_f (>= 1.02, the lowest ratio measured stable)"),
    ("ga", float, 20.0, "Galileo number sqrt((rho_p/rho_f - 1) g d^3) / nu"),
    ("box", float, 6.0, "box width in diameters"),
    ("height", float, 14.0, "box height in diameters"),
] + ib_options("float64", 2, None) + [
    ("u_dt_over_h", float, 0.0, "time step as u dt / h, u the Schiller-Naumann settling speed; 0: 0.2 and the viscous limit")]


def terminal_re(ga, cd):
    """The terminal Reynolds number of a sphere whose drag curve is ``cd(Re)``: the drag balance
    ``(rho_p - rho_f) g V = C_D rho_f U^2 pi d^2 / 8`` reads ``Ga^2 = (3/4) C_D(Re) Re^2``, solved by
    bisection in log Re."""
    lo, hi = 1e-8, 1e5
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if 0.75 * cd(mid) * mid * mid < ga * ga else (lo, mid)
    return math.sqrt(lo * hi)


def schiller_naumann_terminal_re(rho_ratio, ga):
    """Re_t with Schiller & Naumann's C_D = 24/Re (1 + 0.15 Re^0.687) (depends on Ga alone)."""
    return terminal_re(ga, lambda re: 24.0 / re * (1.0 + 0.15 * re**0.687))


def cgw_terminal_speed(rho_p, rho_f, mu, d, g):
    """Terminal speed (m/s) of a sphere in an unbounded fluid by Clift, Grace & Weber's drag curve."""
    nu = mu / rho_f
    ga = math.sqrt((rho_p / rho_f - 1.0) * g * d**3) / nu
    return terminal_re(ga, lambda re: float(clift_grace_weber_cd(re))) * nu / d


def haberman_sayre(l):
    return (1 - 0.75857 * l**5) / (1 - 2.1050 * l + 2.0865 * l**3 - 1.7068 * l**5 + 0.72603 * l**6)


def settling_history(d_over_dx, rho_ratio, ga, box, height, kernel="roma3", retraction=0.3, mdf=2,
                     precision="float64", max_steps=None, stop_height=4.0, start_height=None, scheme="carried",
                     u_dt_over_h=None):
    """Integrate the settling sphere; no range checks beyond rho_ratio > 1 (the stability map runs it
    outside the validated range).

    Returns ``(w, z, info)``: the sphere's vertical velocity and centre height after each step (in units
    of d, rho_f = g = 1), stopped at the first chunk whose last centre is below ``stop_height`` diameters,
    at ``max_steps`` (default: four times the fall at a fifth of the Schiller–Naumann speed), or at the
    first chunk with a non-finite value (``info["finite"]`` is then False). The sphere starts at rest
    with its centre ``start_height`` diameters above the floor (default: 2 d below the lid). ``info``
    also holds ``nu``, ``dt``, ``ug``, ``re_sn``, ``cells``, ``H`` and ``compile_s``.

    dt: ``0.2 h / u`` and the viscous limit ``0.067 h^2 / nu`` with ``u`` the Schiller–Naumann
    settling speed, or with ``u_dt_over_h`` the given ``u dt / h`` (ValueError where the explicit
    viscous step would need a smaller one, naming the limit).
    """
    if not rho_ratio > 1.0:
        raise ValueError(f"rho_ratio {rho_ratio}: must exceed 1 (a settling sphere)")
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
    dt_visc = 0.2 * h * h / (3.0 * nu)
    if u_dt_over_h is None:
        dt = min(0.2 * h / u_est, dt_visc)
    else:
        dt = u_dt_over_h * h / u_est
        if dt > dt_visc * (1 + 1e-9):
            raise ValueError(f"--u-dt-over-h {u_dt_over_h}: the explicit viscous step needs nu dt / h^2 <= 0.0667, "
                             f"i.e. u dt/h <= {dt_visc * u_est / h:.4g} here (u the Schiller-Naumann settling speed)")
    ib = IBScene(1, MarkerLayout(auto_marker_count(0.5, h, retraction), retraction), kernel, mdf, "fixed", scheme=scheme)
    x0 = [[box / 2, box / 2, H - 2.0 if start_height is None else start_height]]
    ps = particle_scene(1, g.size, faces_from_bc(g.bc), 0.5, x0)
    st = init_bed_state(zero_state(g, dtype), init_state(ps, jnp.asarray(x0, dtype)), ib)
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
    w_hist, z_hist = [], []
    if max_steps is None:
        max_steps = int(4 * H / (0.2 * u_est) / dt) + chunk
    finite = True
    while len(w_hist) < max_steps:
        st, (w, z) = compiled(st)
        w, z = np.asarray(w), np.asarray(z)
        w_hist.extend(w.tolist())
        z_hist.extend(z.tolist())
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(z))):
            finite = False
            break
        if z_hist[-1] < stop_height:
            break
    info = {"nu": nu, "dt": dt, "ug": ug, "re_sn": re_sn, "u_est": u_est, "cells": cells, "H": H, "compile_s": compile_s,
            "finite": finite}
    return np.asarray(w_hist), np.asarray(z_hist), info


def settling(d_over_dx=8.0, rho_ratio=4.0, ga=20.0, box=6.0, height=14.0, kernel="roma3", scheme="carried", retraction=-1.0,
             mdf=2, precision="float64", u_dt_over_h=0.0):
    if not MIN_FREE_DENSITY_RATIO <= rho_ratio <= 1e4:
        raise ValueError(f"--rho-ratio {rho_ratio}: must be in [{MIN_FREE_DENSITY_RATIO}, 1e4] (the range measured stable)")
    if not 0.1 <= ga <= 200.0:
        raise ValueError(f"--ga {ga}: must be in [0.1, 200] (steady vertical wake)")
    if not 3.0 <= box <= 20.0 or not 8.0 <= height <= 60.0:
        raise ValueError(f"--box {box} / --height {height}: need 3 <= box <= 20 and 8 <= height <= 60 diameters")
    check_ib_options(d_over_dx, kernel, retraction, mdf, scheme)
    require_precision(precision)
    d = 1.0
    retraction = resolve_retraction(retraction, round(box * d_over_dx) / box, kernel, scheme)
    t0 = time.perf_counter()
    w_hist, z_hist, info = settling_history(d_over_dx, rho_ratio, ga, box, height, kernel, retraction, mdf, precision,
                                            scheme=scheme, u_dt_over_h=u_dt_over_h or None)
    nu, dt, ug, re_sn, cells, H, compile_s = (info[k] for k in ("nu", "dt", "ug", "re_sn", "cells", "H", "compile_s"))
    wall = time.perf_counter() - t0 - compile_s
    if not info["finite"]:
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
         "kernel": kernel, "scheme": scheme, "retraction": retraction, "mdf": mdf, "precision": precision, "dt": dt,
         "inner_fluid": INNER_FLUID[scheme], "u_dt_over_h": dt * info["u_est"] * d_over_dx, "steps": len(w_hist),
         "compile_s": compile_s},
        {"re_terminal": re_t, "t95": (k95 + 1) * dt * ug / d, "re_change_last_2d": float(re_t / re_hist[k_before] - 1.0)},
        {"re_terminal_schiller_naumann_unbounded": re_sn, "confinement_factor_stokes": haberman_sayre(1.0 / box),
         "note": "walls slow the sphere: expect re_terminal below the unbounded value"},
        {"re_terminal_relative_unbounded": re_t / re_sn - 1.0},
        wall,
    )


# ten Cate et al. (2002), Phys. Fluids 14, 4012: a sphere d = 15 mm, rho_p = 1120 kg/m^3, released at rest
# with its centre 120 mm above the bottom of a 100 x 100 x 160 mm box of silicon oil; per experiment
# (rho_f kg/m^3, mu Pa s, u_inf m/s of their Table 1, measured peak speed u_max / u_inf of their
# Table 2). u_inf is the terminal speed in an unbounded fluid (Abraham's 1970 drag curve gives it to
# 0.8 %), not a measurement: the measured peak in the box is u_max = 0.947-0.959 u_inf.
TEN_CATE = {
    "E1": (970.0, 0.373, 0.038, 0.947),
    "E2": (965.0, 0.212, 0.060, 0.953),
    "E3": (962.0, 0.113, 0.091, 0.959),
    "E4": (960.0, 0.058, 0.128, 0.955),
}


def ten_cate_measured_peak(experiment):
    """The measured peak settling speed (m/s) of a ten Cate experiment: u_max / u_inf x u_inf."""
    _, _, u_inf, peak = TEN_CATE[experiment]
    return peak * u_inf
TEN_CATE_D, TEN_CATE_RHO_P, TEN_CATE_G = 0.015, 1120.0, 9.81
TEN_CATE_BOX, TEN_CATE_HEIGHT, TEN_CATE_START = 0.100, 0.160, 0.120

TEN_CATE_OPTIONS = [
    ("experiment", str, "E4", "E1, E2, E3 or E4 (Re 1.5, 4.1, 11.6, 31.9)"),
    ("d_over_dx", float, 8.0, "sphere diameter in grid spacings"),
    ("width", float, 100.0, "container width in mm (the experiment's: 100; wider boxes measure the side walls' effect)"),
] + ib_options("float64", 2, None) + [
    ("u_dt_over_h", float, 0.0, "time step as u dt / h, u the Schiller-Naumann settling speed; 0: 0.2 and the viscous limit")]


def ten_cate(experiment="E4", d_over_dx=8.0, kernel="roma3", scheme="carried", retraction=-1.0, mdf=2, precision="float64",
             u_dt_over_h=0.0, width=100.0):
    """A sphere settling in silicon oil at rho_p / rho_f = 1.15–1.17 (ten Cate et al. 2002).

    The liquid case of the free-sphere coupling: the density ratio lies below 1.2, where Uhlmann's
    (2005) explicit rigid-body estimate of the inner fluid is unstable; here the inner-fluid term
    ``rho_f V_p dv/dt`` uses the previous step's acceleration and is cancelled by the inner fluid's share
    of the IB force (:mod:`fluidbed_jax.coupled`). ``measured.u_max`` is the largest settling speed
    (m/s), reached before the bottom wall slows the sphere; the reference is the measured peak speed
    ``u_max`` of the experiment (their Table 2), ``u_inf`` (their Table 1, an unbounded fluid's terminal
    speed) given beside it. (Below a gap of d/2 to the floor the sphere lands; contact with the floor uses
    the dry restitution, without lubrication, so the run stops there.) ``measured.z_at`` gives the
    centre height (mm) at 0.5 s intervals, for comparison with the published trajectories.
    ``reference.u_free`` is the terminal speed in an unbounded fluid by the standard drag curve of
    Clift, Grace & Weber (1978); ``width`` (the side walls moved out, height and release kept)
    measures the container's effect.
    """
    if experiment not in TEN_CATE:
        raise ValueError(f"--experiment {experiment!r}: must be one of {', '.join(TEN_CATE)}")
    if not 60.0 <= width <= 400.0:
        raise ValueError(f"--width {width}: must be in [60, 400] mm (the experiment's container: {TEN_CATE_BOX * 1e3:g})")
    box = width * 1e-3
    check_ib_options(d_over_dx, kernel, retraction, mdf, scheme)
    require_precision(precision)
    retraction = resolve_retraction(retraction, round(box / TEN_CATE_D * d_over_dx) * TEN_CATE_D / box, kernel, scheme)
    rho_f, mu, u_inf, _ = TEN_CATE[experiment]
    u_peak = ten_cate_measured_peak(experiment)
    d = TEN_CATE_D
    ratio = TEN_CATE_RHO_P / rho_f
    u_unit = math.sqrt(TEN_CATE_G * d)  # velocity unit of the nondimensional case (d = g = 1)
    ga = math.sqrt((ratio - 1.0) * TEN_CATE_G * d**3) / (mu / rho_f)
    t0 = time.perf_counter()
    w, z, info = settling_history(d_over_dx, ratio, ga, box / d, TEN_CATE_HEIGHT / d, kernel, retraction,
                                  mdf, precision, stop_height=1.0, start_height=TEN_CATE_START / d, scheme=scheme,
                                  u_dt_over_h=u_dt_over_h or None)
    wall = time.perf_counter() - t0 - info["compile_s"]
    if not info["finite"]:
        raise RuntimeError(f"ten-cate {experiment}: non-finite sphere velocity after {len(w)} steps")
    speed = -w * u_unit
    t = (np.arange(len(w)) + 1) * info["dt"] * d / u_unit
    # the largest speed while the gap to the floor exceeds d/2 (below, the sphere decelerates and lands)
    k = int(np.argmax(np.where(z > 1.0, speed, -np.inf)))
    z_at = {f"{tt:.1f}": float(np.interp(tt, t, z) * d * 1e3) for tt in np.arange(0.5, t[-1], 0.5)}
    return result(
        "ten-cate",
        {"experiment": experiment, "d_over_dx": d_over_dx, "width_mm": width, "rho_ratio": ratio, "ga": ga, "cells": list(info["cells"]),
         "kernel": kernel, "scheme": scheme, "retraction": retraction, "mdf": mdf, "precision": precision,
         "inner_fluid": INNER_FLUID[scheme],
         "dt": info["dt"] * d / u_unit, "u_dt_over_h": info["dt"] * info["u_est"] * d_over_dx, "steps": len(w), "compile_s": info["compile_s"]},
        {"u_max": float(speed[k]), "t_u_max": float(t[k]), "re_max": float(speed[k] * d * rho_f / mu), "z_at": z_at},
        {"u_max": u_peak, "re_max": u_peak * d * rho_f / mu, "u_inf": u_inf, "re": u_inf * d * rho_f / mu,
         "source": "ten Cate et al. (2002), Phys. Fluids 14, 4012, Tables 1 and 2",
         "u_free": cgw_terminal_speed(TEN_CATE_RHO_P, rho_f, mu, d, TEN_CATE_G)},
        {"u_max_relative": float(speed[k] / u_peak - 1.0)},
        wall,
    )
