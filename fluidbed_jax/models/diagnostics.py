"""The diagnostics every model reports from: the gas's, the spheres' and the bed's (jit-able, SI).

Each model (:mod:`fluidbed_jax.models`) composes its diagnostics from these pieces and names the
groups of :data:`GROUPS` it reports; :func:`names` gives a model's diagnostic names in the run
file's order.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..fluid import operators as ops
from ..fluid.step import FluidParams, FluidState
from ..grid import INFLOW, OUTFLOW

DIAGNOSTICS = (
    "max_divergence",
    "relative_divergence",
    "kinetic_energy",
    "max_velocity",
    "cfl",
    "inflow_flux",
    "outflow_flux",
    "outflow_minus_inflow",
)


PARTICLE_DIAGNOSTICS = (
    "particle_max_speed",
    "particle_mean_height",
    "particle_kinetic_energy",
    "particle_mean_force_z",
    "granular_temperature",
    "bed_height_mean",
    "bed_height_99",
    "bed_porosity",
)
BED_DIAGNOSTICS = ("pressure_drop",)
CONTACT_DIAGNOSTICS = ("max_overlap",)


def fluid_diagnostics(fluid: FluidState, params: FluidParams, grid, face_porosity=None) -> dict:
    """Scalar diagnostics of the fluid (jit-able). Units: SI.

    ``face_porosity``: for the volume-averaged gas of CFD-DEM, the porosity on the three face
    lattices; the divergence and the boundary fluxes are then those of the superficial velocity
    ``eps u`` (the velocity the continuity equation carries: its divergence is ``-d eps / dt``, and
    outflow minus inflow is minus the rate of change of the gas volume), and the kinetic energy is
    the gas's, ``(1/2) rho eps |u|^2`` summed over the cells."""
    vel = fluid.vel
    carried = vel if face_porosity is None else tuple(e * u for e, u in zip(face_porosity, vel))
    div = ops.divergence(carried, grid)
    max_div = jnp.max(jnp.abs(div))
    umax = [jnp.max(jnp.abs(u)) for u in vel]
    vmax = jnp.maximum(jnp.maximum(umax[0], umax[1]), umax[2])
    h = grid.spacing
    centred = [ops.cell_centred(vel[c], c, grid) for c in range(3)]
    if face_porosity is None:
        ke = 0.5 * params.density * grid.cell_volume * sum(jnp.sum(x * x) for x in centred)
    else:  # the gas's share of each cell: (1/2) rho eps |u|^2
        ke = 0.5 * params.density * grid.cell_volume * sum(
            jnp.sum(ops.cell_centred(carried[c], c, grid) * centred[c]) for c in range(3))
    cfl = params.dt * sum(umax[a] / h[a] for a in range(3))
    flux = ops.boundary_flux(carried, grid)
    kinds = grid.face_kinds()
    zero = jnp.zeros((), div.dtype)
    inflow = sum((-flux[k] for k in flux if kinds[k] == INFLOW), zero)
    outflow = sum((flux[k] for k in flux if kinds[k] == OUTFLOW), zero)
    return {
        "max_divergence": max_div,
        "relative_divergence": max_div * min(h) / jnp.maximum(vmax, jnp.finfo(div.dtype).tiny),
        "kinetic_energy": ke,
        "max_velocity": vmax,
        "cfl": cfl,
        "inflow_flux": inflow,
        "outflow_flux": outflow,
        "outflow_minus_inflow": outflow - inflow,
    }


def bed_diagnostics(pos, vel, radius, grid) -> dict:
    """Bed height, porosity and granular temperature of spheres of ``radius`` (jit-able).

    * ``bed_height_mean = 2 <z>``: the height of a uniform bed with the particles' mean height
      (z measured from the distributor, z = 0);
    * ``bed_height_99``: the height below which 99 % of the sphere centres lie, plus one radius;
    * ``bed_porosity = 1 - N V_p / (A bed_height_mean)`` with ``A`` the box cross-section;
    * ``granular_temperature = <|v - <v>|^2> / 3`` (m^2/s^2).
    """
    n = pos.shape[0]
    z = pos[:, 2]
    R = jnp.asarray(radius, pos.dtype)
    h_mean = 2.0 * jnp.mean(z)
    h99 = jnp.quantile(z, jnp.asarray(0.99, z.dtype)) + R  # q as an array: float32 arithmetic whether or not x64 is on
    area = grid.size[0] * grid.size[1]
    vp = 4.0 / 3.0 * np.pi * R**3
    dv = vel - jnp.mean(vel, axis=0)[None, :]
    return {
        "bed_height_mean": h_mean,
        "bed_height_99": h99,
        "bed_porosity": 1.0 - n * vp / (area * h_mean),
        "granular_temperature": jnp.mean(jnp.sum(dv * dv, axis=1)) / 3.0,
    }



GROUPS = {"fluid": DIAGNOSTICS, "particles": PARTICLE_DIAGNOSTICS, "bed": BED_DIAGNOSTICS, "contacts": CONTACT_DIAGNOSTICS}


def names(groups) -> tuple:
    """The diagnostic names of these groups, in the run file's order."""
    return sum((GROUPS[g] for g in groups), ())


def particle_diagnostics(pos, vel, force, mass, radius, grid) -> dict:
    """The spheres' largest speed, mean height, kinetic energy (``mass``: one sphere's, or ``None``
    where the model has no sphere mass: NaN), mean vertical gas force (``force``: ``None`` for
    none) and the bed's height, porosity and granular temperature (:func:`bed_diagnostics`)."""
    speed = jnp.sqrt(jnp.sum(vel * vel, axis=1))
    out = {
        "particle_max_speed": jnp.max(speed),
        "particle_mean_height": jnp.mean(pos[:, 2]),
        "particle_kinetic_energy": 0.5 * jnp.sum(speed**2) * (mass if mass is not None else jnp.nan),
        "particle_mean_force_z": jnp.mean(force[:, 2]) if force is not None else jnp.zeros((), pos.dtype),
    }
    out.update(bed_diagnostics(pos, vel, radius, grid))
    return out


def sphere_mass(pp, dtype):
    """The mass of one sphere of the particle parameters ``pp`` (kg)."""
    return jnp.asarray(pp.density, dtype) * (4.0 / 3.0 * np.pi) * jnp.asarray(pp.radius, dtype) ** 3


def pressure_drop(p) -> jnp.ndarray:
    """Plane-mean pressure of the lowest cell layer minus that of the highest (p = 0 at the outflow)."""
    return jnp.mean(p[:, :, 0]) - jnp.mean(p[:, :, -1])
