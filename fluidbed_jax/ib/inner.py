"""The momentum of the fluid inside each sphere, integrated on the grid (Kempe & Fröhlich 2012).

The force of the fluid on a sphere is the IB force plus the rate of change of the momentum of the
fluid inside it (Uhlmann 2005, Eqs. 13–14): ``F_p = -rho_f sum_l F_l dV_l + rho_f d/dt int_{V_p} u dV``.
Estimating the integral by the rigid-body value ``V_p v_p`` is unstable below ``rho_p / rho_f ~ 1.2``;
integrating it on the grid, as Kempe & Fröhlich (J. Comput. Phys. 231, 2012) do, stays stable for
light spheres, because the part of the forcing that only accelerates the inner fluid cancels
against it whatever the forcing did.

Each velocity point ``x`` is weighted by a smoothed indicator ``alpha = clip((R - |x - x_p|) / h +
1/2, 0, 1)`` (a linear ramp one spacing wide across the surface; the weights sum to the sphere's
volume to O(h^2)) in a window of ``W^3`` points around each sphere, ``W = ceil(2 R_max / h + 1)``
static from the largest radius. Periodic axes wrap; points beyond a wall carry no fluid.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax import lax
from jax.sharding import PartitionSpec

from ..grid import Grid
from ..layout import MESH_AXIS, active


def make_inner_integral(grid: Grid, radius_max: float):
    """``inner(vel, pos, radius, table=None) -> (momentum, angular)``, both ``(N, 3)``: ``int alpha u dV``
    and ``int alpha (x - x_p) x u dV`` (m^4/s and m^5/s; times ``rho_f`` a momentum and an angular
    momentum) of the velocity ``vel`` (a MAC tuple) around spheres at ``pos`` (N, 3). ``table``: the
    device table of :mod:`fluidbed_jax.ib.split` when the fields are split over devices."""
    h = grid.spacing[0]
    # the points with alpha > 0 lie within R + h/2 of the centre: along each axis an open interval of
    # 2 R / h + 1 spacings, which holds at most ceil(2 R / h + 1) points
    W = int(math.ceil(2.0 * radius_max / h + 1.0))
    k = jnp.arange(W)

    def component(u, c, pos, radius, block=None):
        """``block = (a, k, B)``: ``u`` is device ``k``'s block of ``B`` points along axis ``a`` and
        only the points it holds count (the split form); ``None``: the whole field."""
        shape = grid.component_shape(c)
        off = jnp.asarray([0.0 if a == c else 0.5 for a in range(3)], pos.dtype)
        # the first point above x_p - R_max - h/2
        corner = jnp.floor((pos - radius_max) / h - off[None, :] - 0.5).astype(jnp.int32) + 1  # (N, 3)
        idx = corner[:, :, None] + k[None, None, :]  # (N, 3, W), unwrapped point indices
        valid = []
        cols = []
        for a in range(3):
            i = idx[:, a]
            if grid.periodic(a):
                i, ok = jnp.mod(i, shape[a]), jnp.ones(i.shape, bool)
            else:
                ok = (i >= 0) & (i < shape[a])
                i = jnp.clip(i, 0, shape[a] - 1)
            if block is not None and block[0] == a:
                i = i - block[1] * block[2]
                ok = ok & (i >= 0) & (i < block[2])
                i = jnp.clip(i, 0, block[2] - 1)
            cols.append(i)
            valid.append(ok)
        win = u[cols[0][:, :, None, None], cols[1][:, None, :, None], cols[2][:, None, None, :]]  # (N, W, W, W)
        mask = valid[0][:, :, None, None] & valid[1][:, None, :, None] & valid[2][:, None, None, :]
        rel = [(idx[:, a].astype(pos.dtype) + off[a]) * h - pos[:, a:a + 1] for a in range(3)]  # (N, W) each
        r = (rel[0][:, :, None, None], rel[1][:, None, :, None], rel[2][:, None, None, :])
        dist = jnp.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
        alpha = jnp.where(mask, jnp.clip((radius - dist) / h + 0.5, 0.0, 1.0), 0.0)
        wu = alpha * win * h**3
        return jnp.sum(wu, axis=(1, 2, 3)), tuple(jnp.sum(wu * r[a], axis=(1, 2, 3)) for a in range(3))

    def split_component(u, c, pos, radius, table, lay):
        """:func:`component` on a field split over devices: each device sums the points of its block
        for its own spheres (:mod:`fluidbed_jax.ib.split`); the sums are added over the devices."""
        a, P = lay.axis, lay.devices
        B = -(-u.shape[a] // P)
        widths = [(0, 0)] * 3
        widths[a] = (0, P * B - u.shape[a])
        u = jnp.pad(u, widths)
        n = pos.shape[0]

        def local(block, pos, idx, valid):
            rows, ok = idx[0], valid[0]
            m, f = component(block, c, pos[rows], radius, (a, lax.axis_index(MESH_AXIS), B))
            put = lambda x: jnp.zeros((n,), x.dtype).at[rows].add(jnp.where(ok, x, 0))  # noqa: E731
            return lax.psum((put(m), tuple(put(x) for x in f)), MESH_AXIS)

        split = PartitionSpec(*([None] * a), MESH_AXIS)
        dev, rep = PartitionSpec(MESH_AXIS), PartitionSpec()
        return jax.shard_map(local, mesh=lay.mesh, in_specs=(split, rep, dev, dev), out_specs=rep)(u, pos, table.idx, table.valid)

    def inner(vel, pos, radius, table=None):
        lay = active()
        mom, first = [], []
        for c in range(3):
            if table is not None and lay is not None:
                m, f = split_component(vel[c], c, pos, radius, table, lay)
            else:
                m, f = component(vel[c], c, pos, radius)
            mom.append(m)
            first.append(f)  # first[c][a] = int alpha r_a u_c
        mom = jnp.stack(mom, axis=-1)
        # (r x u)_x = r_y u_z - r_z u_y, ...
        ang = jnp.stack([first[2][1] - first[1][2], first[0][2] - first[2][0], first[1][0] - first[0][1]], axis=-1)
        return mom, ang

    return inner
