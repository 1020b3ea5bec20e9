"""Config -> static :class:`Scene` (what the step contains) + initial state + parameters.

The Scene is frozen and hashable: it decides shapes and code paths at trace time, and is the
cache key of compiled steps (:func:`fluidbed_jax.simulate.compiled_chunk`). Physical numbers live in
parameter pytrees of arrays, so a sweep over them reuses the compiled step.

"Skip what a scene doesn't need" is decided here, once. Each scene kind is a :class:`Model` of the
registry :data:`MODELS` (state and params pytrees, ``init``, ``step``, diagnostics); the driver,
restart and CLI look the model up instead of switching on names:

=============  ============================  ==================  ================  ======================
kind           scene                          state               params            step
=============  ============================  ==================  ================  ======================
``fluid``      fluid only                     ``FluidState``      ``FluidParams``   fluid step
``ib``         fixed / prescribed spheres     ``IBState``         ``IBParams``      fluid + IB (stencils
                                                                                    precomputed if fixed)
``bed``        free spheres                   ``BedState``        ``BedParams``     fluid + IB + Newton–
                                                                                    Euler + collisions
``granular``   no fluid                       ``GranularState``   ``GranularParams``  collisions only
``cfd-dem``    unresolved (closure drag)      ``CFDDEMState``     ``CFDDEMParams``  volume-averaged gas +
                                                                                    closure + collisions
=============  ============================  ==================  ================  ======================

One sphere, or ``collisions.search = "none"``, compiles no neighbour search.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .cfd_dem import CFDDEMParams, CFDDEMScene, CFDDEMState, make_cfd_dem_step
from .cfd_dem import init_state as init_cfd_dem_state
from .config import Config, ConfigError
from .coupled import BedParams, BedState, init_bed_state, make_bed_step
from .fluid.operators import apply_velocity_bc
from .fluid.poisson import default_poisson_method
from .fluid.step import FluidParams, FluidState, make_fluid_step, zero_state
from .grid import PERIODIC, Grid
from .ib import (
    IBParams,
    IBScene,
    IBState,
    MarkerLayout,
    Spheres,
    auto_marker_count,
    init_ib_state,
    make_ib_step,
)
from .particles import (
    ParticleParams,
    ParticleScene,
    ParticleState,
    faces_from_bc,
    init_state,
    make_advance,
    particle_scene,
)
from .sharding import SHARD_AXES, DeviceError, device_mesh, sharded_step


@dataclasses.dataclass(frozen=True)
class Scene:
    grid: Grid
    precision: str = "float32"
    viscous: str = "explicit"
    poisson: str = "dense"
    mean_flow_axes: tuple = ()
    hold_particle_mean: bool = False
    fluid: bool = True
    ib: IBScene | None = None
    particles: ParticleScene | None = None
    cfd_dem: CFDDEMScene | None = None
    devices: int = 1  # the fields split over this many devices (fluidbed_jax.sharding)
    shard_axis: int = 0  # ... along this axis (0 = x, 1 = y)

    @property
    def dtype(self):
        return jnp.float64 if self.precision == "float64" else jnp.float32

    @property
    def kind(self) -> str:
        """``"fluid"``, ``"ib"`` (fixed or prescribed spheres), ``"bed"`` (free spheres), ``"granular"``
        or ``"cfd-dem"`` (the unresolved model)."""
        if self.cfd_dem is not None:
            return "cfd-dem"
        if not self.fluid:
            return "granular"
        if self.ib is None:
            return "fluid"
        return "bed" if self.particles is not None else "ib"


def spheres_above_sieve(cfg: Config, x) -> np.ndarray:
    """Ids of the spheres that reach above a ``particles.top_sieve`` mesh (a contact overlap of 1 %
    of the radius allowed)."""
    box, size = cfg.particle_box(), cfg.domain.size
    R = cfg.particles.diameter / 2
    axes = [a for a in range(3) if box[a] < size[a]]
    if not axes:
        return np.zeros((0,), int)
    x = np.asarray(x)
    return np.flatnonzero(np.any(x[:, axes] + 0.99 * R > np.asarray(box)[axes], axis=1))


def particle_faces(cfg: Config):
    """The spheres' face kinds: the fluid's (:func:`faces_from_bc`), with a wall at each sieve."""
    faces = faces_from_bc(cfg.bc)
    if not (cfg.particles.top_sieve and cfg.fluid.enabled):
        return faces
    return tuple((f[0], "wall" if cfg.bc[a][1] == "outflow" else f[1]) for a, f in enumerate(faces))


# A positions file may hold a settled packing, whose contacts overlap by ~1e-4 d under the bed's
# weight; more than this fraction of d (between spheres, or with a wall) is refused.
POSITIONS_OVERLAP_TOLERANCE = 0.01


def load_positions(path: str, n: int, cfg: Config | None = None) -> np.ndarray:
    """Sphere centres (m) from a ``.npy``, ``.csv`` or whitespace-separated text file.

    With ``cfg``, also checked against its box: finite, each centre inside, and no sphere overlapping
    another or a wall by more than :data:`POSITIONS_OVERLAP_TOLERANCE` of its diameter (minimum
    image along periodic axes).
    """
    p = Path(path)
    try:
        x = np.load(p) if p.suffix == ".npy" else np.loadtxt(p, ndmin=2, delimiter="," if p.suffix == ".csv" else None)
    except (OSError, ValueError, EOFError) as exc:
        raise ConfigError(f"particles.positions_file = {path!r}: cannot be read ({exc})") from None
    if getattr(x, "shape", None) != (n, 3) or not np.issubdtype(np.asarray(x).dtype, np.number):
        raise ConfigError(f"particles.positions_file = {path!r}: holds an array of shape {getattr(x, 'shape', '?')}; "
                          f"particles.count = {n} needs ({n}, 3) numbers")
    x = np.asarray(x, np.float64)
    if cfg is not None:
        _check_positions(path, x, cfg)
    return x


def _check_positions(path: str, x: np.ndarray, cfg: Config) -> None:
    from scipy.spatial import cKDTree

    what = f"particles.positions_file = {path!r}"
    bad = np.flatnonzero(~np.all(np.isfinite(x), axis=1))
    if bad.size:
        raise ConfigError(f"{what}: row(s) {bad[:10].tolist()} are not finite")
    R = cfg.particles.diameter / 2
    tol = POSITIONS_OVERLAP_TOLERANCE * 2 * R
    L = np.asarray(cfg.domain.size, float)
    faces = faces_from_bc(cfg.bc)
    per = np.array([f[0] == PERIODIC for f in faces])
    for a in range(3):
        if per[a]:
            continue
        lo = R - tol if faces[a][0] == "wall" else 0.0
        hi = L[a] - (R - tol if faces[a][1] == "wall" else 0.0)
        out = np.flatnonzero((x[:, a] < lo) | (x[:, a] > hi))
        if out.size:
            raise ConfigError(
                f"{what}: sphere(s) {out[:10].tolist()} lie outside the box along {'xyz'[a]} (centres must be within "
                f"[{1e3 * lo:.4g}, {1e3 * hi:.4g}] mm: the box of domain.size, one radius from each wall)"
            )
    # minimum image on periodic axes; bounded axes get a box three times larger, so nothing wraps
    box = np.where(per, L, 3.0 * L)
    pairs = cKDTree(np.where(per, np.mod(x, L), x + L) % box, boxsize=box).query_pairs(2 * R - tol, output_type="ndarray")
    if len(pairs):
        i, j = pairs[0]
        d = x[i] - x[j]
        d = np.where(per, d - L * np.round(d / L), d)
        raise ConfigError(
            f"{what}: {len(pairs)} pair(s) of spheres overlap by more than {100 * POSITIONS_OVERLAP_TOLERANCE:g} % of the "
            f"diameter (e.g. spheres {int(i)} and {int(j)}, {1e3 * np.linalg.norm(d):.4g} mm apart, diameter "
            f"{1e3 * 2 * R:.4g} mm)"
        )


def initial_positions(cfg: Config) -> np.ndarray:
    """Sphere centres (m) for ``particles.init``: a jittered lattice, random sequential addition, a file,
    or a packed bed settled under gravity without fluid (saved next to the config's output and reused);
    then stretched vertically by ``particles.expand``."""
    x = _placed_positions(cfg)
    f = cfg.particles.expand
    if cfg.particles.top_sieve:
        box = cfg.particle_box()
        above = spheres_above_sieve(cfg, x)
        if above.size:
            raise ConfigError(f"particles.top_sieve = true: sphere(s) {above[:10].tolist()} start above the sieve at "
                              f"{[round(1e3 * b, 4) for b in box]} mm")
    if f == 1.0:
        return x
    R = cfg.particles.diameter / 2
    lo, hi = cfg.particle_region()
    base = float(np.min(x[:, 2]))
    x = x.copy()
    x[:, 2] = base + f * (x[:, 2] - base)  # vertical gaps grow by f, horizontal ones are kept: no overlap
    top = float(np.max(x[:, 2])) + R
    if top > hi[2] * (1 + 1e-12):
        span = top - R - base  # > 0 here: a single layer does not move
        limit = f"allowed expand <= {(hi[2] - R - base) / span * f:.4g}" if hi[2] - R > base else "the spheres start above it"
        raise ConfigError(
            f"particles.expand = {f}: the stretched bed reaches z = {top * 1e3:.3g} mm, above the region top "
            f"{hi[2] * 1e3:.3g} mm; {limit}"
        )
    return x


def _placed_positions(cfg: Config) -> np.ndarray:
    from .particles.packing import lattice_positions

    pt = cfg.particles
    n, R = pt.count, pt.diameter / 2
    lo, hi = cfg.particle_region()
    size = tuple(hi[a] - lo[a] for a in range(3))
    faces = faces_from_bc(cfg.bc)
    # inside a sub-region the region's faces act as walls for placement
    rfaces = tuple(faces[a] if (lo[a] == 0.0 and abs(hi[a] - cfg.domain.size[a]) < 1e-12 * hi[a]) else ("wall", "wall") for a in range(3))
    if pt.init == "file":
        return load_positions(pt.positions_file, n, cfg)
    if pt.init == "lattice":
        try:
            x = lattice_positions(n, R, size, rfaces, spacing=pt.lattice_spacing, seed=pt.seed)
        except ValueError as exc:
            raise ConfigError(f"particles.init = 'lattice': {exc}") from None
        return x + np.asarray(lo)
    if pt.init == "random":
        return _random_sequential(n, R, lo, hi, rfaces, pt.seed)
    return packed_positions(cfg)


def _random_sequential(n, R, lo, hi, faces, seed, tries=200000):
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    per = np.array([f[0] == PERIODIC for f in faces])
    a = np.where(per, lo, lo + R)
    b = np.where(per, hi, hi - R)
    L = hi - lo
    x = np.empty((0, 3))
    for _ in range(tries):
        if len(x) == n:
            return x
        p = rng.uniform(a, b)
        d = x - p
        d = np.where(per, d - L * np.round(d / L), d)
        if len(x) == 0 or np.min(np.sum(d * d, axis=1)) >= (2 * R) ** 2:
            x = np.vstack([x, p])
    raise ConfigError(f"particles.init = 'random': placed only {len(x)} of {n} spheres; enlarge particles.region or use 'lattice'")


def packing_path(cfg: Config) -> Path:
    if cfg.particles.positions_file:
        return Path(cfg.particles.positions_file)
    out = Path(cfg.run.output) if cfg.run.output else Path("runs") / f"{cfg.run.name}.h5"
    return out.with_name(out.stem + "_packing.npy")


def packing_protocol(cfg: Config) -> dict:
    """What determines a settled packing: the cache is reused only when all of it matches."""
    pt = cfg.particles
    return {"count": pt.count, "diameter": pt.diameter, "density": pt.density, "seed": pt.seed,
            "box": [float(x) for x in cfg.domain.size], "faces": [list(f) for f in faces_from_bc(cfg.bc)],
            "restitution": pt.packing_restitution, "friction": pt.packing_friction, "dtype": "float64"}


def packed_positions(cfg: Config) -> np.ndarray:
    """A packed bed settled under gravity in the config's box (granular only, always in float64, with
    ``particles.packing_restitution`` and ``packing_friction``), cached in a .npy file with its
    protocol beside it (``.json``); a cache made by another protocol is settled anew and replaced."""
    from .particles import settle_packing

    path = packing_path(cfg)
    meta_path = path.with_suffix(".json")
    pt = cfg.particles
    protocol = packing_protocol(cfg)
    if path.is_file():
        x = np.load(path)
        try:
            meta = json.loads(meta_path.read_text()) if meta_path.is_file() else None
        except (OSError, ValueError):
            meta = None
        # a cache without its protocol file was written by the default protocol (friction 0.1, e 0.5)
        legacy = meta is None and pt.packing_friction == 0.1 and pt.packing_restitution == 0.5
        if x.shape == (pt.count, 3) and (legacy or meta == protocol):
            return x
        if meta is None and pt.positions_file:  # a file of the user's, not a cache of ours: never overwritten
            raise ConfigError(
                f"particles.positions_file = {pt.positions_file!r} exists without the packing protocol file "
                f"{str(meta_path)!r}: with particles.init = 'packed' it would be settled anew and overwritten. "
                "Use particles.init = 'file' to start from it, or leave positions_file empty to cache the "
                "packing beside the run's output")
    faces = faces_from_bc(cfg.bc)
    faces = tuple((("wall", "wall") if f[1] == "open" else f) for f in faces)  # a lid for settling
    # the loose lattice the spheres fall from may need more height than the box has: settle in a
    # box extended upward (same cross-section), then check the packed bed fits the real one
    box = list(cfg.domain.size)
    for _ in range(6):
        try:
            # at rest: every sphere slower than 2 % of sqrt(g d) (kinetic energy < 2e-4 m g d)
            rest = 0.02 * (9.81 * pt.diameter) ** 0.5
            with jax.enable_x64(True):  # the same packing whatever the run's precision
                x = settle_packing(pt.count, pt.diameter / 2, tuple(box), faces=faces, density=pt.density, seed=pt.seed,
                                   dtype=jnp.float64, rest_speed=rest, max_time=3.0,
                                   restitution=pt.packing_restitution, friction=pt.packing_friction)
            break
        except ValueError as exc:
            if "too small" not in str(exc):
                raise ConfigError(f"particles.init = 'packed': {exc}") from None
            box[2] *= 1.5
    else:  # pragma: no cover
        raise ConfigError("particles.init = 'packed': could not place the loose start")
    top = float(np.max(x[:, 2])) + pt.diameter / 2
    if top > cfg.particle_box()[2]:
        raise ConfigError(f"particles.init = 'packed': the settled bed is {top:.4g} m high, above the spheres' box height {cfg.particle_box()[2]:g} m")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, x)
    meta_path.write_text(json.dumps(protocol))
    return x


def _particle_scene(cfg: Config, positions=None) -> ParticleScene:
    """The collision resolver's static scene, sized from ``positions`` (default: the config's start)."""
    pt = cfg.particles
    if positions is None:
        positions = initial_positions(cfg)
    return particle_scene(
        pt.count, cfg.particle_box(), particle_faces(cfg), pt.diameter / 2, positions,
        substeps=cfg.collisions.substeps, contact_substeps=cfg.collisions.contact_substeps, search=cfg.collisions.search,
    )


def scene_from_config(cfg: Config, positions=None) -> Scene:
    if cfg.run.precision == "float64" and not jax.config.jax_enable_x64:
        # float64 arrays need JAX's x64 mode; without it jnp silently makes float32.
        jax.config.update("jax_enable_x64", True)
    grid = Grid(tuple(cfg.domain.cells), tuple(cfg.domain.size), cfg.bc)
    poisson = cfg.numerics.poisson
    if poisson == "auto":
        poisson = default_poisson_method(grid)
    axes = tuple(a for a in range(3) if cfg.fluid.hold_mean_velocity and grid.periodic(a))
    ib = pscene = None
    pt = cfg.particles
    if cfg.is_cfd_dem:
        pscene = _particle_scene(cfg, positions)
        cd = CFDDEMScene(grid, pscene, cfg.cfd_dem.closure, cfg.run.precision, fixed=pt.motion == "fixed",
                         mapping=cfg.cfd_dem.mapping, smoothing_length=cfg.cfd_dem.smoothing_length)
        return Scene(grid=grid, precision=cfg.run.precision, viscous=cfg.numerics.viscous, poisson="dense",
                     particles=pscene, cfd_dem=cd)
    if cfg.has_particles:
        if cfg.fluid.enabled:
            h = grid.spacing[0]
            count = cfg.ib.markers or auto_marker_count(pt.diameter / 2, h, cfg.ib.retraction)
            # free spheres: the bed step (coupled.py) always rebuilds the stencils and ignores
            # IBScene.motion, which only selects the fixed/prescribed variants of make_ib_step
            motion = "fixed" if pt.motion == "free" else pt.motion
            ib = IBScene(pt.count, MarkerLayout(count, cfg.ib.retraction), cfg.ib.kernel, cfg.ib.iterations, motion,
                         cfg.ib.transfer, cfg.ib.scheme)
        if pt.motion == "free" or not cfg.fluid.enabled:
            pscene = _particle_scene(cfg, positions)
    if cfg.run.devices > 1:
        try:
            device_mesh(cfg.run.devices)
        except DeviceError as e:
            raise ConfigError(str(e)) from None
    return Scene(grid=grid, precision=cfg.run.precision, viscous=cfg.numerics.viscous, poisson=poisson,
                 mean_flow_axes=axes, hold_particle_mean=cfg.particles.hold_mean_velocity, fluid=cfg.fluid.enabled,
                 ib=ib, particles=pscene, devices=cfg.run.devices, shard_axis=SHARD_AXES[cfg.run.shard_axis])


class GranularState(eqx.Module):
    """Spheres without fluid, with the step counter and time the driver needs."""

    particles: ParticleState
    time: jnp.ndarray
    step: jnp.ndarray


class GranularParams(eqx.Module):
    particles: ParticleParams
    dt: jnp.ndarray = eqx.field(converter=jnp.asarray)
    time_origin: jnp.ndarray = eqx.field(converter=jnp.asarray, default=0.0)  # s, as FluidParams.time_origin


def _granular_step(scene: Scene):
    advance = make_advance(scene.particles)

    def granular(state: GranularState, params: GranularParams) -> GranularState:
        z = jnp.zeros_like(state.particles.pos)
        new = advance(state.particles, params.particles, z, z, params.dt)
        step = state.step + 1
        dtype = state.time.dtype
        return GranularState(particles=new, time=params.time_origin.astype(dtype) + step.astype(dtype) * params.dt, step=step)

    return granular


def make_step(scene: Scene):
    """The pure step ``(state, params) -> state`` of a scene (its model's, :data:`MODELS`); on
    ``scene.devices > 1`` devices with the fields split into slabs (:mod:`fluidbed_jax.sharding`)."""
    step = model_of(scene).make_step(scene)
    if scene.devices > 1:
        step = sharded_step(step, scene.devices, scene.shard_axis)
    return step


def _model_of_state(state) -> "Model":
    model = _BY_STATE_TYPE.get(type(state))
    if model is None:
        raise TypeError(f"{type(state).__name__} is not the state of a registered model ({', '.join(MODELS)})")
    return model


def fluid_of(state):
    """The :class:`FluidState` inside any model's state (``None`` for granular scenes)."""
    return _model_of_state(state).fluid(state)


def particles_of(state):
    """``(pos, vel, omega)`` of the spheres of a state, or ``None``."""
    return _model_of_state(state).particles(state)


def clock(state):
    """``(time, step)`` of any scene's state."""
    f = fluid_of(state)
    src = f if f is not None else state
    return src.time, src.step


def fluid_params_from_config(cfg: Config, dtype) -> FluidParams:
    return FluidParams(
        density=jnp.asarray(cfg.fluid.density, dtype),
        viscosity=jnp.asarray(cfg.fluid.viscosity, dtype),
        dt=jnp.asarray(cfg.run.dt, dtype),
        body_force=jnp.asarray(cfg.fluid.body_force, dtype),
        inflow_velocity=jnp.asarray(cfg.boundary.inflow_velocity, dtype),
        inflow_ramp_time=jnp.asarray(cfg.boundary.inflow_ramp_time, dtype),
        mean_velocity=jnp.asarray(cfg.fluid.mean_velocity, dtype),
        time_origin=jnp.asarray(0.0, dtype),
    )


def with_time_origin(params, origin: float):
    """``params`` whose clock reads ``origin + step * dt`` (``time_origin`` of the fluid's or the
    granular model's parameters; CFD-DEM reads its fluid's): a run continued with another ``run.dt``
    goes on from its checkpoint's time."""
    def _set(p):
        return eqx.tree_at(lambda q: q.time_origin, p, jnp.asarray(origin, jnp.result_type(p.dt)))
    if isinstance(params, (FluidParams, GranularParams)):
        return _set(params)
    return eqx.tree_at(lambda q: q.fluid, params, _set(params.fluid))


def particle_params_from_config(cfg: Config, dtype) -> ParticleParams:
    pt = cfg.particles
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return ParticleParams(
        f(pt.diameter / 2), f(pt.density), f(pt.restitution), f(pt.friction), f(pt.tangential_restitution),
        wall_restitution=None if pt.wall_restitution == -1.0 else f(pt.wall_restitution),
        wall_friction=None if pt.wall_friction == -1.0 else f(pt.wall_friction),
        wall_tangential_restitution=None if pt.wall_tangential_restitution == -2.0 else f(pt.wall_tangential_restitution),
        gravity=f(pt.gravity),
    )


def params_from_config(cfg: Config, scene: Scene):
    """The parameter pytree of a scene's model, from the config (array leaves: differentiable)."""
    return model_of(scene).params(cfg, scene)


def taylor_green_fields(grid: Grid, amplitude: float = 1.0):
    """2-D Taylor–Green vortex in x–y on a 2 pi periodic box: u = A sin x cos y, v = -A cos x sin y."""
    X = np.meshgrid(*grid.component_coords(0), indexing="ij")
    Y = np.meshgrid(*grid.component_coords(1), indexing="ij")
    u = amplitude * np.sin(X[0]) * np.cos(X[1])
    v = -amplitude * np.cos(Y[0]) * np.sin(Y[1])
    w = np.zeros(grid.component_shape(2))
    return u, v, w


def initial_fluid_state(cfg: Config, scene: Scene) -> FluidState:
    grid, dt = scene.grid, scene.dtype
    st = zero_state(grid, dt)
    init = cfg.initial
    if init.kind == "rest":
        vel = st.vel
    elif init.kind == "uniform":
        vel = tuple(jnp.full(grid.component_shape(c), init.velocity[c], dt) for c in range(3))
    else:
        vel = tuple(jnp.asarray(f, dt) for f in taylor_green_fields(grid, init.amplitude))
    inflow = jnp.asarray(cfg.boundary.inflow_velocity if cfg.boundary.inflow_ramp_time == 0 else 0.0, dt)
    vel = tuple(apply_velocity_bc(vel[c], c, grid, inflow) for c in range(3))
    return FluidState(vel=vel, p=st.p, tendency=st.tendency, time=st.time, step=st.step)


def initial_state(cfg: Config, scene: Scene, positions=None):
    """The initial state of a scene (``positions`` (N, 3) overrides ``particles.init``)."""
    return model_of(scene).init(cfg, scene, positions)


def _start_particles(cfg: Config, scene: Scene, positions):
    if positions is None:
        positions = initial_positions(cfg)
    pos = jnp.asarray(positions, scene.dtype)
    vel0 = jnp.broadcast_to(jnp.asarray(cfg.particles.velocity, scene.dtype), pos.shape)
    return pos, vel0


def _init_ib(cfg, scene, positions):
    pos, vel0 = _start_particles(cfg, scene, positions)
    sph = Spheres(pos=pos, vel=vel0, omega=jnp.zeros_like(pos))
    return init_ib_state(initial_fluid_state(cfg, scene), sph, scene.ib, scene.grid, jnp.asarray(cfg.particles.diameter / 2, scene.dtype))


def _init_bed(cfg, scene, positions):
    pos, vel0 = _start_particles(cfg, scene, positions)
    return init_bed_state(initial_fluid_state(cfg, scene), init_state(scene.particles, pos, vel0, dtype=scene.dtype), scene.ib)


def _init_cfd_dem(cfg, scene, positions):
    pos, vel0 = _start_particles(cfg, scene, positions)
    st = init_cfd_dem_state(init_state(scene.particles, pos, vel0, dtype=scene.dtype), scene.cfd_dem, cfg.particles.diameter / 2)
    fl = initial_fluid_state(cfg, scene)  # the inflow faces of a gas at rest (superficial over eps there)
    return dataclasses.replace(st, gas=dataclasses.replace(st.gas, vel=fl.vel))


def _init_granular(cfg, scene, positions):
    pos, vel0 = _start_particles(cfg, scene, positions)
    ps = init_state(scene.particles, pos, vel0, dtype=scene.dtype)
    return GranularState(particles=ps, time=jnp.zeros((), scene.dtype), step=jnp.zeros((), jnp.int32))


def _fluid_kw(scene: Scene) -> dict:
    return dict(viscous=scene.viscous, poisson=scene.poisson, mean_flow_axes=scene.mean_flow_axes)


def _sphere_triple(ps):
    return ps.pos, ps.vel, ps.omega


# ---------------------------------------------------------------------------------------------
# The models


@dataclasses.dataclass(frozen=True)
class Model:
    """One model of the gas–solid system: what a scene of this kind steps, starts from and reports.

    The driver (:mod:`fluidbed_jax.simulate`), restart and the CLI ask the scene's model for these
    instead of switching on names; a new model is one more entry of :data:`MODELS`.

    Attributes:
        name: the scene kind (``Scene.kind``).
        state: the model's state pytree class.
        make_step: ``scene -> step(state, params) -> state``, pure and jit-able.
        params: ``(cfg, scene) -> params`` pytree (physical numbers as array leaves).
        init: ``(cfg, scene, positions or None) -> state``.
        fluid: ``state -> FluidState`` (DNS), ``GasState`` (CFD-DEM, volume-averaged) or ``None``.
        particles: ``state -> (pos, vel, omega)`` of the spheres, or ``None``.
        positions_field: the checkpoint field holding the sphere centres (they decide the
            capacities of a restarted scene), or ``None``.
        diagnostics: which groups of :mod:`fluidbed_jax.simulate` diagnostics the model has:
            ``"fluid"``, ``"particles"``, ``"bed"``.
    """

    name: str
    state: type
    make_step: Callable
    params: Callable
    init: Callable
    fluid: Callable
    particles: Callable
    positions_field: str | None
    diagnostics: tuple[str, ...]


MODELS: dict[str, Model] = {
    m.name: m
    for m in (
        Model(
            "fluid", FluidState,
            lambda sc: make_fluid_step(sc.grid, sc.dtype, **_fluid_kw(sc)),
            lambda cfg, sc: fluid_params_from_config(cfg, sc.dtype),
            lambda cfg, sc, positions: initial_fluid_state(cfg, sc),
            lambda st: st, lambda st: None, None, ("fluid",),
        ),
        Model(
            "ib", IBState,
            lambda sc: make_ib_step(sc.grid, sc.dtype, sc.ib, **_fluid_kw(sc)),
            lambda cfg, sc: IBParams(fluid=fluid_params_from_config(cfg, sc.dtype), radius=jnp.asarray(cfg.particles.diameter / 2, sc.dtype)),
            _init_ib,
            lambda st: st.fluid, lambda st: _sphere_triple(st.spheres), "spheres_pos", ("fluid", "particles"),
        ),
        Model(
            "bed", BedState,
            lambda sc: make_bed_step(sc.grid, sc.dtype, sc.ib, sc.particles, hold_particle_mean=sc.hold_particle_mean, **_fluid_kw(sc)),
            lambda cfg, sc: BedParams(fluid=fluid_params_from_config(cfg, sc.dtype), particles=particle_params_from_config(cfg, sc.dtype)),
            _init_bed,
            lambda st: st.fluid, lambda st: _sphere_triple(st.particles), "particles_pos", ("fluid", "particles", "bed", "contacts"),
        ),
        Model(
            "cfd-dem", CFDDEMState,
            lambda sc: make_cfd_dem_step(sc.cfd_dem),
            lambda cfg, sc: CFDDEMParams(fluid=fluid_params_from_config(cfg, sc.dtype), particles=particle_params_from_config(cfg, sc.dtype),
                                         drag_scale=jnp.asarray(cfg.cfd_dem.drag_scale, sc.dtype),
                                         correction=jnp.asarray(cfg.cfd_dem.correction, sc.dtype)),
            _init_cfd_dem,
            lambda st: st.gas, lambda st: _sphere_triple(st.particles), "particles_pos", ("fluid", "particles", "bed", "contacts"),
        ),
        Model(
            "granular", GranularState,
            _granular_step,
            lambda cfg, sc: GranularParams(particles=particle_params_from_config(cfg, sc.dtype), dt=jnp.asarray(cfg.run.dt, sc.dtype),
                                           time_origin=jnp.asarray(0.0, sc.dtype)),
            _init_granular,
            lambda st: None, lambda st: _sphere_triple(st.particles), "particles_pos", ("particles", "contacts"),
        ),
    )
}
_BY_STATE_TYPE = {m.state: m for m in MODELS.values()}


def model_of(scene: Scene) -> Model:
    """The :class:`Model` that steps a scene."""
    return MODELS[scene.kind]
