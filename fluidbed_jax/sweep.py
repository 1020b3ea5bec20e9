"""Batch sweeps: the product of config values, vmapped where members share a compiled scene.

    ds = sweep(cfg, {"boundary.inflow_velocity": [0.45, 0.5], "collisions.substeps": [10, 20]}, steps=2000)

Members are the Cartesian product of the listed values (the last key varies fastest). Keys that are
array leaves of the parameters (:data:`fluidbed_jax.sensitivity.PARAMETERS`) or a start
(``particles.seed``) are swept as :mod:`fluidbed_jax.ensemble` members: one compiled, vmapped chunk
per group. Any other key (grid, substeps, schemes, counts) decides shapes or code paths: members are
grouped by the values of those keys, each group compiled once. A group whose members turn out to
need different scenes (seeds that size the neighbour capacities differently) runs member by member.
The result is one Dataset with dims ``(member, time)``, every swept key a coordinate along
``member``, and attrs ``config`` (the base config as JSON) and ``sweep`` (the swept values).
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import xarray as xr

from .config import Config, ConfigError
from .ensemble import START_KEYS, run_ensemble
from .sensitivity import PARAMETERS


def members_of(sets: dict) -> list[dict]:
    """The product of ``{key: [values]}`` as a list of ``{key: value}`` (the last key fastest)."""
    if not sets:
        raise ConfigError("a sweep needs at least one --set KEY=V1,V2,...")
    for k, v in sets.items():
        if not isinstance(v, (list, tuple)) or len(v) == 0:
            raise ConfigError(f"sweep key {k!r}: needs a non-empty list of values")
    keys = list(sets)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(sets[k] for k in keys))]


def sweep(cfg: Config, sets: dict, steps: int | None = None, every: int | None = None, progress=None,
          share: tuple[int, int] = (0, 1)) -> xr.Dataset:
    """Run every member of the product ``sets`` for ``steps`` steps; diagnostics every ``every`` steps.

    Each member's config is validated before anything runs (a bad value is refused by name).
    ``progress(done, total)`` is called after each group. ``share = (i, n)``: run only the members
    ``i, i + n, i + 2 n, ...`` (process ``i`` of ``n``; :func:`merge_shares` joins the ``n`` results
    into the whole sweep's).
    """
    everyone = members_of(sets)
    index, count = share
    mine = list(range(index, len(everyone), count))
    members = [everyone[i] for i in mine]
    if cfg.run.devices > 1 or "run.devices" in sets:
        raise ConfigError("run.devices: a sweep runs its members on one device (set run.devices = 1)")
    if cfg.run.processes > 1 or "run.processes" in sets:
        raise ConfigError("run.processes: a sweep splits its members over processes with fluidbed sweep --processes N, "
                          "not a run over several (set run.processes = 1)")
    for m in everyone:
        cfg.replace(m)  # validates: fails before any compilation
    dynamic = [k for k in sets if k in PARAMETERS or k in START_KEYS]
    static = [k for k in sets if k not in dynamic]
    groups: dict[tuple, list[int]] = {}
    for i, m in enumerate(members):
        groups.setdefault(tuple(m[k] for k in static), []).append(i)
    parts: list[tuple[list[int], xr.Dataset]] = []
    done = 0
    for values, idx in groups.items():
        base = cfg.replace(dict(zip(static, values)))
        varied = {k: [members[i][k] for i in idx] for k in dynamic}
        try:
            parts.append((idx, run_ensemble(base, varied, steps=steps, every=every)))
        except ConfigError as exc:
            if "needs another scene" not in str(exc):
                raise
            for i in idx:
                parts.append(([i], run_ensemble(base, {k: [members[i][k]] for k in dynamic}, steps=steps, every=every)))
        done += len(idx)
        if progress is not None:
            progress(done, len(members))
    order = np.argsort([i for idx, _ in parts for i in idx])
    ds = xr.concat([p.drop_vars(dynamic, errors="ignore") for _, p in parts], dim="member").isel(member=order)
    ds = ds.assign_coords({k: ("member", np.asarray([m[k] for m in members])) for k in sets})
    if count > 1:
        ds = ds.assign_coords(member_index=("member", np.asarray(mine)))
    ds.attrs = {"config": json.dumps(cfg.to_dict()), "sweep": json.dumps({k: list(v) for k, v in sets.items()}),
                "wall_s": float(sum(p.attrs["wall_s"] for _, p in parts)),
                "compile_s": float(sum(p.attrs["compile_s"] for _, p in parts)), "compiled_groups": len(parts)}
    return ds


def merge_shares(shares: list[xr.Dataset]) -> xr.Dataset:
    """The whole sweep from the results of :func:`sweep` with ``share = (i, n)`` for every ``i``:
    members in the product's order; ``wall_s``, ``compile_s`` and ``compiled_groups`` summed over
    the processes (each compiles its own groups)."""
    # string coordinates as objects: numpy would keep the first share's width ('crank-ni')
    shares = [p.assign_coords({k: p[k].astype(object) for k in p.coords if p[k].dtype.kind in "US"}) for p in shares]
    ds = xr.concat(shares, dim="member")
    ds = ds.isel(member=np.argsort(ds["member_index"].values)).drop_vars("member_index")
    ds = ds.assign_coords({k: ("member", np.asarray(ds[k].values.tolist())) for k in ds.coords if ds[k].dtype == object})
    ds.attrs = dict(shares[0].attrs)
    for k, kind in (("wall_s", float), ("compile_s", float), ("compiled_groups", int)):
        ds.attrs[k] = kind(sum(kind(p.attrs[k]) for p in shares))
    return ds
