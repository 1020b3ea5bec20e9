"""A run over two local processes (``run.processes = 2``: jax.distributed with CPU collectives through
Gloo, one CPU device each, the gas fields split into slabs) against the same run on one process:
the run file (every variable, dimension and attribute but the config) equal to round-off, through a
restart, and written without a gather (each process's part file holds its slab only).

The tolerances are the step's round-off over the run: the split pressure solve and the reductions
sum in another order (measured 1e-14 in float64, ~1e-7 in float32), so 1e-12 and 1e-6 relative to
each variable's largest magnitude. Each launch runs under a timeout that fails a hung collective.
"""

import copy
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from fluidbed_jax.io import open_run
from fluidbed_jax.simulate import run

# a 16 x 12 x 32 box with walls on x and y, inflow below, outflow above; spheres fixed or free
BOX = {
    "run": {"name": "box", "steps": 20, "dt": 2e-5, "chunk": 5, "snapshot_every": 2, "precision": "float64"},
    "domain": {"size": [4e-3, 3e-3, 8e-3], "cells": [16, 12, 32]},
    "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow",
                 "inflow_velocity": 0.5},
    "particles": {"count": 6, "diameter": 1e-3, "init": "random", "region": [0, 0, 0, 4e-3, 3e-3, 4e-3], "seed": 1,
                  "motion": "fixed"},
}
LAUNCH_TIMEOUT_S = 420
# the launched processes compile with XLA's LLVM optimisation off: their cost is compilation (a few
# dozen steps), and the values agree with the optimised build's to round-off
FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"


def _toml(cfg: dict, path):
    def val(v):
        return json.dumps(v) if not isinstance(v, bool) else str(v).lower()

    path.write_text("\n".join(f"[{sec}]\n" + "\n".join(f"{k} = {val(v)}" for k, v in keys.items()) for sec, keys in cfg.items()))
    return path


def _cli(tmp_path, *args, env=None):
    """``fluidbed run ...`` in a fresh interpreter (which starts the processes), with a timeout."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_ENABLE_X64": "1", "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "jax_cache"),
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0", "XLA_FLAGS": FAST_COMPILE, **(env or {})}
    return _launch([sys.executable, "-m", "fluidbed_jax.cli", "run", *map(str, args), "--no-progress"], env, tmp_path)


def _launch(cmd, env, cwd):
    """Run ``cmd`` in its own process group; past :data:`LAUNCH_TIMEOUT_S` (a hung collective) the
    whole group, the processes it started included, is killed and the test fails."""
    import signal

    p = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        out, err = p.communicate(timeout=LAUNCH_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        pytest.fail(f"{' '.join(map(str, cmd[2:5]))}: no end within {LAUNCH_TIMEOUT_S} s (a hung collective?): killed")
    assert p.returncode == 0, err[-3000:]
    return subprocess.CompletedProcess(cmd, p.returncode, out, err)


def _compare(one, other, rtol):
    """Every variable of two run files: the same dims and sizes, values within ``rtol`` of each
    variable's largest magnitude (integers equal); the attrs equal but for the config."""
    with open_run(one) as a, open_run(other) as b:
        assert set(a.variables) == set(b.variables)
        assert dict(a.sizes) == dict(b.sizes)
        assert {k: v for k, v in a.attrs.items() if k != "config"} == {k: v for k, v in b.attrs.items() if k not in ("config", "previous_configs")}
        worst = {}
        for k in a.variables:
            x, y = np.asarray(a[k].values), np.asarray(b[k].values)
            assert a[k].dims == b[k].dims, k
            if x.dtype.kind == "f" and x.size:
                worst[k] = float(np.max(np.abs(x - y)) / max(float(np.max(np.abs(x))), 1e-300))
            else:
                assert np.array_equal(x, y), k
    assert max(worst.values()) < rtol, sorted(worst.items(), key=lambda kv: -kv[1])[:5]
    return worst


def _two_processes_through_a_restart(tmp_path, cfg):
    run(cfg, tmp_path / "one.h5")
    toml = _toml(cfg, tmp_path / "box.toml")
    _cli(tmp_path, toml, "--out", "two.h5", "--set", "run.processes=2", "--set", "run.steps=10")
    _cli(tmp_path, toml, "--restart", "two.h5", "--set", "run.processes=2")
    worst = _compare(tmp_path / "one.h5", tmp_path / "two.h5", 1e-12)
    assert worst["p"] > 0  # the split solve really ran (sums in another order)
    # no gather: each process wrote its own slab of the pressure (8 of the 16 cells along x), per segment
    import h5py

    for seg in (0, 1):
        for rank in (0, 1):
            with h5py.File(tmp_path / f"two.s{seg}.p{rank}.h5", "r") as h:
                assert h["p"].shape[1:] == (8, 12, 32)
    with h5py.File(tmp_path / "two.h5", "r") as h:
        assert h["p"].is_virtual and h["p"].shape == (3, 16, 12, 32)  # snapshots after chunks 0, 2 (the restart) and 4


def test_two_processes_equal_one_through_a_restart(tmp_path):
    """The gas alone (walls, inflow, outflow: the split pressure solve and stencils), the cheapest
    case for the default suite; the spheres' cases are the slow tests below."""
    cfg = copy.deepcopy(BOX)
    del cfg["particles"]
    _two_processes_through_a_restart(tmp_path, cfg)


@pytest.mark.slow
def test_fixed_spheres_on_two_processes_equal_one_through_a_restart(tmp_path):
    _two_processes_through_a_restart(tmp_path, copy.deepcopy(BOX))


@pytest.mark.slow
def test_free_spheres_on_two_processes_restart_on_one_and_back(tmp_path):
    """Free spheres (collisions, the coupled step): a two-process run restarted on one process and
    then on two again, and a one-process run file continued on two (its fields move into the run
    file's first segment), each equal to the uninterrupted one-process run."""
    cfg = copy.deepcopy(BOX)
    cfg["particles"]["motion"] = "free"
    cfg["run"]["steps"] = 30
    run(cfg, tmp_path / "one.h5")
    toml = _toml(cfg, tmp_path / "box.toml")
    _cli(tmp_path, toml, "--out", "mixed.h5", "--set", "run.processes=2", "--set", "run.steps=10")
    _cli(tmp_path, toml, "--restart", "mixed.h5", "--set", "run.steps=20")
    _cli(tmp_path, toml, "--restart", "mixed.h5", "--set", "run.processes=2")
    _compare(tmp_path / "one.h5", tmp_path / "mixed.h5", 1e-12)
    _cli(tmp_path, toml, "--out", "grown.h5", "--set", "run.steps=10")
    _cli(tmp_path, toml, "--restart", "grown.h5", "--set", "run.processes=2")
    _compare(tmp_path / "one.h5", tmp_path / "grown.h5", 1e-12)
    # the run file reads through every tool that reads one: analyze (the DNS forces) and xdmf
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    for cmd in (["analyze", "mixed.h5", "--json"], ["xdmf", "mixed.h5"]):
        _launch([sys.executable, "-m", "fluidbed_jax.cli", *cmd], env, tmp_path)
    import h5py

    with h5py.File(tmp_path / "mixed_mesh.h5", "r") as m, open_run(tmp_path / "one.h5") as a:
        n = a.sizes["time"]
        assert sorted(m["snap/p"], key=int) == [str(i) for i in range(n)]  # ParaView's views of the virtual fields
        for i in (0, n - 1):  # through the views (virtual over virtual) to the part files
            assert np.allclose(m[f"snap/p/{i}"][...], a["p"].values[i], rtol=0, atol=1e-12 * float(np.abs(a["p"].values).max()))


@pytest.mark.slow
def test_demo_bed_on_two_processes_float32(tmp_path):
    """The demo bed (packed start, float32) over two processes, 250 steps, against one process with
    the same two devices (virtual CPU devices): the same partitioned program, equal to 1e-6
    (measured: bitwise). Against one device the packed bed's float32 contacts amplify the order of
    the split sums (measured 0.72 of the spheres' velocity scale after 250 steps, the same for one
    process on two devices), so one device is not the reference here; the float64 tests above are."""
    import shutil
    from pathlib import Path

    shutil.copy(Path(__file__).parents[1] / "configs" / "demo.toml", tmp_path / "demo.toml")
    sets = ["--set", "run.steps=250", "--set", "run.chunk=50", "--set", "run.snapshot_every=1", "--set", "run.output=runs/demo.h5"]
    _cli(tmp_path, "demo.toml", "--out", "one.h5", "--set", "run.devices=2", *sets,
         env={"XLA_FLAGS": FAST_COMPILE + " --xla_force_host_platform_device_count=2"})
    _cli(tmp_path, "demo.toml", "--out", "two.h5", "--set", "run.processes=2", *sets)
    _compare(tmp_path / "one.h5", tmp_path / "two.h5", 1e-6)


@pytest.mark.slow
def test_sweep_over_two_processes_equals_one(tmp_path):
    """A sweep's members split over two processes (``fluidbed sweep --processes 2``): one output,
    the members in the product's order, equal to the one-process sweep to 1e-12 (float64)."""
    from fluidbed_jax.cli import main

    L = 2 * np.pi
    tg = {"run": {"name": "sw", "steps": 20, "dt": 0.02, "chunk": 10, "precision": "float64"},
          "domain": {"size": [L, L, L / 8], "cells": [16, 16, 2]}, "fluid": {"density": 1.0, "viscosity": 0.1},
          "initial": {"kind": "taylor-green", "amplitude": 1.0}}
    toml = _toml(tg, tmp_path / "tg.toml")
    sets = ["--set", "fluid.viscosity=0.1,0.2,0.3", "--set", "numerics.viscous=explicit,crank-nicolson"]
    assert main(["sweep", str(toml), *sets, "--out", str(tmp_path / "one.h5"), "--json"]) == 0
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1")
    _launch([sys.executable, "-m", "fluidbed_jax.cli", "sweep", str(toml), *sets, "--out", "two.h5", "--processes", "2", "--json"],
            env, tmp_path)
    assert sorted(x.name for x in tmp_path.iterdir() if "share" in x.name) == []  # the shares are joined and removed
    import xarray as xr

    with xr.open_dataset(tmp_path / "one.h5", engine="h5netcdf") as a, xr.open_dataset(tmp_path / "two.h5", engine="h5netcdf") as b:
        assert dict(a.sizes) == dict(b.sizes) and set(a.variables) == set(b.variables)
        for k in ("fluid.viscosity", "numerics.viscous"):
            assert list(a[k].values) == list(b[k].values)
        for k in a.data_vars:
            x, y = a[k].values, b[k].values
            assert np.max(np.abs(x - y)) <= 1e-12 * max(np.max(np.abs(x)), 1e-300), k
        assert b.attrs["compiled_groups"] == 2  # members alternate: process 0 runs the explicit ones, process 1 the Crank-Nicolson ones
