"""Validation cases of the unresolved CFD-DEM model (:mod:`fluidbed_jax.cfd_dem`).

``packed-bed``: a fixed bed of spheres on a face-centred cubic lattice (unit cell ``a``, solid fraction
``4 V_p / a^3``) filling the middle of a box periodic in x and y, gas entering at the bottom at the
superficial velocity ``U0`` and leaving at the top; gas cells of ``2 a`` (about 3 d), so every cell
inside the bed holds the same 32 spheres and the bed's porosity is uniform there. In steady state the
gas momentum balance in a homogeneous bed is ``-dp/dz = n_p F_d / eps`` (model A), which with the
Ergun closure is Ergun's equation ``150 mu U0 phi^2 / (eps^3 d^2) + 1.75 rho U0^2 phi / (eps^3 d)``: the
reference. ``measured.pressure_gradient`` is the least-squares slope of the cell pressure over the
inner cells of the bed (two cells away from its ends: a particle within a cell of an end sees the
end through the interpolated porosity), ``measured.porosity`` their mean porosity.
``reference.closure`` is the chosen closure's own homogeneous prediction
``18 mu phi F_A(eps, Re) U0 / (eps d^2)``, ``Re = rho d U0 / mu``.

``settling-cfddem``: one sphere falling from rest through still gas with one-way coupling (the gas is
held), in a periodic box of 4^3 gas cells of 3 d, the sphere's x and y at a cell centre. The
porosity it sees is its own trilinear deposit interpolated back,
``eps(z) = 1 - (V_p / V_c) ((1 - t)^2 + t^2)`` with ``t`` the fractional cell position along z
(closed form). Reference: Newton's law ``m dv/dt = -K(eps(z), Re) v - (m - m_f) g`` with the
closure's drag, integrated by diffrax (Tsit5, relative tolerance 1e-10). The model integrates the
particle with the external force held over each step (first order), so the trajectories agree to
``O(dt / tau)``.
"""

from __future__ import annotations

import functools
import math
import time as _time

import jax
import jax.numpy as jnp
import numpy as np

from ..closures.drag import CLOSURES, get_closure
from ..driver import final
from ..fluid.step import FluidParams
from ..grid import Grid
from ..particles import ParticleParams, init_state, particle_scene
from ._common import require_precision, result

D, RHO_P, RHO_F, MU, G = 1e-3, 1000.0, 1.2, 1.8e-5, 9.81

PACKED_OPTIONS = [
    ("u0", float, 0.15, "superficial gas velocity (m/s), below minimum fluidization (~0.26 m/s)"),
    ("porosity", float, 0.45, "bed porosity (0.26 < eps < 0.9): the FCC lattice's"),
    ("closure", str, "ergun_wen_yu", f"drag closure: {', '.join(CLOSURES)}"),
    ("steps", int, 200, "time steps of 1e-5 s, in chunks of 50 (the gas is steady after about 50)"),
    ("precision", str, "float64", "float32 or float64"),
]

SETTLING_OPTIONS = [
    ("closure", str, "beetstra", f"drag closure: {', '.join(CLOSURES)}"),
    ("time", float, 0.5, "simulated time (s)"),
    ("dt", float, 1e-5, "time step (s)"),
    ("precision", str, "float64", "float32 or float64"),
]


def _check_closure(closure):
    if closure not in CLOSURES:
        raise ValueError(f"--closure {closure!r}: must be one of {', '.join(CLOSURES)}")


def _params(dtype, dt, u0=0.0):
    fp = FluidParams(density=jnp.asarray(RHO_F, dtype), viscosity=jnp.asarray(MU, dtype), dt=jnp.asarray(dt, dtype),
                     body_force=jnp.zeros(3, dtype), inflow_velocity=jnp.asarray(u0, dtype))
    return fp, ParticleParams(jnp.asarray(D / 2, dtype), jnp.asarray(RHO_P, dtype), gravity=jnp.asarray([0.0, 0.0, -G], dtype))


def ergun_gradient(eps, u0):
    phi = 1.0 - eps
    return 150.0 * MU * u0 * phi**2 / (eps**3 * D**2) + 1.75 * RHO_F * u0**2 * phi / (eps**3 * D)


@functools.lru_cache(maxsize=8)
def _packed_bed_setup(porosity, closure, precision):
    """The bed, its scene and initial state, and the compiled 50-step chunk (reused across ``u0``)."""
    from .. import cfd_dem as cd

    dtype = jnp.float64 if precision == "float64" else jnp.float32
    phi = 1.0 - porosity
    vp = math.pi * D**3 / 6.0
    a = (4.0 * vp / phi) ** (1.0 / 3.0)  # FCC unit cell
    h = 2.0 * a  # gas cell: 2 x 2 x 2 unit cells, 32 spheres
    nxy, nz, bed = 3, 14, (3, 11)  # the bed fills gas cells 3..10 along z
    size = (nxy * h, nxy * h, nz * h)
    grid = Grid((nxy, nxy, nz), size, (("periodic", "periodic"), ("periodic", "periodic"), ("inflow", "outflow")))
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]) + 0.25
    cells = np.stack(np.meshgrid(np.arange(2 * nxy), np.arange(2 * nxy), np.arange(2 * bed[0], 2 * bed[1]), indexing="ij"), -1).reshape(-1, 3)
    x = ((cells[:, None, :] + base[None]).reshape(-1, 3)) * a
    faces = (("periodic", "periodic"), ("periodic", "periodic"), ("wall", "open"))
    pscene = particle_scene(len(x), size, faces, D / 2, x, search="none")
    scene = cd.CFDDEMScene(grid, pscene, closure, precision, fixed=True)
    state = cd.init_state(init_state(pscene, x, dtype=dtype), scene, D / 2)
    fp, pp = _params(dtype, 1e-5, 0.1)
    step = cd.make_cfd_dem_step(scene)
    t0 = _time.perf_counter()
    chunk = jax.jit(final(step, 50)).lower(
        state, cd.CFDDEMParams(fluid=fp, particles=pp)).compile()
    return grid, bed, x, scene, state, chunk, _time.perf_counter() - t0


def packed_bed(u0=0.15, porosity=0.45, closure="ergun_wen_yu", steps=200, precision="float64"):
    from .. import cfd_dem as cd

    _check_closure(closure)
    require_precision(precision)
    if not 0.0 < u0 <= 5.0:
        raise ValueError(f"--u0 {u0}: must be in (0, 5] m/s")
    if not 0.26 < porosity < 0.9:
        raise ValueError(f"--porosity {porosity}: must be in (0.26, 0.9) (an FCC lattice of touching spheres has 0.26)")
    if steps < 100:
        raise ValueError(f"--steps {steps}: at least 100 (two chunks of 50)")
    dtype = jnp.float64 if precision == "float64" else jnp.float32
    grid, bed, x, scene, state, chunk, compile_s = _packed_bed_setup(porosity, closure, precision)
    nz, h, n = grid.shape[2], grid.spacing[2], len(x)
    fp, pp = _params(dtype, 1e-5, u0)
    params = cd.CFDDEMParams(fluid=fp, particles=pp)
    t0 = _time.perf_counter()
    done, history = 0, []
    while done < steps:
        state = chunk(state, params)
        done += 50
        history.append(np.asarray(state.gas.p))
    wall = _time.perf_counter() - t0
    zc = (np.arange(nz) + 0.5) * h
    # the porosity interpolated to a particle within one cell of the bed's ends feels the ends: the
    # inner cells, two away from them, see a homogeneous bed
    inner = slice(bed[0] + 2, bed[1] - 2)
    p_mean = np.asarray(state.gas.p).mean(axis=(0, 1))
    grad = -np.polyfit(zc[inner], p_mean[inner], 1)[0]
    change = abs(np.mean(history[-1] - history[-2], axis=(0, 1))[inner]).max() / max(abs(p_mean[inner]).max(), 1e-300)
    eps_bed = float(np.asarray(state.gas.eps)[:, :, inner].mean())
    re = RHO_F * D * u0 / MU
    fa = float(get_closure(closure)(eps_bed, re))
    own = 18.0 * MU * (1.0 - eps_bed) * fa * u0 / (eps_bed * D**2)
    ref = {"ergun": ergun_gradient(eps_bed, u0), "closure": own}
    return result(
        "packed-bed",
        {"u0": u0, "porosity": porosity, "closure": closure, "steps": done, "precision": precision, "spheres": n,
         "gas_cells": list(grid.shape), "gas_cell_over_d": h / D, "compile_s": compile_s},
        {"pressure_gradient": float(grad), "porosity": eps_bed, "relative_change_last_chunk": float(change)},
        ref,
        {"relative_to_ergun": float(grad) / ref["ergun"] - 1.0, "relative_to_closure": float(grad) / own - 1.0},
        wall,
    )


def _reference_settling(closure, times, h, vol_ratio):
    """diffrax solution of the sphere's Newton's law with the model's porosity ``eps(z)`` (closed form)."""
    import diffrax

    f = get_closure(closure)
    m = RHO_P * math.pi * D**3 / 6.0
    m_f = RHO_F * math.pi * D**3 / 6.0

    def rhs(t, y, args):
        z, v = y[0], y[1]
        s = z / h - 0.5
        frac = s - jnp.floor(s)
        eps = 1.0 - vol_ratio * ((1.0 - frac) ** 2 + frac**2)
        re = RHO_F * D * eps * jnp.abs(v) / MU
        K = 3.0 * math.pi * MU * D * eps * f(eps, re)
        return jnp.stack([v, (-K * v - (m - m_f) * G) / m])

    with jax.enable_x64(True):
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(rhs), diffrax.Tsit5(), 0.0, float(times[-1]), 1e-5, jnp.array([0.0, 0.0]),
            saveat=diffrax.SaveAt(ts=jnp.asarray(times)), stepsize_controller=diffrax.PIDController(rtol=1e-10, atol=1e-12),
            max_steps=1_000_000,
        )
        return np.asarray(sol.ys[:, 1])


def settling_cfddem(closure="beetstra", time=0.5, dt=1e-5, precision="float64"):
    from .. import cfd_dem as cd

    _check_closure(closure)
    require_precision(precision)
    if not (time > 0 and dt > 0 and 100 <= time / dt <= 2_000_000):
        raise ValueError(f"--time {time} --dt {dt}: need 100 to 2e6 steps")
    dtype = jnp.float64 if precision == "float64" else jnp.float32
    h = 3.0 * D
    L = 4 * h
    per = (("periodic", "periodic"),) * 3
    grid = Grid((4, 4, 4), (L, L, L), per)
    x = np.array([[1.5 * h, 1.5 * h, 2.3 * h]])
    pscene = particle_scene(1, (L, L, L), per, D / 2, x)
    scene = cd.CFDDEMScene(grid, pscene, closure, precision, two_way=False)
    fp, pp = _params(dtype, dt)
    params = cd.CFDDEMParams(fluid=fp, particles=pp)
    state = cd.init_state(init_state(pscene, x, dtype=dtype), scene, D / 2)
    step = cd.make_cfd_dem_step(scene)
    steps = int(round(time / dt))
    n_out = 50
    per_out = max(1, steps // n_out)

    run = final(step, per_out)

    @jax.jit
    def chunk(s, p):
        s = run(s, p)
        return s, s.particles.vel[0, 2]

    chunk.lower(state, params).compile()  # compile outside the timed loop
    t0 = _time.perf_counter()
    vz, ts = [], []
    for k in range(n_out):
        state, v = chunk(state, params)
        vz.append(float(v))
        ts.append((k + 1) * per_out * dt)
    wall = _time.perf_counter() - t0
    ref = _reference_settling(closure, np.array(ts), h, (math.pi * D**3 / 6.0) / grid.cell_volume)
    vz = np.array(vz)
    dev = float(np.max(np.abs(vz - ref)) / abs(ref[-1]))
    return result(
        "settling-cfddem",
        {"closure": closure, "time": ts[-1], "dt": dt, "precision": precision, "gas_cell_over_d": h / D, "coupling": "one-way"},
        {"velocity_final": float(vz[-1]), "re_final": float(RHO_F * D * abs(vz[-1]) / MU)},
        {"velocity_final": float(ref[-1])},
        {"max_deviation_over_final": dev, "final_relative": float(vz[-1] / ref[-1] - 1.0)},
        wall,
    )



MINFLUID_OPTIONS = [
    ("closure", str, "beetstra", f"drag closure: {', '.join(CLOSURES)}"),
    ("ramp_time", float, 0.1, "time (s) over which U0 rises linearly from 0 to 1.5 x the predicted U_mf"),
    ("substeps", int, 4, "collision substeps per step (contact duration = dt)"),
    ("layers", int, 18, "layers of the stack, a multiple of 3 (gas cells of 3 d; the box is twice as tall)"),
    ("precision", str, "float32", "float32 or float64"),
]


def homogeneous_u_mf(closure, eps):
    """The closure's minimum fluidization velocity of a homogeneous bed at porosity ``eps``: the ``U0``
    at which the drag balance ``18 mu (1 - eps) F_A(eps, Re) U0 / (eps d^2)`` equals the bed's buoyant
    weight per volume ``(1 - eps)(rho_p - rho_f) g`` (``Re = rho d U0 / mu``), by bisection."""
    f = get_closure(closure)

    def excess(u):
        return 18.0 * MU * float(f(eps, RHO_F * D * u / MU)) * u / (eps * D**2) - (RHO_P - RHO_F) * G

    lo, hi = 1e-6, 20.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


def min_fluidization(closure="beetstra", ramp_time=0.1, substeps=4, layers=18, precision="float32"):
    """U_mf of a bed whose gas velocity is ramped up: a simple-cubic stack of touching spheres
    (porosity 1 - pi/6 = 0.476, 6 x 6 spheres per layer, ``layers`` layers) in a box periodic in x and y,
    gas cells of 3 d aligned with the stack (uniform porosity but for the top and bottom cells),
    ``U0`` rising linearly to 1.5 x the closure's homogeneous U_mf over ``ramp_time``. In steady flow
    the pressure drop over the box times its cross-section is the total gas force on the particles,
    so the bed is carried when the pressure drop reaches the buoyant weight per area:
    ``measured.u_mf`` is the ``U0`` at which the pressure drop (sampled every 100 steps, linearly
    interpolated) first reaches it. Reference: :func:`homogeneous_u_mf` at the porosity of the bed's
    interior cells. The bed's ends, where the porosity interpolated to a particle sees the free gas,
    make the difference: +13.6 % for 18 layers and +6.0 % for 36 (ramped over 0.03 s; +14.6 % for 18
    layers over 0.06 s): the top cell's porosity is higher, so its particles need a faster gas, and
    the share halves as the stack doubles (extrapolated in 1 / height: -1.6 %)."""
    from .. import cfd_dem as cd
    from ..fluid.step import FluidParams as _FP

    _check_closure(closure)
    require_precision(precision)
    if not 0.01 <= ramp_time <= 5.0:
        raise ValueError(f"--ramp-time {ramp_time}: must be in [0.01, 5] s")
    if not 1 <= substeps <= 50:
        raise ValueError(f"--substeps {substeps}: must be in [1, 50]")
    if layers < 9 or layers % 3:
        raise ValueError(f"--layers {layers}: a multiple of 3, at least 9")
    dtype = jnp.float64 if precision == "float64" else jnp.float32
    eps0 = 1.0 - math.pi / 6.0
    u_ref0 = homogeneous_u_mf(closure, eps0)
    nl, h = 6, 3.0 * D
    size = (nl * D, nl * D, 2 * layers * D)
    grid = Grid((2, 2, int(round(size[2] / h))), size, (("periodic", "periodic"), ("periodic", "periodic"), ("inflow", "outflow")))
    c = (np.arange(nl) + 0.5) * D
    x = np.stack(np.meshgrid(c, c, (np.arange(layers) + 0.5) * D, indexing="ij"), -1).reshape(-1, 3)
    n = len(x)
    faces = (("periodic", "periodic"), ("periodic", "periodic"), ("wall", "open"))
    # the stack stays packed until it lifts, where the case stops: its contacts keep their count, so one
    # size of the substep loop serves (each further size is one more compiled copy of the loop)
    pscene = particle_scene(n, size, faces, D / 2, x, substeps=substeps, contact_substeps=substeps, loop_buckets=1)
    scene = cd.CFDDEMScene(grid, pscene, closure, precision)
    dt = 1e-5
    u_top = 1.5 * u_ref0
    fp = _FP(density=jnp.asarray(RHO_F, dtype), viscosity=jnp.asarray(MU, dtype), dt=jnp.asarray(dt, dtype),
             body_force=jnp.zeros(3, dtype), inflow_velocity=jnp.asarray(u_top, dtype),
             inflow_ramp_time=jnp.asarray(ramp_time * 1.0, dtype))
    pp = ParticleParams(jnp.asarray(D / 2, dtype), jnp.asarray(RHO_P, dtype), gravity=jnp.asarray([0.0, 0.0, -G], dtype))
    params = cd.CFDDEMParams(fluid=fp, particles=pp)
    state = cd.init_state(init_state(pscene, x, dtype=dtype), scene, D / 2)
    step = cd.make_cfd_dem_step(scene)

    run = final(step, 100)

    @jax.jit
    def chunk(s, p):
        s = run(s, p)
        return s, jnp.mean(s.gas.p[:, :, 0]) - jnp.mean(s.gas.p[:, :, -1])

    t0 = _time.perf_counter()
    chunk.lower(state, params).compile()
    compile_s = _time.perf_counter() - t0
    t0 = _time.perf_counter()
    weight = n * (RHO_P - RHO_F) * math.pi * D**3 / 6.0 * G / (size[0] * size[1])  # Pa
    us, dps, u_mf = [], [], math.nan
    for k in range(int(round(ramp_time / dt / 100))):
        state, dp = chunk(state, params)
        t = (k + 1) * 100 * dt
        us.append(u_top * t / ramp_time)
        dps.append(float(dp))
        if dps[-1] >= weight:
            if len(dps) > 1:
                u_mf = us[-2] + (weight - dps[-2]) * (us[-1] - us[-2]) / (dps[-1] - dps[-2])
            else:
                u_mf = us[-1]
            break
    wall = _time.perf_counter() - t0
    # the stack fills gas cells 0 .. layers/3 - 1; all but the first and last are its interior
    eps_bed = float(np.asarray(state.gas.eps)[:, :, 1 : layers // 3 - 1].mean())
    u_ref = homogeneous_u_mf(closure, eps_bed)
    return result(
        "min-fluidization",
        {"closure": closure, "ramp_time": ramp_time, "substeps": substeps, "precision": precision, "spheres": n,
         "gas_cells": list(grid.shape), "u0_top": u_top, "compile_s": compile_s},
        {"u_mf": u_mf, "porosity": eps_bed, "pressure_drop_at_end": dps[-1], "weight_per_area": weight},
        {"u_mf": u_ref},
        {"u_mf_relative": u_mf / u_ref - 1.0},
        wall,
    )
