"""Run driver, files, restart, failure handling, CLI and the sweep API."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import fluidbed_jax as fb
from fluidbed_jax import simulate
from fluidbed_jax.cli import main
from fluidbed_jax.io import read_checkpoint

BED = {
    "run": {"name": "t", "steps": 40, "dt": 1e-4, "chunk": 10, "snapshot_every": 2, "precision": "float64"},
    "domain": {"size": [0.004, 0.003, 0.008], "cells": [8, 6, 16]},
    "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow", "inflow_velocity": 0.5},
}


@pytest.fixture(scope="module")
def cfg():
    return fb.load_config(BED)


def test_run_writes_schema(tmp_path, cfg):
    res = fb.run(cfg, tmp_path / "a.h5")
    with fb.open_run(res["path"]) as ds:
        nx, ny, nz = cfg.domain.cells
        assert ds["u"].dims == ("time", "xf", "y", "z") and ds["u"].shape[1:] == (nx + 1, ny, nz)
        assert ds["v"].dims == ("time", "x", "yf", "z") and ds["v"].shape[1:] == (nx, ny + 1, nz)
        assert ds["w"].dims == ("time", "x", "y", "zf") and ds["w"].shape[1:] == (nx, ny, nz + 1)
        assert ds["p"].dims == ("time", "x", "y", "z")
        # Snapshots at chunks 0, 2, 4 (every 2 chunks, the last always); diagnostics after every chunk.
        np.testing.assert_array_equal(ds["step"], [0, 20, 40])
        np.testing.assert_array_equal(ds["diag_step"], [0, 10, 20, 30, 40])
        assert ds["diag_time"].dims == ("diag_time",)
        assert fb.load_config(fb.run_config(ds)) == cfg  # the file reproduces its run
        np.testing.assert_allclose(ds["x"], (np.arange(nx) + 0.5) * 0.004 / nx)
        np.testing.assert_allclose(ds["zf"], np.arange(nz + 1) * 0.008 / nz)
        assert float(ds["relative_divergence"][-1]) < 1e-12
        assert float(ds["outflow_flux"][-1]) == pytest.approx(0.5 * 0.004 * 0.003, rel=1e-10)


def test_restart_matches_uninterrupted_run(tmp_path, cfg):
    fb.run(cfg, tmp_path / "full.h5")
    half = fb.run(cfg.replace({"run.steps": 20}), tmp_path / "half.h5")
    assert half["final_step"] == 20
    cont = fb.run(cfg, restart=tmp_path / "half.h5")
    assert cont["path"] == str(tmp_path / "half.h5") and cont["final_step"] == 40
    a, _ = read_checkpoint(tmp_path / "full.h5")
    b, _ = read_checkpoint(tmp_path / "half.h5")
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)  # same compiled chunks, same inputs: bitwise
    with fb.open_run(tmp_path / "half.h5") as ds:
        np.testing.assert_array_equal(ds["diag_step"], [0, 10, 20, 30, 40])


def test_restart_refuses_changed_physics(tmp_path, cfg):
    fb.run(cfg.replace({"run.steps": 10}), tmp_path / "r.h5")
    with pytest.raises(fb.RunFileError, match="fluid.viscosity"):
        fb.run(cfg.replace({"fluid.viscosity": 2e-5}), restart=tmp_path / "r.h5")


def test_restart_may_change_the_time_step(tmp_path, cfg):
    """A run continued with a smaller ``run.dt`` goes on from its checkpoint's time. The inflow
    ramps up linearly over 6e-3 s, and the face velocity is set to the ramp at each step's time:
    the inflow flux at every record equals A U0 t / T (the exact ramp at the clock's time), so a
    clock that restarted from step * dt_new would read 0.5x too early. A second restart at the new
    step keeps the origin: it equals the single continuation bitwise."""
    ramp = cfg.replace({"boundary.inflow_ramp_time": 6e-3, "run.steps": 20})
    area = 0.004 * 0.003
    fb.run(ramp, tmp_path / "a.h5")
    fb.run(ramp, tmp_path / "b.h5")
    finer = ramp.replace({"run.dt": 5e-5, "run.steps": 60})
    with pytest.warns(RuntimeWarning, match="run.dt changes from 0.0001 s to 5e-05 s at step 20"):
        fb.run(finer, restart=tmp_path / "a.h5")
    with pytest.warns(RuntimeWarning, match="run.dt changes"):
        fb.run(finer.replace({"run.steps": 40}), restart=tmp_path / "b.h5")
    fb.run(finer, restart=tmp_path / "b.h5")  # the same dt again: no change, the recorded origin
    with fb.open_run(tmp_path / "a.h5") as ds:
        np.testing.assert_array_equal(ds["diag_step"], [0, 10, 20, 30, 40, 50, 60])
        t = np.asarray(ds["diag_time"])
        np.testing.assert_allclose(t, [0, 1e-3, 2e-3, 2.5e-3, 3e-3, 3.5e-3, 4e-3], rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(ds["inflow_flux"], area * 0.5 * t / 6e-3, rtol=1e-10, atol=1e-20)
        assert fb.run_config(ds)["run"]["dt"] == 5e-5
    a, _ = read_checkpoint(tmp_path / "a.h5")
    b, _ = read_checkpoint(tmp_path / "b.h5")
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    _, _, state, params = simulate.checkpoint_state(tmp_path / "a.h5", with_params=True)
    after = simulate.advance(simulate.scene_from_config(finer), state, params, 10, chunk=10)
    assert float(simulate.clock(after)[0]) == pytest.approx(4.5e-3, rel=1e-12)


def test_existing_output_is_never_overwritten(tmp_path, cfg, capsys):
    out = tmp_path / "x.h5"
    out.write_bytes(b"precious")
    with pytest.raises(fb.RunFileError, match="exists"):
        fb.run(cfg, out)
    assert out.read_bytes() == b"precious"


def test_interrupted_run_keeps_finished_chunks(tmp_path, cfg, monkeypatch):
    calls = {"n": 0}
    real = simulate.compiled_chunk

    def flaky(scene, n):
        fn = real(scene, n)

        def wrapped(s, p):
            calls["n"] += 1
            if calls["n"] == 3:
                raise KeyboardInterrupt
            return fn(s, p)

        return wrapped

    monkeypatch.setattr(simulate, "compiled_chunk", flaky)
    with pytest.raises(KeyboardInterrupt):
        fb.run(cfg, tmp_path / "k.h5")
    with fb.open_run(tmp_path / "k.h5") as ds:
        np.testing.assert_array_equal(ds["diag_step"], [0, 10, 20])
    arrays, _ = read_checkpoint(tmp_path / "k.h5")
    assert int(arrays["step"]) == 20
    monkeypatch.setattr(simulate, "compiled_chunk", real)
    res = fb.run(cfg, restart=tmp_path / "k.h5")
    assert res["final_step"] == 40


def test_nan_stops_with_step_and_field(tmp_path, cfg):
    scene = fb.scene_from_config(cfg)
    params = fb.params_from_config(cfg, scene)
    # An unphysical negative viscosity makes the explicit step blow up within a few chunks.
    bad = fb.FluidParams(params.density, jnp.asarray(-0.05), params.dt, params.body_force, params.inflow_velocity)
    with pytest.raises(fb.SimulationError) as exc:
        fb.run(cfg.replace({"run.steps": 400}), tmp_path / "n.h5", params=bad)
    msg = str(exc.value)
    assert "at step" in msg and ("non-finite" in msg or "CFL" in msg)
    arrays, _ = read_checkpoint(tmp_path / "n.h5")
    assert all(np.all(np.isfinite(v)) for v in arrays.values())  # the last good checkpoint survives
    with fb.open_run(tmp_path / "n.h5") as ds:
        assert int(ds["diag_step"][-1]) == int(arrays["step"])


def test_sweep_reuses_compiled_chunk(cfg):
    """Changing array parameters (viscosity) does not retrace the chunk: every value's config gives
    the same scene, hence the same jitted chunk, and that function compiles once (its own cache of
    compiled executables, counted before and after)."""
    scene = fb.scene_from_config(cfg)
    state = fb.initial_state(cfg, scene)
    fn = simulate.compiled_chunk(scene, 7)
    before = fn._cache_size()
    outs = []
    for mu in (1.8e-5, 3.6e-5, 7.2e-5):
        c = cfg.replace({"fluid.viscosity": mu})
        sc = fb.scene_from_config(c)
        assert simulate.compiled_chunk(sc, 7) is fn  # the function advance calls
        outs.append(fb.advance(sc, state, fb.params_from_config(c, scene), 7, chunk=7))
    assert fn._cache_size() == max(before, 1)
    assert not np.allclose(outs[0].vel[0], outs[2].vel[0])


def _check_memory_plan(cfg):
    """The plan's state memory is the bytes of the state the run builds, on 64 times the test grid
    (where the fields dominate the scalars): the plan counts one value per cell for u, v, w and p,
    the state holds n + 1 faces along each velocity's own axis, so the plan is low by
    sum(1 / n_a) / 4 (2.2 % here; measured 2.5 %), and 0.5 % more is allowed for the scalars. The
    80 GB flag follows the peak estimate: the same bed 80 times larger per axis (3.9e8 cells,
    float64) does not fit."""
    import jax

    from fluidbed_jax.cli import plan_dict

    scaled = lambda k: cfg.replace({"domain.size": [k * x for x in cfg.domain.size],  # noqa: E731
                                    "domain.cells": [k * n for n in cfg.domain.cells]})
    c4 = scaled(4)
    state = fb.initial_state(c4, fb.scene_from_config(c4))
    actual = sum(x.nbytes for x in jax.tree_util.tree_leaves(state)) / 1e6
    p4 = plan_dict(c4)
    faces = sum(1.0 / n for n in c4.domain.cells) / 4
    assert 0.0 <= 1.0 - p4["state_memory_MB"] / actual < faces + 0.005 and p4["fits_80GB_gpu"]
    p80 = plan_dict(scaled(80))
    assert p80["peak_memory_estimate_MB"] > 80e3 and not p80["fits_80GB_gpu"]


def test_cli_run_plan_validate(tmp_path, capsys):
    cfgfile = tmp_path / "bed.toml"
    lines = []
    for sec, kv in BED.items():
        lines.append(f"[{sec}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in kv.items()]
    cfgfile.write_text("\n".join(lines) + "\n")
    assert main(["run", str(cfgfile), "--out", str(tmp_path / "c.h5"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "40 steps" in out and (tmp_path / "c.png").exists()
    assert main(["run", str(cfgfile), "--out", str(tmp_path / "c.h5"), "--no-progress"]) == 2
    # --overwrite replaces it: a new file with the whole run, once (not the old records and the new)
    with fb.open_run(tmp_path / "c.h5") as ds:
        first = (ds["diag_step"].values.tolist(), ds["step"].values.tolist())
    before = (tmp_path / "c.h5").stat().st_mtime_ns
    assert main(["run", str(cfgfile), "--out", str(tmp_path / "c.h5"), "--no-progress", "--overwrite"]) == 0
    assert (tmp_path / "c.h5").stat().st_mtime_ns > before
    with fb.open_run(tmp_path / "c.h5") as ds:
        assert (ds["diag_step"].values.tolist(), ds["step"].values.tolist()) == first and first[0][-1] == 40
    # --set overrides a key of the config for this run (one value per key)
    assert main(["run", str(cfgfile), "--set", "run.steps=30", "--set", "domain.cells=[8, 6, 16]", "--out",
                 str(tmp_path / "s.h5"), "--no-progress", "--log"]) == 0
    out, err = capsys.readouterr()
    assert "30 steps" in out
    # --log: a line at each snapshot chunk (every 2 chunks of 10 steps) and at the last step, each
    # with the wall time per step over the steps since the line before; the first counts the compile
    lines = [ln for ln in err.splitlines() if ln.startswith("fluidbed: step")]
    assert [ln.split()[2] for ln in lines] == ["20", "30"], err
    assert "over 20 steps (incl. compile), CFL" in lines[0] and "over 10 steps, CFL" in lines[1]
    assert "(t = 0.003 s)" in lines[1]
    for bad in ("nope.key=1", "run.steps=20,40", "run.steps=many", "run.steps", "domain.cells=[8,6]"):
        assert main(["run", str(cfgfile), "--set", bad, "--out", str(tmp_path / "t.h5"), "--no-progress"]) == 2
    assert not (tmp_path / "t.h5").exists()
    capsys.readouterr()
    assert main(["plan", str(cfgfile), "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["n_cells"] == 8 * 6 * 16
    _check_memory_plan(fb.load_config(cfgfile))  # validate: tests/test_validate_cli.py


@pytest.mark.slow
def test_float64_config_runs_in_float64_without_x64_preset(tmp_path):
    """A fresh process (JAX x64 off by default) honours run.precision = "float64"."""
    import subprocess
    import sys

    code = (
        "import fluidbed_jax as fb;"
        "cfg = fb.load_config('configs/duct.toml').replace({'run.steps': 4, 'run.chunk': 2});"
        f"r = fb.run(cfg, {str(tmp_path / 'd.h5')!r});"
        "print(r['state'].vel[0].dtype)"
    )
    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, env={**__import__("os").environ, "JAX_ENABLE_X64": "0"})
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "float64"


@pytest.mark.parametrize("name, fmt", [pytest.param("run_format0_bed.h5", 0, marks=pytest.mark.slow), ("run_format3_bed.h5", 3),
                                       ("run_format3_fixed.h5", 3)])
def test_run_file_of_an_earlier_format_restarts(tmp_path, name, fmt):
    """Run files of earlier checkpoint formats (format 0 in the slow suite), 20 steps each in float64: ``run_format0_bed.h5``
    (a 3-sphere bed written before ``run.model`` and the CFD-DEM model existed) and two of format 3,
    the last that named its fields by the state's key paths (the same bed, and 2 fixed spheres whose
    stencils the file holds and a restart rebuilds). Continued by today's code to 40 steps, each
    equals today's uninterrupted 40-step run: its config keys and checkpoint names are still
    understood, a key it lacks takes its default. To float64 round-off, not bitwise: its first 20
    steps may have run on another machine, and XLA:CPU compiles for the host's CPU features, so the
    same step can differ in the last bits (measured: 5e-12 relative after 40 steps on an AVX-512
    host); a field read into the wrong place, or a default that differs, would differ at O(1)."""
    import shutil
    from pathlib import Path

    import h5py

    src = Path(__file__).parent / "data" / name
    with h5py.File(src) as f:
        assert int(np.asarray(f["checkpoint"].attrs.get("checkpoint_format", 0)).reshape(-1)[0]) == fmt
    with fb.open_run(src) as ds:
        stored = fb.run_config(ds)
    assert fmt > 0 or "model" not in stored["run"]  # really the earlier format
    stored["run"]["steps"] = 40
    cfg = fb.load_config(stored)
    shutil.copy(src, tmp_path / "old.h5")
    cont = fb.run(cfg, restart=tmp_path / "old.h5")
    assert cont["final_step"] == 40
    fb.run(cfg, tmp_path / "new.h5")
    a, _ = read_checkpoint(tmp_path / "new.h5")
    b, _ = read_checkpoint(tmp_path / "old.h5")
    assert set(a) == set(b)
    for k in a:
        if np.issubdtype(np.asarray(a[k]).dtype, np.floating):
            scale = max(float(np.max(np.abs(a[k]))), 1e-300)
            np.testing.assert_allclose(b[k], a[k], rtol=1e-9, atol=1e-9 * scale, err_msg=k)
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_checkpoint_names_are_versioned(tmp_path, cfg, monkeypatch):
    """A field renamed in a later format is found under its new name in an older file, and a file
    of a format newer than the code's is refused by name."""
    import h5py

    from fluidbed_jax import io

    fb.run(cfg.replace({"run.steps": 10}), tmp_path / "c.h5")
    arrays, _ = read_checkpoint(tmp_path / "c.h5")
    with h5py.File(tmp_path / "c.h5", "a") as f:
        assert np.asarray(f["checkpoint"].attrs["checkpoint_format"]).reshape(-1)[0] == io.CHECKPOINT_FORMAT
        f["checkpoint"].attrs["checkpoint_format"] = 0
    old = sorted(arrays)[0]
    monkeypatch.setattr(io, "CHECKPOINT_RENAMES", {**io.CHECKPOINT_RENAMES, 0: {old: "renamed_field"}})
    renamed, _ = read_checkpoint(tmp_path / "c.h5")
    assert old not in renamed and set(renamed) == set(arrays) - {old} | {"renamed_field"}
    np.testing.assert_array_equal(renamed["renamed_field"], arrays[old])
    with h5py.File(tmp_path / "c.h5", "a") as f:
        f["checkpoint"].attrs["checkpoint_format"] = io.CHECKPOINT_FORMAT + 1
    with pytest.raises(io.RunFileError, match="newer than this fluidbed_jax"):
        read_checkpoint(tmp_path / "c.h5")


def test_checkpoint_state_continues_like_a_restart(tmp_path, cfg):
    """``checkpoint_state`` gives the config, scene and state of a run file's checkpoint: advanced in
    memory by the remaining steps it equals the uninterrupted run bitwise."""
    fb.run(cfg, tmp_path / "full.h5")
    fb.run(cfg.replace({"run.steps": 20}), tmp_path / "half.h5")
    stored, scene, state = simulate.checkpoint_state(tmp_path / "half.h5")
    assert stored.run.steps == 20 and int(simulate.clock(state)[1]) == 20
    state = simulate.advance(scene, state, simulate.params_from_config(stored, scene), 20, chunk=10)
    want, _ = read_checkpoint(tmp_path / "full.h5")
    got = simulate.state_arrays(state)
    assert set(got) == set(want)
    for k in want:
        np.testing.assert_array_equal(np.asarray(got[k]), want[k], err_msg=k)


def test_cfl_above_one_stops_the_run(tmp_path):
    """A uniform flow accelerated by a body force a in a periodic box reaches u = a t: with dt/h =
    1/125 s/m the CFL number u dt / h passes 1 at u = 125 m/s (t = 0.125 s, step 125), so the chunk
    of steps 120..130 stops the run, naming the CFL number; the file keeps the chunks before."""
    cfg = fb.load_config({
        "run": {"name": "c", "steps": 200, "dt": 1e-3, "chunk": 10, "precision": "float64"},
        "domain": {"size": [1.0, 1.0, 1.0], "cells": [8, 8, 8]},
        "boundary": {a: "periodic" for a in ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")},
        "fluid": {"density": 1.0, "viscosity": 1e-3, "body_force": [1000.0, 0.0, 0.0]},
        "numerics": {"velocity_scale": 1.0},
    })
    with pytest.raises(simulate.SimulationError, match=r"CFL number 1\.04 > 1\.0 at step 130 .*first above 1\.0 at step 12[56]"):
        fb.run(cfg, tmp_path / "c.h5")
    with fb.open_run(tmp_path / "c.h5") as ds:
        assert int(ds["diag_step"][-1]) == 120


@pytest.mark.slow
def test_float32_bed_diagnostics_do_not_depend_on_x64():
    """The bed diagnostics of float32 positions are the same bits in this process (x64 on, as after
    a float64 run or ``analyze``) and in a fresh one with x64 off: no Python float may carry the
    arithmetic into float64 (``jnp.quantile`` with a Python-float q did, for bed_height_99)."""
    import subprocess
    import sys

    code = """
import sys, json, numpy as np, jax, jax.numpy as jnp
from fluidbed_jax.grid import Grid
from fluidbed_jax.particles import ParticleParams
from fluidbed_jax.simulate import bed_diagnostics
rng = np.random.default_rng(3)
out = []
for n in (12, 80, 500, 2000):
    pos = jnp.asarray(rng.uniform(0, 0.004, (n, 3)), jnp.float32)
    vel = jnp.asarray(rng.standard_normal((n, 3)), jnp.float32)
    p = type("P", (), {"particles": ParticleParams(jnp.float32(5e-4), jnp.float32(1000.0))})()
    d = jax.jit(lambda x, v: bed_diagnostics(x, v, p.particles.radius, Grid((8, 8, 8), (0.004, 0.004, 0.004), (("wall", "wall"),) * 3)))(pos, vel)
    out.append({k: float(v).hex() for k, v in d.items()})
print(json.dumps(out))
"""
    runs = []
    for x64 in ("0", "1"):
        env = {**__import__("os").environ, "JAX_ENABLE_X64": x64, "JAX_PLATFORMS": "cpu"}
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
        assert p.returncode == 0, p.stderr[-2000:]
        runs.append(json.loads(p.stdout.strip().splitlines()[-1]))
    assert runs[0] == runs[1]


GRANULAR = {
    "run": {"name": "g", "steps": 20, "dt": 1e-4, "chunk": 10, "precision": "float64"},
    "domain": {"size": [0.006, 0.006, 0.010], "cells": [6, 6, 10]},
    "boundary": {k: "wall" for k in ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")},
    "fluid": {"enabled": False},
    "particles": {"count": 20, "init": "lattice", "lattice_spacing": 1.6, "region": [0, 0, 0, 0.006, 0.006, 0.010]},
}


def _sabotaged(monkeypatch, breaks):
    """compiled_chunk whose result is made non-finite, with the contact-capacity overflow bit set,
    while ``breaks(scene)`` holds (a chunk whose lost contacts drove it unstable)."""
    import dataclasses

    from fluidbed_jax.particles.state import OVERFLOW_BITS

    real = simulate.compiled_chunk

    def chunk(scene, n):
        fn = real(scene, n)

        def run(s, p):
            new = fn(s, p)
            if not breaks(scene):
                return new
            ps = new.particles
            ps = dataclasses.replace(ps.with_kinematics(pos=ps.pos * jnp.nan), overflow=ps.overflow | OVERFLOW_BITS["max_contacts"])
            return dataclasses.replace(new, particles=ps)

        return run

    monkeypatch.setattr(simulate, "compiled_chunk", chunk)


@pytest.mark.slow
def test_overflow_that_went_non_finite_is_redone_first(tmp_path, monkeypatch):
    """A chunk that overflowed a capacity and went non-finite is redone with grown capacities (lost
    contacts can drive a bed unstable within the chunk); a redo that holds runs on. One that keeps
    failing ends after the last reallocation allowed, with the non-finite message and the overflow
    named. (The step is sabotaged here; the replay that locates the first non-finite step runs the
    real one.)"""
    cfg = fb.load_config(GRANULAR)
    cap = simulate.scene_from_config(cfg).particles.max_contacts
    _sabotaged(monkeypatch, lambda scene: scene.particles.max_contacts == cap)
    with pytest.warns(RuntimeWarning, match=r"steps 0\.\.10 redone with larger particle capacities \(max_contacts"):
        res = fb.run(cfg, tmp_path / "a.h5")
    assert res["final_step"] == 20 and res["scene"].particles.max_contacts >= 2 * cap
    _sabotaged(monkeypatch, lambda scene: True)
    monkeypatch.setattr(simulate, "MAX_REDO", 2)  # each reallocation recompiles
    with pytest.warns(RuntimeWarning), pytest.raises(simulate.SimulationError,
                                                    match=r"non-finite .*at step .*overflowed too \(max_contacts\) after 2 reallocation\(s\) of the particle capacities"):
        fb.run(cfg, tmp_path / "b.h5")
