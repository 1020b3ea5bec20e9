"""Run files: netCDF4/HDF5 (via h5netcdf) written chunk by chunk, reopened as ``xarray.Dataset``.

Schema (root group; see docs/schema.md):

* dims ``x, y, z`` (cell centres, m), ``xf, yf, zf`` (faces, m; ``N`` along periodic axes, ``N + 1``
  along bounded ones), ``time`` (snapshots, unlimited), ``diag_time`` (diagnostics, unlimited);
* ``u(time, xf, y, z)``, ``v(time, x, yf, z)``, ``w(time, x, y, zf)`` in m/s, ``p(time, x, y, z)`` in Pa;
* diagnostics ``<name>(diag_time)`` and ``diag_step(diag_time)``; ``step(time)`` for snapshots;
* attrs: ``config`` (the full config as JSON: reproduce the run with ``load_config(json.loads(...))``),
  ``fluidbed_version``, ``grid_bc``, ``precision``.

Group ``checkpoint`` holds the complete state after the last finished chunk (overwritten in place after
every chunk, only once the chunk is known to be finite), which ``--restart`` continues from.
The file is opened and closed around every chunk, so a killed run keeps every finished chunk.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import h5netcdf
import numpy as np
import xarray as xr

from .grid import AXES, Grid

SNAPSHOT_DIM = "time"
DIAG_DIM = "diag_time"
CENTRE_DIMS = AXES
FACE_DIMS = ("xf", "yf", "zf")
VELOCITY_NAMES = ("u", "v", "w")
UNITS = {"u": "m/s", "v": "m/s", "w": "m/s", "p": "Pa"}


def component_dims(c: int) -> tuple[str, str, str]:
    return tuple(FACE_DIMS[a] if a == c else CENTRE_DIMS[a] for a in range(3))


class RunFileError(ValueError):
    """A run file is missing, unreadable, or does not fit the config."""


def _version():
    from . import __version__

    return __version__


def create_run_file(path: Path, grid: Grid, config: dict, dtype, diag_names) -> None:
    """Create a new, empty run file. Refuses to touch an existing path."""
    path = Path(path)
    if path.exists():
        raise RunFileError(f"output {str(path)!r} exists: choose another --out, pass --overwrite, or --restart from it")
    path.parent.mkdir(parents=True, exist_ok=True)
    dtype = np.dtype(dtype)
    tmp = path.with_name(path.name + ".partial")
    with h5netcdf.File(tmp, "w") as f:
        dims = {CENTRE_DIMS[a]: grid.shape[a] for a in range(3)}
        dims.update({FACE_DIMS[a]: grid.n_faces(a) for a in range(3)})
        dims[SNAPSHOT_DIM] = None
        dims[DIAG_DIM] = None
        f.dimensions = dims
        for a in range(3):
            v = f.create_variable(CENTRE_DIMS[a], (CENTRE_DIMS[a],), "f8")
            v[:] = grid.centres(a)
            v.attrs["units"] = "m"
            v.attrs["long_name"] = f"cell-centre {AXES[a]}"
            v = f.create_variable(FACE_DIMS[a], (FACE_DIMS[a],), "f8")
            v[:] = grid.faces(a)
            v.attrs["units"] = "m"
            v.attrs["long_name"] = f"face {AXES[a]} (staggered)"
        t = f.create_variable(SNAPSHOT_DIM, (SNAPSHOT_DIM,), "f8")
        t.attrs["units"] = "s"
        f.create_variable("step", (SNAPSHOT_DIM,), "i8")
        t = f.create_variable(DIAG_DIM, (DIAG_DIM,), "f8")
        t.attrs["units"] = "s"
        f.create_variable("diag_step", (DIAG_DIM,), "i8")
        for c, name in enumerate(VELOCITY_NAMES):
            shape = grid.component_shape(c)
            v = f.create_variable(name, (SNAPSHOT_DIM,) + component_dims(c), dtype, chunks=(1,) + shape)
            v.attrs["units"] = UNITS[name]
        v = f.create_variable("p", (SNAPSHOT_DIM,) + CENTRE_DIMS, dtype, chunks=(1,) + grid.shape)
        v.attrs["units"] = "Pa"
        for name in diag_names:
            f.create_variable(name, (DIAG_DIM,), "f8")
        f.attrs["config"] = json.dumps(config)
        f.attrs["fluidbed_version"] = _version()
        f.attrs["grid_bc"] = json.dumps(grid.bc)
        f.attrs["precision"] = dtype.name
        f.attrs["staggering"] = "MAC: u on x-faces, v on y-faces, w on z-faces, p at cell centres"
    os.replace(tmp, path)


def _append(f, dim, var_values: dict):
    n = f.dimensions[dim].size
    f.resize_dimension(dim, n + 1)
    for name, value in var_values.items():
        f.variables[name][n, ...] = value
    return n


def append_diagnostics(path: Path, time: float, step: int, diags: dict) -> None:
    with h5netcdf.File(path, "a") as f:
        vals = {DIAG_DIM: time, "diag_step": step}
        vals.update({k: float(v) for k, v in diags.items() if k in f.variables})
        _append(f, DIAG_DIM, vals)


def append_snapshot(path: Path, time: float, step: int, vel, p) -> None:
    with h5netcdf.File(path, "a") as f:
        vals = {SNAPSHOT_DIM: time, "step": step, "p": np.asarray(p)}
        vals.update({n: np.asarray(u) for n, u in zip(VELOCITY_NAMES, vel)})
        _append(f, SNAPSHOT_DIM, vals)


def write_checkpoint(path: Path, arrays: dict) -> None:
    """Overwrite the ``checkpoint`` group with ``name -> array``."""
    with h5netcdf.File(path, "a") as f:
        if "checkpoint" not in f.groups:
            g = f.create_group("checkpoint")
            for name, arr in arrays.items():
                arr = np.asarray(arr)
                dims = tuple(f"ck_{name}_{i}" for i in range(arr.ndim))
                for d, s in zip(dims, arr.shape):
                    g.dimensions[d] = s
                g.create_variable(name, dims, arr.dtype)
        g = f.groups["checkpoint"]
        for name, arr in arrays.items():
            g.variables[name][...] = np.asarray(arr)


def read_checkpoint(path: Path) -> tuple[dict, dict]:
    """Return ``(arrays, config_dict)`` of a run file's checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise RunFileError(f"restart file {str(path)!r}: not found")
    try:
        with h5netcdf.File(path, "r") as f:
            if "checkpoint" not in f.groups:
                raise RunFileError(f"restart file {str(path)!r}: holds no checkpoint (no chunk finished)")
            g = f.groups["checkpoint"]
            arrays = {k: np.asarray(v[...]) for k, v in g.variables.items()}
            config = json.loads(f.attrs["config"])
    except (OSError, KeyError) as exc:
        raise RunFileError(f"restart file {str(path)!r}: not a fluidbed run file ({exc})") from None
    return arrays, config


def copy_run_file(src: Path, dst: Path) -> None:
    if Path(dst).exists():
        raise RunFileError(f"output {str(dst)!r} exists: choose another --out")
    shutil.copyfile(src, dst)


def open_run(path) -> xr.Dataset:
    """Reopen a (finished or interrupted) run as an ``xarray.Dataset`` (lazy)."""
    path = Path(path)
    if not path.is_file():
        raise RunFileError(f"run file {str(path)!r}: not found")
    try:
        return xr.open_dataset(path, engine="h5netcdf")
    except (OSError, ValueError) as exc:
        raise RunFileError(f"run file {str(path)!r}: cannot be read as a fluidbed run ({exc})") from None


def run_config(ds: xr.Dataset) -> dict:
    """The config dict stored in a run's attrs."""
    return json.loads(ds.attrs["config"])
