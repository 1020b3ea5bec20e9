"""The device layout a step is being traced for (set by :func:`fluidbed_jax.sharding.sharded_step`).

Kernels that partition better by hand than by XLA's partitioner (the pressure solve's transposes,
:mod:`fluidbed_jax.fluid.poisson`; the immersed boundary's blocked transfers,
:mod:`fluidbed_jax.ib.transfer`) read it while they are traced; outside a sharded step it is
``None`` and they trace their single-device form.
"""

from __future__ import annotations

import contextlib
import contextvars
from typing import NamedTuple

MESH_AXIS = "slab"


class Layout(NamedTuple):
    mesh: object  # jax.sharding.Mesh with the one axis MESH_AXIS
    axis: int  # the field axis split over it (0 = x, 1 = y)

    @property
    def devices(self) -> int:
        return self.mesh.shape[MESH_AXIS]


_ACTIVE: contextvars.ContextVar = contextvars.ContextVar("fluidbed_layout", default=None)


def active() -> Layout | None:
    return _ACTIVE.get()


@contextlib.contextmanager
def tracing(layout: Layout):
    token = _ACTIVE.set(layout)
    try:
        yield
    finally:
        _ACTIVE.reset(token)
