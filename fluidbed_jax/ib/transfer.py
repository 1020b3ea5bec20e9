"""Interpolation (gather) and spreading (scatter-add) between the MAC grid and Lagrangian markers.

Each velocity component uses its own point positions: along its own axis the faces ``i h``, along the
other axes the cell centres ``(i + 1/2) h`` (see :mod:`fluidbed_jax.grid`). The kernel is separable,
so a :class:`Stencil` stores, per marker, the corner of its ``W^3`` support window and the three 1-D
weight vectors ``phi(x/h - i)``; the ``W^3`` weights are formed on the fly. The stencil of one marker
is a function of that marker, vmapped over all markers.

Transfers move whole ``W x W x W`` windows (one ``dynamic_slice`` / windowed scatter-add per
marker) on a padded copy of the field: on a 2-core CPU this is 3x faster than gathering and
scattering the ``W^3`` points one by one (``benchmarks/ib_step.py``).

Boundaries:

* periodic axes wrap: the window corner is taken modulo ``n`` and the field is padded on the high
  side by ``W - 1`` periodic copies (spreading folds that pad back), so sphere centres need not be
  wrapped into the box;
* bounded axes are padded by ``W`` ghost layers holding the mirror image of the field about the
  boundary face: odd for the velocity tangential to a wall or to the inflow plate (no slip), odd about
  the boundary value for the normal component (no penetration, or the inflow velocity), even at the
  outflow (zero gradient). A marker near a wall therefore interpolates the velocity the boundary
  condition implies beyond it, and its spread force folds back onto the points the ghosts mirror (the
  adjoint of the padding; the image part of the force is taken by the wall). The boundary faces of
  the normal component are never written, so the boundary condition stays exact. Without the images
  (a truncated kernel) the IB loses its grip in the first cell next to a wall, and in a packed bed
  the gas leaks along the walls at several times the superficial velocity (measured: 6 m/s at
  U0 = 0.5 m/s in ``configs/cpu_bed.toml``).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import lax
from jax.sharding import PartitionSpec

from .._fusion import materialised
from ..grid import Grid, boundary
from ..layout import MESH_AXIS, active
from .kernels import kernel as _kernel


class Stencil(eqx.Module):
    """Kernel support of ``M`` markers for one velocity component.

    Attributes:
        corner: ``(M, 3)`` int32 window corner in the padded field.
        interp_weight: per axis a ``(M, W)`` array of 1-D weights for interpolation (boundary
            faces included).
        spread_weight: per axis a ``(M, W)`` array of 1-D weights for spreading (boundary faces
            excluded).
    """

    corner: jnp.ndarray
    interp_weight: tuple
    spread_weight: tuple
    component: int = eqx.field(static=True, default=0)

    @property
    def width(self) -> int:
        return self.interp_weight[0].shape[-1]


class MarkerSupport(eqx.Module):
    """Markers ``X`` ``(M, 3)`` (m) for the host transfers, which build each marker's windows and
    weights inside the loop for all three components (:mod:`fluidbed_jax.ib.host`); read by
    :func:`interpolate_all` and :func:`spread_all`."""

    X: jnp.ndarray
    kernel: str = eqx.field(static=True, default="roma3")

    @property
    def width(self) -> int:
        return _kernel(self.kernel)[1]


class SplitStencil(eqx.Module):
    """Kernel support of the markers of each device's spheres, for the transfers on fields split over
    devices (the device table of :mod:`fluidbed_jax.ib.split`), for component ``component``.

    Every array has the device axis leading and is split over the devices: row ``k`` holds the
    markers of the ``capacity`` spheres of device ``k``'s table, ``capacity * L`` of them, in table
    order (the *table layout* of marker values, :func:`fluidbed_jax.ib.split.to_table`).

    Attributes:
        corner: ``(P, capacity * L, 3)`` window corners in the padded field, the split axis local
            to the device's block.
        interp_weight, spread_weight: per axis ``(P, capacity * L, W)`` 1-D weights.
        owned: ``(P, capacity * L)`` whether the device's block holds the marker's window corner
            (every marker is owned by exactly one device; a padding entry of the table by none).
    """

    corner: jnp.ndarray
    interp_weight: tuple
    spread_weight: tuple
    owned: jnp.ndarray
    component: int = eqx.field(static=True, default=0)

    @property
    def width(self) -> int:
        return self.interp_weight[0].shape[-1]


def split_stencils(X, valid, grid: Grid, kernel: str = "roma3"):
    """The three components' :class:`SplitStencil` s of markers ``X`` ``(P, capacity * L, 3)`` in
    the table layout, ``valid`` ``(P, capacity * L)`` (the table's valid entries, per marker); traced
    inside a sharded step (:mod:`fluidbed_jax.layout`)."""
    _kernel(kernel)
    lay = active()
    a, P = lay.axis, lay.devices
    W = _kernel(kernel)[1]
    blocks = tuple(_blocks(n[a], P, W) for n in _padded_shapes(grid, W))

    def local(X, valid):
        k = lax.axis_index(MESH_AXIS)
        out = []
        for c in range(3):
            st = component_stencil(X[0], grid, kernel, c)
            lc = st.corner[:, a] - k * blocks[c]
            owned = (lc >= 0) & (lc < blocks[c]) & valid[0]
            corner = st.corner.at[:, a].set(jnp.clip(lc, 0, blocks[c] - 1))
            out.append((corner[None], tuple(w[None] for w in st.interp_weight), tuple(w[None] for w in st.spread_weight),
                        owned[None]))
        return tuple(out)

    dev = PartitionSpec(MESH_AXIS)
    parts = jax.shard_map(local, mesh=lay.mesh, in_specs=(dev, dev), out_specs=dev)(X, valid)
    # computed once, as make_stencils: the passes' transfers and the force sums read them
    out = tuple(SplitStencil(corner=p[0], interp_weight=p[1], spread_weight=p[2], owned=p[3], component=c)
                for c, p in enumerate(parts))
    return materialised(out, guard(out[0]))


def guard(st) -> jnp.ndarray:
    """A value that is always true and depends on the stencil (for :func:`fluidbed_jax._fusion.materialised`)."""
    return st.corner[0, 0] >= 0 if isinstance(st, Stencil) else st.corner[0, 0, 0] >= 0


TRANSFERS = ("xla", "host")


def resolve_transfer(transfer: str) -> str:
    """The transfer a step uses: ``"host"`` (the compiled loops of :mod:`fluidbed_jax.ib.host`) only
    where asked for, on a CPU backend and outside a device split; ``"xla"`` otherwise."""
    from . import host  # lazy: importing the package does not load numba

    if transfer not in TRANSFERS:
        raise ValueError(f"IB transfer {transfer!r}; allowed: {', '.join(TRANSFERS)}")
    if transfer == "host" and not host.HAVE_NUMBA:
        raise ValueError("IB transfer 'host' needs numba (pip install 'fluidbed_jax[host]'), which does not load here")
    if transfer == "xla" or active() is not None or jax.default_backend() != "cpu":
        return "xla"
    return "host"


def _pad_widths(grid: Grid, width: int):
    return tuple((0, width - 1) if grid.periodic(a) else (width, width) for a in range(3))


def _axis_support(x, axis: int, c: int, grid: Grid, phi, width: int):
    """Window corners (padded index) and the two 1-D weight vectors of coordinates ``x`` ``(M,)``.

    Written for one marker (scalar ``x``) and broadcast over all markers: the arithmetic is
    elementwise, so this *is* the vmapped per-marker kernel, with the marker axis leading.
    """
    h = grid.spacing[axis]
    offset = 0.0 if axis == c else 0.5
    n = grid.component_shape(c)[axis]
    s = (x / h - offset)[..., None]
    first = jnp.floor(s - 0.5 * width + 1.0).astype(jnp.int32)
    j = jnp.arange(width, dtype=jnp.int32)[None, :]
    if grid.periodic(axis):
        w = phi(s - (first + j).astype(s.dtype))
        return jnp.mod(first[..., 0], n), w, w
    # padded index p = i + width; keep the window inside the padded array (a marker beyond the
    # padding has zero weight anyway: the weights are evaluated at the clipped window)
    corner = jnp.clip(first + width, 0, n + width)
    idx = corner - width + j
    w = phi(s - idx.astype(s.dtype))
    if axis != c:
        return corner[..., 0], w, w
    # the boundary faces of the normal component hold the boundary condition: never written
    # (ghost faces beyond them are written: they fold back onto the faces they mirror)
    writable = (idx != 0) & (idx != n - 1)
    return corner[..., 0], w, jnp.where(writable, w, jnp.zeros_like(w))


def make_stencils(X, grid: Grid, kernel: str = "roma3", transfer: str = "xla"):
    """Stencils of markers ``X`` ``(M, 3)`` (m) for the three velocity components.

    ``transfer="host"`` returns one :class:`MarkerSupport` in the three places instead: the host
    loops of :mod:`fluidbed_jax.ib.host` evaluate the same windows and weights inside each transfer.
    """
    if transfer == "host":
        _kernel(kernel)  # unknown names fail here, as on the XLA path
        return (MarkerSupport(X=X, kernel=kernel),) * 3
    phi, width, _ = _kernel(kernel)
    out, cache = [], {}
    for c in range(3):
        # along axis a the supports of the two components tangential to it are the same (cell centres)
        for a in range(3):
            if (a, a == c) not in cache:
                cache[(a, a == c)] = _axis_support(X[:, a], a, c, grid, phi, width)
        sup = [cache[(a, a == c)] for a in range(3)]
        corner = jnp.stack([s[0] for s in sup], axis=1)
        out.append(Stencil(corner=corner, interp_weight=tuple(s[1] for s in sup), spread_weight=tuple(s[2] for s in sup), component=c))
    # computed once: otherwise XLA:CPU rebuilds the marker positions and weights inside each transfer
    return materialised(tuple(out), out[0].corner[0, 0] >= 0)


def component_stencil(X, grid: Grid, kernel: str, c: int) -> Stencil:
    """The :class:`Stencil` of component ``c`` alone (the XLA reference of the host transfers)."""
    phi, width, _ = _kernel(kernel)
    sup = [_axis_support(X[:, a], a, c, grid, phi, width) for a in range(3)]
    return Stencil(corner=jnp.stack([s[0] for s in sup], axis=1), interp_weight=tuple(s[1] for s in sup),
                   spread_weight=tuple(s[2] for s in sup), component=c)


def _outer(w):
    """Three ``(M, W)`` -> ``(M, W, W, W)`` products of the 1-D weights."""
    return w[0][:, :, None, None] * w[1][:, None, :, None] * w[2][:, None, None, :]


def _mirror_sign(kind: str) -> float:
    """Odd reflection (no-slip: wall, inflow plate) or even (outflow: zero normal gradient)."""
    return boundary(kind).tangential_mirror


def _ghosts(field, a: int, c: int, grid: Grid, width: int):
    """Ghost layers ``(lo, hi)`` beyond the two faces of bounded axis ``a``, as mirror images.

    Cell-centred along ``a`` (``a != c``): ghost cell ``-1-k`` mirrors cell ``k`` about the boundary
    face, with the sign of the boundary kind (tangential velocity 0 at a wall or the inflow plate).
    Face-centred (``a == c``): ghost face ``-k`` mirrors face ``k`` about the boundary face ``0``:
    ``2 u_0 - u_k`` (no penetration / prescribed inflow ``u_0``) or ``u_k`` (outflow).
    """
    n = field.shape[a]
    lo_kind, hi_kind = grid.bc[a]
    take = lambda i0, i1: lax.slice_in_dim(field, i0, i1, axis=a)  # noqa: E731
    rev = lambda x: jnp.flip(x, axis=a)  # noqa: E731
    if a != c:
        lo = _mirror_sign(lo_kind) * rev(take(0, width))
        hi = _mirror_sign(hi_kind) * rev(take(n - width, n))
        return lo, hi
    lo_in, hi_in = rev(take(1, width + 1)), rev(take(n - 1 - width, n - 1))
    lo = 2.0 * take(0, 1) - lo_in if boundary(lo_kind).normal_prescribed else lo_in
    hi = 2.0 * take(n - 1, n) - hi_in if boundary(hi_kind).normal_prescribed else hi_in
    return lo, hi


def _pad(field, grid: Grid, width: int, c: int):
    for a, (lo, hi) in enumerate(_pad_widths(grid, width)):
        if grid.periodic(a):
            field = jnp.concatenate([field, lax.slice_in_dim(field, 0, hi, axis=a)], axis=a)
        else:
            glo, ghi = _ghosts(field, a, c, grid, width)
            field = jnp.concatenate([glo, field, ghi], axis=a)
    return field


def _unpad(field, grid: Grid, width: int, shape, c: int):
    """Adjoint of :func:`_pad` (linear part): fold the ghost layers back onto the points they mirror."""
    for a, (lo, hi) in enumerate(_pad_widths(grid, width)):
        n = shape[a]
        take = lambda x, i0, i1: lax.slice_in_dim(x, i0, i1, axis=a)  # noqa: E731
        rev = lambda x: jnp.flip(x, axis=a)  # noqa: E731
        if grid.periodic(a):
            core = take(field, 0, n)
            ghost = take(field, n, n + hi)
            field = lax.dynamic_update_slice_in_dim(core, take(core, 0, hi) + ghost, 0, axis=a)
            continue
        lo_kind, hi_kind = grid.bc[a]
        glo, core, ghi = take(field, 0, lo), take(field, lo, lo + n), take(field, lo + n, lo + n + hi)
        slo = _mirror_sign(lo_kind)
        shi = _mirror_sign(hi_kind)
        if a != c:
            core = lax.dynamic_update_slice_in_dim(core, take(core, 0, width) + slo * rev(glo), 0, axis=a)
            core = lax.dynamic_update_slice_in_dim(core, take(core, n - width, n) + shi * rev(ghi), n - width, axis=a)
        else:
            # ghost face -k = (2 u_0) - u_k: its linear dependence on the writable faces is -u_k
            # (+u_k at an outflow); the boundary face u_0 itself is never written
            core = lax.dynamic_update_slice_in_dim(core, take(core, 1, width + 1) + slo * rev(glo), 1, axis=a)
            core = lax.dynamic_update_slice_in_dim(core, take(core, n - 1 - width, n - 1) + shi * rev(ghi), n - 1 - width, axis=a)
        field = core
    return field


def interpolate(field, st: Stencil, grid: Grid):
    """``U_l = sum_ijk phi phi phi u_ijk`` at every marker: ``(M,)``."""
    W = st.width
    padded = _pad(field, grid, W, st.component)
    lay = active()
    if isinstance(st, SplitStencil):
        return _interpolate_selected(padded, st, lay)
    if lay is not None:
        return _interpolate_split(padded, st, lay)
    return _weighted_windows(padded, st.corner, st.interp_weight, W)


def _weighted_windows(padded, corner, weights, W):
    win = jax.vmap(lambda c: lax.dynamic_slice(padded, (c[0], c[1], c[2]), (W, W, W)))(corner)
    wx, wy, wz = weights
    # unrolled weighted sum: XLA:CPU fuses it into one pass over the windows (2x faster than
    # multiplying by the broadcast W^3 outer product and reducing, measured in benchmarks/ib_step.py)
    acc = None
    for i in range(W):
        for j in range(W):
            row = win[:, i, j, 0] * wz[:, 0]
            for k in range(1, W):
                row = row + win[:, i, j, k] * wz[:, k]
            term = (wx[:, i] * wy[:, j]) * row
            acc = term if acc is None else acc + term
    return acc


SCATTER_DIMS = lax.ScatterDimensionNumbers(
    update_window_dims=(1, 2, 3), inserted_window_dims=(), scatter_dims_to_operand_dims=(0, 1, 2)
)


def spread(values, st: Stencil, grid: Grid, shape):
    """``f_ijk = sum_l phi phi phi values_l`` (the caller folds in ``dV_l / h^3``): field of ``shape``."""
    W = st.width
    pshape = tuple(n + lo + hi for n, (lo, hi) in zip(shape, _pad_widths(grid, W)))
    lay = active()
    if isinstance(st, SplitStencil):
        return _unpad(_spread_selected(values, st, pshape, lay), grid, W, shape, st.component)
    upd = _outer(st.spread_weight) * values[:, None, None, None]
    if lay is not None:
        out = _spread_split(upd, st.corner, pshape, lay)
    else:
        out = lax.scatter_add(jnp.zeros(pshape, values.dtype), st.corner, upd, SCATTER_DIMS)
    return _unpad(out, grid, W, shape, st.component)


def _padded_shapes(grid: Grid, W: int):
    return tuple(tuple(n + lo + hi for n, (lo, hi) in zip(grid.component_shape(c), _pad_widths(grid, W)))
                 for c in range(3))


def _xla_interp_padded(grid: Grid, kernel: str, pu, pv, pw, X):
    """The three components at markers ``X`` from padded fields, through XLA: the tangent of the
    host interpolation (:func:`fluidbed_jax.ib.host.transfers`)."""
    out = []
    for c, padded in enumerate((pu, pv, pw)):
        st = component_stencil(X, grid, kernel, c)
        out.append(_weighted_windows(padded, st.corner, st.interp_weight, st.width))
    return jnp.stack(out, axis=-1)


def _xla_spread_padded(grid: Grid, kernel: str, pshapes, values, X):
    """``values`` ``(M, 3)`` spread onto padded fields of ``pshapes`` through XLA: the tangent of the
    host spreading."""
    out = []
    for c, pshape in enumerate(pshapes):
        st = component_stencil(X, grid, kernel, c)
        upd = _outer(st.spread_weight) * values[:, c, None, None, None]
        out.append(lax.scatter_add(jnp.zeros(pshape, values.dtype), st.corner, upd, SCATTER_DIMS))
    return tuple(out)


def _host_transfers(grid: Grid, st: MarkerSupport):
    from . import host  # lazy: importing the package does not load numba

    return host.transfers(grid, st.kernel, _padded_shapes(grid, st.width), (_xla_interp_padded, _xla_spread_padded))


def interpolate_all(vel, stencils, grid: Grid):
    """The three components ``vel`` at the markers: ``(M, 3)``. With :class:`MarkerSupport` s, one host
    loop over the markers reads all three (:mod:`fluidbed_jax.ib.host`)."""
    if isinstance(stencils[0], MarkerSupport):
        st = stencils[0]
        padded = [_pad(vel[c], grid, st.width, c) for c in range(3)]
        return _host_transfers(grid, st)[0](*padded, st.X)
    return jnp.stack([interpolate(vel[c], stencils[c], grid) for c in range(3)], axis=-1)


def spread_all(values, stencils, grid: Grid):
    """``values`` ``(M, 3)`` spread onto the three components (see :func:`spread`): a tuple of fields."""
    if isinstance(stencils[0], MarkerSupport):
        st = stencils[0]
        out = _host_transfers(grid, st)[1](values, st.X)
        return tuple(_unpad(out[c], grid, st.width, grid.component_shape(c), c) for c in range(3))
    return tuple(spread(values[..., c], stencils[c], grid, grid.component_shape(c)) for c in range(3))


# Transfers on fields split over devices (fluidbed_jax.sharding). The padded field is cut into P
# equal blocks of B points along the split axis (zero points appended to make P B); each device
# holds its block and the first W - 1 points of the next one (a halo, by one collective permute),
# so every window whose corner lies in its block is whole there. Every device sees every marker:
# interpolation sums each device's windows (zero for corners outside its block) over the devices,
# an all-reduce of M values; spreading adds each device's windows into its block and halo and then
# sends the halo to the next device, which adds it to its first W - 1 points. Without this, XLA's
# partitioner gathers the whole padded field onto every device for each interpolation.


def _blocks(n: int, P: int, W: int) -> int:
    return max(-(-n // P), W - 1)


def _interpolate_split(padded, st: Stencil, lay):
    a, P, W = lay.axis, lay.devices, st.width
    B = _blocks(padded.shape[a], P, W)
    widths = [(0, 0)] * 3
    widths[a] = (0, P * B - padded.shape[a])
    padded = jnp.pad(padded, widths)

    def local(block, corner, *weights):
        k = lax.axis_index(MESH_AXIS)
        nxt = lax.ppermute(lax.slice_in_dim(block, 0, W - 1, axis=a), MESH_AXIS, [(i + 1, i) for i in range(P - 1)])
        ext = jnp.concatenate([block, nxt], axis=a)
        lc = corner[:, a] - k * B
        mine = (lc >= 0) & (lc < B)
        corner = corner.at[:, a].set(jnp.clip(lc, 0, B - 1))
        return lax.psum(jnp.where(mine, _weighted_windows(ext, corner, weights, W), 0), MESH_AXIS)

    split = PartitionSpec(*([None] * a), MESH_AXIS)
    rep = PartitionSpec()
    return jax.shard_map(local, mesh=lay.mesh, in_specs=(split, rep) + (rep,) * 3, out_specs=rep)(
        padded, st.corner, *st.interp_weight
    )


def _spread_split(upd, corner, pshape, lay):
    a, P = lay.axis, lay.devices
    W = upd.shape[1]
    B = _blocks(pshape[a], P, W)
    ext_shape = list(pshape)
    ext_shape[a] = B + W - 1

    def local(upd, corner):
        k = lax.axis_index(MESH_AXIS)
        lc = corner[:, a] - k * B
        mine = (lc >= 0) & (lc < B)
        corner = corner.at[:, a].set(jnp.clip(lc, 0, B - 1))
        ext = lax.scatter_add(jnp.zeros(ext_shape, upd.dtype), corner, jnp.where(mine[:, None, None, None], upd, 0),
                              SCATTER_DIMS)
        block = lax.slice_in_dim(ext, 0, B, axis=a)
        halo = lax.ppermute(lax.slice_in_dim(ext, B, B + W - 1, axis=a), MESH_AXIS, [(i, i + 1) for i in range(P - 1)])
        return lax.dynamic_update_slice_in_dim(block, lax.slice_in_dim(block, 0, W - 1, axis=a) + halo, 0, axis=a)

    split = PartitionSpec(*([None] * a), MESH_AXIS)
    rep = PartitionSpec()
    out = jax.shard_map(local, mesh=lay.mesh, in_specs=(rep, rep), out_specs=split)(upd, corner)
    return lax.slice_in_dim(out, 0, pshape[a], axis=a)


# The same with the spheres split (fluidbed_jax.ib.split): the marker values are in the table layout
# (P, capacity * L), split over the devices, and each device works on its own row alone: it
# interpolates the markers whose window corner its block holds, spreads them into its block and halo,
# and leaves zero for the others. No marker value crosses a device: a marker's window lies in the
# owner's block and halo, and the forcing passes need its value on the owner only.


def _interpolate_selected(padded, st: SplitStencil, lay):
    a, P, W = lay.axis, lay.devices, st.width
    B = _blocks(padded.shape[a], P, W)
    widths = [(0, 0)] * 3
    widths[a] = (0, P * B - padded.shape[a])
    padded = jnp.pad(padded, widths)

    def local(block, corner, owned, *weights):
        nxt = lax.ppermute(lax.slice_in_dim(block, 0, W - 1, axis=a), MESH_AXIS, [(i + 1, i) for i in range(P - 1)])
        ext = jnp.concatenate([block, nxt], axis=a)
        vals = _weighted_windows(ext, corner[0], tuple(w[0] for w in weights), W)
        return jnp.where(owned[0], vals, 0)[None]

    split = PartitionSpec(*([None] * a), MESH_AXIS)
    dev = PartitionSpec(MESH_AXIS)
    return jax.shard_map(local, mesh=lay.mesh, in_specs=(split, dev, dev) + (dev,) * 3, out_specs=dev)(
        padded, st.corner, st.owned, *st.interp_weight)


def _spread_selected(values, st: SplitStencil, pshape, lay):
    a, P, W = lay.axis, lay.devices, st.width
    B = _blocks(pshape[a], P, W)
    ext_shape = list(pshape)
    ext_shape[a] = B + W - 1

    def local(values, corner, owned, *weights):
        upd = _outer(tuple(w[0] for w in weights)) * jnp.where(owned[0], values[0], 0)[:, None, None, None]
        ext = lax.scatter_add(jnp.zeros(ext_shape, values.dtype), corner[0], upd, SCATTER_DIMS)
        block = lax.slice_in_dim(ext, 0, B, axis=a)
        halo = lax.ppermute(lax.slice_in_dim(ext, B, B + W - 1, axis=a), MESH_AXIS, [(i, i + 1) for i in range(P - 1)])
        return lax.dynamic_update_slice_in_dim(block, lax.slice_in_dim(block, 0, W - 1, axis=a) + halo, 0, axis=a)

    split = PartitionSpec(*([None] * a), MESH_AXIS)
    dev = PartitionSpec(MESH_AXIS)
    out = jax.shard_map(local, mesh=lay.mesh, in_specs=(dev, dev, dev) + (dev,) * 3, out_specs=split)(
        values, st.corner, st.owned, *st.spread_weight)
    return lax.slice_in_dim(out, 0, pshape[a], axis=a)
