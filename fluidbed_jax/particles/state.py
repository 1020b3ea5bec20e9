"""Particle state (arrays only), physical parameters (array leaves) and the static contact scene.

Conventions
-----------
* SI units throughout. The box is ``[0, L_x] x [0, L_y] x [0, L_z]`` (the fluid grid's domain);
  z is vertical.
* Each box face is ``"wall"`` (a contact plane: a sphere of infinite mass; the bed's inflow face,
  the distributor plate, is a wall), ``"periodic"`` (both faces of an axis; displacements use the
  minimum image, positions are wrapped into the box after every step) or ``"open"`` (an outflow face:
  a sphere whose centre crosses it is flagged in ``ParticleState.escaped``, never dropped silently).
* Neighbour slots hold particle ids; the empty slot is ``n`` (one past the last particle). A pair's
  contact history lives in the slot of its lower id (``j > i``); the other slot's history is unused.
* Solid spheres: ``m = rho 4/3 pi R^3``, ``I = 2 m R^2 / 5``.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax.numpy as jnp

from ..grid import boundary

WALL = "wall"
PERIODIC = "periodic"
OPEN = "open"
FACE_KINDS = (WALL, PERIODIC, OPEN)
SEARCHES = ("auto", "cells", "all", "none")

# Bits of ParticleState.overflow (a step with any bit set must be rerun after ``reallocate``).
OVERFLOW_BITS = {
    "cell_capacity": 1,  # a cell of the cell list held more than ``cell_capacity`` spheres
    "max_neighbours": 2,  # a sphere had more than ``max_neighbours`` spheres within the cutoff
    "max_contacts": 4,  # more close pairs in one step than ``max_contacts``
    "max_wall_contacts": 8,  # more sphere–wall candidates in one step than ``max_wall_contacts``
    "stale_list": 16,  # a sphere moved more than skin/2 since the neighbour list was built
    "missed_contact": 32,  # a sphere moved farther in one step than the margin assumed (contacts may be missed)
    "radius": 64,  # a radius exceeds the scene's ``radius_max`` (cell size too small)
    "device_spheres": 128,  # a device's slab reached more spheres than ``device_spheres`` (fluidbed_jax.ib.split)
}


def wall_faces(faces) -> tuple:
    """The wall faces of per-axis ``(lo, hi)`` contact kinds as ``(axis, side)``, in the order the
    wall arrays of :class:`ParticleState` use: by axis, then side."""
    return tuple((a, s) for a in range(3) for s in range(2) if faces[a][s] == WALL)


def faces_from_bc(bc):
    """Map the fluid grid's per-face kinds (``periodic/wall/inflow/outflow``) to contact faces:
    inflow (the distributor plate) and wall -> ``"wall"``, outflow -> ``"open"``."""
    return tuple((boundary(lo).particle_face, boundary(hi).particle_face) for lo, hi in bc)


@dataclasses.dataclass(frozen=True)
class ParticleScene:
    """Static choices (hashable): they fix shapes and code paths, so changing one recompiles.

    Build it with :func:`particle_scene`, which sizes the capacities from initial positions.

    Attributes:
        n: number of spheres.
        box: ``(L_x, L_y, L_z)`` in m.
        faces: per axis ``(lo, hi)`` face kinds, see the module docstring.
        radius_max: upper bound of the radii (m); sets the cell size. Exceeding it is flagged.
        substeps: collision substeps per outer (fluid) step.
        contact_substeps: binary contact duration ``n_c`` in substeps (``t_c = n_c dt / substeps``).
        skin: neighbour-list skin (m); the list holds pairs closer than ``2 radius_max + skin``.
        search: ``"cells"`` (O(N) cell list), ``"all"`` (every pair, for a handful of spheres) or
            ``"none"`` (no sphere–sphere contacts: one sphere, or collisions switched off).
        max_neighbours: neighbour slots per sphere ``K`` (``n - 1`` for ``"all"``, 0 for ``"none"``).
        cell_capacity: spheres per cell ``M`` (cell list only).
        max_contacts: close pairs handled in the substeps of one step ``P``.
        max_wall_contacts: sphere–wall candidates handled in one step ``Q``.
        margin_factor: a sphere is assumed to move at most ``margin_factor dt (max|v| + max|a| dt)`` in
            one step (collisions can speed spheres up within a step); checked after every step.
        loop_buckets: number of compiled sizes of the substep loop (full, 1/2, 1/4, ... of the contact
            capacities); each step runs the smallest that holds its contacts.
        device_spheres: with the gas split over devices, the most spheres one device's immersed
            boundary works on (:mod:`fluidbed_jax.ib.split`); 0: every sphere (no split of the spheres).
    """

    n: int
    box: tuple
    faces: tuple
    radius_max: float
    substeps: int = 10
    contact_substeps: int = 10
    skin: float = 0.0
    search: str = "cells"
    max_neighbours: int = 0
    cell_capacity: int = 0
    max_contacts: int = 0
    max_wall_contacts: int = 0
    margin_factor: float = 2.0
    loop_buckets: int = 3
    device_spheres: int = 0

    def __post_init__(self):
        if self.n < 1:
            raise ValueError(f"n = {self.n}: need at least one sphere")
        if len(self.box) != 3 or any(L <= 0 for L in self.box):
            raise ValueError(f"box {self.box}: need three positive lengths (m)")
        if len(self.faces) != 3:
            raise ValueError(f"faces {self.faces}: need one (lo, hi) pair per axis")
        for a, (lo, hi) in enumerate(self.faces):
            for f in (lo, hi):
                if f not in FACE_KINDS:
                    raise ValueError(f"face kind {f!r} on axis {'xyz'[a]}; allowed: {FACE_KINDS}")
            if (lo == PERIODIC) != (hi == PERIODIC):
                raise ValueError(f"axis {'xyz'[a]}: periodic must be set on both faces or neither")
            if lo == PERIODIC and self.box[a] < 2 * self.cutoff:
                raise ValueError(
                    f"periodic axis {'xyz'[a]}: length {self.box[a]} m is below twice the neighbour cutoff "
                    f"{self.cutoff} m (a sphere would meet two images of one neighbour)"
                )
        if self.contact_substeps < 4:
            raise ValueError(f"contact_substeps = {self.contact_substeps}: need >= 4 (stability in dense packings)")
        if self.loop_buckets < 1:
            raise ValueError(f"loop_buckets = {self.loop_buckets}: need >= 1")
        if self.substeps < 1:
            raise ValueError(f"substeps = {self.substeps}: need >= 1")
        if self.search not in SEARCHES[1:]:
            raise ValueError(f"search {self.search!r}; allowed after sizing: {SEARCHES[1:]}")

    @property
    def periodic(self) -> tuple:
        return tuple(lo == PERIODIC for lo, _ in self.faces)

    @property
    def walls(self) -> tuple:
        """Static list of wall faces as ``(axis, side)``, side 0 = low face (x_a = 0), 1 = high."""
        return wall_faces(self.faces)

    @property
    def cutoff(self) -> float:
        return 2.0 * self.radius_max + self.skin

    @property
    def cells(self) -> tuple:
        """Cells per axis of the cell list (cell side >= cutoff)."""
        return tuple(max(1, int(math.floor(L / self.cutoff))) for L in self.box)


class Kinematics(eqx.Module):
    """The spheres' motion: ``N`` centres, velocities and spins."""

    pos: jnp.ndarray  # (N, 3) centre, m
    vel: jnp.ndarray  # (N, 3) m/s
    omega: jnp.ndarray  # (N, 3) angular velocity, rad/s


class NeighbourList(eqx.Module):
    """A neighbour list in the manner of jax-md's ``partition.NeighborList``: ``idx[i]`` holds the ids
    of the spheres within the cutoff of sphere ``i`` (``N``: an empty slot), built at the centres
    ``reference``. Its capacity is static (the width of ``idx``, ``ParticleScene.max_neighbours``);
    a build that ran out of it sets the ``cell_capacity`` or ``max_neighbours`` bit of
    :attr:`ParticleState.overflow`, and a sphere that moved more than skin/2 from ``reference`` sets
    ``stale_list``: the step is then rerun after :func:`fluidbed_jax.particles.reallocate`."""

    idx: jnp.ndarray  # (N, K) int32
    reference: jnp.ndarray  # (N, 3) centres when the list was built, m

    @property
    def capacity(self) -> int:
        return self.idx.shape[1]


class PairHistory(eqx.Module):
    """Contact histories of the listed pairs, in the neighbour slots of :class:`NeighbourList` (a pair's
    history lives in the slot of its lower id)."""

    age: jnp.ndarray  # (N, K) int32 substeps in contact (0: no contact), capped at contact_substeps
    impact: jnp.ndarray  # (N, K, 3) collision-phase tangential vector c (dimensionless)
    spring: jnp.ndarray  # (N, K, 3) enduring-phase tangential spring, m
    normal: jnp.ndarray  # (N, K, 3) contact normal frozen at impact (collision phase)


class WallHistory(eqx.Module):
    """Sphere–wall contact histories, one column per wall of ``ParticleScene.walls``."""

    age: jnp.ndarray  # (N, W) int32
    impact: jnp.ndarray  # (N, W, 3)
    spring: jnp.ndarray  # (N, W, 3) m


class ParticleState(eqx.Module):
    """Arrays only. ``N`` spheres, ``K = scene.max_neighbours``, ``W = len(scene.walls)``.

    ``pos``, ``vel`` and ``omega`` read the :class:`Kinematics`; replace them there
    (:meth:`with_kinematics`).
    """

    kinematics: Kinematics
    neighbours: NeighbourList
    pair_history: PairHistory
    wall_history: WallHistory
    escaped: jnp.ndarray  # (N,) bool: the centre crossed an open face (or went through a wall); in a bed step
    # also a sphere whose IB markers' kernel support reaches an outflow face (coupled.py)
    overflow: jnp.ndarray  # () int32 bit mask, see OVERFLOW_BITS: the neighbour list's and the step's capacities
    contacts: jnp.ndarray  # (2,) int32: close pairs and sphere–wall candidates in the last step
    max_overlap: jnp.ndarray  # () largest overlap / d (sphere–sphere or sphere–wall) at a step start since
    # the last reset (the run driver resets it every chunk): the run-time check of the contact stiffness

    @property
    def pos(self) -> jnp.ndarray:
        return self.kinematics.pos

    @property
    def vel(self) -> jnp.ndarray:
        return self.kinematics.vel

    @property
    def omega(self) -> jnp.ndarray:
        return self.kinematics.omega

    def with_kinematics(self, pos=None, vel=None, omega=None) -> "ParticleState":
        """This state with the given centres, velocities or spins (the others kept)."""
        k = self.kinematics
        new = Kinematics(k.pos if pos is None else pos, k.vel if vel is None else vel, k.omega if omega is None else omega)
        return dataclasses.replace(self, kinematics=new)


# The pre-split attribute of each ParticleState field (checkpoints of formats <= 3 name fields by
# the state's key paths, which ran through these).
LEGACY_ATTRIBUTES = {
    ("kinematics", "pos"): "pos", ("kinematics", "vel"): "vel", ("kinematics", "omega"): "omega",
    ("neighbours", "idx"): "nbr", ("neighbours", "reference"): "nbr_pos",
    ("pair_history", "age"): "age", ("pair_history", "impact"): "impact", ("pair_history", "spring"): "spring",
    ("pair_history", "normal"): "normal",
    ("wall_history", "age"): "wall_age", ("wall_history", "impact"): "wall_impact",
    ("wall_history", "spring"): "wall_spring",
}


def add_walls(history: WallHistory, walls, new_walls) -> WallHistory:
    """The wall histories of ``walls`` (``(axis, side)`` in the order of ``ParticleScene.walls``) for
    the walls ``new_walls``, a superset (a sieve added to a scene): every new wall's column empty, the
    others kept."""
    walls, new_walls = tuple(walls), tuple(new_walls)
    if history.age.shape[1] != len(walls):
        raise ValueError(f"the history has {history.age.shape[1]} walls, not the {len(walls)} of {walls}")
    missing = [w for w in walls if w not in new_walls]
    if missing:
        raise ValueError(f"walls {missing} would be removed: add_walls only adds walls")
    keep = jnp.asarray([new_walls.index(w) for w in walls], jnp.int32)

    def widen(arr):
        arr = jnp.asarray(arr)
        return jnp.zeros((arr.shape[0], len(new_walls)) + arr.shape[2:], arr.dtype).at[:, keep].set(arr)

    return WallHistory(widen(history.age), widen(history.impact), widen(history.spring))


class ParticleParams(eqx.Module):
    """Differentiable physical parameters (array leaves; changing them never recompiles).

    ``radius`` and ``density`` are scalars or (N,) arrays. ``wall_*`` default to the sphere values.
    """

    radius: jnp.ndarray = eqx.field(converter=jnp.asarray)  # m
    density: jnp.ndarray = eqx.field(converter=jnp.asarray)  # solid density, kg/m^3
    restitution: jnp.ndarray = eqx.field(converter=jnp.asarray)  # e_n, (0, 1]
    friction: jnp.ndarray = eqx.field(converter=jnp.asarray)  # mu >= 0
    tangential_restitution: jnp.ndarray = eqx.field(converter=jnp.asarray)  # beta0 in [-1, 1]
    wall_restitution: jnp.ndarray = eqx.field(converter=jnp.asarray)
    wall_friction: jnp.ndarray = eqx.field(converter=jnp.asarray)
    wall_tangential_restitution: jnp.ndarray = eqx.field(converter=jnp.asarray)
    gravity: jnp.ndarray = eqx.field(converter=jnp.asarray)  # (3,) m/s^2

    def __init__(
        self,
        radius,
        density,
        restitution=0.97,
        friction=0.1,
        tangential_restitution=0.33,
        *,
        wall_restitution=None,
        wall_friction=None,
        wall_tangential_restitution=None,
        gravity=(0.0, 0.0, -9.81),
    ):
        self.radius = radius
        self.density = density
        self.restitution = restitution
        self.friction = friction
        self.tangential_restitution = tangential_restitution
        self.wall_restitution = restitution if wall_restitution is None else wall_restitution
        self.wall_friction = friction if wall_friction is None else wall_friction
        self.wall_tangential_restitution = (
            tangential_restitution if wall_tangential_restitution is None else wall_tangential_restitution
        )
        self.gravity = gravity

    def radii(self, n: int, dtype) -> jnp.ndarray:
        return jnp.broadcast_to(jnp.asarray(self.radius, dtype), (n,))

    def masses(self, n: int, dtype) -> jnp.ndarray:
        R = self.radii(n, dtype)
        return jnp.asarray(self.density, dtype) * (4.0 / 3.0 * math.pi) * R**3

    def inertia(self, n: int, dtype) -> jnp.ndarray:
        R = self.radii(n, dtype)
        return 0.4 * self.masses(n, dtype) * R * R


def check_params(params: ParticleParams):
    """Host-side validation of concrete parameter values (ValueError naming the field)."""
    import numpy as np

    def val(name):
        return np.asarray(getattr(params, name))

    for name in ("radius", "density"):
        if np.any(val(name) <= 0):
            raise ValueError(f"{name} must be > 0, got {val(name)}")
    for name in ("restitution", "wall_restitution"):
        v = val(name)
        if np.any(v <= 0) or np.any(v > 1):
            raise ValueError(f"{name} = {v}: must lie in (0, 1]")
    for name in ("friction", "wall_friction"):
        if np.any(val(name) < 0):
            raise ValueError(f"{name} = {val(name)}: must be >= 0")
    for name in ("tangential_restitution", "wall_tangential_restitution"):
        v = val(name)
        if np.any(v < -1) or np.any(v > 1):
            raise ValueError(f"{name} = {v}: must lie in [-1, 1]")
    if val("gravity").shape != (3,):
        raise ValueError(f"gravity must have shape (3,), got {val('gravity').shape}")
