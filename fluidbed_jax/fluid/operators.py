"""Second-order finite-difference operators on the staggered grid, with ghost layers.

The stencils work on *padded* arrays: one ghost layer on each side of every axis, filled by
:func:`pad_velocity` / :func:`pad_scalar` from the boundary conditions of :class:`~fluidbed_jax.grid.Grid`
(:func:`gradient` alone takes the unpadded pressure and selects its ghosts on the boundary faces, so
that no padded copy is written). With that, one slicing rule serves periodic and bounded axes alike:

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

import jax
import jax.numpy as jnp

from ..grid import FACE_NAMES, INFLOW, OUTFLOW, WALL, Grid, boundary


def take(x, axis, start, stop):
    """``x[start:stop]`` along ``axis``."""
    idx = [slice(None)] * x.ndim
    idx[axis] = slice(start, stop)
    return x[tuple(idx)]


def _pad(x, signs, grid: Grid):
    """One ghost layer on every side: ``sign * edge value`` along bounded axes, wrap along periodic ones.

    Same values as padding axis 0, then 1, then 2 one after another (ghost corners included), but
    in one copy of the array: a zero pad, then the six ghost planes written in place. The planes are
    built from ``x``'s boundary planes (small arrays), never read back from the padded array, so
    that XLA can update it in place. On XLA:CPU the per-axis concatenates of an edge pad were a
    fifth of the float64 step on 96 x 36 x 272 (docs/results/speed.md).
    """
    P = jax.lax.pad(x, jnp.zeros((), x.dtype), [(1, 1, 0)] * 3)
    for a in range(3):
        n = x.shape[a]
        for side in (0, 1):
            if grid.periodic(a):
                g = take(x, a, n - 1, n) if side == 0 else take(x, a, 0, 1)
            else:
                g = signs[a][side] * (take(x, a, 0, 1) if side == 0 else take(x, a, n - 1, n))
            g = _pad_axes(g, signs, grid, range(a))  # its ghosts along the axes padded before a
            start = [0 if b < a else 1 for b in range(3)]
            start[a] = 0 if side == 0 else n + 1
            P = jax.lax.dynamic_update_slice(P, g, start)
    return P


def _pad_axes(x, signs, grid: Grid, axes):
    """Pad ``x`` by one ghost layer along ``axes``, one after another (used on boundary planes)."""
    for a in axes:
        n = x.shape[a]
        if grid.periodic(a):
            lo, hi = take(x, a, n - 1, n), take(x, a, 0, 1)
        else:
            lo, hi = signs[a][0] * take(x, a, 0, 1), signs[a][1] * take(x, a, n - 1, n)
        x = jnp.concatenate([lo, x, hi], axis=a)
    return x


def _interior(x):
    return x[1:-1, 1:-1, 1:-1]


def _tangential_sign(kind: str) -> float:
    return boundary(kind).tangential_mirror


def _scalar_sign(kind: str) -> float:
    return boundary(kind).scalar_mirror


def pad_velocity(u, c: int, grid: Grid):
    """Pad velocity component ``c`` with the ghost layers its boundary conditions imply."""
    signs = []
    for a in range(3):
        lo, hi = grid.bc[a]
        # Along the component's own bounded axis the ghosts lie beside boundary faces, whose values
        # the BC sets: the stencils' results there are discarded, so the ghost value is irrelevant.
        signs.append((1.0, 1.0) if a == c else (_tangential_sign(lo), _tangential_sign(hi)))
    return _pad(u, signs, grid)


def pad_scalar(p, grid: Grid):
    """Pad a cell-centred pressure-like field: Neumann at walls/inflow, zero at outflow faces."""
    return _pad(p, [(_scalar_sign(lo), _scalar_sign(hi)) for lo, hi in grid.bc], grid)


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


def gradient(p, c: int, grid: Grid):
    """Derivative along ``c`` of the *unpadded* cell-centred ``p`` (pressure ghost rules of
    :func:`pad_scalar`), on the faces of component ``c``.

    The same values as differencing ``pad_scalar(p)``, but the two cells beside each face are ``p`` shifted by a zero pad along ``c`` (a pad XLA fuses into
    the consumer), with the ghost planes selected on the boundary faces: no padded copy of ``p`` is
    written. (Concatenating the ghost planes instead is not fused by XLA:CPU: it writes the copy.)
    """
    n = p.shape[c]
    shape = list(p.shape)
    shape[c] = grid.n_faces(c)
    face = jax.lax.broadcasted_iota(jnp.int32, shape, c)

    def shifted(lo, hi):
        cfg = [(0, 0, 0)] * 3
        cfg[c] = (lo, hi, 0)
        return jax.lax.pad(p, jnp.zeros((), p.dtype), cfg)

    if grid.periodic(c):  # faces 0 .. n-1, face i between cells i-1 (mod n) and i
        right = p
        left = jnp.where(face == 0, take(p, c, n - 1, n), shifted(1, -1))
    else:  # faces 0 .. n
        lo_kind, hi_kind = grid.bc[c]
        right = jnp.where(face == n, _scalar_sign(hi_kind) * take(p, c, n - 1, n), shifted(0, 1))
        left = jnp.where(face == 0, _scalar_sign(lo_kind) * take(p, c, 0, 1), shifted(1, 0))
    return (right - left) / grid.spacing[c]


def divergence(vel, grid: Grid):
    """Cell-centred divergence of unpadded face velocities ``(u, v, w)``."""
    out = 0.0
    for a, u in enumerate(vel):
        if grid.periodic(a):
            d = jnp.roll(u, -1, axis=a) - u
        else:
            n = u.shape[a]
            d = take(u, a, 1, n) - take(u, a, 0, n - 1)
        out = out + d / grid.spacing[a]
    return out


def edge_product(Pa, Pc, a: int, c: int, grid: Grid):
    """Padded ``Pa`` (on a-faces) interpolated along ``c`` times padded ``Pc`` (on c-faces) interpolated
    along ``a``, on the edges between a-faces and c-faces (a != c), centred along the third axis.

    Shape: ``n_a + 1`` along ``a`` and ``n_c + 1`` along ``c`` (faces 0..n; along a periodic axis face
    n is face 0 again), ``n_b`` along ``b``.
    """
    na, nc = grid.shape[a], grid.shape[c]
    b = 3 - a - c
    Pa = take(take(Pa, a, 1, na + 2), b, 1, grid.shape[b] + 1)
    Pc = take(take(Pc, c, 1, nc + 2), b, 1, grid.shape[b] + 1)
    ua = take(Pa, c, 0, nc + 1) + take(Pa, c, 1, nc + 2)  # u_a interpolated along c onto c-faces
    uc = take(Pc, a, 0, na + 1) + take(Pc, a, 1, na + 2)  # u_c interpolated along a onto a-faces
    return 0.25 * ua * uc


def _edge_flux(Ps, a: int, c: int, grid: Grid):
    """``u_a u_c`` on the a-c edges (:func:`edge_product` of the velocity with itself). Both momentum
    components use the same edge product, so it is computed once per pair."""
    return edge_product(Ps[a], Ps[c], a, c, grid)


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
        out.append((take(flux, c, 1, nf) - take(flux, c, 0, nf - 1)) / h[c])
    for a, c in ((0, 1), (0, 2), (1, 2)):
        E = _edge_flux(Ps, a, c, grid)
        na, nc = grid.shape[a], grid.shape[c]
        # c-momentum through a-faces: difference along a, at the c-points along c.
        Ec = take(E, c, 0, grid.n_faces(c))
        out[c] = out[c] + (take(Ec, a, 1, na + 1) - take(Ec, a, 0, na)) / h[a]
        # a-momentum through c-faces: difference along c, at the a-points along a.
        Ea = take(E, a, 0, grid.n_faces(a))
        out[a] = out[a] + (take(Ea, c, 1, nc + 1) - take(Ea, c, 0, nc)) / h[c]
    return tuple(out)


def outflow_faces(grid: Grid, c: int):
    """``(face, source)`` pairs: the outflow faces of component ``c`` and the interior faces whose
    values they copy (the zero-gradient rule of :func:`apply_velocity_bc`)."""
    if grid.periodic(c):
        return []
    n = grid.n_faces(c)
    return [(0, 1) if side == 0 else (n - 1, n - 2) for side, kind in enumerate(grid.bc[c]) if kind == OUTFLOW]


def gradient_at(p, c: int, grid: Grid, face: int):
    """The plane of :func:`gradient` at an interior ``face`` (``0 < face < n``) along bounded axis ``c``."""
    return (take(p, c, face, face + 1) - take(p, c, face - 1, face)) / grid.spacing[c]


def apply_velocity_bc(u, c: int, grid: Grid, inflow_velocity, outflow: bool = True):
    """Set the boundary faces of component ``c`` (normal to bounded faces of axis ``c``).

    wall: 0; inflow: ``inflow_velocity`` directed into the domain; outflow: zero normal gradient
    (copy of the first interior face; the projection then corrects it to conserve mass).
    Written as selects on the face index rather than in-place plane updates, so that XLA fuses it
    into the pass that computes ``u`` (an update of planes cost a whole extra pass on XLA:CPU).
    With ``outflow=False`` the outflow faces are left as they are: the explicit predictor writes
    them itself (:func:`outflow_faces`), because a consumer that reads ``u`` at a second index makes
    XLA:CPU compute the pressure gradient inside ``u`` in a pass of its own.
    """
    if grid.periodic(c):
        return u
    n = u.shape[c]
    shape = [1, 1, 1]
    shape[c] = n
    i = jax.lax.broadcasted_iota(jnp.int32, tuple(shape), c)
    out = u
    for side, kind in enumerate(grid.bc[c]):
        idx = 0 if side == 0 else n - 1
        if kind == WALL:
            value = jnp.zeros((), u.dtype)
        elif kind == INFLOW:
            value = jnp.asarray((1.0 if side == 0 else -1.0) * inflow_velocity, u.dtype)
        elif kind == OUTFLOW and outflow:
            nb = 1 if side == 0 else n - 2
            value = take(u, c, nb, nb + 1)
        else:
            continue
        out = jnp.where(i == idx, value, out)
    return out


def cell_centred(u, c: int, grid: Grid):
    """Average a face component onto cell centres."""
    if grid.periodic(c):
        return 0.5 * (u + jnp.roll(u, -1, axis=c))
    n = u.shape[c]
    return 0.5 * (take(u, c, 0, n - 1) + take(u, c, 1, n))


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
        lo = jnp.sum(take(u, c, 0, 1)) * area
        hi = jnp.sum(take(u, c, n - 1, n)) * area
        out[FACE_NAMES[2 * c]] = -lo
        out[FACE_NAMES[2 * c + 1]] = hi
    return out
