"""Config -> static :class:`Scene` (what the step contains) + initial state + parameters.

The Scene is frozen and hashable: it decides shapes and code paths at trace time, and is the
cache key of compiled steps (:func:`fluidbed_jax.simulate.compiled_chunk`). Physical numbers live in
parameter pytrees of arrays, so a sweep over them reuses the compiled step.

"Skip what a scene doesn't need" is decided here, once: :func:`fluidbed_jax.models.model_for_config`
picks the config's model (:mod:`fluidbed_jax.models`: the gas alone, fixed or prescribed spheres, the
DNS bed, granular, CFD-DEM), which builds the scene and holds it. This module computes the spheres'
start positions (a lattice, random sequential addition, a file, or a packing settled under gravity
and cached) and passes them to the model, whose ``from_config(cfg, positions)`` is pure and cheap.

One sphere, or ``collisions.search = "none"``, compiles no neighbour search.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .config import Config, ConfigError
from .grid import PERIODIC
from .models import MODELS as MODELS
from .models import GranularParams as GranularParams
from .models import GranularState as GranularState
from .models import Scene as Scene
from .models import clock as clock
from .models import fluid_of as fluid_of
from .models import model_for_config
from .models import model_of_state as model_of_state
from .models import model_of as model_of
from .models import particles_of as particles_of
from .models._common import fluid_params_from_config as fluid_params_from_config
from .models._common import initial_fluid_state as initial_fluid_state
from .models._common import particle_faces as particle_faces
from .models._common import particle_params_from_config as particle_params_from_config
from .models._common import taylor_green_fields as taylor_green_fields
from .particles import faces_from_bc
from .sharding import sharded_step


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


def cached_packing(cfg: Config) -> np.ndarray | None:
    """The packing cached at :func:`packing_path` if its protocol file matches this config's, else None.

    Raises ConfigError for a user's ``positions_file`` without a protocol file: settling anew would
    overwrite it."""
    path = packing_path(cfg)
    meta_path = path.with_suffix(".json")
    pt = cfg.particles
    if not path.is_file():
        return None
    x = np.load(path)
    try:
        meta = json.loads(meta_path.read_text()) if meta_path.is_file() else None
    except (OSError, ValueError):
        meta = None
    # a cache without its protocol file was written by the default protocol (friction 0.1, e 0.5)
    legacy = meta is None and pt.packing_friction == 0.1 and pt.packing_restitution == 0.5
    if x.shape == (pt.count, 3) and (legacy or meta == packing_protocol(cfg)):
        return x
    if meta is None and pt.positions_file:  # a file of the user's, not a cache of ours: never overwritten
        raise ConfigError(
            f"particles.positions_file = {pt.positions_file!r} exists without the packing protocol file "
            f"{str(meta_path)!r}: with particles.init = 'packed' it would be settled anew and overwritten. "
            "Use particles.init = 'file' to start from it, or leave positions_file empty to cache the "
            "packing beside the run's output")
    return None


def packed_positions(cfg: Config) -> np.ndarray:
    """A packed bed settled under gravity in the config's box (granular only, always in float64, with
    ``particles.packing_restitution`` and ``packing_friction``), cached in a .npy file with its
    protocol beside it (``.json``); a cache made by another protocol is settled anew and replaced."""
    from .particles import settle_packing

    x = cached_packing(cfg)
    if x is not None:
        return x
    path = packing_path(cfg)
    meta_path = path.with_suffix(".json")
    pt = cfg.particles
    protocol = packing_protocol(cfg)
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


def scene_from_config(cfg: Config, positions=None) -> Scene:
    """The scene of the config's model (:func:`fluidbed_jax.models.model_for_config`). ``positions``
    (N, 3) m size a free-sphere scene's capacities (default: the config's start,
    :func:`initial_positions`); a scene of fixed spheres or gas alone does not need them."""
    model = model_for_config(cfg)
    if positions is None and model.scene_needs_positions:
        positions = initial_positions(cfg)
    return model.from_config(cfg, positions)


def make_step(scene: Scene):
    """The pure step ``(state, params) -> state`` of a scene (its model's); on ``scene.devices > 1``
    devices with the fields split into slabs (:mod:`fluidbed_jax.sharding`)."""
    step = scene.model.step(scene)
    if scene.devices > 1:
        step = sharded_step(step, scene.devices, scene.shard_axis)
    return step


def with_time_origin(params, origin: float, scene: Scene):
    """``params`` whose clock reads ``origin + step * dt`` (the fluid's or the granular model's
    ``time_origin``; CFD-DEM reads its fluid's): a run continued with another ``run.dt`` goes on from
    its checkpoint's time."""
    return scene.model.with_time_origin(params, origin)


def params_from_config(cfg: Config, scene: Scene):
    """The parameter pytree of a scene's model, from the config (array leaves: differentiable)."""
    return scene.model.params(cfg, scene)


def initial_state(cfg: Config, scene: Scene, positions=None):
    """The initial state of a scene (``positions`` (N, 3) overrides ``particles.init``)."""
    if positions is None and scene.model.has_spheres:
        positions = initial_positions(cfg)
    return scene.model.init(cfg, scene, positions)

