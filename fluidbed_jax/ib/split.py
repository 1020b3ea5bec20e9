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
each device on its own row of the table, and sum per marker or per sphere over the devices.

Each marker (and each window point of the inner integral) is counted on exactly one device, the
one whose block holds it, so the sums over devices add one non-zero term per entry: the results
are those of the unsplit kernels.

``capacity`` is static (it sizes the compiled arrays). A device whose spheres exceed it sets the
particle state's ``device_spheres`` overflow bit (:data:`fluidbed_jax.particles.state.OVERFLOW_BITS`),
and the run driver redoes the chunk with a grown capacity, as for the collision lists' capacities.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..grid import Grid
from .kernels import kernel as _kernel

# points of slack on each side of a sphere's index range (floating-point floor, and the inner
# integral's second call at the position one step back, which lies less than a spacing away)
SLACK = 2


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
