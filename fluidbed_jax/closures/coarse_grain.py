"""Coarse graining of a resolved (DNS) bed onto a DEM-like grid, for the a-priori closure test.

Kriebitzsch, van der Hoef & Kuipers (2013) evaluate, for every particle of the DNS, the force a
CFD-DEM code would have computed: porosity and gas velocity averaged over coarse cells of about
3 d, interpolated to the particle. This module provides the pieces.

Conventions
-----------
* Grids are :class:`fluidbed_jax.grid.Grid` objects (static, hashable): cell ``i`` along an axis
  spans ``[i h, (i + 1) h]``, centre ``(i + 1/2) h``; an axis is periodic or bounded. A coarse
  grid is a ``Grid`` with the same ``size`` and ``bc`` and fewer cells (:func:`coarsen`); its
  cell edges must coincide with fine-grid cell edges (fine shape divisible by coarse shape).
* Positions are ``(N, 3)`` in m, in the domain frame (origin at the domain corner).
* Porosity is the gas volume fraction ``eps = 1 - (solid volume in cell) / (cell volume)``.
* Gas velocity per coarse cell is the *interstitial* velocity: the average over the fluid part
  of the cell, ``u_C = sum_f (1 - alpha_f) u_f / sum_f (1 - alpha_f)`` over the fine cells ``f``
  in ``C``, with ``alpha_f`` the solid fraction of fine cell ``f`` and ``u_f`` the MAC velocity
  averaged to the fine-cell centre. The superficial velocity is ``eps_C u_C``.

Exact sphere–box volumes
------------------------
``V(a, b, c)``, the volume of the unit sphere inside ``{x < a, y < b, z < c}`` (an "octant"
region with its corner at ``(a, b, c)`` relative to the centre), gives the volume inside any
axis-aligned box by inclusion–exclusion over its 8 corners, and on a grid the volumes of all
cells a sphere touches are the third mixed finite difference of ``V`` on the cell corners. ``V``
is ``int Q(a, b, rho(z)) dz``, where ``Q`` is the exact (closed-form) area of a disc of radius
``rho`` inside the quadrant ``{x < a, y < b}``. The integral is taken in ``z = sin(theta)``
(``rho = cos(theta)``, so the sphere's poles are regular), split where ``rho`` equals ``|a|``,
``|b|`` or ``|(a, b)|`` (the disc touches an edge line or the corner, where ``Q`` has
``(rho - d)^(3/2)`` and ``(rho - d)^2`` kinks), and each piece is mapped by
``t = (1 - cos(pi u))/2`` (which makes the endpoint kinks smooth) and integrated with
40-point Gauss–Legendre. Measured against an independent 22-digit mpmath integration of the same
exact area over 500 corners, including cut planes 1e-9 R from the centre: worst error
1.4e-14 R^3 (round-off; 32 points gave 1.5e-13, 20 points 9e-12, the worst cases being cut planes
within ~0.03 R of the centre); the spherical-cap formula is met to 1e-15. Half-chords enter the
area formula through ``atan2`` (not ``asin(x/r)``, which loses ``sqrt(r - x)`` to rounding near
``x = r``; that alone had cost 1e-9).
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..grid import Grid
from ..safemath import safe_acos as _safe_acos, safe_asin as _safe_asin, safe_hypot as _safe_hypot, safe_ratio_positive, safe_sqrt as _safe_sqrt

__all__ = [
    "cell_gradient",
    "coarsen",
    "deposit",
    "face_to_centre",
    "fluid_average",
    "fluid_average_velocity",
    "interpolate",
    "porosity_exact",
    "porosity_gaussian",
    "porosity_pcm",
    "pressure_and_gradient",
    "solid_fraction_fine",
    "solid_volume_exact",
    "solid_volume_gaussian",
    "solid_volume_pcm",
    "sphere_box_volume",
    "sphere_octant_volume",
]

_QUAD_POINTS = 40  # Gauss–Legendre points per sub-interval (see the module docstring)


# ----------------------------------------------------------------------------------------------
# exact geometry
# ----------------------------------------------------------------------------------------------


def _quad_rule(n: int):
    x, w = np.polynomial.legendre.leggauss(n)
    u = 0.5 * (x + 1.0)
    t = 0.5 * (1.0 - np.cos(np.pi * u))
    wt = 0.5 * w * 0.5 * np.pi * np.sin(np.pi * u)
    return t, wt


_T, _WT = _quad_rule(_QUAD_POINTS)


def _half_chord_integral(x, s, r):
    """``int_0^x sqrt(r^2 - t^2) dt`` for ``|x| <= r``, given ``s = sqrt(r^2 - x^2)``.

    ``atan2(x, s)`` instead of ``asin(x / r)``: near ``|x| = r`` the ratio ``x / r`` rounds to 1
    and ``asin`` loses ``s / r`` entirely, while this form is stationary in ``s`` (errors in ``s``
    enter at second order). Finite gradient at ``r = 0``.
    """
    pos = r > 0
    ss = jnp.where(pos, s, 1.0)
    return jnp.where(pos, 0.5 * (x * s + r * r * jnp.arctan2(x, ss)), 0.0)


def _disc_quadrant_area(a, b, r):
    """Area of the disc ``|p| < r`` (centre 0) inside ``{x < a, y < b}``, closed form.

    ``Q = int_{-r}^{A} [s(x) + clip(b, -s(x), s(x))] dx`` with ``s = sqrt(r^2 - x^2)`` and
    ``A = clip(a, -r, r)``; ``clip(b, -s, s)`` is ``b`` where ``|x| < w = sqrt(r^2 - b^2)`` and
    ``sign(b) s`` elsewhere. Half-chords are passed exactly (``s(+-w) = |b|``) to avoid
    cancellation.
    """
    A = jnp.clip(a, -r, r)
    s_a = _safe_sqrt((r - A) * (r + A))
    sgn = jnp.sign(b)
    s_w = jnp.minimum(jnp.abs(b), r)  # half-chord at x = +-w
    w = _safe_sqrt((r - s_w) * (r + s_w))
    # jhi = clip(A, -w, w); ties go to the +-w branch, which does not depend on A (so the
    # gradient is right when the interval [-w, w] is degenerate, w = 0).
    above, below = A >= w, A <= -w
    jhi = jnp.where(above, w, jnp.where(below, -w, A))
    s_j = jnp.where(above | below, s_w, s_a)
    g_w = _half_chord_integral(w, s_w, r)  # G is odd: G(-w) = -g_w
    left = _half_chord_integral(A, s_a, r) + 0.25 * jnp.pi * r * r  # int_{-r}^{A} s
    inner = _half_chord_integral(jhi, s_j, r) + g_w  # int_{-w}^{jhi} s
    return (1.0 + sgn) * left + b * (jhi + w) - sgn * inner


def _octant_column(a, b, c):
    """``V(a, b, c_k)`` for one ``(a, b)`` and a vector ``c`` ``(K,)``, sharing one integration.

    The integral over ``theta`` is split at the breakpoints of ``(a, b)`` and at every
    ``theta_k = asin(c_k)``; the cumulative integral read at ``theta_k`` is ``V(a, b, c_k)``.
    """
    t = jnp.asarray(_T, dtype=a.dtype)
    wt = jnp.asarray(_WT, dtype=a.dtype)
    lo = jnp.asarray(-0.5 * np.pi, dtype=a.dtype)
    th = _safe_acos(jnp.stack([jnp.abs(a), jnp.abs(b), _safe_hypot(a, b)]))
    tc = _safe_asin(c)
    pts = jnp.concatenate([jnp.stack([lo, -lo]), th, -th, tc])
    order = jnp.argsort(pts)
    bp = pts[order]
    start, width = bp[:-1], bp[1:] - bp[:-1]
    theta = start[:, None] + width[:, None] * t[None, :]
    rho = jnp.cos(theta)
    q = _disc_quadrant_area(a, b, rho)
    pieces = jnp.sum(width[:, None] * wt[None, :] * q * rho, axis=1)
    cum = jnp.concatenate([jnp.zeros((1,), pieces.dtype), jnp.cumsum(pieces)])
    where_k = jnp.argsort(order)[8:]  # rank of each theta_k among the sorted points
    return cum[where_k]


def _octant_scalar(a, b, c):
    return _octant_column(a, b, c[None])[0]


@jax.jit
def sphere_octant_volume(a, b, c):
    """Volume of the unit sphere (centre 0) inside ``{x < a, y < b, z < c}``.

    Args:
        a, b, c: corner coordinates in sphere radii, broadcastable arrays (any sign, any size).
    Returns:
        Volume in units of ``R^3`` (``4 pi / 3`` for a corner beyond ``(1, 1, 1)``, ``pi / 6``
        at ``(0, 0, 0)``), the broadcast shape. Accurate to ~1e-14 (float64); differentiable.
    """
    a, b, c = jnp.broadcast_arrays(jnp.asarray(a), jnp.asarray(b), jnp.asarray(c))
    dtype = jnp.result_type(a.dtype, jnp.float32)
    a, b, c = (x.astype(dtype) for x in (a, b, c))
    f = _octant_scalar
    for _ in range(a.ndim):
        f = jax.vmap(f)
    return f(a, b, c)


@jax.jit
def sphere_box_volume(center, radius, lo, hi):
    """Exact volume of the sphere ``|x - center| < radius`` inside the box ``[lo, hi]``.

    Args:
        center: ``(..., 3)`` m; radius: scalar or ``(...)`` m; lo, hi: ``(..., 3)`` box corners.
    Returns:
        ``(...)`` volume, m^3 (inclusion–exclusion over the 8 box corners).
    """
    center, lo, hi = jnp.broadcast_arrays(*(jnp.asarray(x) for x in (center, lo, hi)))
    r = jnp.asarray(radius)
    rr = r[..., None] if r.ndim else r
    ends = jnp.stack([(hi - center) / rr, (lo - center) / rr], axis=-1)  # (..., 3, 2)
    # the 8 corners (i, j, k) with sign (-1)^(i + j + k), evaluated in one call: (..., 2, 2, 2)
    cx = ends[..., 0, :, None, None]
    cy = ends[..., 1, None, :, None]
    cz = ends[..., 2, None, None, :]
    cx, cy, cz = jnp.broadcast_arrays(cx, cy, cz)
    sign = jnp.asarray(np.fromfunction(lambda i, j, k: (-1.0) ** (i + j + k), (2, 2, 2)), cx.dtype)
    vol = jnp.sum(jnp.broadcast_to(sign, cx.shape) * sphere_octant_volume(cx, cy, cz), axis=(-3, -2, -1))
    return vol * r**3


# ----------------------------------------------------------------------------------------------
# grids and stencils
# ----------------------------------------------------------------------------------------------


def coarsen(grid: Grid, shape) -> Grid:
    """The coarse grid of ``shape`` cells over the same domain and boundaries as ``grid``."""
    shape = tuple(int(s) for s in shape)
    return Grid(shape, grid.size, grid.bc)


def _check_pair(fine: Grid, coarse: Grid):
    if tuple(fine.size) != tuple(coarse.size) or tuple(fine.bc) != tuple(coarse.bc):
        raise ValueError("fine and coarse grids must share size and boundary conditions")


def _block_factors(fine: Grid, coarse: Grid):
    """Fine cells per coarse cell along each axis, or ``None`` for an axis whose coarse cell edges
    do not fall on fine cell edges (the fine count is not a multiple of the coarse count)."""
    _check_pair(fine, coarse)
    return tuple(fine.shape[a] // coarse.shape[a] if fine.shape[a] % coarse.shape[a] == 0 else None for a in range(3))


def overlap_matrix(fine: Grid, coarse: Grid, axis: int) -> np.ndarray:
    """``M[C, f]``: the fraction of fine cell ``f`` that lies in coarse cell ``C`` along ``axis``
    (the length of the intersection of ``[f h, (f + 1) h]`` and ``[C H, (C + 1) H]`` over ``h``).

    Columns sum to 1, so ``M @ x`` is the sum of a fine quantity over each coarse cell with the
    fine cells cut by a coarse edge shared in proportion to their length in each; the coarse cells
    need not align with fine cells. For aligned grids it is the block sum."""
    _check_pair(fine, coarse)
    n, m = fine.shape[axis], coarse.shape[axis]
    # in units of the fine spacing: fine edges 0..n, coarse edges at C n / m
    fe = np.arange(n + 1, dtype=np.float64)
    ce = np.arange(m + 1, dtype=np.float64) * (n / m)
    lo = np.maximum(ce[:-1, None], fe[None, :-1])
    hi = np.minimum(ce[1:, None], fe[None, 1:])
    return np.clip(hi - lo, 0.0, None)


def _coarse_sum(x, fine: Grid, coarse: Grid):
    """Sum of a fine cell field ``fine.shape (+ rest)`` over each coarse cell: a reshape-sum along
    aligned axes, a contraction with :func:`overlap_matrix` along the others."""
    factors = _block_factors(fine, coarse)
    for a in range(3):
        f = factors[a]
        if f == 1:
            continue
        if f is not None:
            shp = x.shape
            x = x.reshape(shp[:a] + (shp[a] // f, f) + shp[a + 1 :]).sum(axis=a + 1)
        else:
            M = jnp.asarray(overlap_matrix(fine, coarse, a), x.dtype)
            x = jnp.moveaxis(jnp.tensordot(M, x, axes=([1], [a])), 0, a)
    return x


def _concrete_max(x, what: str) -> float:
    try:
        return float(np.max(np.asarray(x)))
    except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
        raise ValueError(f"{what} is traced: it fixes a stencil size; pass the stencil explicitly") from None


def _default_stencil(radius, grid: Grid) -> int:
    """Cells per axis a sphere of ``radius`` can touch: ``floor(2R/h) + 2`` for the finest axis."""
    r = _concrete_max(radius, "radius")
    return max(int(math.floor(2.0 * r / h)) + 2 for h in grid.spacing)


def _scatter(grid: Grid, idx, weights):
    """Add ``weights[n, i, j, k]`` to the cells ``(idx[0][n, i], idx[1][n, j], idx[2][n, k])``.

    Periodic axes wrap; on bounded axes indices outside the grid are dropped.
    """
    keep = 1.0
    fixed = []
    for a in range(3):
        ia = idx[a]
        if grid.periodic(a):
            ia = jnp.mod(ia, grid.shape[a])
            ok = jnp.ones(ia.shape, bool)
        else:
            ok = (ia >= 0) & (ia < grid.shape[a])
            ia = jnp.clip(ia, 0, grid.shape[a] - 1)
        fixed.append(ia)
        shape = [1, 1, 1, 1]
        shape[0], shape[a + 1] = ia.shape[0], ia.shape[1]
        keep = keep * ok.reshape(shape)
    ix = jnp.broadcast_to(fixed[0][:, :, None, None], weights.shape)
    iy = jnp.broadcast_to(fixed[1][:, None, :, None], weights.shape)
    iz = jnp.broadcast_to(fixed[2][:, None, None, :], weights.shape)
    out = jnp.zeros(grid.shape, weights.dtype)
    return out.at[ix, iy, iz].add(weights * keep)


# ----------------------------------------------------------------------------------------------
# porosity filters
# ----------------------------------------------------------------------------------------------


def _sphere_cell_volumes(center, radius, grid: Grid, stencil: int):
    """Exact volumes of one sphere in the ``stencil^3`` cells from its lowest touched cell.

    Returns the first cell index per axis ``(3,)`` (int) and the volumes ``(K, K, K)``.
    """
    h = jnp.asarray(grid.spacing, center.dtype)
    first = jnp.floor((center - radius) / h).astype(jnp.int32)
    k = jnp.arange(stencil + 1)
    # corner coordinates relative to the centre, in radii, per axis: (stencil + 1,)
    corners = [((first[a] + k) * h[a] - center[a]) / radius for a in range(3)]
    column = jax.vmap(jax.vmap(_octant_column, (None, 0, None)), (0, None, None))
    v = column(corners[0], corners[1], corners[2]) * radius**3
    v = jnp.diff(jnp.diff(jnp.diff(v, axis=0), axis=1), axis=2)
    return first, v


@partial(jax.jit, static_argnames=("grid", "stencil", "batch_size"))
def _solid_volume_exact(pos, r, grid: Grid, stencil: int, batch_size: int):
    first, vols = jax.lax.map(lambda c: _sphere_cell_volumes(c, r, grid, stencil), pos, batch_size=batch_size)
    k = jnp.arange(stencil)
    idx = [first[:, a : a + 1] + k[None, :] for a in range(3)]
    return _scatter(grid, idx, vols)


def solid_volume_exact(positions, radius, grid: Grid, *, stencil: int | None = None, batch_size: int = 64):
    """Solid volume (m^3) of the spheres in each cell of ``grid``, from exact sphere–cell overlaps.

    Args:
        positions: ``(N, 3)`` sphere centres, m. radius: scalar, m (all spheres equal).
        grid: the (coarse or fine) grid; spheres crossing a bounded face lose the outside part.
        stencil: cells per axis one sphere can touch (static); default ``floor(2R/h) + 2`` from a
            concrete ``radius``; pass it when calling under an outer ``jit``.
        batch_size: spheres processed at once (memory ~ batch * (stencil + 1)^2 * (stencil + 9) * 40
            doubles). Compiled once per (grid, stencil, batch_size, N).
    Returns:
        ``grid.shape`` array of solid volume per cell.
    """
    pos = jnp.asarray(positions)
    r = jnp.asarray(radius, pos.dtype)
    if stencil is None:
        stencil = _default_stencil(radius, grid)
    return _solid_volume_exact(pos, r, grid, int(stencil), int(min(batch_size, max(pos.shape[0], 1))))


def porosity_exact(positions, radius, grid: Grid, *, stencil: int | None = None, batch_size: int = 64):
    """Porosity per cell from exact sphere–cell overlap volumes (see :func:`solid_volume_exact`)."""
    return 1.0 - solid_volume_exact(positions, radius, grid, stencil=stencil, batch_size=batch_size) / grid.cell_volume


def _gaussian_weights_1d(x, h, n, periodic, width, half):
    """Cell integrals of a normalised 1-D Gaussian centred at ``x`` over cells ``i0-half..i0+half``.

    On a bounded axis of fewer than ``2 half + 1`` cells the stencil is the axis's ``n`` cells
    themselves, those beyond ``i0 +- half`` weighted 0: the same weights without the entries that
    fall outside the grid (on the paper's bed, 2 cells across, 7 entries per axis would be 2)."""
    i0 = jnp.floor(x / h).astype(jnp.int32)
    if not periodic and 2 * half + 1 >= n:
        idx = jnp.arange(n)
        edges = jnp.arange(n + 1) * h
        cdf = 0.5 * jax.scipy.special.erf((edges - x) / (jnp.sqrt(2.0) * width))
        w = jnp.where(jnp.abs(idx - i0) <= half, jnp.diff(cdf), 0.0)
        return idx, w / jnp.sum(w)
    k = jnp.arange(-half, half + 2)
    edges = (i0 + k) * h
    cdf = 0.5 * jax.scipy.special.erf((edges - x) / (jnp.sqrt(2.0) * width))
    w = jnp.diff(cdf)
    idx = i0 + k[:-1]
    if not periodic:
        w = jnp.where((idx >= 0) & (idx < n), w, 0.0)
    return idx, w / jnp.sum(w)


@partial(jax.jit, static_argnames=("grid", "halves"))
def _solid_volume_gaussian(pos, r, width, grid: Grid, halves):
    vp = 4.0 / 3.0 * jnp.pi * r**3
    idx, ws = [], []
    for a in range(3):
        h, n, per = grid.spacing[a], grid.shape[a], grid.periodic(a)
        i, w = jax.vmap(lambda x: _gaussian_weights_1d(x, h, n, per, width, halves[a]))(pos[:, a])
        idx.append(i)
        ws.append(w)
    weights = vp * ws[0][:, :, None, None] * ws[1][:, None, :, None] * ws[2][:, None, None, :]
    return _scatter(grid, idx, weights)


def solid_volume_gaussian(positions, radius, grid: Grid, width, *, truncate: float = 4.0, stencil_width=None):
    """Solid volume per cell with each sphere's volume spread by a Gaussian of std ``width`` (m).

    The weights are the exact cell integrals of the Gaussian (products of ``erf`` differences),
    truncated at ``truncate * width`` and renormalised per axis (also where a bounded face cuts the
    kernel), so every sphere deposits exactly ``V_p``: total solid volume is conserved. Periodic
    axes wrap (images included). A width of about ``d`` to ``2 d`` gives a field smoother than the
    exact cell overlap on cells of ``3 d``. ``width`` may be traced if ``stencil_width`` (a
    concrete upper bound on it, m) is given; it fixes the stencil.
    """
    pos = jnp.asarray(positions)
    r = jnp.asarray(radius, pos.dtype)
    wmax = _concrete_max(width if stencil_width is None else stencil_width, "width")
    halves = tuple(int(math.ceil(truncate * wmax / h)) + 1 for h in grid.spacing)
    return _solid_volume_gaussian(pos, r, jnp.asarray(width, pos.dtype), grid, halves)


def porosity_gaussian(positions, radius, grid: Grid, width, *, truncate: float = 4.0, stencil_width=None):
    """Porosity per cell from the Gaussian-spread solid volume (:func:`solid_volume_gaussian`)."""
    sv = solid_volume_gaussian(positions, radius, grid, width, truncate=truncate, stencil_width=stencil_width)
    return 1.0 - sv / grid.cell_volume


def _containing_cell(positions, grid: Grid):
    out = []
    for a in range(3):
        i = jnp.floor(positions[..., a] / grid.spacing[a]).astype(jnp.int32)
        n = grid.shape[a]
        out.append(jnp.mod(i, n) if grid.periodic(a) else jnp.clip(i, 0, n - 1))
    return tuple(out)


@partial(jax.jit, static_argnames=("grid",))
def solid_volume_pcm(positions, radius, grid: Grid):
    """Particle-centroid method: each sphere's whole volume goes to the cell holding its centre."""
    pos = jnp.asarray(positions)
    vp = 4.0 / 3.0 * jnp.pi * jnp.asarray(radius, pos.dtype) ** 3
    ix, iy, iz = _containing_cell(pos, grid)
    return jnp.zeros(grid.shape, pos.dtype).at[ix, iy, iz].add(jnp.broadcast_to(vp, ix.shape))


def porosity_pcm(positions, radius, grid: Grid):
    """Porosity per cell by the particle-centroid method (:func:`solid_volume_pcm`)."""
    return 1.0 - solid_volume_pcm(positions, radius, grid) / grid.cell_volume


@partial(jax.jit, static_argnames=("fine", "samples", "stencil", "batch_size"))
def _solid_fraction_subsample(pos, r, fine: Grid, samples: int, stencil: int, batch_size: int):
    h = jnp.asarray(fine.spacing, pos.dtype)
    sub = (jnp.arange(samples, dtype=pos.dtype) + 0.5) / samples
    k = jnp.arange(stencil)

    def one(c):
        first = jnp.floor((c - r) / h).astype(jnp.int32)
        # sub-point coordinates relative to the centre per axis: (stencil, samples)
        d = [((first[a] + k)[:, None] + sub[None, :]) * h[a] - c[a] for a in range(3)]
        r2 = (
            d[0][:, None, None, :, None, None] ** 2
            + d[1][None, :, None, None, :, None] ** 2
            + d[2][None, None, :, None, None, :] ** 2
        )
        return first, jnp.mean((r2 < r * r).astype(pos.dtype), axis=(3, 4, 5))

    first, fr = jax.lax.map(one, pos, batch_size=batch_size)
    idx = [first[:, a : a + 1] + k[None, :] for a in range(3)]
    return _scatter(fine, idx, fr)


def solid_fraction_fine(
    positions,
    radius,
    fine: Grid,
    *,
    method: str = "exact",
    samples: int = 4,
    stencil: int | None = None,
    batch_size: int = 16,
):
    """Fraction of each fine cell inside any sphere (spheres assumed not to overlap), ``fine.shape``.

    ``method="exact"``: exact sphere–cell volumes (:func:`solid_volume_exact`); about 0.8 s per
    64 spheres at h = d/10 on 2 (shared) CPU cores, ~25 s for the seed's 2000 spheres; the
    coarse (3 d) grid takes 0.5 s for all 2000. ``method="subsample"``: the fraction of ``samples^3``
    midpoint sub-points per fine cell inside a sphere (error ~ 1/samples^2 in surface cells;
    cheap, not differentiable). Clipped to [0, 1].
    """
    pos = jnp.asarray(positions)
    r = jnp.asarray(radius, pos.dtype)
    if stencil is None:
        stencil = _default_stencil(radius, fine)
    batch_size = int(min(batch_size, max(pos.shape[0], 1)))
    if method == "exact":
        vol = _solid_volume_exact(pos, r, fine, int(stencil), batch_size)
        return jnp.clip(vol / fine.cell_volume, 0.0, 1.0)
    if method != "subsample":
        raise ValueError(f"method {method!r}; allowed: 'exact', 'subsample'")
    return jnp.clip(_solid_fraction_subsample(pos, r, fine, int(samples), int(stencil), batch_size), 0.0, 1.0)


# ----------------------------------------------------------------------------------------------
# fluid averages
# ----------------------------------------------------------------------------------------------


def face_to_centre(u, c: int, grid: Grid):
    """Average velocity component ``c`` (on its faces, ``grid.component_shape(c)``) to cell centres."""
    if grid.periodic(c):
        return 0.5 * (u + jnp.roll(u, -1, axis=c))
    lo = jax.lax.slice_in_dim(u, 0, grid.shape[c], axis=c)
    hi = jax.lax.slice_in_dim(u, 1, grid.shape[c] + 1, axis=c)
    return 0.5 * (lo + hi)


@partial(jax.jit, static_argnames=("fine", "coarse"))
def fluid_average(field, solid_fraction, fine: Grid, coarse: Grid):
    """Average a fine cell-centred field over the fluid part of each coarse cell.

    Args:
        field: ``fine.shape`` or ``fine.shape + (k,)`` (e.g. pressure, or centred velocity).
        solid_fraction: ``fine.shape``, fraction of each fine cell inside particles.
    Returns:
        ``coarse.shape (+ (k,))``. A coarse cell with no fluid at all returns 0.
    """
    field = jnp.asarray(field)
    wgt = 1.0 - jnp.asarray(solid_fraction)
    w = wgt.reshape(wgt.shape + (1,) * (field.ndim - 3))
    num = _coarse_sum(w * field, fine, coarse)
    den = _coarse_sum(wgt, fine, coarse)
    den = den.reshape(den.shape + (1,) * (field.ndim - 3))
    return safe_ratio_positive(num, den)


@partial(jax.jit, static_argnames=("fine", "coarse"))
def fluid_average_velocity(vel, solid_fraction, fine: Grid, coarse: Grid):
    """Interstitial gas velocity per coarse cell, ``coarse.shape + (3,)``, m/s.

    ``vel`` is the fine MAC velocity ``(u, v, w)`` on its faces; each component is averaged to
    the fine-cell centres, then weighted by the fluid fraction ``1 - solid_fraction``.
    """
    centred = jnp.stack([face_to_centre(jnp.asarray(vel[c]), c, fine) for c in range(3)], axis=-1)
    return fluid_average(centred, solid_fraction, fine, coarse)


@partial(jax.jit, static_argnames=("grid",))
def cell_gradient(field, grid: Grid, mean_gradient=None):
    """Gradient of a cell-centred scalar, ``grid.shape + (3,)``.

    Central differences inside and across periodic faces; second-order one-sided differences
    at bounded ends (exact for linear fields). ``mean_gradient`` (3,), e.g. the imposed mean
    pressure gradient of a periodic box (``-rho * body_force``), is added.
    """
    field = jnp.asarray(field)
    out = []
    for a in range(3):
        h = grid.spacing[a]
        n = grid.shape[a]
        if grid.periodic(a):
            g = (jnp.roll(field, -1, axis=a) - jnp.roll(field, 1, axis=a)) / (2 * h)
        elif n == 1:
            g = jnp.zeros_like(field)
        elif n == 2:
            d = jnp.diff(field, axis=a) / h
            g = jnp.concatenate([d, d], axis=a)
        else:
            sl = lambda i, j: jax.lax.slice_in_dim(field, i, j, axis=a)  # noqa: E731
            inner = (sl(2, n) - sl(0, n - 2)) / (2 * h)
            first = (-3 * sl(0, 1) + 4 * sl(1, 2) - sl(2, 3)) / (2 * h)
            last = (3 * sl(n - 1, n) - 4 * sl(n - 2, n - 1) + sl(n - 3, n - 2)) / (2 * h)
            g = jnp.concatenate([first, inner, last], axis=a)
        out.append(g)
    grad = jnp.stack(out, axis=-1)
    if mean_gradient is not None:
        grad = grad + jnp.broadcast_to(jnp.asarray(mean_gradient, grad.dtype), grad.shape)
    return grad


def pressure_and_gradient(p, solid_fraction, fine: Grid, coarse: Grid, mean_gradient=None):
    """Coarse-cell pressure (fluid-weighted average of the fine ``p``, Pa) and its gradient (Pa/m).

    Returns ``(coarse.shape, coarse.shape + (3,))``; see :func:`fluid_average` and
    :func:`cell_gradient` (``mean_gradient``: an imposed mean gradient not contained in ``p``).
    """
    pc = fluid_average(p, solid_fraction, fine, coarse)
    return pc, cell_gradient(pc, coarse, mean_gradient)


# ----------------------------------------------------------------------------------------------
# interpolation to particles
# ----------------------------------------------------------------------------------------------


def _axis_stencil(x, grid: Grid, a: int, extrapolate: bool, face: bool = False):
    """Two neighbouring nodes and the linear weight of the upper one along axis ``a``: nodes at the
    cell centres ``(i + 1/2) h``, or (``face``) at the cell faces ``i h`` (``n + 1`` of them on a
    bounded axis, ``n`` on a periodic one). Beyond the outermost node of a bounded axis the weight is
    clamped (the value there is held) unless ``extrapolate``."""
    h, n = grid.spacing[a], grid.shape[a]
    s = x / h - (0.0 if face else 0.5)
    i0 = jnp.floor(s).astype(jnp.int32)
    if grid.periodic(a):
        t = s - i0
        return jnp.mod(i0, n), jnp.mod(i0 + 1, n), t
    nodes = n + 1 if face else n
    if nodes == 1:
        z = jnp.zeros_like(i0)
        return z, z, jnp.zeros_like(s)
    i0 = jnp.clip(i0, 0, nodes - 2)
    t = s - i0
    if not extrapolate:
        t = jnp.clip(t, 0.0, 1.0)
    return i0, i0 + 1, t


MAPPINGS = ("trilinear", "pcm", "gaussian")


def _check_lattice(lattice):
    if lattice != "cells" and lattice not in (0, 1, 2):
        raise ValueError(f"lattice {lattice!r}; allowed: 'cells' or a velocity component 0, 1, 2 (its faces)")


def _axis_weights(x, grid: Grid, a: int, face: bool, method: str, width, extrapolate: bool = False):
    """Per-axis node indices ``(N, K)`` and weights ``(N, K)`` (summing to 1) of a particle-to-lattice
    mapping along axis ``a``: ``"trilinear"`` (the two neighbouring nodes, :func:`_axis_stencil`),
    ``"pcm"`` (the node whose dual cell holds the particle: its cell, for cell centres) or
    ``"gaussian"`` (the integrals of a Gaussian of standard deviation ``width`` over the nodes' dual
    cells, truncated at 4 ``width`` and renormalised, also where a bounded end cuts it)."""
    if method == "trilinear":
        i0, i1, t = _axis_stencil(x, grid, a, extrapolate, face)
        return jnp.stack([i0, i1], axis=-1), jnp.stack([1.0 - t, t], axis=-1)
    h, n = grid.spacing[a], grid.shape[a]
    per = grid.periodic(a)
    nodes = n if per or not face else n + 1
    off = 0.0 if face else 0.5
    if method == "pcm":
        i = jnp.floor(x / h - off + 0.5).astype(jnp.int32)
        i = jnp.mod(i, nodes) if per else jnp.clip(i, 0, nodes - 1)
        return i[:, None], jnp.ones(x.shape + (1,), x.dtype)
    if method == "gaussian":
        half = int(math.ceil(4.0 * _concrete_max(width, "width") / h)) + 1
        # node i's dual cell [(i + off - 1/2) h, (i + off + 1/2) h] is cell i of the coordinate shifted by off - 1/2
        idx, w = jax.vmap(lambda y: _gaussian_weights_1d(y, h, nodes, per, width, half))(x - (off - 0.5) * h)
        return (jnp.mod(idx, nodes) if per else jnp.clip(idx, 0, nodes - 1)), w
    raise ValueError(f"mapping {method!r}; allowed: {', '.join(MAPPINGS)}")


def _product(weights):
    """The tensor-product stencil of three per-axis ``(idx (N, K_a), w (N, K_a))`` sets: the index
    arrays broadcast to ``(N, Kx, Ky, Kz)`` and the weights ``(N, Kx, Ky, Kz)``."""
    (ix, wx), (iy, wy), (iz, wz) = weights
    idx = (ix[:, :, None, None], iy[:, None, :, None], iz[:, None, None, :])
    return idx, wx[:, :, None, None] * wy[:, None, :, None] * wz[:, None, None, :]


@partial(jax.jit, static_argnames=("grid", "method", "extrapolate", "lattice", "width"))
def interpolate(field, grid: Grid, positions, *, method: str = "trilinear", extrapolate: bool = False, lattice="cells",
                width=None):
    """Interpolate a field on the cell centres (``grid.shape (+ (k,))``) or, with ``lattice = c``, on the
    faces of velocity component ``c`` (``grid.component_shape(c)``) to ``positions`` ``(N, 3)``.

    ``method="trilinear"`` (as DEM codes do; Deen et al. 2007) uses the 8 surrounding nodes, wrapping
    periodic axes; between a bounded face and the first cell centre the value is held constant
    unless ``extrapolate=True`` (then linear fields are reproduced everywhere). ``"pcm"`` (or
    ``"cell"``) takes the value of the node whose dual cell holds the particle (its cell, for cell
    centres); ``"gaussian"`` a Gaussian-weighted average of standard deviation ``width`` (m) over the
    nodes (:func:`_axis_weights`). The weights at a point sum to 1: :func:`deposit` with the same
    method is the exact transpose. Returns ``(N (+ , k))``.
    """
    field = jnp.asarray(field)
    pos = jnp.asarray(positions)
    _check_lattice(lattice)
    method = "pcm" if method == "cell" else method
    if method not in MAPPINGS:
        raise ValueError(f"method {method!r}; allowed: 'trilinear', 'pcm' (or 'cell'), 'gaussian'")
    idx, w = _product([_axis_weights(pos[:, a], grid, a, lattice == a, method, width, extrapolate) for a in range(3)])
    extra = field.ndim - 3
    return jnp.sum(w.reshape(w.shape + (1,) * extra) * field[idx], axis=(1, 2, 3))


@partial(jax.jit, static_argnames=("grid", "lattice", "method", "width"))
def deposit(values, grid: Grid, positions, *, lattice="cells", method="trilinear", width=None):
    """Sum ``values`` ``(N (+ , k))`` held at ``positions`` onto the nodes of a lattice with the weights
    of :func:`interpolate` (its transpose, so the total is conserved and
    ``sum(deposit(a) * f) == sum(a * interpolate(f))``). Returns ``grid.shape (+ (k,))`` (cells) or
    ``grid.component_shape(lattice) (+ (k,))`` (faces)."""
    values = jnp.asarray(values)
    pos = jnp.asarray(positions)
    _check_lattice(lattice)
    shape = grid.shape if lattice == "cells" else grid.component_shape(lattice)
    extra = values.shape[1:]
    idx, w = _product([_axis_weights(pos[:, a], grid, a, lattice == a, method, width) for a in range(3)])
    contrib = w.reshape(w.shape + (1,) * len(extra)) * values.reshape(values.shape[:1] + (1, 1, 1) + extra)
    return jnp.zeros(tuple(shape) + extra, values.dtype).at[idx].add(contrib)
