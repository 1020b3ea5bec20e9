"""Crash safety: a run killed with SIGKILL keeps a readable file with every finished chunk, and
``--restart`` from it gives the uninterrupted run's file bit for bit.

The kill is real (the process gets SIGKILL, so no Python cleanup runs) and placed deterministically:
``chunk`` kills while the third chunk is being computed; ``record`` kills after the third record's
diagnostics and snapshot were appended but before its checkpoint was written, the one window where
the file holds records past its checkpoint.
"""

import json
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

import fluidbed_jax as fb

FLUID = {
    "run": {"name": "k", "steps": 40, "dt": 1e-4, "chunk": 10, "snapshot_every": 2, "precision": "float64"},
    "domain": {"size": [0.004, 0.003, 0.008], "cells": [8, 6, 16]},
    "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow", "inflow_velocity": 0.5},
}
BED = {
    "run": {"name": "k", "steps": 40, "dt": 1e-5, "chunk": 10, "snapshot_every": 2, "precision": "float32"},
    "domain": {"size": [0.004, 0.003, 0.008], "cells": [24, 18, 48]},
    "boundary": FLUID["boundary"],
    "particles": {"count": 12, "region": [0, 0, 0, 0.004, 0.003, 0.004]},
}

KILLER = textwrap.dedent("""
    import json, os, signal, sys
    import fluidbed_jax as fb
    from fluidbed_jax import io, simulate
    cfg, out, mode = json.loads(sys.argv[1]), sys.argv[2], sys.argv[3]
    calls = {"n": 0}
    if mode == "restart":
        fb.run(fb.load_config(cfg), restart=out)
        sys.exit(0)
    if mode == "chunk":
        real = simulate.compiled_chunk
        def killing_chunk(scene, n):
            fn = real(scene, n)
            def wrapped(s, p):
                calls["n"] += 1
                new = fn(s, p)  # dispatched: the kill lands while XLA computes the chunk
                if calls["n"] == 3:
                    os.kill(os.getpid(), signal.SIGKILL)
                return new
            return wrapped
        simulate.compiled_chunk = killing_chunk
    elif mode == "record":
        real = io.write_checkpoint
        def killing_checkpoint(*a, **k):
            calls["n"] += 1
            if calls["n"] == 3:
                os.kill(os.getpid(), signal.SIGKILL)
            return real(*a, **k)
        io.write_checkpoint = killing_checkpoint
    fb.run(fb.load_config(cfg), out)
""")


def _contents(path):
    """Every dataset of a run file (root and checkpoint), as numpy arrays."""
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[...]) if isinstance(obj, h5py.Dataset) else None)
    return out


def _fluidbed(config, out, mode):
    """Run ``KILLER`` in a fresh interpreter. Every run of a comparison gets one: a process that
    has enabled x64 for an earlier float64 run traces a float32 run's Python-float constants
    differently (1-ulp differences in diagnostics), so in-process references would not be bitwise."""
    proc = subprocess.run([sys.executable, "-c", KILLER, json.dumps(config), str(out), mode], capture_output=True, text=True, timeout=600)
    return proc


def _killed_then_restarted(tmp_path, config, mode, fresh=True):
    killed = tmp_path / "killed.h5"
    proc = _fluidbed(config, killed, mode)
    assert proc.returncode == -9, proc.stderr[-2000:]
    # the file is readable and holds every finished chunk
    checkpoint_step = 20 if mode == "chunk" else 10
    with fb.open_run(killed) as ds:
        recorded = ds["diag_step"].values.tolist()
    assert recorded == [0, 10, 20]  # 'record': step 20 is recorded but not checkpointed
    arrays, _ = fb.io.read_checkpoint(killed)
    assert int(arrays["step"]) == checkpoint_step
    if not fresh:  # float64 traces the same in any process
        cfg = fb.load_config(config)
        fb.run(cfg, restart=killed)
        fb.run(cfg, tmp_path / "full.h5")
    for out, how in ((killed, "restart"), (tmp_path / "full.h5", "none")) if fresh else ():
        proc = _fluidbed(config, out, how)
        assert proc.returncode == 0, proc.stderr[-2000:]
    return _contents(killed), _contents(tmp_path / "full.h5")


def _assert_same_file(got, want):
    assert set(got) == set(want)
    for k in want:
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)


@pytest.mark.slow
def test_sigkill_between_records_then_restart_is_bitwise(tmp_path):
    """Killed between a chunk's snapshot and its checkpoint: the restart drops the stale records of
    that chunk and the file ends equal to the uninterrupted run's (float64, gas only)."""
    got, want = _killed_then_restarted(tmp_path, FLUID, "record", fresh=False)
    _assert_same_file(got, want)


@pytest.mark.slow
@pytest.mark.parametrize(("mode", "precision"), [("chunk", "float32"), ("chunk", "float64"), ("record", "float64")])
def test_sigkill_of_a_bed_run_then_restart_is_bitwise(tmp_path, precision, mode):
    """A 12-sphere bed killed while XLA computes a chunk (float32 and float64), or between a chunk's
    records and its checkpoint (float64; the record bookkeeping does not depend on the precision):
    the restarted file equals the uninterrupted run's in every dataset, bit for bit."""
    config = json.loads(json.dumps(BED))
    config["run"]["precision"] = precision
    got, want = _killed_then_restarted(tmp_path, config, mode)
    _assert_same_file(got, want)


def test_write_waits_for_a_reader_holding_the_lock(tmp_path):
    """A reader of a live run file (another process holding HDF5's lock) delays the driver's next
    write, with a warning, instead of failing it; the write then lands."""
    import subprocess
    import sys
    import time

    import h5netcdf

    from fluidbed_jax import io as fio

    path = tmp_path / "r.h5"
    with h5netcdf.File(path, "w") as f:
        f.dimensions = {fio.DIAG_DIM: None}
        for name in (fio.DIAG_DIM, "diag_step", "cfl"):
            f.create_variable(name, (fio.DIAG_DIM,), "f8" if name != "diag_step" else "i8")
    reader = subprocess.Popen([sys.executable, "-c", f"import h5py, time; f = h5py.File({str(path)!r}, 'r'); "
                               "print('open', flush=True); time.sleep(2.5)"], stdout=subprocess.PIPE, text=True)
    assert reader.stdout.readline().strip() == "open"
    t0 = time.monotonic()
    with pytest.warns(RuntimeWarning, match="locked by another process"):
        fio.append_diagnostics(path, 0.5, 7, {"cfl": 0.25})
    assert time.monotonic() - t0 > 0.5
    reader.wait()
    with h5netcdf.File(path, "r") as f:
        assert float(f.variables["cfl"][0]) == 0.25 and int(f.variables["diag_step"][0]) == 7


def test_open_run_waits_for_a_writer(tmp_path):
    """``open_run`` of a file a running run is writing (it holds HDF5's lock) waits for the write to
    end instead of failing; past its wait it fails with the run-file message."""
    import subprocess
    import sys
    import time

    import h5netcdf

    from fluidbed_jax import io as fio

    path = tmp_path / "w.h5"
    with h5netcdf.File(path, "w") as f:
        f.attrs["config"] = "{}"
    writer = subprocess.Popen([sys.executable, "-c", f"import h5py, time; f = h5py.File({str(path)!r}, 'a'); "
                               "print('open', flush=True); time.sleep(2.0)"], stdout=subprocess.PIPE, text=True)
    assert writer.stdout.readline().strip() == "open"
    with pytest.raises(fio.RunFileError, match="cannot be read"):
        fio.open_run(path, wait_s=0.3)
    t0 = time.monotonic()
    with fio.open_run(path) as ds:
        assert ds.attrs["config"] == "{}"
    assert time.monotonic() - t0 > 0.3
    writer.wait()
