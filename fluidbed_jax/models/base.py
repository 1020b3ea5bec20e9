"""The scene and the one abstract model every kind of simulation implements.

A :class:`Scene` is frozen and hashable: it decides shapes and code paths at trace time and is the
cache key of compiled steps. It holds its model, a final subclass of :class:`AbstractModel`. The
model knows how to build the scene from a config and the spheres' start positions, how to start,
step and parametrise it, what it reports, which of its state fields a checkpoint stores under which
stable name, and which config keys are differentiable. Code outside :mod:`fluidbed_jax.models`
asks the scene's model; it never infers the kind of a scene from its fields.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Callable, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..grid import Grid
from ..particles.state import LEGACY_ATTRIBUTES


@dataclasses.dataclass(frozen=True)
class Scene:
    """What a step contains (static): the grid, precision and solver choices, and the model's parts.

    ``model`` is the scene's :class:`AbstractModel`; ``ib``, ``particles`` and ``cfd_dem`` are the
    static scenes of the immersed boundary, the collision resolver and the unresolved gas, where
    the model has them."""

    grid: Grid
    model: "AbstractModel"
    precision: str = "float32"
    viscous: str = "explicit"
    poisson: str = "dense"
    mean_flow_axes: tuple = ()
    hold_particle_mean: bool = False
    fluid: bool = True
    ib: object = None
    particles: object = None
    cfd_dem: object = None
    devices: int = 1  # the fields split over this many devices (fluidbed_jax.sharding)
    shard_axis: int = 0  # ... along this axis (0 = x, 1 = y)

    @property
    def dtype(self):
        return jnp.float64 if self.precision == "float64" else jnp.float32

    @property
    def kind(self) -> str:
        """The model's name: ``"fluid"``, ``"ib"``, ``"bed"``, ``"granular"`` or ``"cfd-dem"``."""
        return self.model.name


@dataclasses.dataclass(frozen=True)
class Differentiable:
    """A config key as leaves of a model's parameter pytree: ``leaves(params)`` returns them, and
    ``scale`` converts the key's unit to the leaves' (the diameter key sets the radius: 0.5)."""

    leaves: Callable
    scale: float = 1.0


class AbstractModel(eqx.Module):
    """One model of the gas–solid system. Its subclasses are final and hold no fields: a model is a
    kind of simulation, its static choices live in the :class:`Scene`, its numbers in the params.

    Class attributes:
        name: the scene kind.
        state_type: the state pytree class.
        diagnostic_groups: which groups of :data:`fluidbed_jax.models.diagnostics.GROUPS` it reports.
        checkpoint_fields: stable checkpoint name -> ``state -> leaf``. A checkpoint stores every
            leaf of the state under these names, except those of ``derived_fields`` (rebuilt from the
            restarted config and positions); renaming a state field leaves the file format alone.
        derived_fields: ``state -> subtree`` of leaves a restart rebuilds instead of reading.
        scene_needs_positions: whether :meth:`from_config` sizes capacities from the start positions.
        has_spheres: whether the model has spheres (its :meth:`init` starts from their positions).
        differentiable: config key -> :class:`Differentiable`, the keys gradients may take.
        fixed_start_keys: differentiable keys that also shape the initial state (refused as
            gradient keys: the start is held fixed), with the reason.
        resolved_forces: whether the force on each sphere comes from the resolved gas (the a-priori
            test of closures, ``fluidbed analyze``, needs it; a CFD-DEM run has bed statistics only).
        continuity: the field whose divergence the gas's continuity equation holds at zero.
    """

    name: ClassVar[str]
    state_type: ClassVar[type]
    diagnostic_groups: ClassVar[tuple[str, ...]]
    checkpoint_fields: ClassVar[dict[str, Callable]]
    derived_fields: ClassVar[tuple[Callable, ...]] = ()
    scene_needs_positions: ClassVar[bool] = False
    has_spheres: ClassVar[bool] = True
    differentiable: ClassVar[dict[str, Differentiable]]
    fixed_start_keys: ClassVar[dict[str, str]] = {}
    resolved_forces: ClassVar[bool] = True
    continuity: ClassVar[str] = "u"

    def check(self, cfg) -> None:
        """The model's own checks of a config that span its sections (``ConfigError`` naming the
        key and what is allowed); run by :func:`fluidbed_jax.config.load_config`."""

    @abc.abstractmethod
    def from_config(self, cfg, positions) -> Scene:
        """The scene of ``cfg`` with the spheres starting at ``positions`` ((N, 3) m, or ``None``
        without spheres): pure and cheap (no packing is settled here)."""

    @abc.abstractmethod
    def init(self, cfg, scene: Scene, positions):
        """The initial state, the spheres at ``positions``."""

    @abc.abstractmethod
    def step(self, scene: Scene) -> Callable:
        """The pure, jit-able ``step(state, params) -> state``."""

    @abc.abstractmethod
    def params(self, cfg, scene: Scene):
        """The parameter pytree (physical numbers as array leaves: differentiable, no recompile)."""

    @abc.abstractmethod
    def diagnostics(self, state, params, scene: Scene) -> dict:
        """Scalar diagnostics of a state (jit-able), named as in the run file schema."""

    def describe(self, cfg) -> str:
        """What a run of this model is, in a few words (``fluidbed plan``)."""
        return self.name

    def plan(self, cfg, grid, nbytes: int) -> tuple[dict, float]:
        """``fluidbed plan``'s entries of this model and the bytes its own arrays add to the peak."""
        return {}, 0.0

    def fluid(self, state):
        """The gas of a state (``FluidState``, CFD-DEM's ``GasState``) or ``None``."""
        return None

    def kinematics(self, state):
        """``(pos, vel, omega)`` of the spheres, or ``None``."""
        return None

    def particle_state(self, state):
        """The collision resolver's ``ParticleState`` of a state, or ``None``."""
        return None

    def with_particle_state(self, state, ps):
        return dataclasses.replace(state, particles=ps)

    def with_particle_scene(self, scene: Scene, pscene) -> Scene:
        """The scene with new particle capacities in every part that holds them."""
        return dataclasses.replace(scene, particles=pscene)

    def clock(self, state):
        """``(time, step)`` of a state."""
        src = self.fluid(state)
        src = state if src is None else src
        return src.time, src.step

    def with_time_origin(self, params, origin: float):
        """``params`` whose clock reads ``origin + step * dt``."""
        fp = eqx.tree_at(lambda q: q.time_origin, params.fluid, jnp.asarray(origin, jnp.result_type(params.fluid.dt)))
        return eqx.tree_at(lambda q: q.fluid, params, fp)

    def snapshot(self, state) -> dict | None:
        """The spheres' positions, velocities, spins and, where the state has them, forces and
        torques, under the run file's names."""
        kin = self.kinematics(state)
        if kin is None:
            return None
        out = dict(zip(("particle_position", "particle_velocity", "particle_spin"), kin))
        for name, attr in (("particle_force", "force"), ("particle_torque", "torque")):
            if getattr(state, attr, None) is not None:
                out[name] = getattr(state, attr)
        return out


# ---------------------------------------------------------------------------------------------
# The checkpoint name map


def checkpoint_arrays(model: AbstractModel, state) -> dict:
    """The checkpoint contents: each field of ``model.checkpoint_fields`` by its stable name."""
    return {name: get(state) for name, get in model.checkpoint_fields.items()}


def state_from_checkpoint(model: AbstractModel, arrays: dict, template, added: tuple = (), error=ValueError):
    """A state shaped like ``template`` (the restarted config's initial state, which also holds the
    derived fields) with each stored field of ``arrays`` by its stable name. ``added``: names of
    fields newer than the checkpoint's format, taken from the template."""
    names, values = [], []
    for name, get in model.checkpoint_fields.items():
        leaf = get(template)
        if name not in arrays:
            if name in added:
                continue
            raise error(f"checkpoint has no field {name!r}: it was written by another kind of scene than {model.name!r}")
        arr = np.asarray(arrays[name])
        if arr.shape != leaf.shape:
            raise error(f"checkpoint field {name!r} has shape {arr.shape}, the config's scene needs {leaf.shape}")
        names.append(name)
        values.append(jnp.asarray(arr, leaf.dtype))
    getters = [model.checkpoint_fields[n] for n in names]
    return eqx.tree_at(lambda s: [g(s) for g in getters], template, values)


def _numbered(state):
    """``state`` with its leaves replaced by their flattening order, and the number of leaves."""
    leaves, treedef = jax.tree_util.tree_flatten(state)
    return jax.tree_util.tree_unflatten(treedef, list(range(len(leaves)))), len(leaves)


def unmapped_leaves(model: AbstractModel, state) -> list[str]:
    """Key paths of the state's leaves neither stored nor derived (empty for a complete map), and
    of leaves two names share."""
    numbered, n = _numbered(state)
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(state)[0]]
    stored = [get(numbered) for get in model.checkpoint_fields.values()]
    derived = [i for get in model.derived_fields for i in jax.tree_util.tree_leaves(get(numbered))]
    seen = stored + derived
    return [paths[i] for i in range(n) if seen.count(i) != 1]


class _Path:
    """Records the attribute and index path a checkpoint getter takes."""

    def __init__(self, parts=()):
        self._parts = parts

    def __getattr__(self, name):
        return _Path(self._parts + (name,))

    def __getitem__(self, i):
        return _Path(self._parts + (str(i),))


def key_path_names(model: AbstractModel) -> dict[str, str]:
    """The format <= 3 checkpoint name of each stored field -> its stable name: the state's key
    path joined by "_" (``fluid_vel_0``, ``particles_pos``), read off each getter's path, with the
    resolver state's parts at their attributes of those formats
    (:data:`fluidbed_jax.particles.state.LEGACY_ATTRIBUTES`)."""
    return {"_".join(_legacy_parts(get(_Path())._parts)): name for name, get in model.checkpoint_fields.items()}


def _legacy_parts(parts: tuple) -> tuple:
    for i in range(len(parts) - 1):
        legacy = LEGACY_ATTRIBUTES.get(parts[i : i + 2])
        if legacy is not None:
            return parts[:i] + (legacy,) + parts[i + 2 :]
    return parts
