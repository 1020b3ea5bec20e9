"""The spheres split over devices: each device does the immersed-boundary work of the spheres near
its slab only (``run.devices`` > 1, free spheres).

The gas fields are split into slabs along one axis (:mod:`fluidbed_jax.sharding`); the sphere state
stays replicated (a bed's ~10^3-10^5 spheres are small beside its fields). Without a split of the
work, every device would also build the markers, stencils and window sums of *every* sphere and
mask those outside its slab, and XLA's partitioning of the inner-fluid integral's window gathers
would all-reduce each sphere's whole window (``W^3`` points per component): both grow with the total
sphere count, not with a device's share. Here each step first lists, for every device ``k``, the
spheres whose kernel supports can reach its block (:func:`device_table`, from the centres along the
split axis, conservative by two points), at most ``capacity`` of them; the split kernels
(:mod:`fluidbed_jax.ib.transfer`, :mod:`fluidbed_jax.ib.inner`) then work on those spheres alone,
each device on its own row of the table.

The markers' values live in the *table layout*: ``(P, capacity, L, ...)``, split over the devices,
row ``k`` the ``L`` markers of each sphere of device ``k``'s table. Each marker component is *owned*
by exactly one device, the one whose block holds its window corner; that device interpolates it,
spreads it and adds it to its sphere's force and torque, and the others hold zero for it. So the
forcing passes move no marker value between devices; only the per-sphere sums (force, torque, the
inner integral: ``N x 3`` each) are added over the devices, each entry's terms coming from the
owners, and the results are those of the unsplit kernels.

The carried scheme keeps the last step's marker forces (:class:`TableMarkers`). As the spheres
move, a marker's owner can change, but only to a neighbouring block (a marker moves far less than a
block in a step), and the old owner's table held the sphere. So :func:`regather` lays the last
step's forces out on the new table from the device's own row and its two neighbours' rows (the
rows' values, ``capacity x L x 3``, sphere indices and valid flags, each by a collective permute
from either side, matched by an ``N``-long map from sphere index to slot), and each marker's value
comes from the one row that held it. Along a periodic split axis the window corners wrap into the
``n`` points of the axis while the blocks cover its padded length, so the devices that own corners
may be fewer than ``P``: they form the ring, the last of them next to device 0
(:func:`owning_devices`). Between chunks of a run the forces are kept per marker, ``(N L, 3)``
(:func:`from_table`: one reduction per chunk of a run's scan, :func:`fluidbed_jax.driver.rollout`;
a step called on its own converts both ways), so that checkpoints, a grown capacity and a restart
on another device count see the same state.

``capacity`` is static (it sizes the compiled arrays). A device whose spheres exceed it sets the
particle state's ``device_spheres`` overflow bit (:data:`fluidbed_jax.particles.state.OVERFLOW_BITS`),
and the run driver redoes the chunk with a grown capacity, as for the collision lists' capacities.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.sharding import PartitionSpec

from ..grid import Grid
from ..layout import MESH_AXIS, active
from .kernels import kernel as _kernel

# points of slack on each side of a sphere's index range (floating-point floor, and the inner
# integral's second call at the position one step back, which lies less than a spacing away)
SLACK = 2


class TableMarkers(NamedTuple):
    """Marker values in the table layout: ``values`` ``(P, capacity, L, 3)``, each marker component
    non-zero on its owner's row only, with the table that laid them out (``idx``, ``valid``
    ``(P, capacity)``). Split over the devices along the leading axis."""

    values: jnp.ndarray
    idx: jnp.ndarray
    valid: jnp.ndarray


class Table(NamedTuple):
    """The spheres of each device: ``idx`` ``(P, capacity)`` sphere indices (the first ``count[k]``
    of row ``k`` valid, the rest padding), ``valid`` ``(P, capacity)``, ``count`` ``(P,)`` (may exceed
    ``capacity``: an overflow)."""

    idx: jnp.ndarray
    valid: jnp.ndarray
    count: jnp.ndarray


def marker_block(grid: Grid, c: int, axis: int, devices: int, width: int) -> int:
    """Points per device of component ``c``'s padded field along the split axis (the transfers'
    blocks, :func:`fluidbed_jax.ib.transfer._blocks`)."""
    n = grid.component_shape(c)[axis]
    padded = n + (width - 1 if grid.periodic(axis) else 2 * width)
    return max(-(-padded // devices), width - 1)


def field_block(grid: Grid, c: int, axis: int, devices: int) -> int:
    """Points per device of component ``c``'s field along the split axis (the inner integral's)."""
    return -(-grid.component_shape(c)[axis] // devices)


def inner_width(grid: Grid, radius_max: float) -> int:
    """Window points per axis of the inner-fluid integral (:mod:`fluidbed_jax.ib.inner`)."""
    return int(math.ceil(2.0 * radius_max / grid.spacing[0] + 1.0))


def _overlaps(lo, hi, k, B, period):
    """Whether index ranges ``[lo, hi]`` ``(N,)`` meet block ``k`` (points ``[k B, (k+1) B)``),
    modulo ``period`` (0: no wrapping)."""
    hit = (hi >= k * B) & (lo < (k + 1) * B)
    if period:
        for s in (-period, period):
            hit = hit | ((hi + s >= k * B) & (lo + s < (k + 1) * B))
    return hit


def touching(centre, grid: Grid, axis: int, devices: int, kernel: str, radius_max: float):
    """``(P, N)``: whether sphere ``n`` (centre coordinate ``centre[n]`` along the split axis, m)
    has marker windows or inner-integral points in device ``k``'s block, for any component."""
    h = grid.spacing[axis]
    W = _kernel(kernel)[1]
    Wi = inner_width(grid, radius_max)
    s = centre / h
    periodic = grid.periodic(axis)
    rows = []
    for k in range(devices):
        hit = jnp.zeros(centre.shape, bool)
        for c in range(3):
            n = grid.component_shape(c)[axis]
            # marker window corners (padded index, before wrapping or clipping): markers lie within
            # radius_max of the centre; the offset is 0 or 1/2
            lo = jnp.floor(s - radius_max / h - 0.5 - 0.5 * W + 1.0).astype(jnp.int32) - SLACK
            hi = jnp.floor(s + radius_max / h - 0.5 * W + 1.0).astype(jnp.int32) + SLACK
            if not periodic:  # corners are clipped into the padded field: so is the range
                lo, hi = jnp.clip(lo + W, 0, n + W), jnp.clip(hi + W, 0, n + W)
            hit = hit | _overlaps(lo, hi, k, marker_block(grid, c, axis, devices, W), n if periodic else 0)
            # the inner integral's points (field index)
            first = jnp.floor(s - radius_max / h - 1.0).astype(jnp.int32) + 1 - SLACK
            last = jnp.floor(s - radius_max / h - 0.5).astype(jnp.int32) + Wi + SLACK
            hit = hit | _overlaps(first, last, k, field_block(grid, c, axis, devices), n if periodic else 0)
        rows.append(hit)
    return jnp.stack(rows)


def device_table(pos, grid: Grid, axis: int, devices: int, kernel: str, radius_max: float, capacity: int) -> Table:
    """The spheres each device works on (see the module docstring), from centres ``pos`` ``(N, 3)``."""
    hit = touching(pos[:, axis], grid, axis, devices, kernel, radius_max)
    idx = jax.vmap(lambda r: jnp.nonzero(r, size=capacity, fill_value=0)[0])(hit).astype(jnp.int32)
    count = jnp.sum(hit, axis=1, dtype=jnp.int32)
    valid = jnp.arange(capacity)[None, :] < count[:, None]
    return Table(idx=idx, valid=valid, count=count)


def auto_capacity(pos, grid: Grid, axis: int, devices: int, kernel: str, radius_max: float, factor: float = 1.5) -> int:
    """A capacity for the spheres at ``pos`` (host side): ``factor`` times the most any device holds,
    plus a few, at most the sphere count."""
    n = int(pos.shape[0])
    most = int(jnp.max(jnp.sum(touching(jnp.asarray(pos)[:, axis], grid, axis, devices, kernel, radius_max), axis=1)))
    return min(n, int(math.ceil(factor * most)) + 4)


def _dev():
    return PartitionSpec(MESH_AXIS)


def table_rows(table: Table, *arrays):
    """Each device's rows of per-sphere arrays ``(N, ...)`` (replicated): ``(P, capacity, ...)``,
    split over the devices (a padding entry reads sphere 0)."""
    lay = active()
    rep = PartitionSpec()
    local = lambda idx, *xs: tuple(x[idx[0]][None] for x in xs)  # noqa: E731
    return jax.shard_map(local, mesh=lay.mesh, in_specs=(_dev(),) + (rep,) * len(arrays),
                         out_specs=(_dev(),) * len(arrays))(table.idx, *arrays)


def owning_devices(grid: Grid, axis: int, devices: int, kernel: str) -> int | None:
    """How many devices can own a marker's window corner along a periodic split axis (the corners
    wrap into ``[0, n)``, the blocks of :func:`marker_block` cover the padded ``n + W - 1``), or
    ``None`` along a bounded one (every device has its neighbours in a line)."""
    if not grid.periodic(axis):
        return None
    W = _kernel(kernel)[1]
    owners = {(grid.component_shape(c)[axis] - 1) // marker_block(grid, c, axis, devices, W) + 1 for c in range(3)}
    assert len(owners) == 1, owners  # a periodic axis has as many faces as cells: one block size
    return owners.pop()


def _neighbour_perms(P: int, ring: int | None):
    """The collective permutes that bring each device its lower and upper neighbours' rows: along a
    bounded axis (``ring`` None) the end devices have one neighbour; along a periodic one the
    ``ring`` devices that own corners wrap, the last next to device 0 (with two, the lower and upper
    neighbour are the same device, fetched once; with one, none)."""
    if ring is None:
        return [[(i, i + 1) for i in range(P - 1)], [(i + 1, i) for i in range(P - 1)]]
    if ring == 1:
        return []
    perms = [[(i, (i + 1) % ring) for i in range(ring)], [((i + 1) % ring, i) for i in range(ring)]]
    return perms[:1] if ring == 2 else perms


def _slots(idx, valid, n: int):
    """``(n,)`` the slot of each sphere in a table row (``idx``, ``valid`` ``(capacity,)``), or -1."""
    cap = idx.shape[0]
    return jnp.full((n + 1,), -1, jnp.int32).at[jnp.where(valid, idx, n)].set(jnp.arange(cap, dtype=jnp.int32))[:n]


def regather(old: TableMarkers, table: Table, n_spheres: int, ring: int | None):
    """The marker values of ``old`` (laid out on the last step's table) on ``table``'s slots:
    ``(P, capacity, L, 3)``, each marker's value taken from the one row of the device or its
    neighbours that holds it (module docstring; ``ring``: :func:`owning_devices`). A sphere that
    none of them held reads zero (where it has markers, the device does not own them)."""
    lay = active()

    def local(vals, oidx, ovalid, nidx, nvalid):
        sources = [(vals, oidx, ovalid)]
        for perm in _neighbour_perms(lay.devices, ring):
            sources.append(tuple(lax.ppermute(x, MESH_AXIS, perm) for x in (vals, oidx, ovalid)))
        out = jnp.zeros(vals.shape[1:], vals.dtype)
        for v, i, ok in sources:
            slot = _slots(i[0], ok[0], n_spheres)[nidx[0]]
            got = (slot >= 0) & nvalid[0]
            out = out + jnp.where(got[:, None, None], v[0][jnp.maximum(slot, 0)], 0)
        return out[None]

    d = _dev()
    return jax.shard_map(local, mesh=lay.mesh, in_specs=(d,) * 5, out_specs=d)(old.values, old.idx, old.valid,
                                                                             table.idx, table.valid)


def sphere_sums(values, idx, valid, n_spheres: int):
    """Per-sphere sums of table-layout values ``(P, capacity, ...)`` over the devices: ``(N, ...)``
    (replicated; an all-reduce of ``N x ...``)."""
    lay = active()

    def local(v, i, ok):
        put = jnp.zeros((n_spheres + 1,) + v.shape[2:], v.dtype).at[jnp.where(ok[0], i[0], n_spheres)].add(v[0])
        return lax.psum(put[:n_spheres], MESH_AXIS)

    d = _dev()
    return jax.shard_map(local, mesh=lay.mesh, in_specs=(d, d, d), out_specs=PartitionSpec())(values, idx, valid)


def from_table(tm: TableMarkers, n_spheres: int):
    """Table-layout marker values back per marker: ``(N L, 3)``, replicated (each marker from its
    owner's row)."""
    return sphere_sums(tm.values, tm.idx, tm.valid, n_spheres).reshape(-1, tm.values.shape[-1])
