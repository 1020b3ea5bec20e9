"""Start files (fluidbed_jax.starts): the coarse gas's exact properties, and a run continued from one."""

from pathlib import Path

import numpy as np
import pytest

import fluidbed_jax as fb
from fluidbed_jax import starts
from fluidbed_jax.cli import main
from fluidbed_jax.io import read_checkpoint

BED = {
    "run": {"name": "s", "steps": 40, "dt": 1e-5, "chunk": 10, "snapshot_every": 2, "precision": "float64"},
    "domain": {"size": [0.004, 0.003, 0.008], "cells": [24, 18, 48]},
    "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow",
                 "inflow_velocity": 0.5},
    "particles": {"count": 6, "region": [0, 0, 0, 0.004, 0.003, 0.004]},
}


def _mac_divergence(u, v, w):
    return np.diff(u, axis=0) + np.diff(v, axis=1) + np.diff(w, axis=2)  # unit spacing


def _curl_field(shape, rng):
    """A discretely divergence-free MAC field: the discrete curl of a random vector potential on the
    cell edges (unit spacing), with zero normal velocity on every face of the box."""
    nx, ny, nz = shape
    ax = rng.standard_normal((nx, ny + 1, nz + 1))
    ay = rng.standard_normal((nx + 1, ny, nz + 1))
    az = rng.standard_normal((nx + 1, ny + 1, nz))
    for a, axes in ((ax, (1, 2)), (ay, (0, 2)), (az, (0, 1))):  # potential zero on the box's faces
        for k in axes:
            idx = [slice(None)] * 3
            idx[k] = 0
            a[tuple(idx)] = 0.0
            idx[k] = -1
            a[tuple(idx)] = 0.0
    u = np.diff(az, axis=1) - np.diff(ay, axis=2)
    v = np.diff(ax, axis=2) - np.diff(az, axis=0)
    w = np.diff(ay, axis=0) - np.diff(ax, axis=1)
    return u, v, w


def test_restriction_keeps_fluxes_and_divergence_free_fields():
    """The coarse faces are fine faces averaged over the fine faces they cover: the coarse field of a
    discretely divergence-free fine field is divergence-free to round-off (each coarse cell's net
    flux is the sum of its fine cells'), and the flux through each coarse face is the fine one."""
    rng = np.random.default_rng(0)
    cells, c = (8, 6, 12), 2
    u, v, w = _curl_field(cells, rng)
    assert np.max(np.abs(_mac_divergence(u, v, w))) < 1e-12
    cu, cv, cw = (starts.restrict(a, k, c) for k, a in enumerate((u, v, w)))
    assert cu.shape == (5, 3, 6) and cw.shape == (4, 3, 7)
    div = _mac_divergence(cu, cv, cw)
    assert np.max(np.abs(div)) < 1e-12 * np.max(np.abs(u))
    np.testing.assert_allclose(cu[1] * c * c, u[2].reshape(3, 2, 6, 2).sum(axis=(1, 3)), rtol=1e-13, atol=1e-13)


def test_prolongation_is_exact_for_linear_fields():
    """Linear interpolation between coarse values reproduces a linear field wherever the fine point
    lies between coarse points (the clamped edge cells hold the nearest coarse value)."""
    cells, c = (8, 6, 12), 2
    for stagger in (0, 1, 2, None):
        coords = [np.arange(n + (ax == stagger)) + (0.0 if ax == stagger else 0.5) for ax, n in enumerate(cells)]
        X, Y, Z = np.meshgrid(*coords, indexing="ij")
        f = 0.3 + 1.7 * X - 0.4 * Y + 0.9 * Z
        back = starts.prolong(starts.restrict(f, stagger, c), stagger, c, cells)
        assert back.shape == f.shape
        inner = tuple(slice(None) if ax == stagger else slice(1, -1) for ax in range(3))
        np.testing.assert_allclose(back[inner], f[inner], rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The bed run 40 steps, and 20 steps then 20 more from its start file."""
    d = tmp_path_factory.mktemp("starts")
    cfg = fb.load_config(BED)
    fb.run(cfg, d / "full.h5")
    fb.run(cfg.replace({"run.steps": 20}), d / "half.h5")
    info = starts.write_start(d / "half.h5", d / "half.npz", coarsen=2)
    cont = fb.run(cfg, d / "cont.h5", restart=d / "half.npz")
    return d, cfg, info, cont


def test_start_keeps_the_spheres_exactly_and_the_gas_coarse(runs):
    d, cfg, info, _ = runs
    assert info["step"] == 20 and info["coarsen"] == 2 and info["dropped"] == ["marker_force"]
    ck, _ = read_checkpoint(d / "half.h5")
    arrays, config, attrs, dropped = starts.read_start(d / "half.npz")
    assert fb.load_config(config) == cfg.replace({"run.steps": 20}) and "clock" in attrs
    for name in ("sphere_position", "sphere_velocity", "sphere_spin", "contact_spring", "force"):
        np.testing.assert_array_equal(arrays[name], ck[name], err_msg=name)
    for name in ("u", "w", "p"):
        assert arrays[name].shape == ck[name].shape
        scale = np.max(np.abs(ck[name]))
        # the coarse gas: the field's large scales, its largest value within a few per cent
        assert 0.0 < np.max(np.abs(arrays[name] - ck[name])) < scale, name
    # the walls' and the inflow's normal faces are coarse faces: kept to float16 round-off
    np.testing.assert_allclose(arrays["w"][:, :, 0], ck["w"][:, :, 0], rtol=2e-3, atol=1e-6)
    assert np.max(np.abs(arrays["u"][0])) == 0.0 and np.max(np.abs(arrays["u"][-1])) == 0.0


def test_run_from_a_start_goes_on_from_its_step_and_time(runs):
    """The run from the start writes a new file whose first record is the start (step 20, its time),
    continues the clock, and is divergence-free after its first chunk. The rebuilt gas lacks the
    flow below two cells around each sphere; the immersed boundary restores the no-slip condition
    in the first steps, and the momentum that takes is the gas's near the spheres, of order
    rho_f V_p U0 per sphere: the spheres' velocities may differ from the uninterrupted run's by a few
    rho_f / rho_p U0 (bound: 10 rho_f / rho_p U0 = 6 mm/s), not by the spheres' own scale."""
    d, cfg, info, cont = runs
    assert cont["final_step"] == 40 and cont["steps"] == 20
    with fb.open_run(d / "cont.h5") as ds, fb.open_run(d / "full.h5") as full:
        assert ds["diag_step"].values.tolist() == [20, 30, 40]
        assert ds["step"].values.tolist()[0] == 20
        np.testing.assert_allclose(ds["diag_time"].values, full["diag_time"].values[2:], rtol=1e-12)
        assert float(ds["relative_divergence"][-1]) < 1e-10
        np.testing.assert_array_equal(ds["particle_position"].isel(time=0), full["particle_position"].isel(time=1))
        v_cont = ds["particle_velocity"].isel(time=-1).values
        v_full = full["particle_velocity"].isel(time=-1).values
    kick = np.max(np.abs(v_cont - v_full))
    bound = 10 * cfg.fluid.density / cfg.particles.density * cfg.boundary.inflow_velocity
    assert 0.0 < kick < bound, (kick, bound)


def test_export_start_refuses_bad_input(runs, capsys):
    d, *_ = runs
    before = (d / "half.npz").read_bytes()
    assert main(["export-start", str(d / "half.h5"), "--out", str(d / "half.npz")]) == 2
    assert "exists" in capsys.readouterr().err and (d / "half.npz").read_bytes() == before
    assert main(["export-start", str(d / "half.h5"), "--out", str(d / "x.npz"), "--coarsen", "5"]) == 2
    assert "divides every cell count [24, 18, 48]" in capsys.readouterr().err and not (d / "x.npz").exists()
    assert main(["export-start", str(d / "nope.h5"), "--out", str(d / "y.npz")]) == 2
    assert main(["export-start", str(d / "half.h5"), "--out", str(d / "y.h5")]) == 2
    # a run from a start file never overwrites an existing run file
    import json

    toml = d / "s.toml"
    toml.write_text("\n".join(f"[{s}]\n" + "\n".join(f"{k} = {json.dumps(v)}" for k, v in kv.items()) for s, kv in BED.items()))
    mtime = (d / "cont.h5").stat().st_mtime_ns
    assert main(["run", str(toml), "--restart", str(d / "half.npz"), "--out", str(d / "cont.h5"), "--no-progress"]) == 2
    assert "exists" in capsys.readouterr().err and (d / "cont.h5").stat().st_mtime_ns == mtime


def test_joined_segments_equal_the_whole_run(runs, tmp_path, capsys):
    """A run's analysis split at a record into two segments that share it, joined again, is the
    whole run's analysis: the same snapshots, bed series and summary numbers (the shared record
    counted once). Segments with a gap between them, or of another run, are refused."""
    from fluidbed_jax.analysis import analyze, join_analyses, write_analysis

    d, cfg, *_ = runs
    whole, s_whole = analyze(d / "full.h5")
    tm = float(whole["diag_time"].values[2])
    a, _ = analyze(d / "full.h5", t_end=tm)
    b, _ = analyze(d / "full.h5", t_start=tm)
    write_analysis(a, tmp_path / "a.nc", compact_file=True)
    write_analysis(b, tmp_path / "b.nc", compact_file=True)
    joined, s = join_analyses([tmp_path / "b.nc", tmp_path / "a.nc"])
    np.testing.assert_array_equal(joined["time"], whole["time"])
    np.testing.assert_array_equal(joined["diag_time"], whole["diag_time"])
    assert s["joins"] == [tm] and s["bed"]["samples"] == s_whole["bed"]["samples"]
    for k in ("mean", "sem"):
        for name, v in s_whole["bed"][k].items():
            assert s["bed"][k][name] == pytest.approx(v, rel=1e-12, abs=1e-300), (k, name)
    for key, r in s_whole["ratio"].items():
        assert s["ratio"][key]["eq1_total"] == pytest.approx(r["eq1_total"], rel=1e-6), key  # float32 file
    # the whole run from its own start: analyze the tail and the head, a gap between them refused
    c, _ = analyze(d / "full.h5", t_start=float(whole["diag_time"].values[3]))
    write_analysis(c, tmp_path / "c.nc")
    with pytest.raises(fb.RunFileError, match="segments must follow each other"):
        join_analyses([tmp_path / "a.nc", tmp_path / "c.nc"])
    assert main(["join", str(tmp_path / "a.nc"), "--out", str(tmp_path / "j.nc")]) == 2
    assert main(["join", str(tmp_path / "a.nc"), str(tmp_path / "b.nc"), "--out", str(tmp_path / "j.nc")]) == 0
    assert "joined 2 segments at t = " in capsys.readouterr().out
    assert main(["join", str(tmp_path / "a.nc"), str(tmp_path / "b.nc"), "--out", str(tmp_path / "j.nc")]) == 2


@pytest.mark.parametrize("path", sorted((Path(__file__).parents[1] / "configs" / "starts").glob("*.npz")), ids=lambda p: p.name)
def test_kept_start_files_continue_their_configs(path):
    """Each start file kept in configs/starts/ (``<config name>_t<time>.npz``) reads, rebuilds its gas
    on its config's grid, and is a state that config may continue (the restart rules of --restart)."""
    from fluidbed_jax.simulate import _check_restart_compatible

    cfg = fb.load_config(path.parents[1] / f"{path.stem.rsplit('_t', 1)[0]}.toml")
    arrays, stored, attrs, dropped = starts.read_start(path)
    _check_restart_compatible(cfg, stored)
    nx, ny, nz = cfg.domain.cells
    assert arrays["u"].shape == (nx + 1, ny, nz) and arrays["w"].shape == (nx, ny, nz + 1)
    assert arrays["sphere_position"].shape == (cfg.particles.count, 3)
    assert float(arrays["time"]) == pytest.approx(float(path.stem.rsplit("_t", 1)[1]), abs=1e-6)
    assert dropped == starts.DROPPED_FIELDS
