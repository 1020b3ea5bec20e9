"""Second-order finite-difference operators on the staggered grid, with ghost layers.

Every operator works on *padded* arrays: one ghost layer on each side of every axis, filled by
:func:`pad_velocity` / :func:`pad_scalar` from the boundary conditions of :class:`~fluidbed_jax.grid.Grid`.
With that, one slicing rule serves periodic and bounded axes alike:

* a quantity on faces ``0 .. nf-1`` of an axis is read from padded indices ``1 .. nf``;
* face ``i`` lies between cells ``i-1`` and ``i``, which are padded indices ``i`` and ``i+1``.

Ghost rules (the ghost value ``g`` beside the boundary value ``b`` of the first interior point):

==========================  ===========================  ==========================
component along axis        wall / inflow                 outflow
==========================  ===========================  ==========================
tangential (cell-centred)   ``g = -b`` (zero at the face)  ``g = b`` (zero gradient)
normal (on faces)           unused (boundary faces are set by the BC, not by the stencils)
pressure (cell-centred)     ``g = b`` (Neumann)           ``g = -b`` (``p = 0`` on the face)
==========================  ===========================  ==========================

Fluxes are in divergence form (energy-conserving central scheme of Harlow & Welch 1965 /
Morinishi et al. 1998 on uniform grids).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..grid import FACE_NAMES, INFLOW, OUTFLOW, PERIODIC, WALL, Grid


def _take(x, axis, start, stop):
    idx = [slice(None)] * x.ndim
    idx[axis] = slice(start, stop)
    return x[tuple(idx)]


def _pad(x, signs, grid: Grid):
    """One ghost layer on every side: ``sign * edge value`` along bounded axes, wrap along periodic ones.

    Built as one edge-pad times per-axis sign vectors, then the periodic ghost planes overwritten in
    place; on XLA:CPU a padded Laplacian takes 2.7 ms instead of 22 ms at 128^3 (benchmarks/RESULTS.md).
    Ghost corners are consistent with padding the axes one after another.
    """
    P = jnp.pad(x, 1, mode="edge")
    for a in range(3):
        if grid.periodic(a):
            continue
        lo, hi = signs[a]
        if lo == 1.0 and hi == 1.0:
            continue
        m = np.ones(x.shape[a] + 2, dtype=np.dtype(x.dtype))
        m[0], m[-1] = lo, hi
        shape = [1, 1, 1]
        shape[a] = -1
        P = P * m.reshape(shape)
    for a in range(3):
        if grid.periodic(a):
            n = x.shape[a]
            P = _set_plane(P, a, 0, _plane(P, a, n))
            P = _set_plane(P, a, n + 1, _plane(P, a, 1))
    return P


def _plane(P, a, i):
    idx = [slice(None)] * 3
    idx[a] = slice(i, i + 1)
    return P[tuple(idx)]


def _set_plane(P, a, i, value):
    idx = [slice(None)] * 3
    idx[a] = slice(i, i + 1)
    return P.at[tuple(idx)].set(value)


def _interior(x):
    return x[1:-1, 1:-1, 1:-1]


_TANGENTIAL_SIGN = {WALL: -1.0, INFLOW: -1.0, OUTFLOW: 1.0, PERIODIC: 1.0}
_SCALAR_SIGN = {WALL: 1.0, INFLOW: 1.0, OUTFLOW: -1.0, PERIODIC: 1.0}


def pad_velocity(u, c: int, grid: Grid):
    """Pad velocity component ``c`` with the ghost layers its boundary conditions imply."""
    signs = []
    for a in range(3):
        lo, hi = grid.bc[a]
        # Along the component's own bounded axis the ghosts lie beside boundary faces, whose values
        # the BC sets: the stencils' results there are discarded, so the ghost value is irrelevant.
        signs.append((1.0, 1.0) if a == c else (_TANGENTIAL_SIGN[lo], _TANGENTIAL_SIGN[hi]))
    return _pad(u, signs, grid)


def pad_scalar(p, grid: Grid):
    """Pad a cell-centred pressure-like field: Neumann at walls/inflow, zero at outflow faces."""
    return _pad(p, [(_SCALAR_SIGN[lo], _SCALAR_SIGN[hi]) for lo, hi in grid.bc], grid)


def _inner(x, keep: int, start: int, stop: int):
    """Slice ``[start:stop]`` along ``keep`` and ``[1:-1]`` along the other axes."""
    idx = [slice(1, -1)] * 3
    idx[keep] = slice(start, stop)
    return x[tuple(idx)]


def laplacian(P, grid: Grid):
    """7-point Laplacian of a padded field, on its unpadded points."""
    h = grid.spacing
    centre = _interior(P)
    out = 0.0
    for a in range(3):
        n = P.shape[a]
        out = out + (_inner(P, a, 2, n) - 2.0 * centre + _inner(P, a, 0, n - 2)) / (h[a] * h[a])
    return out


def gradient(Pp, c: int, grid: Grid):
    """Derivative along ``c`` of a padded cell-centred field, on the faces of component ``c``."""
    nf = grid.n_faces(c)
    return (_inner(Pp, c, 1, nf + 1) - _inner(Pp, c, 0, nf)) / grid.spacing[c]


def divergence(vel, grid: Grid):
    """Cell-centred divergence of unpadded face velocities ``(u, v, w)``."""
    out = 0.0
    for a, u in enumerate(vel):
        if grid.periodic(a):
            d = jnp.roll(u, -1, axis=a) - u
        else:
            n = u.shape[a]
            d = _take(u, a, 1, n) - _take(u, a, 0, n - 1)
        out = out + d / grid.spacing[a]
    return out


def _edge_flux(Ps, a: int, c: int, grid: Grid):
    """``u_a u_c`` on the edges between a-faces and c-faces (a != c), centred along the third axis.

    Shape: ``n_a + 1`` along ``a`` and ``n_c + 1`` along ``c`` (faces 0..n; along a periodic axis face
    n is face 0 again), ``n_b`` along ``b``. Both momentum components use the same edge product, so it
    is computed once per pair.
    """
    na, nc = grid.shape[a], grid.shape[c]
    Pa, Pc = Ps[a], Ps[c]
    b = 3 - a - c
    Pa = _take(_take(Pa, a, 1, na + 2), b, 1, grid.shape[b] + 1)
    Pc = _take(_take(Pc, c, 1, nc + 2), b, 1, grid.shape[b] + 1)
    ua = _take(Pa, c, 0, nc + 1) + _take(Pa, c, 1, nc + 2)  # u_a interpolated along c onto c-faces
    uc = _take(Pc, a, 0, na + 1) + _take(Pc, a, 1, na + 2)  # u_c interpolated along a onto a-faces
    return 0.25 * ua * uc


def convection_all(Ps, grid: Grid):
    """Divergence-form convective terms ``sum_a d(u_a u_c)/dx_a`` of all three components.

    Args:
        Ps: the three padded velocity components.
    Returns:
        tuple of arrays of ``grid.component_shape(c)``, in m/s^2.
    """
    h = grid.spacing
    out = []
    for c in range(3):
        Pc = Ps[c]
        n = Pc.shape[c]
        m = 0.5 * (_inner(Pc, c, 1, n) + _inner(Pc, c, 0, n - 1))  # u_c at cells -1 .. nf-1
        flux = m * m
        nf = flux.shape[c]
        out.append((_take(flux, c, 1, nf) - _take(flux, c, 0, nf - 1)) / h[c])
    for a, c in ((0, 1), (0, 2), (1, 2)):
        E = _edge_flux(Ps, a, c, grid)
        na, nc = grid.shape[a], grid.shape[c]
        # c-momentum through a-faces: difference along a, at the c-points along c.
        Ec = _take(E, c, 0, grid.n_faces(c))
        out[c] = out[c] + (_take(Ec, a, 1, na + 1) - _take(Ec, a, 0, na)) / h[a]
        # a-momentum through c-faces: difference along c, at the a-points along a.
        Ea = _take(E, a, 0, grid.n_faces(a))
        out[a] = out[a] + (_take(Ea, c, 1, nc + 1) - _take(Ea, c, 0, nc)) / h[c]
    return tuple(out)


def apply_velocity_bc(u, c: int, grid: Grid, inflow_velocity):
    """Set the boundary faces of component ``c`` (normal to bounded faces of axis ``c``).

    wall: 0; inflow: ``inflow_velocity`` directed into the domain; outflow: zero normal gradient
    (copy of the first interior face; the projection then corrects it to conserve mass).
    """
    if grid.periodic(c):
        return u
    n = u.shape[c]
    for side, kind in enumerate(grid.bc[c]):
        idx = 0 if side == 0 else n - 1
        nb = 1 if side == 0 else n - 2
        sl = [slice(None)] * 3
        sl[c] = idx
        sl = tuple(sl)
        if kind == WALL:
            u = u.at[sl].set(0.0)
        elif kind == INFLOW:
            sign = 1.0 if side == 0 else -1.0
            u = u.at[sl].set(sign * inflow_velocity)
        elif kind == OUTFLOW:
            sn = [slice(None)] * 3
            sn[c] = nb
            u = u.at[sl].set(u[tuple(sn)])
    return u


def cell_centred(u, c: int, grid: Grid):
    """Average a face component onto cell centres."""
    if grid.periodic(c):
        return 0.5 * (u + jnp.roll(u, -1, axis=c))
    n = u.shape[c]
    return 0.5 * (_take(u, c, 0, n - 1) + _take(u, c, 1, n))


def boundary_flux(vel, grid: Grid):
    """Net volume flux out of the domain through each bounded face, m^3/s.

    Returns a dict ``face name -> outward flux`` (periodic faces are absent).
    """
    out = {}
    h = grid.spacing
    for c in range(3):
        if grid.periodic(c):
            continue
        area = h[(c + 1) % 3] * h[(c + 2) % 3]
        u = vel[c]
        n = u.shape[c]
        lo = jnp.sum(_take(u, c, 0, 1)) * area
        hi = jnp.sum(_take(u, c, n - 1, n)) * area
        out[FACE_NAMES[2 * c]] = -lo
        out[FACE_NAMES[2 * c + 1]] = hi
    return out
