"""The step over several devices (``run.devices``): the gas fields split into slabs along one
horizontal axis, the sphere state replicated, the spheres' immersed-boundary work split.

The fields of a resolved run (``u, v, w, p`` and the Adams–Bashforth tendencies) are laid out on a
one-axis device mesh, each device holding a slab of the cells along ``run.shard_axis`` (x or y: a
bed is tallest along z, but the bounded vertical axis carries the inflow and the outflow). Every other
leaf of the state — the spheres, their contact histories, the clock — is replicated: a bed has
~10^3 spheres against ~10^6 cells, so replicating the particle step costs each device the same small
amount and needs no particle migration. The immersed boundary's work for free spheres (their
markers' windows, the inner-fluid integral) is not replicated: each device does it for the spheres
near its slab only (:mod:`fluidbed_jax.ib.split`), so that it shrinks with the device count.

The partitioning itself is XLA's (GSPMD): the step is the single-device step, with the state's
layout pinned at its entry and exit by :func:`jax.lax.with_sharding_constraint`; stencils along the
split axis exchange one-cell halos. Two kernels are partitioned by hand, because XLA's own
partitioning moves whole fields for them; they read the layout being traced from
:mod:`fluidbed_jax.layout`:

* the pressure solve (:meth:`fluidbed_jax.fluid.poisson.PressureSolver.sharded`): its transforms
  along the split axis need that whole axis on one device, so the field is transposed through the
  mesh (an all-to-all from slabs along x to slabs along y, or back) between the transforms, two
  all-to-alls per solve (XLA sums the split contraction over devices: an all-reduce of the field);
* the immersed boundary's interpolation and spreading (:mod:`fluidbed_jax.ib.transfer`): each
  device works on its block of the padded field plus a halo of W - 1 points from the next device
  (XLA gathers the whole padded field onto every device for each interpolation), for free spheres
  on its own spheres' markers only;
* the inner-fluid integral of free spheres (:mod:`fluidbed_jax.ib.inner`): each device sums the
  window points of its block for its own spheres, and only the per-sphere sums are added over the
  devices (XLA's partitioning of the window gathers all-reduces every sphere's whole window);
* the free spheres' marker values (:mod:`fluidbed_jax.ib.split`): held per device on its table
  (split along their leading axis inside a scan), so that no marker value is reduced over the
  devices in a step.

``benchmarks/sharding.py`` lists the collectives of a compiled step and their bytes.

A field dimension that the device count does not divide (a staggered component has one face more
than cells) is padded by XLA internally; the results are the single-device results to round-off
(reductions summed in another order), checked in ``tests/test_sharding.py`` with virtual CPU devices
(``XLA_FLAGS=--xla_force_host_platform_device_count=2``).
"""

from __future__ import annotations

from typing import Callable

import jax
import numpy as np
from jax.sharding import AxisType, Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from .driver import carried_state, carry_conversions
from .fluid.step import FluidState
from .ib.split import TableMarkers
from .layout import MESH_AXIS, Layout, tracing

SHARD_AXES = {"x": 0, "y": 1}


class DeviceError(ValueError):
    """``run.devices`` asks for more devices than JAX sees."""


def device_mesh(devices: int) -> Mesh:
    """A one-axis mesh over the first ``devices`` devices of the default backend (of every process,
    in process order, when several run together)."""
    avail = jax.devices()
    if devices > len(avail):
        plat = avail[0].platform
        hint = (
            f"on CPU, start with XLA_FLAGS=--xla_force_host_platform_device_count={devices} in the environment"
            if plat == "cpu"
            else f"use a machine with {devices} {plat.upper()} devices"
        )
        raise DeviceError(f"run.devices = {devices}: JAX sees {len(avail)} {plat} device(s); {hint}")
    return Mesh(np.asarray(avail[:devices]), (MESH_AXIS,), axis_types=(AxisType.Auto,))


def state_shardings(state, mesh: Mesh, axis: int):
    """The layout of a state: fields split along ``axis``, everything else replicated (a pytree of
    :class:`NamedSharding` with the state's structure)."""
    split = NamedSharding(mesh, P(*([None] * axis), MESH_AXIS))
    rep = NamedSharding(mesh, P())

    rows = NamedSharding(mesh, P(MESH_AXIS))

    def node(x):
        if isinstance(x, FluidState):
            return FluidState(
                vel=tuple(split for _ in x.vel), p=split, tendency=tuple(split for _ in x.tendency), time=rep, step=rep
            )
        if isinstance(x, TableMarkers):  # a device table's rows (inside a scan's carry)
            return TableMarkers(values=rows, idx=rows, valid=rows)
        return rep

    return jax.tree.map(node, state, is_leaf=lambda x: isinstance(x, (FluidState, TableMarkers)))


def _pin(mesh: Mesh, axis: int):
    def pin(state):
        return jax.lax.with_sharding_constraint(state, state_shardings(state, mesh, axis))

    return pin


def place(state, devices: int, axis: int):
    """``state`` moved into the layout a sharded step returns, so that the first chunk of a run is
    compiled for the same input layout as every later one (a jit specialises on its inputs' layout).

    Over several processes (:mod:`fluidbed_jax.distributed`) each process holds the same host state
    and keeps its own slabs of it. A field axis that the devices do not divide (a staggered
    component's faces) is held whole, as the sharded step returns it (XLA pads it inside the step)."""
    mesh = device_mesh(devices)
    if jax.process_count() == 1:
        return jax.jit(_pin(mesh, axis))(state)
    rep = NamedSharding(mesh, P())

    def put(x, s):
        x = np.asarray(x)
        if x.ndim <= axis or len(s.spec) <= axis or x.shape[axis] % devices:
            s = rep
        return jax.make_array_from_callback(x.shape, s, lambda idx: x[idx])

    return jax.tree.map(put, state, state_shardings(state, mesh, axis))


def sharded_step(step: Callable, devices: int, axis: int) -> Callable:
    """``step`` with its state laid out on ``devices`` devices (fields split along ``axis``).

    The layout is pinned where a step starts and ends, so that a scan of steps keeps it from step to
    step and XLA partitions everything in between; so are the conversions of a carried state
    (:func:`fluidbed_jax.driver.carried_state`).
    """
    mesh = device_mesh(devices)
    pin = _pin(mesh, axis)

    def traced(f):
        def run(state, params):
            with tracing(Layout(mesh, axis)):
                return pin(f(pin(state), params))

        return run

    enter, leave = carry_conversions(step)
    return carried_state(traced(step), traced(enter), traced(leave))
