"""The a-priori DEM comparison: wiring checked on a snapshot with a known answer, and the outputs
of a real (tiny) bed run: dataset, summary, figures, XDMF sidecar."""

import math
from pathlib import Path
import xml.etree.ElementTree as ET

import h5py
import jax.numpy as jnp
import numpy as np
import pytest

import fluidbed_jax as fb
from fluidbed_jax.analysis import (analyze, analyze_snapshot, bed_statistics, coarse_shape, crossing_period, dominant_period, plot_analysis,
                                   ratio_standard_error, snapshot_dataset, standard_error, summarize)
from fluidbed_jax.closures.drag import drag_force, get_closure
from fluidbed_jax.grid import Grid
from fluidbed_jax.xdmf import write_xdmf

BED = {
    "run": {"name": "a", "steps": 20, "dt": 1e-5, "chunk": 10, "precision": "float32"},
    "domain": {"size": [0.004, 0.003, 0.008], "cells": [24, 18, 48]},
    "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow", "inflow_velocity": 0.5},
    "particles": {"count": 12, "region": [0, 0, 0, 0.004, 0.003, 0.004]},
}


def test_coarse_cells_closest_to_the_target_size():
    """Per axis the count whose cell is closest to 3 mm in ratio, whether or not it divides the fine
    count: the paper's box gets 5 x 2 x 14 cells (2.96 x 2.8 x 3.0 mm) on both its grids."""
    bc = (("wall", "wall"), ("wall", "wall"), ("inflow", "outflow"))
    g = Grid((48, 18, 273), (7.385e-3, 2.769e-3, 0.042), bc)
    assert coarse_shape(g, 3e-3) == (3, 1, 14)  # 3 cells (2.46 mm, 3/2.46 = 1.219) beat 2 (3.69 mm, 1.231)
    for cells in ((148, 56, 420), (96, 36, 272)):
        h = 0.0148 / cells[0] if cells[0] == 148 else 1e-3 / 6.5
        g = Grid(cells, tuple(n * h for n in cells), bc)
        assert coarse_shape(g, 3e-3) == (5, 2, 14)


def test_snapshot_with_known_answer():
    """Uniform upward gas velocity U everywhere and zero (dynamic) pressure: the fluid-averaged gas
    velocity at every particle is U exactly, the pressure force is the hydrostatic buoyancy alone,
    the DEM drag is the closure's formula at the particle's porosity, and F_DNS adds the buoyancy the
    DNS pressure leaves out."""
    cfg = fb.load_config(BED)
    g = Grid(tuple(cfg.domain.cells), tuple(cfg.domain.size), cfg.bc)
    U = 0.7
    vel = tuple(np.full(g.component_shape(c), U if c == 2 else 0.0) for c in range(3))
    p = np.zeros(g.shape)
    rng = np.random.default_rng(0)
    pos = np.array([[1e-3, 1e-3, 1.2e-3], [3e-3, 2e-3, 4.0e-3], [2e-3, 1.5e-3, 6e-3]]) + rng.uniform(-1e-4, 1e-4, (3, 3))
    pvel = np.zeros((3, 3))
    force = np.tile([0.0, 0.0, 3e-6], (3, 1))
    out = analyze_snapshot(vel, p, pos, pvel, force, cfg, closures=["beetstra"], filters=["exact"], solid_method="exact")
    np.testing.assert_allclose(out["gas_velocity"], np.tile([0.0, 0.0, U], (3, 1)), atol=1e-12)
    vp = math.pi * 1e-9 / 6
    rho_g = 1.2 * 9.81 * vp
    np.testing.assert_allclose(out["pressure_force"], np.tile([0.0, 0.0, rho_g], (3, 1)), rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(out["F_dns"][:, 2], 3e-6 + rho_g, rtol=1e-12)
    eps = out["porosity"][:, 0]
    # exact filter, analytic: each sphere lies wholly inside one coarse cell, so a cell's porosity is
    # 1 - (its spheres) V_p / V_cell; DEM-style trilinear interpolation between cell centres, held
    # constant between a wall and the first centre
    shape = coarse_shape(g, 3e-3)
    hc = np.array(cfg.domain.size) / np.array(shape)
    cell = np.floor(pos / hc).astype(int)
    assert np.all(np.floor((pos - 5e-4) / hc) == cell) and np.all(np.floor((pos + 5e-4) / hc) == cell)
    eps_cell = np.ones(shape)
    for c in cell:
        eps_cell[tuple(c)] -= vp / np.prod(hc)
    expected = []
    for x in pos:
        w = []
        for a in range(3):
            s = x[a] / hc[a] - 0.5
            i0 = int(np.clip(np.floor(s), 0, max(shape[a] - 2, 0)))
            t = float(np.clip(s - i0, 0.0, 1.0)) if shape[a] > 1 else 0.0
            w.append({i0: 1.0 - t, min(i0 + 1, shape[a] - 1): t} if shape[a] > 1 else {0: 1.0})
        expected.append(sum(wx * wy * wz * eps_cell[i, j, k] for i, wx in w[0].items() for j, wy in w[1].items() for k, wz in w[2].items()))
    np.testing.assert_allclose(eps, expected, rtol=1e-12)
    fd = np.asarray(drag_force("beetstra", jnp.asarray(eps), jnp.tile(jnp.array([0.0, 0.0, U]), (3, 1)), 1e-3, 1.2, 1.8e-5))
    np.testing.assert_allclose(out["F_dem_drag"][:, 0, 0], fd, rtol=1e-10)
    np.testing.assert_allclose(out["F_dem"][:, 0, 0], fd / eps[:, None], rtol=1e-10)
    np.testing.assert_allclose(out["F_dem_model_a"][:, 0, 0], fd + out["pressure_force"], rtol=1e-10)


def test_three_ratios_in_homogeneous_equilibrium():
    """A homogeneous bed in equilibrium, built as fields: a simple cubic lattice at solid fraction
    0.437 (the paper's bed, porosity 0.563) in a box periodic in x and y with walls in z, coarse
    cells of 3 x 3 x 3 lattice cells (every particle sees the same porosity), particles at rest,
    the interstitial gas velocity U0 / eps everywhere, the dynamic pressure falling linearly by
    (1 - eps) W / V_p per metre (each coarse cell is symmetric about its mid-plane, so its
    fluid-weighted pressure is exactly linear) and every DNS force the buoyant weight W. Then the
    closure's drag ratio r = F_A(eps, Re_0) / F_needed(eps) is, in closed form: eq1_total = drag =
    equilibrium_prediction = r, model_a = (r eps W + (1 - eps) W + B) / (W + B) with B the
    hydrostatic buoyancy, the pressure force over the weight 1 - eps + B / W; and Beetstra's r at
    this state is 0.65-0.67 (22.2-22.7 against the 34.1 the weight needs)."""
    d, rho, mu, rho_p, U0, g0 = 1e-3, 1.2, 1.8e-5, 1000.0, 0.5, 9.81
    vp = math.pi * d**3 / 6
    a = (vp / 0.437) ** (1 / 3)  # lattice spacing: solid fraction 0.437
    L = 6 * a
    cfg = fb.load_config({
        "run": {"name": "eq", "steps": 10, "dt": 1e-6, "chunk": 10, "precision": "float64"},
        "domain": {"size": [L, L, L], "cells": [36, 36, 36]},
        "boundary": {"x_lo": "periodic", "x_hi": "periodic", "y_lo": "periodic", "y_hi": "periodic",
                     "z_lo": "inflow", "z_hi": "outflow", "inflow_velocity": U0},
        "fluid": {"density": rho, "viscosity": mu},
        "particles": {"count": 216, "diameter": d, "density": rho_p, "motion": "fixed"},
    })  # fmt: skip
    g = Grid(tuple(cfg.domain.cells), tuple(cfg.domain.size), cfg.bc)
    c = (np.arange(6) + 0.5) * a
    pos = np.stack(np.meshgrid(c, c, c, indexing="ij"), -1).reshape(-1, 3)
    eps = 1 - 0.437
    W = (rho_p - rho) * vp * g0
    B = rho * vp * g0
    G = (1 - eps) * W / vp  # -dp/dz of the dynamic pressure
    vel = tuple(np.full(g.component_shape(k), U0 / eps if k == 2 else 0.0) for k in range(3))
    z = g.centres(2)
    p = np.broadcast_to(-G * z, g.shape).copy()
    force = np.tile([0.0, 0.0, W], (len(pos), 1))  # the DNS force (IB + inner fluid), hydrostatic part excluded
    rec = analyze_snapshot(vel, p, pos, np.zeros_like(pos), force, cfg, cell_diameters=3 * a / d,
                           closures=["beetstra", "ergun_wen_yu"], filters=["exact"], solid_method="exact")
    assert rec["coarse_shape"] == (2, 2, 2)
    np.testing.assert_allclose(rec["porosity"], eps, rtol=1e-12)
    np.testing.assert_allclose(rec["pressure_force"][:, 2], (1 - eps) * W + B, rtol=1e-9)
    ds = snapshot_dataset([rec], [1e-3], ["beetstra", "ergun_wen_yu"], ["exact"], cfg)
    s = summarize(ds)
    assert s["pressure_force_over_weight"] == pytest.approx(1 - eps + B / W, rel=1e-9)
    assert s["mean_porosity"]["exact"] == pytest.approx(eps, rel=1e-12)
    for name in ("beetstra", "ergun_wen_yu"):
        f_needed = eps * W / (3 * math.pi * mu * d * U0)
        r = float(get_closure(name)(eps, rho * d * U0 / mu)) / f_needed
        res = s["ratio"][f"{name}/exact"]
        assert res["eq1_total"] == pytest.approx(r, rel=1e-9) and res["mean_ratio"] == res["eq1_total"]
        assert res["drag"] == pytest.approx(r, rel=1e-9)
        assert res["equilibrium_prediction"] == pytest.approx(r, rel=1e-12)
        assert res["model_a"] == pytest.approx((r * eps * W + (1 - eps) * W + B) / (W + B), rel=1e-9)
    assert 0.65 <= s["ratio"]["beetstra/exact"]["eq1_total"] <= 0.67


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("an")
    res = fb.run(fb.load_config(BED), d / "a.h5")
    return d, res


def test_analyze_a_bed_run(tiny_run):
    d, res = tiny_run
    ds, summary = analyze(res["path"])
    assert ds["F_dem"].dims == ("time", "particle", "closure", "filter", "xyz")
    assert ds.sizes["time"] == 2 and ds.sizes["particle"] == 12  # snapshots at steps 10, 20 (step 0 has no force)
    assert set(summary["ratio"]) == {f"{c}/{f}" for c in ("ergun_wen_yu", "beetstra", "tenneti", "tang") for f in ("exact", "gaussian")}
    r = summary["ratio"]["beetstra/exact"]
    hb = 1.2 * math.pi / 6 * 1e-9 * 9.81  # the hydrostatic buoyancy, which Eq. 1's total force leaves out
    # the DNS force as the run wrote it (the closure's force is checked against its formula above)
    with fb.open_run(res["path"]) as run:
        keep = np.isin(np.round(run["time"].values, 12), np.round(ds["time"].values, 12))
        f_run = run["particle_force"].values[keep][..., 2]
    assert keep.sum() == 2
    np.testing.assert_allclose(ds["F_dns"].sel(xyz="z").values, f_run + hb, rtol=1e-6)  # a float32 run
    manual = float(ds["F_dem"].sel(closure="beetstra", filter="exact", xyz="z").mean() / f_run.mean())
    assert r["mean_ratio"] == pytest.approx(manual, rel=1e-6) and r["eq1_total"] == r["mean_ratio"]
    assert {"drag", "model_a", "mean_porosity", "equilibrium_prediction"} <= set(r)
    assert r["eq1_total_sem"] is None and r["drag_sem"] is None  # two snapshots: too few for an error
    figs = plot_analysis(ds, res["path"], d)
    assert all(p.stat().st_size > 1000 for p in figs)
    # bed statistics: the means of the stored diagnostics, and the force in units of the buoyant weight
    b = summary["bed"]
    with fb.open_run(res["path"]) as run:
        h = run["bed_height_mean"].values
        fz = run["particle_mean_force_z"].values
    assert b["samples"] == len(h) and b["mean"]["bed_height_mean"] == pytest.approx(h.mean(), rel=1e-12)
    assert set(b["sem"]) == set(b["mean"]) and b["sem"]["bed_height_mean"] is None  # 3 records: too few
    weight = (1000.0 - 1.2) * math.pi / 6 * 1e-9 * 9.81
    assert b["force_z_over_weight"] == pytest.approx(fz.mean() / weight, rel=1e-12)
    with pytest.raises(fb.io.RunFileError, match="fewer than 2 diagnostics"):
        bed_statistics(res["path"], t_start=1.0)
    with fb.open_run(res["path"]) as run:
        t = run["diag_time"].values
    part = bed_statistics(res["path"], t_end=float(t[2]))  # the first three records
    assert part["samples"] == 3 and part["mean"]["bed_height_mean"] == pytest.approx(h[:3].mean(), rel=1e-12)
    # a window ending at the first forced snapshot (step 10): that snapshot alone, the bed statistics to it
    t10 = float(ds["time"].values[0])
    first, s1 = analyze(res["path"], t_end=t10, closures=["beetstra"], filters=["exact"])
    assert first.sizes["time"] == 1 and s1["bed"]["t_end"] <= t10 + 1e-12
    np.testing.assert_array_equal(first["F_dem"].values[0], ds["F_dem"].sel(closure=["beetstra"], filter=["exact"]).values[0])
    with pytest.raises(fb.io.RunFileError, match="no snapshot in 0.0 <= t <= 1e-06 s"):
        analyze(res["path"], t_end=1e-6)


@pytest.mark.parametrize("f", [6.1, 12.0, 23.7])
def test_dominant_period_of_a_noisy_tone(f):
    """A tone of frequency f (3 to 12 periods) plus a drift and 20 % noise, 0.5 s sampled every 5 ms (the bed
    diagnostics' rate): the periodogram peak with log-parabolic refinement finds 1/f to 3 % (its bias
    for a pure Hann-windowed tone is below ~2 % of a bin, 1/T = 2 Hz, i.e. < 0.04 Hz; the noise adds
    less than that), and the rms of a unit-amplitude sine is 1/sqrt(2)."""
    rng = np.random.default_rng(1)
    t = np.arange(101) * 5e-3
    x = 20e-3 + 1e-3 * t + np.sin(2 * np.pi * f * t + 0.4) + 0.2 * rng.standard_normal(t.size)
    period, rms = dominant_period(t, x)
    assert period == pytest.approx(1.0 / f, rel=0.03)
    assert rms == pytest.approx(math.sqrt(0.5 + 0.04), rel=0.1)
    assert math.isnan(dominant_period(t[:5], x[:5])[0])
    slow = np.sin(2 * np.pi * 3.0 * t)  # 1.5 periods: not resolved
    assert math.isnan(dominant_period(t, slow)[0])
    # the mean-crossing period: each crossing time is off by ~noise / slope = 0.2 / (2 pi) ~ 3 % of a
    # period (1 sigma); the difference of the first and last, over n >= 2 periods: ~2 % (1 sigma), 5 %
    cp, n = crossing_period(t, x)
    assert n >= 2 and cp == pytest.approx(1.0 / f, rel=0.05)
    # 1.5 periods, no noise: one full cycle; detrending a non-integer number of periods shifts the
    # two crossings by different amounts (+2.9 % here), hence 4 %
    cp, n = crossing_period(t, np.sin(2 * np.pi * 3.0 * t + 5.34))
    assert n == 1 and cp == pytest.approx(1 / 3.0, rel=0.04)
    # sampled every 5 ms, then every 3 ms from 0.25 s on (a run continued with a smaller run.dt):
    # interpolated onto uniform times, the same tone to the same 3 % (read as uniform: 13-24 % off)
    tv = np.concatenate([np.arange(51) * 5e-3, 0.25 + np.arange(1, 84) * 3e-3])
    xv = 20e-3 + 1e-3 * tv + np.sin(2 * np.pi * f * tv + 0.4) + 0.2 * rng.standard_normal(tv.size)
    assert dominant_period(tv, xv)[0] == pytest.approx(1.0 / f, rel=0.03)


def _ar1(rho, n, reps, rng):
    """``reps`` stationary AR(1) series of ``n`` samples, unit innovations."""
    e = rng.standard_normal((reps, n))
    x = np.empty_like(e)
    x[:, 0] = e[:, 0] / math.sqrt(1 - rho**2)
    for i in range(1, n):
        x[:, i] = rho * x[:, i - 1] + e[:, i]
    return x


def _ar1_sem(rho, n):
    """The exact standard error of the mean of ``n`` samples of that AR(1) series:
    var = gamma_0 / n * (1 + 2 sum_k (1 - k/n) rho^k), gamma_0 = 1 / (1 - rho^2)."""
    k = np.arange(1, n)
    return math.sqrt((1 + 2 * np.sum((1 - k / n) * rho**k)) / (n * (1 - rho**2)))


def test_standard_error_of_correlated_series():
    """Overlapping batch means against the exact error of an AR(1) mean (rho = 0.7, tau = 5.7 samples,
    N = 1000): over 2000 series the rms estimate is that error to 5 % (the estimator's bias at a
    batch of 200 samples is ~2 %, the sampling scatter of the rms 0.8 %). The effective sample count,
    pooled over the series, is N / tau to 8 %. A ratio of means whose numerator is R0 times the denominator plus an
    independent AR(1) error e: to first order its error is that of mean(e) over the denominator's mean."""
    rng = np.random.default_rng(11)
    rho, n = 0.7, 1000
    x = _ar1(rho, n, 2000, rng)
    est = np.array([standard_error(xi) for xi in x])
    exact = _ar1_sem(rho, n)
    assert np.sqrt(np.mean(est[:, 0] ** 2)) == pytest.approx(exact, rel=0.05)
    assert x.mean(axis=1).std(ddof=1) == pytest.approx(exact, rel=0.05)  # the reference itself, checked by sampling
    tau = (1 + rho) / (1 - rho)
    # effective samples var(x) / sem^2, pooled over the series (the estimator's ~4 % low bias in sem^2 included)
    assert np.mean(x.var(axis=1, ddof=1)) / np.mean(est[:, 0] ** 2) == pytest.approx(n / tau, rel=0.08)
    assert math.isnan(standard_error(x[0, :9])[0]) and standard_error(np.full(50, 2.0)) == (0.0, 50.0)
    den = 2.0 + 0.1 * _ar1(rho, n, 2000, rng)
    num = 0.55 * den + 0.05 * x
    r_est = np.array([ratio_standard_error(a, b)[0] for a, b in zip(num, den)])
    assert np.sqrt(np.mean(r_est**2)) == pytest.approx(0.05 * exact / 2.0, rel=0.05)
    assert ratio_standard_error(0.55 * den[0], den[0])[0] == pytest.approx(0.0, abs=1e-15)


def test_analyze_command_prints_the_ratios_and_bed(tiny_run, capsys):
    """The text report of ``fluidbed analyze``: one line per closure and filter with its ratios, and the
    bed line; a window of two snapshots has no standard error, which reads ``n/a``."""
    from fluidbed_jax.cli import main

    d, res = tiny_run
    assert main(["analyze", str(res["path"]), "--out", str(d / "cli_analysis.nc")]) == 0
    out = capsys.readouterr().out
    assert "beetstra/exact" in out and "+-   n/a" in out and "2<z> = " in out and "standard error n/a" in out


def test_xdmf_sidecar_points_at_real_datasets(tiny_run):
    d, res = tiny_run
    xmf = write_xdmf(res["path"])
    root = ET.parse(xmf).getroot()
    times = root.findall(".//Time")
    assert len(times) == 3
    # no HyperSlab (ParaView's Xdmf3 reader skips them) and every Polyvertex names its connectivity
    assert not [e for e in root.iter("DataItem") if e.get("ItemType") == "HyperSlab"]
    topo = [t for t in root.iter("Topology") if t.get("TopologyType") == "Polyvertex"]
    assert len(topo) == 3 and all(t.find("DataItem") is not None for t in topo)
    refs = [e for e in root.iter("DataItem") if e.get("Format") == "HDF"]
    assert refs
    for e in refs:
        fname, name = e.text.split(":")
        with h5py.File(d / fname, "r") as f:
            assert tuple(f[name].shape) == tuple(int(x) for x in e.get("Dimensions").split()), e.text
    # the geometry of u is the x-face / y-centre / z-centre lattice, in the file's memory order
    with h5py.File(d / "a_mesh.h5", "r") as f:
        xyz = f["u_xyz"][...].reshape(25, 18, 48, 3)
    np.testing.assert_allclose(xyz[3, 0, 0], [3 * 0.004 / 24, 0.5 * 0.003 / 18, 0.5 * 0.008 / 48], rtol=1e-6)


def test_xdmf_loads_in_vtk_bit_identical_to_the_run_file(tiny_run, tmp_path, monkeypatch):
    """VTK's XDMF reader (the one the ``vtk`` wheel ships) loads every field and every sphere
    attribute of a snapshot equal to the run file, bit for bit, also after the run file, sidecar and
    .xmf are moved together to another directory and read from a third one."""
    vtk_xdmf = pytest.importorskip("vtkmodules.vtkIOXdmf2")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as pipeline

    d, res = tiny_run
    xmf = write_xdmf(res["path"])
    moved = tmp_path / "moved"
    moved.mkdir()
    for p in (Path(res["path"]), xmf, d / "a_mesh.h5"):
        (moved / p.name).write_bytes(p.read_bytes())
    monkeypatch.chdir(tmp_path)
    reader = vtk_xdmf.vtkXdmfReader()
    reader.SetFileName(str(moved / xmf.name))
    reader.UpdateInformation()
    times = reader.GetOutputInformation(0).Get(pipeline.TIME_STEPS())
    assert len(times) == 3
    with h5py.File(moved / "a.h5", "r") as f:
        for i in (1, 2):
            reader.UpdateTimeStep(times[i])
            out = reader.GetOutputDataObject(0)
            blocks = {out.GetMetaData(b).Get(out.NAME()).split("[")[0]: out.GetBlock(b) for b in range(out.GetNumberOfBlocks())}
            assert set(blocks) == {"u", "v", "w", "p", "spheres"}
            for k in ("u", "v", "w", "p"):
                np.testing.assert_array_equal(vtk_to_numpy(blocks[k].GetPointData().GetArray(k)), f[k][i].ravel())
            sph = blocks["spheres"]
            assert sph.GetNumberOfCells() == 12
            np.testing.assert_array_equal(vtk_to_numpy(sph.GetPoints().GetData()), f["particle_position"][i])
            for k in ("particle_velocity", "particle_spin", "particle_force", "particle_torque"):
                np.testing.assert_array_equal(vtk_to_numpy(sph.GetPointData().GetArray(k)), f[k][i])

def test_xdmf_command_rewrites_the_sidecar_and_refuses_a_foreign_file(tiny_run, tmp_path, capsys):
    from fluidbed_jax.cli import main

    d, res = tiny_run
    assert main(["xdmf", str(res["path"])]) == 0
    assert (d / "a.xmf").is_file() and (d / "a_mesh.h5").is_file()
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["data"] = np.zeros(3)
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["xdmf", str(foreign)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "not a fluidbed run file" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_window_edges_admit_float32_record_times():
    """A compact analysis stores record times in float32: ``step * dt`` at step 40 000 of 7.5e-6 s
    reads 0.29999998. A window edge at 0.3 keeps that record; one time step beyond an edge stays out."""
    from fluidbed_jax.analysis import in_window

    t = (np.float32([38000, 40000, 42000]) * np.float32(7.5e-6)).astype(float)
    assert t[1] < 0.3
    assert in_window(t, 0.3).tolist() == [False, True, True]
    assert in_window(t, 0.0, 0.3).tolist() == [True, True, False]
    assert in_window(t, 0.285, 0.315).all()
    assert not in_window(np.array([0.3 - 7.5e-6]), 0.3)[0] and not in_window(np.array([0.3 + 7.5e-6]), 0.0, 0.3)[0]
