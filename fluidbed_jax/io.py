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
The file is opened and closed around every chunk, so a killed run keeps every finished chunk; a
kill between a chunk's records and its checkpoint leaves records past the checkpoint, which
``--restart`` drops before it continues (the restarted file equals the uninterrupted run's bitwise).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import h5netcdf
import numpy as np
import xarray as xr

from ._version import __version__
from .grid import AXES, Grid


# A reader of a live run file (fluidbed analyze, open_run, ParaView) holds HDF5's file lock while
# it reads; the run driver's next write then waits for it instead of failing.
APPEND_WAIT_S = 900.0


def _locked(exc: OSError) -> bool:
    return getattr(exc, "errno", None) == 11 or "unable to lock file" in str(exc)


def _open_append(path, opener=None):
    """``h5netcdf.File(path, "a")`` (or ``opener(path, "a")``), waiting up to :data:`APPEND_WAIT_S`
    while another process holds the file's lock (a warning names the wait)."""
    import warnings

    opener = opener or h5netcdf.File
    t0, warned = time.monotonic(), False
    while True:
        try:
            return opener(path, "a")
        except OSError as exc:
            if not _locked(exc) or time.monotonic() - t0 > APPEND_WAIT_S:
                raise
            if not warned:
                warnings.warn(f"run file {str(path)!r} is locked by another process (a reader such as fluidbed "
                              f"analyze?); waiting up to {APPEND_WAIT_S:g} s to write", RuntimeWarning, stacklevel=3)
                warned = True
            time.sleep(1.0)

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
    return __version__


PARTICLE_DIM = "particle"
VECTOR_DIM = "xyz"
PARTICLE_VARS = {
    "particle_position": "m",
    "particle_velocity": "m/s",
    "particle_spin": "rad/s",
    "particle_force": "N",
    "particle_torque": "N m",
}


def check_output_dir(path: Path) -> None:
    """Make the output's directory (with parents) and check that it is writable, or raise RunFileError."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if not os.access(path.parent, os.W_OK):
            raise PermissionError(f"directory {str(path.parent)!r} is not writable")
    except OSError as exc:
        raise RunFileError(f"output {str(path)!r}: cannot be written ({exc})") from None


def create_run_file(path: Path, grid: Grid, config: dict, dtype, diag_names, *, fluid: bool = True, n_particles: int = 0) -> None:
    """Create a new, empty run file. Refuses to touch an existing path.

    ``fluid = False`` (granular scenes) leaves out the field variables; ``n_particles > 0`` adds the
    per-sphere variables ``particle_*(time, particle, xyz)``.
    """
    path = Path(path)
    if path.exists():
        raise RunFileError(f"output {str(path)!r} exists: choose another --out, pass --overwrite, or --restart from it")
    check_output_dir(path)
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
        if fluid:
            for c, name in enumerate(VELOCITY_NAMES):
                shape = grid.component_shape(c)
                v = f.create_variable(name, (SNAPSHOT_DIM,) + component_dims(c), dtype, chunks=(1,) + shape)
                v.attrs["units"] = UNITS[name]
            v = f.create_variable("p", (SNAPSHOT_DIM,) + CENTRE_DIMS, dtype, chunks=(1,) + grid.shape)
            v.attrs["units"] = "Pa"
        if n_particles > 0:
            f.dimensions[PARTICLE_DIM] = n_particles
            f.dimensions[VECTOR_DIM] = 3
            v = f.create_variable(PARTICLE_DIM, (PARTICLE_DIM,), "i8")
            v[:] = np.arange(n_particles)
            v = f.create_variable(VECTOR_DIM, (VECTOR_DIM,), "S1")
            v[:] = np.array([b"x", b"y", b"z"])
            for name, unit in PARTICLE_VARS.items():
                v = f.create_variable(name, (SNAPSHOT_DIM, PARTICLE_DIM, VECTOR_DIM), dtype, chunks=(1, n_particles, 3))
                v.attrs["units"] = unit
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
    with _open_append(path) as f:
        vals = {DIAG_DIM: time, "diag_step": step}
        vals.update({k: float(v) for k, v in diags.items() if k in f.variables})
        _append(f, DIAG_DIM, vals)


def append_snapshot(path: Path, time: float, step: int, vel, p, particles: dict | None = None) -> None:
    with _open_append(path) as f:
        vals = {SNAPSHOT_DIM: time, "step": step}
        if vel is not None:
            vals["p"] = np.asarray(p)
            vals.update({n: np.asarray(u) for n, u in zip(VELOCITY_NAMES, vel)})
        for name, arr in (particles or {}).items():
            if name in f.variables:
                vals[name] = np.asarray(arr)
        _append(f, SNAPSHOT_DIM, vals)


# Checkpoint field names are stable names that each model maps to its state's fields
# (:attr:`fluidbed_jax.models.AbstractModel.checkpoint_fields`: ``u``, ``p``, ``sphere_position``,
# ``contact_spring``, ...): renaming or moving a state field in the code leaves the file format
# alone. Each file records its CHECKPOINT_FORMAT; CHECKPOINT_RENAMES[k] maps the names of format k
# to those of format k + 1 where a stable name changes, so every earlier file still restarts. Files
# without the attribute are format 0. Formats up to KEY_PATH_FORMAT named the fields by the state
# pytree's key paths joined by "_" (``fluid_vel_0``, ``particles_pos``); a restart maps them to
# the stable names through the model (:func:`fluidbed_jax.models.key_path_names`).
# CHECKPOINT_ADDED[k] names the fields (stable names) that format k + 1 added; a restart from an
# earlier file starts them from the config's initial state.
CHECKPOINT_FORMAT = 4
KEY_PATH_FORMAT = 3
CHECKPOINT_RENAMES: dict[int, dict[str, str]] = {
    0: {},  # format 1 only starts recording the format; the names are those of format 0
    1: {},
    2: {},
    3: {},  # format 4: stable names from the models' maps instead of key paths (see above)
}
CHECKPOINT_ADDED: dict[int, tuple[str, ...]] = {
    0: (),
    1: ("max_overlap",),  # the particle state's running largest overlap (reset every chunk)
    # the IB markers' last force per unit mass (the carried scheme's memory); a restart of an
    # older file starts it from zero, as a new run does
    2: ("marker_force",),
    3: (),
}


def fields_added_since(fmt: int) -> tuple[str, ...]:
    """Stable names of the state fields a checkpoint of format ``fmt`` lacks by design."""
    return sum((CHECKPOINT_ADDED[k] for k in range(fmt, CHECKPOINT_FORMAT)), ())


def upgrade_checkpoint(arrays: dict, fmt: int) -> dict:
    """Checkpoint ``arrays`` of format ``fmt`` under today's names (:data:`CHECKPOINT_RENAMES`)."""
    if fmt > CHECKPOINT_FORMAT:
        raise RunFileError(f"checkpoint format {fmt} is newer than this fluidbed_jax's ({CHECKPOINT_FORMAT}): upgrade fluidbed_jax")
    for k in range(fmt, CHECKPOINT_FORMAT):
        renames = CHECKPOINT_RENAMES[k]
        arrays = {renames.get(name, name): a for name, a in arrays.items()}
    return arrays


def write_checkpoint(path: Path, arrays: dict, attrs: dict | None = None) -> None:
    """Overwrite the ``checkpoint`` group with ``name -> array`` (and string ``attrs``).

    The group is rewritten in place; it is recreated when a field changes shape (a particle capacity
    grew after a neighbour-list overflow).
    """
    # netCDF has no booleans: flags are stored as int8 (the state template restores the dtype)
    arrays = {k: (np.asarray(v).astype(np.int8) if np.asarray(v).dtype == bool else np.asarray(v)) for k, v in arrays.items()}
    with _open_append(path) as f:
        if "checkpoint" in f.groups:
            g = f.groups["checkpoint"]
            same = set(g.variables) == set(arrays) and all(g.variables[k].shape == a.shape for k, a in arrays.items())
            if not same:
                f.close()
                import h5py

                with _open_append(path, h5py.File) as h:
                    del h["checkpoint"]
                f = _open_append(path)
        try:
            if "checkpoint" not in f.groups:
                g = f.create_group("checkpoint")
                for name, arr in arrays.items():
                    dims = tuple(f"ck_{name}_{i}" for i in range(arr.ndim))
                    for d, n in zip(dims, arr.shape):
                        g.dimensions[d] = n
                    g.create_variable(name, dims, arr.dtype)
            g = f.groups["checkpoint"]
            for name, arr in arrays.items():
                g.variables[name][...] = arr
            for k, v in (attrs or {}).items():
                g.attrs[k] = v
            g.attrs["checkpoint_format"] = CHECKPOINT_FORMAT
        finally:
            f.close()


def read_checkpoint(path: Path, with_attrs: bool = False):
    """Return ``(arrays, config_dict)`` (and the checkpoint attrs) of a run file's checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise RunFileError(f"restart file {str(path)!r}: not found")
    deadline = time.monotonic() + 60.0  # a run in progress holds the file's lock while it writes a chunk
    try:
        while True:
            try:
                with h5netcdf.File(path, "r") as f:
                    if "checkpoint" not in f.groups:
                        raise RunFileError(f"restart file {str(path)!r}: holds no checkpoint (no chunk finished)")
                    g = f.groups["checkpoint"]
                    arrays = {k: np.asarray(v[...]) for k, v in g.variables.items()}
                    config = json.loads(f.attrs["config"])
                    attrs = {k: g.attrs[k] for k in g.attrs}
                break
            except OSError as exc:
                if not (_locked(exc) and time.monotonic() < deadline):
                    raise
                time.sleep(0.5)
        if "parts" in attrs:  # written by several processes: the split fields are in the part files
            from .parts import read_part_checkpoint

            arrays.update(read_part_checkpoint(path, json.loads(attrs["parts"])))
    except (OSError, KeyError) as exc:
        raise RunFileError(f"restart file {str(path)!r}: not a fluidbed run file ({exc})") from None
    raw = attrs.pop("checkpoint_format", 0)
    try:
        fmt = int(np.asarray(raw).reshape(-1)[0])
    except (TypeError, ValueError, IndexError):
        raise RunFileError(f"restart file {str(path)!r}: checkpoint_format {raw!r} is not an integer") from None
    if fmt < 0:
        raise RunFileError(f"restart file {str(path)!r}: checkpoint_format {fmt} is negative")
    try:
        arrays = upgrade_checkpoint(arrays, fmt)
    except RunFileError as exc:
        raise RunFileError(f"restart file {str(path)!r}: {exc}") from None
    attrs["checkpoint_format"] = fmt
    if with_attrs:
        return arrays, config, attrs
    return arrays, config


def drop_records_after(path: Path, step: int) -> int:
    """Remove diagnostics and snapshots recorded after ``step`` (the checkpoint's step); returns how many.

    A chunk's records are appended one after the other (diagnostics, snapshot, checkpoint), so a run
    killed between them leaves records of a chunk whose checkpoint was never written. A restart
    continues from the checkpoint and would record that chunk again: its stale records go first.
    """
    from .parts import drop_snapshots_after, is_parts_file

    dropped, split, remap = 0, is_parts_file(path), None
    with _open_append(path) as f:
        for dim, steps in ((DIAG_DIM, "diag_step"), (SNAPSHOT_DIM, "step")):
            if steps not in f.variables:
                continue
            s = np.asarray(f.variables[steps][...])
            keep = len(s)
            while keep > 0 and s[keep - 1] > step:  # the trailing records past the checkpoint
                keep -= 1
            if keep < len(s):
                if dim == SNAPSHOT_DIM and split:
                    remap = keep  # virtual fields cannot be resized: remapped below
                else:
                    f.resize_dimension(dim, keep)
                dropped += len(s) - keep
    if remap is not None:
        drop_snapshots_after(path, remap)
    return dropped


def update_config(path: Path, config: dict) -> None:
    """Store the config a restart runs with as the run's ``config`` attr; a different earlier one moves to
    ``previous_configs`` (a JSON list, oldest first), so the file names every config that made it."""
    with _open_append(path) as f:
        old = f.attrs["config"]
        new = json.dumps(config)
        if old == new:
            return
        prev = json.loads(f.attrs["previous_configs"]) if "previous_configs" in f.attrs else []
        f.attrs["previous_configs"] = json.dumps(prev + [json.loads(old)])
        f.attrs["config"] = new


def copy_run_file(src: Path, dst: Path) -> None:
    """Copy a run file (and its part files, renamed after ``dst``: a restart remaps them)."""
    from .parts import part_files

    if Path(dst).exists():
        raise RunFileError(f"output {str(dst)!r} exists: choose another --out")
    shutil.copyfile(src, dst)
    src, dst = Path(src), Path(dst)
    for part in part_files(src):
        shutil.copyfile(part, dst.with_name(dst.stem + part.name[len(src.stem):]))


def open_run(path, wait_s: float = 60.0, chunks=None) -> xr.Dataset:
    """Reopen a (finished, interrupted or running) run as an ``xarray.Dataset`` (lazy).

    A run in progress locks its file while it writes a chunk; the open waits up to ``wait_s``
    seconds for that write to end. ``chunks`` (e.g. ``{"time": 1}``, or ``"auto"``): the variables
    as dask arrays of those chunks, for computations over files larger than memory
    (``ds.u.mean("time").compute()`` reads one chunk at a time); ``None``: xarray's lazy arrays,
    read whole when first used."""
    path = Path(path)
    if not path.is_file():
        raise RunFileError(f"run file {str(path)!r}: not found")
    # a run in progress holds the file's lock while it writes a chunk: wait for it (up to wait_s)
    deadline = time.monotonic() + wait_s
    while True:
        try:
            ds = xr.open_dataset(path, engine="h5netcdf", phony_dims="sort", chunks=chunks)
            break
        except (OSError, ValueError) as exc:
            if isinstance(exc, OSError) and _locked(exc) and time.monotonic() < deadline:
                time.sleep(0.5)
                continue
            raise RunFileError(f"run file {str(path)!r}: cannot be read as a fluidbed run ({exc})") from None
    if "config" not in ds.attrs:
        ds.close()
        raise RunFileError(f"run file {str(path)!r}: not a fluidbed run file (no stored config)")
    return ds


def run_config(ds: xr.Dataset) -> dict:
    """The config dict stored in a run's attrs; a key the file predates and whose absence means
    another value than today's default (:data:`fluidbed_jax.config.STORED_ABSENT`) gets that value."""
    from .config import STORED_ABSENT

    try:
        cfg = json.loads(ds.attrs["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise RunFileError(f"run file: no readable stored config ({exc!r})") from None
    if isinstance(cfg, dict):
        for (sec, key), val in STORED_ABSENT.items():
            if isinstance(cfg.get(sec), dict) and key not in cfg[sec]:
                cfg[sec][key] = val
    return cfg
