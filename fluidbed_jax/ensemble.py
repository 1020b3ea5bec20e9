"""Ensembles: independent members of one scene advanced together by ``jax.vmap`` in one compiled call.

    ds = run_ensemble(cfg, {"boundary.inflow_velocity": [0.4, 0.5, 0.6]}, steps=2000, every=100)

Members differ in physical parameters (the differentiable keys of
:data:`fluidbed_jax.sensitivity.PARAMETERS`: array leaves, so one compilation serves all values) and/or
in their start (``particles.seed``). All members must give the same static scene: with spheres, the
neighbour and contact capacities are sized from the initial positions, so different seeds usually
give different scenes and are refused with that reason (as is ``particles.diameter``, which sizes
the markers and cells). The
members' states and parameters are stacked along a leading axis and the model's chunk is vmapped
over it; the result is an :class:`xarray.Dataset` of the model's diagnostics with dimensions
``(member, time)`` and each varied key as a coordinate along ``member``.
"""

from __future__ import annotations

import dataclasses
import time as _time

import jax
import jax.numpy as jnp
import numpy as np
import xarray as xr

from .config import Config, ConfigError
from .driver import final
from .models import model_for_config
from .scene import (
    initial_state,
    make_step,
    params_from_config,
    scene_from_config,
)
from .sensitivity import allowed_keys
from .simulate import scene_diagnostics

START_KEYS = ("particles.seed",)


def _check_members(cfg: Config, members: dict) -> int:
    if not members:
        return 1  # one member: the config itself
    sizes = {k: len(v) for k, v in members.items()}
    if len(set(sizes.values())) != 1:
        raise ConfigError(f"ensemble keys must list the same number of values; got {sizes}")
    model = model_for_config(cfg)
    kind = model.name
    for key in members:
        if key not in START_KEYS and key not in model.differentiable:
            allowed = allowed_keys(model) + list(START_KEYS)
            raise ConfigError(f"ensemble key {key!r}: not a parameter or start of a {kind} run; allowed: {', '.join(allowed)}")
    return next(iter(sizes.values()))


def member_inputs(cfg: Config, members: dict):
    """``(scene, states, params)``: the members' initial states and parameters stacked on axis 0."""
    m = _check_members(cfg, members)
    scene = scene_from_config(cfg)
    states, params = [], []
    for i in range(m):
        # each member's config is validated on its own (CFL, closure ranges, ...): a faster inflow
        # may need a smaller dt than the common config's
        ci = cfg.replace({k: v[i] for k, v in members.items()})
        if scene_from_config(ci) != scene:
            raise ConfigError(f"ensemble member {i} ({ {k: v[i] for k, v in members.items()} }): needs another scene "
                              "(shapes or capacities); members must share one compiled scene")
        states.append(initial_state(ci, scene))
        params.append(params_from_config(ci, scene))
    stack = lambda xs: jax.tree.map(lambda *a: jnp.stack(a), *xs)  # noqa: E731
    return scene, stack(states), stack(params)


def _check_members_ok(model, states, diags: dict, step: int) -> None:
    """Stop on what the run driver stops on: non-finite diagnostics, capacity overflow, escapes."""
    from .simulate import SimulationError

    bad = [name for name, x in diags.items() if not np.all(np.isfinite(x))]
    if bad:
        members = sorted({int(i) for name in bad for i in np.nonzero(~np.isfinite(diags[name]))[0]})
        raise SimulationError(f"ensemble step {step}: non-finite {', '.join(bad)} in member(s) {members}")
    ps = model.particle_state(states)
    if ps is not None:
        over = np.nonzero(np.asarray(ps.overflow) != 0)[0]
        if over.size:
            raise SimulationError(f"ensemble step {step}: member(s) {over.tolist()} overflowed a neighbour or contact capacity; "
                                  "run them one at a time (the run driver reallocates)")
        esc = np.nonzero(np.any(np.asarray(ps.escaped), axis=-1))[0]
        if esc.size:
            raise SimulationError(f"ensemble step {step}: spheres of member(s) {esc.tolist()} left the box")


def _one_bucket(scene):
    """The scene with the collision resolver's substep loop compiled at one size: under vmap a switch
    on a per-member index runs every branch, so the smaller buckets would only add work."""
    ps = scene.particles
    if ps is None or ps.loop_buckets == 1:
        return scene
    return dataclasses.replace(scene, particles=dataclasses.replace(ps, loop_buckets=1))


def ensemble_chunk(scene, n: int):
    """jit ``(states, params) -> (states, diagnostics (member,))``: ``n`` steps of stacked members."""
    scene = _one_bucket(scene)
    run = final(make_step(scene), n)
    diag = scene_diagnostics(scene)

    def one(state, p):
        state = run(state, p)
        return state, diag(state, p)

    return jax.jit(jax.vmap(one))


def run_ensemble(cfg: Config, members: dict, steps: int | None = None, every: int | None = None) -> xr.Dataset:
    """Advance the members ``steps`` steps (default ``run.steps``) and return their diagnostics.

    Args:
        cfg: the common config. members: ``{key: [value per member]}`` (see the module docstring).
        steps: steps to run. every: keep the diagnostics of every ``every``-th step (default ``run.chunk``).

    Returns:
        Dataset with one variable per diagnostic, dims ``("member", "time")``; coords ``time`` (s),
        ``step`` and one per varied key along ``member``; attrs ``wall_s``, ``compile_s``.
    """
    n = cfg.run.steps if steps is None else int(steps)
    k = cfg.run.chunk if every is None else int(every)
    if n < 1 or k < 1 or n % k:
        raise ConfigError(f"ensemble: steps = {n} must be a positive multiple of every = {k}")
    scene, states, params = member_inputs(cfg, members)
    chunk = ensemble_chunk(scene, k)
    t0 = _time.perf_counter()
    compiled = chunk.lower(states, params).compile()
    compile_s = _time.perf_counter() - t0
    t0 = _time.perf_counter()
    series = []
    for c in range(n // k):
        states, d = compiled(states, params)
        series.append({name: np.asarray(x) for name, x in d.items()})
        _check_members_ok(scene.model, states, series[-1], (c + 1) * k)
    wall = _time.perf_counter() - t0
    names = list(series[0])
    steps_kept = k * np.arange(1, n // k + 1)
    data = {name: (("member", "time"), np.stack([s[name] for s in series], axis=1)) for name in names}
    coords = {"time": steps_kept * cfg.run.dt, "step": ("time", steps_kept)}
    coords.update({key: ("member", np.asarray(v)) for key, v in members.items()})
    return xr.Dataset(data, coords=coords, attrs={"wall_s": wall, "compile_s": compile_s, "steps": n})
