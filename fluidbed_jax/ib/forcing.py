"""Uhlmann (2005) direct forcing and the hydrodynamic force and torque on each sphere.

Given the predicted velocity ``u*`` (boundary faces set, before projection):

1. interpolate ``U_l = I[u*](X_l)`` at every marker;
2. the marker force per unit mass ``F_l = (V_l - U_l) / dt`` with the rigid-body velocity
   ``V_l = v_p + omega_p x (X_l - x_p)``;
3. spread ``f = S[F_l dV_l / h^3]`` and set ``u* <- u* + dt f``;
4. with multidirect forcing (Luo et al. 2007; Breugem 2012) repeat 1–3 ``iterations`` times (static
   count), summing the marker forces, which drives the marker slip ``V_l - U_l`` further toward zero.

The force of the fluid on sphere ``p`` is ``F_p = -rho_f sum_l F_l dV_l + rho_f d/dt int_{V_p} u dV``
and the torque ``T_p = -rho_f sum_l (X_l - x_p) x F_l dV_l + rho_f d/dt int_{V_p} r x u dV``
(Uhlmann 2005, Eqs. 13–14). The inner-fluid terms vanish for fixed spheres and for spheres in
uniform translation; for freely moving spheres :mod:`fluidbed_jax.particles` adds them with the
rigid-body estimate ``rho_f V_p dv_p/dt`` (valid for ``rho_p / rho_f`` above about 1.2, Uhlmann 2005;
the beds here have ``rho_p / rho_f ~ 800``). A periodic box driven at a fixed superficial velocity
puts the mean pressure gradient inside the spheres too, so ``F_p`` here is the total force (drag plus
the ``-V_p grad p`` part, convention B of :mod:`fluidbed_jax.closures.drag`).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..grid import Grid
from .markers import MarkerLayout
from .transfer import MarkerSupport, SplitStencil, guard, interpolate, interpolate_all, make_stencils, materialised, spread, spread_all


def marker_offsets(layout: MarkerLayout, radius, h, orientation=None, dtype=jnp.float32):
    """Offsets ``X_l - x_p`` ``(N, N_L, 3)`` (or ``(N_L, 3)`` without orientations)."""
    unit = jnp.asarray(layout.unit, dtype) * layout.marker_radius(radius, h)
    if orientation is None:
        return unit
    return jnp.einsum("nij,lj->nli", orientation, unit)


def marker_kinematics(pos, vel, omega, offsets):
    """Marker positions and rigid-body velocities, both ``(N * N_L, 3)``."""
    n = pos.shape[0]
    off = jnp.broadcast_to(offsets, (n,) + offsets.shape[-2:])
    X = pos[:, None, :] + off
    V = vel[:, None, :] + jnp.cross(omega[:, None, :], off)
    return X.reshape(-1, 3), V.reshape(-1, 3)


def direct_forcing(vel, stencils, target, iterations: int, vol_ratio, grid: Grid):
    """Force ``vel`` toward ``target`` at the markers.

    Args:
        vel: predicted velocity ``(u, v, w)``.
        stencils: the three component :class:`~fluidbed_jax.ib.transfer.Stencil` s (or
            :class:`~fluidbed_jax.ib.transfer.MarkerSupport` s for the host transfers).
        target: ``(M, 3)`` marker velocities, m/s (``(P, capacity L, 3)`` in the table layout
            with :class:`~fluidbed_jax.ib.transfer.SplitStencil` s: :mod:`fluidbed_jax.ib.split`).
        iterations: forcing passes (1 = Uhlmann's direct forcing; > 1 multidirect).
        vol_ratio: ``dV_l / h^3``.
    Returns:
        the forced velocity and the summed velocity increments ``dt F_l`` (m/s), shaped as
        ``target`` (in the table layout zero where a device does not own the marker component).
    """
    if isinstance(stencils[0], MarkerSupport):
        # the three components at once, in one host loop each way (the components do not interact
        # within a pass, so this is the same arithmetic as the component loop below)
        incr = jnp.zeros_like(target)
        for _ in range(iterations):
            slip = target - interpolate_all(vel, stencils, grid)
            vel = tuple(v + f for v, f in zip(vel, spread_all(slip * vol_ratio, stencils, grid)))
            incr = incr + slip
        return vel, incr
    vel = list(vel)
    incr = [jnp.zeros(target.shape[:-1], vel[0].dtype) for _ in range(3)]
    for _ in range(iterations):
        for c in range(3):
            slip = target[..., c] - interpolate(vel[c], stencils[c], grid)
            if isinstance(stencils[c], SplitStencil):  # the table layout: each marker on its owner only
                slip = jnp.where(stencils[c].owned, slip, 0)
            # computed once (materialised): the spread and the force sums read it many times
            slip = materialised(slip, guard(stencils[c]))
            vel[c] = vel[c] + spread(slip * vol_ratio, stencils[c], grid, grid.component_shape(c))
            incr[c] = incr[c] + slip
    return tuple(vel), jnp.stack(incr, axis=-1)


def sphere_force_torque(incr, offsets, n_spheres: int, marker_volume, rho_f, dt):
    """Force and torque of the fluid on each sphere from the marker increments (the IB part).

    Returns ``(N, 3)`` force (N) and ``(N, 3)`` torque (N m).
    """
    inc = incr.reshape(n_spheres, -1, 3)
    scale = -rho_f * marker_volume / dt
    off = jnp.broadcast_to(offsets, inc.shape)
    return scale * jnp.sum(inc, axis=1), scale * jnp.sum(jnp.cross(off, inc), axis=1)


__all__ = ["direct_forcing", "make_stencils", "marker_kinematics", "marker_offsets", "sphere_force_torque"]
