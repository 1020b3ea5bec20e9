"""A freely evolving homogeneous gas–solid suspension: the DNS drag of moving spheres at a held slip.

The setting of Tenneti et al. (2010) and Tang, Peters & Kuipers (2016): ``M`` free spheres in a box
periodic on every axis at solid fraction ``phi``, the box-mean gas velocity held at the superficial
slip ``U_s = Re mu / (rho d)`` along z, and the spheres' mean velocity held at zero by one uniform force
on every sphere that balances their mean gas force and weight (``particles.hold_mean_velocity``).
Each sphere moves, collides and rotates under its own gas force, so the suspension develops the
velocity fluctuations (granular temperature) of a fluidized bed while its mean state — ``phi``,
``Re`` — is the one a closure is evaluated at. The gas, particles and gravity are the paper's: air
(1.2 kg/m^3, 1.8e-5 Pa s), d = 1 mm, rho_p = 1000 kg/m^3, g = 9.81 m/s^2; ``phi = 0.437`` and
``Re = 33.3`` are its bed-average state (porosity 0.563, U0 = 0.5 m/s).

Measured, as time means over the second half of the run. The first half is the start-up: the
held flow settles and the fluctuations grow over the particle relaxation time
``rho_p d^2 / (18 mu F)``, 0.12 s at the default state and 0.3 s at phi = 0.3, Re = 20. In a box of a
few tens of spheres the mean drag swings by +-15 % over ~0.1 s after the start, so a window shorter
than that depends on the trajectory (round-off alone moved a 0.1-0.2 s mean at phi = 0.3 by 10 %, a
0.2-0.4 s one by 2 %); ``F_standard_error``, from batch means, does not see swings longer than the
window:

* ``F``: the DNS drag in convention A, ``eps <F_h,z> / (3 pi mu d U_s)``. In the time mean of a
  statistically steady periodic suspension the held mean flow's uniform forcing (the mean pressure
  gradient) carries ``phi`` of the total force, so the drag is ``eps F_h`` exactly as in a static
  array, and ``F`` compares directly with Beetstra's static correlation (``error.F_relative_beetstra``);
* ``force_over_weight``: ``<F_h,z> / W``, ``W = (rho_p - rho_f) V_p g`` the buoyant weight: 1 where the
  DNS suspension at this state would carry the paper's particles (the bed's own balance);
* ``ratio_eq1``: Beetstra's total force by Eq. 1, ``3 pi mu d F_A(eps, Re) U_s / eps``, over the DNS
  total force ``<F_h,z>`` — the paper's metric for this homogeneous, moving state. In this setting the
  paper's other two ratios follow from it and are not reported apart: the drag ratio equals it, and
  model A's is ``eps ratio_eq1 + phi``;
* ``granular_temperature``: ``<|v_i - <v>|^2> / 3`` (m^2/s^2), also over ``U_s^2``;
* ``re_slip``: ``rho d eps |u_g - <v>| / mu`` with the gas-phase mean ``u_g = (U_box - phi <v>)/eps``
  (the inner fluid moves with the spheres): ``Re`` by construction, reported as the check.
"""

from __future__ import annotations

import math
import tempfile
import time as _time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..coupled import INNER_FLUID
from ._common import ib_options, require_precision, result
from .random_array import random_array_positions
from .sc_array import check_ib_options

OPTIONS = [
    ("phi", float, 0.437, "solid volume fraction (0 < phi <= 0.5)"),
    ("re", float, 33.3, "superficial-slip Reynolds number rho d U_s / mu"),
    ("d_over_dx", float, 8.0, "sphere diameter in grid spacings (target; actual reported)"),
    ("spheres", int, 64, "number of spheres M in the box"),
    ("seed", int, 0, "random seed of the start"),
    ("time", float, 0.2, "simulated time (s); the mean is taken over its second half"),
    ("dt", float, 0.0, "time step (s); 0: 1e-5 s as in the paper, or from --u-dt-over-h"),
    ("u_dt_over_h", float, 0.0, "time step as U_s dt / h, U_s the superficial slip velocity (excludes --dt)"),
] + ib_options("float32", 1, None)

D, RHO_P, RHO_F, MU, G = 1e-3, 1000.0, 1.2, 1.8e-5, 9.81


def suspension_config(phi, re, d_over_dx, spheres, seed, dt, steps, kernel, retraction, mdf, precision, chunk=500,
                      scheme="carried"):
    """The config dict of the suspension and the start positions (m)."""
    x, L = random_array_positions(spheres, phi, seed, D)
    n = max(8, round(d_over_dx * L / D))
    u_s = re * MU / (RHO_F * D)
    per = {f"{a}_{s}": "periodic" for a in "xyz" for s in ("lo", "hi")}
    cfg = {
        "run": {"name": "suspension", "steps": steps, "dt": dt, "chunk": chunk, "precision": precision},
        "domain": {"size": [L, L, L], "cells": [n, n, n]},
        "boundary": per,
        "fluid": {"density": RHO_F, "viscosity": MU, "hold_mean_velocity": True, "mean_velocity": [0.0, 0.0, u_s]},
        "initial": {"kind": "uniform", "velocity": [0.0, 0.0, u_s]},
        "particles": {"count": spheres, "diameter": D, "density": RHO_P, "motion": "free", "init": "file",
                      "gravity": [0.0, 0.0, -G], "hold_mean_velocity": True},
        "ib": {"kernel": kernel, "scheme": scheme, "iterations": mdf, **({"retraction": retraction} if retraction >= 0 else {})},
    }
    return cfg, x


def _series_chunk(scene, n):
    """jit ``(state, params) -> (state, (n, 4))``: per step the mean vertical gas force per sphere,
    the granular temperature, the spheres' mean vertical velocity and the box-mean gas velocity w."""
    from ..scene import make_step

    from ..driver import rollout

    def observe(s):
        v = s.particles.vel
        vm = jnp.mean(v, axis=0, keepdims=True)
        temp = jnp.mean(jnp.sum((v - vm) ** 2, axis=1)) / 3.0
        return jnp.stack([jnp.mean(s.force[:, 2]), temp, vm[0, 2], jnp.mean(s.fluid.vel[2])])

    return jax.jit(rollout(make_step(scene), n, observe))


def suspension(phi=0.437, re=33.3, d_over_dx=8.0, spheres=64, seed=0, time=0.2, dt=0.0, kernel="roma3", scheme="carried",
               retraction=-1.0, mdf=1, precision="float32", u_dt_over_h=0.0, keep_positions=False):
    """The case (module docstring). ``keep_positions``: the result also holds ``positions``, the sphere
    centres (m) after each chunk, ``(chunks, M, 3)``, and ``positions_time`` (s), for freezing the
    suspension's configurations into static arrays (``benchmarks/suspension_frozen.py``)."""
    from ..api import initial_state, load_config, params_from_config, scene_from_config
    from ..closures import beetstra, tang, tenneti

    _check_state(phi, re, spheres)
    if dt and u_dt_over_h:
        raise ValueError(f"--dt {dt} and --u-dt-over-h {u_dt_over_h}: give one of them")
    if u_dt_over_h:
        if not 0.0 < u_dt_over_h <= 0.3:
            raise ValueError(f"--u-dt-over-h {u_dt_over_h}: must be in (0, 0.3]")
        x0, L0 = random_array_positions(spheres, phi, seed, D)
        h0 = L0 / max(8, round(d_over_dx * L0 / D))
        dt = u_dt_over_h * h0 / (re * MU / (RHO_F * D))
    dt = dt or 1e-5
    if not (time > 0 and dt > 0 and time / dt >= 20):
        raise ValueError(f"--time {time} --dt {dt}: need time, dt > 0 and at least 20 steps")
    check_ib_options(d_over_dx, kernel, retraction, mdf, scheme)
    require_precision(precision)
    steps = int(round(time / dt))
    chunk = min(500, steps // 2)
    steps = chunk * max(2, -(-steps // chunk))
    cfg_dict, x = suspension_config(phi, re, d_over_dx, spheres, seed, dt, steps, kernel, retraction, mdf, precision, chunk,
                                    scheme)
    with tempfile.TemporaryDirectory() as tmp:  # the start positions go through the config as a file
        path = Path(tmp) / "positions.npy"
        np.save(path, x)
        cfg_dict["particles"]["positions_file"] = str(path)
        cfg = load_config(cfg_dict)
        scene = scene_from_config(cfg, positions=x)
        state = initial_state(cfg, scene, positions=x)
        params = params_from_config(cfg, scene)
    run = _series_chunk(scene, chunk)
    t0 = _now()
    compiled = run.lower(state, params).compile()
    t_compile = _now() - t0
    t0 = _now()
    series, kept = [], []
    for k in range(steps // chunk):
        state, s = compiled(state, params)
        if keep_positions:
            kept.append(np.asarray(state.particles.pos))
        s = np.asarray(s)
        if not np.all(np.isfinite(s)):
            raise RuntimeError(f"suspension: non-finite force or velocity in steps {k * chunk}..{(k + 1) * chunk}")
        series.append(s)
    wall = _now() - t0
    s = np.concatenate(series)
    half = s[len(s) // 2 :]
    fz, temp, vm, box_w = (half[:, i] for i in range(4))
    eps = 1.0 - phi
    vp = math.pi * D**3 / 6.0
    weight = (RHO_P - RHO_F) * vp * G
    u_s = re * MU / (RHO_F * D)
    norm = 3.0 * math.pi * MU * D * u_s
    f_total = float(np.mean(fz))
    F = eps * f_total / norm
    u_g = (np.mean(box_w) - phi * np.mean(vm)) / eps
    re_slip = RHO_F * D * eps * abs(u_g - np.mean(vm)) / MU
    refs = {name: float(fn(eps, re)) for name, fn in (("beetstra", beetstra), ("tenneti", tenneti), ("tang", tang))}
    ratio_eq1 = refs["beetstra"] * norm / eps / f_total
    # standard error of the force mean from 8 batch means of the averaging window
    batches = np.array_split(fz, 8)
    se = float(np.std([b.mean() for b in batches], ddof=1) / math.sqrt(8)) * eps / norm
    out = result(
        "suspension",
        {"phi": phi, "re": re, "d_over_dx": float(D / cfg.spacing[0]), "cells": cfg.domain.cells[0], "spheres": spheres,
         "seed": seed, "time": steps * dt, "dt": dt, "steps": steps, "kernel": kernel, "scheme": scheme, "retraction": cfg.ib.retraction, "mdf": mdf,
         "inner_fluid": INNER_FLUID[scheme],
         "u_dt_over_h": dt * (re * MU / (RHO_F * D)) / cfg.spacing[0], "viscous_number": MU / RHO_F * dt / cfg.spacing[0] ** 2,
         "precision": precision, "box_over_d": cfg.domain.size[0] / D, "compile_s": t_compile},
        {"F": F, "F_standard_error": se, "force_over_weight": f_total / weight, "ratio_eq1": ratio_eq1,
         "granular_temperature": float(np.mean(temp)), "granular_temperature_over_us2": float(np.mean(temp)) / u_s**2,
         "re_slip": float(re_slip), "mean_particle_velocity_z": float(np.mean(vm))},
        refs,
        {f"F_relative_{k}": F / v - 1.0 for k, v in refs.items()},
        wall,
    )
    if keep_positions:
        out["positions"] = np.stack(kept)
        out["positions_time"] = dt * chunk * np.arange(1, len(kept) + 1)
        out["F_chunks"] = eps * s[:, 0].reshape(-1, chunk).mean(axis=1) / norm  # F of each chunk, as ``F``
    return out


def frozen_drag(r: dict, at: float, window: float = 0.01) -> dict:
    """The suspension's arrangement at time ``at`` frozen into a static array: its steady drag
    (``fluidbed validate random-array``'s solver: the same spheres held fixed, the same grid,
    kernel, scheme and retraction, the flow turned from z to x) against the moving drag of the
    chunks within ``window`` s of it, both in convention A over Beetstra's F(phi, Re).

    ``r``: the result of :func:`suspension` with ``keep_positions=True``. Returns ``t`` (the frozen
    chunk's time), ``static_over_beetstra``, ``moving_over_beetstra`` and ``converged``."""
    import math

    from ._arrays import steady_periodic

    par, beetstra = r["params"], r["reference"]["beetstra"]
    L, n, t = par["box_over_d"], par["cells"], r["positions_time"]
    mu = 1.0 / par["re"]  # the static solver's units: d = 1, rho = 1, U = 1
    k = int(np.argmin(np.abs(t - at)))
    x = (r["positions"][k][:, [2, 0, 1]] / D) % L
    st = steady_periodic(x, 0.5, (L, L, L), (n, n, n), density=1.0, viscosity=mu, velocity=1.0, kernel=par["kernel"],
                         retraction=par["retraction"], iterations=par["mdf"], scheme=par["scheme"], dtype=par["precision"],
                         tol=1e-4, cfl=0.25)
    static = (1.0 - par["phi"]) * st["force_mean"] / (3.0 * math.pi * mu) / beetstra
    near = np.abs(t - 0.5 * (t[1] - t[0]) - t[k]) <= window  # chunk centres within the window
    return {"t": float(t[k]), "static_over_beetstra": float(static),
            "moving_over_beetstra": float(np.mean(r["F_chunks"][near])) / beetstra, "converged": bool(st["converged"])}


def _check_state(phi, re, spheres):
    if not 0.0 < phi <= 0.5:
        raise ValueError(f"--phi {phi}: must be in (0, 0.5]")
    if not 0.0 < re <= 300.0:
        raise ValueError(f"--re {re}: must be in (0, 300]")
    if not 2 <= spheres <= 2000:
        raise ValueError(f"--spheres {spheres}: must be in [2, 2000]")


def _now():
    return _time.perf_counter()
