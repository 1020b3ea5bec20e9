"""Start files: a run's state at one instant, small enough to keep beside the configs.

A run file's checkpoint restarts a run exactly, but the gas fields make it tens of MB (the paper's
bed in the tall box: 46 MB). A *start file* (``.npz``, written by ``fluidbed export-start``) keeps
the spheres' state exactly (positions, velocities, spins, contact histories: every non-gas field of
the checkpoint, at the run's precision) and the gas on a grid ``coarsen`` times coarser, in float16:

* a face velocity (``u`` on x faces, its tendency likewise) keeps every ``coarsen``-th face plane
  normal to it (the coarse grid's faces are fine faces) averaged over the ``coarsen**2`` fine faces
  of each coarse face: the flux through every coarse face is kept, so the coarse field is as
  divergence-free as the fine one;
* the pressure is averaged over the ``coarsen**3`` fine cells of each coarse cell.

``fluidbed run CONFIG --restart START.npz`` rebuilds the fine fields by linear interpolation
between the coarse values (along and across each face's normal; clamped at the box's edges) and
continues from the start's step and time into a new run file; the IB markers' carried force starts
from zero, as in a new run. The first step's projection makes the interpolated velocity
divergence-free, and the immersed boundary re-imposes the no-slip condition at the spheres: what
is lost is the gas's structure below ``coarsen`` cells, the pore-scale flow between the spheres,
which the viscous and IB terms rebuild within a few pore-scale viscous times (``(2h)**2 / nu``,
~6 ms at d/6.5 in air). The gas carries a negligible share of a gas-fluidized bed's momentum
(density ratio ~800), so the spheres go on from their exact state.

A start is a join in a run, not a bitwise restart: the run from it is statistically, not
bitwise, the uninterrupted run's continuation. A run continued across machines whose run files are
lost keeps each segment's start here and its analysis, and says where the joins are.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .io import RunFileError, read_checkpoint

START_FORMAT = 1
# gas field -> the axis its values are staggered along (None: cell centres)
GAS_FIELDS = {"u": 0, "v": 1, "w": 2, "p": None, "tendency_u": 0, "tendency_v": 1, "tendency_w": 2}
# fields a start does not keep: a restart from it starts them as a new run does
DROPPED_FIELDS = ("marker_force",)


def _block_mean(a: np.ndarray, axis: int, c: int) -> np.ndarray:
    shape = a.shape[:axis] + (a.shape[axis] // c, c) + a.shape[axis + 1:]
    return a.reshape(shape).mean(axis=axis + 1)


def restrict(a: np.ndarray, stagger: int | None, c: int) -> np.ndarray:
    """The coarse field of a fine one: faces normal to ``stagger`` sampled every ``c``-th plane and
    averaged over the ``c`` fine faces across; cell values averaged over ``c`` along every other axis."""
    a = np.asarray(a, np.float64)
    for ax in range(3):
        if ax == stagger:
            a = np.take(a, np.arange(0, a.shape[ax], c), axis=ax)
        else:
            a = _block_mean(a, ax, c)
    return a


def _lerp_axis(a: np.ndarray, axis: int, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """``a`` (sampled at ``src`` along ``axis``) linearly interpolated to ``dst``, clamped at the ends."""
    if len(src) == 1:
        return np.repeat(a, len(dst), axis=axis)
    x = np.clip(dst, src[0], src[-1])
    i = np.clip(np.searchsorted(src, x, side="right") - 1, 0, len(src) - 2)
    w = (x - src[i]) / (src[i + 1] - src[i])
    shape = [1] * a.ndim
    shape[axis] = len(dst)
    w = w.reshape(shape)
    return np.take(a, i, axis=axis) * (1.0 - w) + np.take(a, i + 1, axis=axis) * w


def prolong(a: np.ndarray, stagger: int | None, c: int, cells) -> np.ndarray:
    """The fine field (``cells`` cells; faces along ``stagger``) of a coarse one, in units of the fine
    spacing: coarse faces at fine faces ``0, c, 2c, ...``, coarse centres at ``c (I + 1/2)``."""
    for ax in range(3):
        n = cells[ax]
        if ax == stagger:
            src, dst = np.arange(a.shape[ax]) * float(c), np.arange(n + 1, dtype=float)
        else:
            src, dst = (np.arange(a.shape[ax]) + 0.5) * c, np.arange(n) + 0.5
        a = _lerp_axis(a, ax, src, dst)
    return a


def _check_coarsen(cells, c: int, what: str) -> None:
    if c < 1 or any(n % c for n in cells):
        raise RunFileError(f"{what}: --coarsen {c} must be a positive integer that divides every cell count {list(cells)}")


def _encode(a: np.ndarray) -> tuple[np.ndarray, float]:
    """float16 of ``a / scale`` (``scale``: the largest magnitude, 1 for a zero field): a relative
    precision of 2**-11 of the field's largest value, whatever its units."""
    scale = float(np.max(np.abs(a))) or 1.0
    return (a / scale).astype(np.float16), scale


def write_start(run_path, out, coarsen: int = 2) -> dict:
    """Write the start file ``out`` from the checkpoint of the run file ``run_path``; returns what it
    holds (step, time, sizes). Refuses an existing ``out``, a cell count ``coarsen`` does not divide."""
    out = Path(out)
    if out.suffix != ".npz":
        raise RunFileError(f"start file {str(out)!r}: must end with .npz")
    if out.exists():
        raise RunFileError(f"start file {str(out)!r} exists: choose another name (starts are kept, not replaced)")
    arrays, config, attrs = read_checkpoint(run_path, with_attrs=True)
    if attrs.get("checkpoint_format") is not None and int(attrs["checkpoint_format"]) < 4:
        raise RunFileError(f"run file {str(run_path)!r}: checkpoint format {attrs['checkpoint_format']} is too old "
                           "for a start (restart it once with this version first)")
    cells = tuple(config["domain"]["cells"])
    _check_coarsen(cells, coarsen, f"run file {str(run_path)!r}")
    keep, scales = {}, {}
    for name, a in arrays.items():
        if name in DROPPED_FIELDS:
            continue
        if name in GAS_FIELDS and np.ndim(a) == 3:
            keep[f"gas_{name}"], scales[name] = _encode(restrict(a, GAS_FIELDS[name], coarsen))
        else:
            keep[f"exact_{name}"] = np.asarray(a)
    t, step = float(np.asarray(arrays["time"])), int(np.asarray(arrays["step"]))
    meta = {"start_format": START_FORMAT, "coarsen": coarsen, "scales": scales, "cells": list(cells),
            "time": t, "step": step, "run_file": str(run_path),
            "attrs": {k: (v if isinstance(v, str) else np.asarray(v).tolist()) for k, v in attrs.items()}}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".partial.npz")
    np.savez_compressed(tmp, config=np.asarray(json.dumps(config)), meta=np.asarray(json.dumps(meta)), **keep)
    tmp.replace(out)
    return {"path": str(out), "step": step, "time": t, "coarsen": coarsen, "bytes": out.stat().st_size,
            "gas_fields": sorted(scales), "dropped": [n for n in DROPPED_FIELDS if n in arrays]}


def is_start_file(path) -> bool:
    return Path(path).suffix == ".npz"


def read_start(path):
    """``(arrays, config, attrs, dropped)`` of a start file: the checkpoint arrays a restart needs, the
    gas at full resolution; ``dropped``: the stable names a restart starts afresh."""
    path = Path(path)
    if not path.is_file():
        raise RunFileError(f"start file {str(path)!r}: not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            config = json.loads(str(z["config"]))
            meta = json.loads(str(z["meta"]))
            stored = {k: np.asarray(z[k]) for k in z.files if k not in ("config", "meta")}
    except (OSError, ValueError, KeyError) as exc:
        raise RunFileError(f"start file {str(path)!r}: not a fluidbed start file ({exc})") from None
    if meta.get("start_format") != START_FORMAT:
        raise RunFileError(f"start file {str(path)!r}: start_format {meta.get('start_format')!r}, this version reads {START_FORMAT}")
    c, cells = int(meta["coarsen"]), tuple(meta["cells"])
    arrays = {}
    for key, a in stored.items():
        kind, _, name = key.partition("_")
        if kind == "exact":
            arrays[name] = a
        elif kind == "gas":
            arrays[name] = prolong(a.astype(np.float64) * meta["scales"][name], GAS_FIELDS[name], c, cells)
    attrs = dict(meta["attrs"])
    return arrays, config, attrs, tuple(DROPPED_FIELDS)


def describe(path) -> dict:
    """Step, time, coarsening and source run of a start file (without rebuilding its gas)."""
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
    return {k: meta[k] for k in ("time", "step", "coarsen", "run_file")}
