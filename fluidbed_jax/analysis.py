"""The a-priori test of unresolved CFD-DEM gas–solid force closures against the DNS (Kriebitzsch,
van der Hoef & Kuipers 2013, Section 3).

For every sampled snapshot of a bed run and every particle:

1. coarse-grain the DNS onto a DEM-like grid of cells about ``cell_diameters * d`` wide (the paper's
   DEM used ~3 d; per axis the cell count whose cell size is closest to that; coarse cells need not
   be unions of fine cells, :func:`fluidbed_jax.closures.coarse_grain.overlap_matrix`):

   * porosity ``eps`` per coarse cell, by each filter: ``"exact"`` (exact sphere–cell volume
     overlap) and ``"gaussian"`` (each sphere's volume spread by a Gaussian of standard deviation
     ``d``, conserving the solid volume);
   * gas velocity: the interstitial velocity, the average over the *fluid* part of each coarse cell
     (the fine cells weighted by ``1 - alpha``, ``alpha`` their solid fraction, so the IB fluid
     inside the spheres does not count);
   * pressure: the fluid-weighted average, and its gradient (central differences); the hydrostatic
     part ``rho_f g`` — which the DNS pressure excludes — is added back;

2. interpolate ``eps``, ``u`` and ``grad P`` to the particle centre (trilinear, as DEM codes do);

3. evaluate each closure ``F_A(eps, Re)`` (:mod:`fluidbed_jax.closures.drag`, convention A) with
   ``Re = rho d eps |u - v| / mu``: the closure's drag ``F_d = 3 pi mu d eps F_A (u - v)`` and its
   total gas–solid force by the paper's Eq. 1, ``F_d / eps = 3 pi mu d F_A (u - v)`` (in a
   homogeneous suspension the mean pressure gradient carries ``(1 - eps)/eps`` of the drag, so
   drag plus pressure force is ``F_d / eps``);

4. the DNS total gas–solid force is ``F_DNS = F_h - rho_f V_p g`` (the IB force plus the inner-fluid
   term, :mod:`fluidbed_jax.coupled`, plus the hydrostatic buoyancy the DNS pressure leaves out), and
   its drag part ``F_DNS + V_p grad P`` with the coarse pressure gradient ``grad P``.

Three ratios of particle means of the vertical components, per closure and filter:

* ``eq1_total = <F_d / eps> / <F_DNS + rho_f V_p g>``: the closure's total force by Eq. 1 against
  the DNS total force, the paper's metric (its "about 33 % smaller" is this ratio at about 0.67)
  and the headline ``mean_ratio``. Eq. 1 is derived with the pressure less its hydrostatic part
  (:mod:`fluidbed_jax.closures.drag`), so its DNS counterpart is the DNS force without the
  hydrostatic buoyancy ``-rho_f V_p g`` (the force the DNS pressure itself exerts); for air the
  difference is ``rho_f / rho_p`` = 0.12 %;
* ``drag = <F_d> / <F_DNS + V_p grad P>``: drag against drag, both without the coarse pressure part;
* ``model_a = <F_d - V_p grad P> / <F_DNS>``: the closure's drag plus the *DNS* pressure force, the
  force a model-A CFD-DEM code would apply if it had the DNS pressure. The shared pressure part pulls
  it toward 1: in a homogeneous bed in equilibrium it is ``r eps + 1 - eps`` where the other two
  are ``r``.

Beside them, per closure and filter, the particle-averaged local porosity ``<eps>`` and the
homogeneous-equilibrium prediction ``F_A(<eps>, Re_0) / F_needed(<eps>)``, with ``Re_0 = rho d U0 / mu``
and ``F_needed = eps (rho_p - rho) g V_p / (3 pi mu d U0)`` (the drag that carries the buoyant
weight in a homogeneous bed at the superficial velocity ``U0``): how much of the measured ratio the
bed's mean porosity alone explains. In that bed ``eq1_total = drag = `` the prediction. Per run,
``<pressure force> / weight`` (the coarse pressure force with its hydrostatic part, over the
buoyant weight ``W``: ``1 - eps + rho_f / (rho_p - rho_f)`` in homogeneous equilibrium).

Each ratio comes with its standard error (``eq1_total_sem``, ``drag_sem``, ``model_a_sem``): the
snapshots are correlated in time, so the error is that of a correlated series' mean, from the
per-snapshot values by overlapping batch means (:func:`standard_error`); the bed's time
statistics carry the same (``sem``, ``effective_samples``).

The summary also gives the distribution of the per-particle Eq. 1 ratio, and that ratio in bins of
local porosity and of the particle's velocity fluctuation (its speed relative to the mean velocity
of the particles in its coarse cell: a local granular temperature).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import xarray as xr

from .closures import coarse_grain as cg
from .closures.drag import CLOSURES, drag_force
from .config import load_config
from .grid import Grid
from .io import RunFileError, open_run, run_config

FILTERS = ("exact", "gaussian")


def coarse_shape(grid: Grid, target: float) -> tuple:
    """Per axis the coarse cell count (at most the fine count) whose cell size is closest to
    ``target`` (m) in ratio."""
    out = []
    for a in range(3):
        n, L = grid.shape[a], grid.size[a]
        out.append(min(range(1, n + 1), key=lambda m: (abs(math.log((L / m) / target)), m)))
    return tuple(out)


def _porosity(filt, pos, R, coarse: Grid, d):
    if filt == "exact":
        return cg.porosity_exact(pos, R, coarse)
    if filt == "gaussian":
        return cg.porosity_gaussian(pos, R, coarse, d)
    raise ValueError(f"filter {filt!r}; allowed: {FILTERS}")


def analyze_snapshot(vel, p, pos, pvel, force, cfg, *, cell_diameters=3.0, closures=None, filters=FILTERS,
                     solid_method="subsample"):
    """The a-priori comparison for one snapshot. Arrays are numpy/jax; returns a dict of numpy arrays."""
    closures = list(closures or CLOSURES)
    grid = Grid(tuple(cfg.domain.cells), tuple(cfg.domain.size), cfg.bc)
    d = cfg.particles.diameter
    R = d / 2
    rho, mu = cfg.fluid.density, cfg.fluid.viscosity
    g = np.asarray(cfg.particles.gravity)
    vp = math.pi * d**3 / 6
    coarse = cg.coarsen(grid, coarse_shape(grid, cell_diameters * d))
    pos = jnp.asarray(pos, jnp.float64)
    alpha = cg.solid_fraction_fine(pos, R, grid, method=solid_method)
    u_c = cg.fluid_average_velocity(tuple(jnp.asarray(v, jnp.float64) for v in vel), alpha, grid, coarse)
    # the DNS pressure excludes the hydrostatic part; DEM codes' grad P contains it
    _, gradp_c = cg.pressure_and_gradient(jnp.asarray(p, jnp.float64), alpha, grid, coarse, mean_gradient=rho * g)
    u_p = np.asarray(cg.interpolate(u_c, coarse, pos))
    gradp_p = np.asarray(cg.interpolate(gradp_c, coarse, pos))
    pvel = np.asarray(pvel, np.float64)
    f_dns = np.asarray(force, np.float64) - rho * vp * g[None, :]
    pressure_force = -vp * gradp_p
    out = {"F_dns": f_dns, "pressure_force": pressure_force, "F_dns_drag": f_dns - pressure_force, "gas_velocity": u_p}
    eps_all, fdrag = [], []
    for filt in filters:
        eps_p = np.clip(np.asarray(cg.interpolate(_porosity(filt, pos, R, coarse, d), coarse, pos)), 1e-3, 1.0)
        eps_all.append(eps_p)
        slip = u_p - pvel
        fdrag.append([np.asarray(drag_force(name, jnp.asarray(eps_p), jnp.asarray(slip), d, rho, mu)) for name in closures])
    out["porosity"] = np.stack(eps_all, axis=-1)  # (N, filter)
    drag = np.stack([np.stack(r, axis=1) for r in fdrag], axis=2)  # (N, closure, filter, 3)
    out["F_dem_drag"] = drag
    out["F_dem"] = drag / out["porosity"][:, None, :, None]  # Eq. 1: the closure's total force F_d / eps
    out["F_dem_model_a"] = drag + pressure_force[:, None, None, :]
    # local velocity fluctuation: speed relative to the mean particle velocity of its coarse cell
    idx = np.stack([np.clip((np.asarray(pos)[:, a] / coarse.spacing[a]).astype(int), 0, coarse.shape[a] - 1) for a in range(3)], 1)
    flat = np.ravel_multi_index(idx.T, coarse.shape)
    mean = np.zeros((np.prod(coarse.shape), 3))
    cnt = np.bincount(flat, minlength=mean.shape[0])[:, None]
    for k in range(3):
        mean[:, k] = np.bincount(flat, weights=pvel[:, k], minlength=mean.shape[0])
    mean = mean / np.maximum(cnt, 1)
    out["velocity_fluctuation_sq"] = np.sum((pvel - mean[flat]) ** 2, axis=1) / 3.0
    out["coarse_shape"] = coarse.shape
    return out


BED_SERIES = ("bed_height_mean", "bed_height_99", "bed_porosity", "pressure_drop", "particle_mean_force_z",
              "granular_temperature")


def dominant_period(t, x):
    """The strongest oscillation of a uniformly sampled series ``x(t)``: ``(period_s, rms)``.

    The series is detrended (least-squares line) and Hann-windowed; the period is that of the
    periodogram peak (the zero frequency excluded), refined by a parabola through the log power of the
    peak bin and its two neighbours (for a pure tone the bias is below ~2 % of one bin, ``1/T``).
    It needs at least ~3 periods in the series (the window and the detrending take out the lowest
    bins): a peak below 2.5 periods per window returns ``nan``, as do fewer than 8 samples and a
    constant series. ``rms`` is the standard deviation of the detrended series. A series whose
    sampling interval changes (a run continued with another ``run.dt``) is first interpolated
    linearly onto uniform times with as many samples.
    """
    t, x = np.asarray(t, float), np.asarray(x, float)
    n = len(t)
    if n < 8:
        return math.nan, float(np.std(x)) if n else math.nan
    dt = (t[-1] - t[0]) / (n - 1)
    if np.ptp(np.diff(t)) > 1e-6 * dt:
        t_u = t[0] + dt * np.arange(n)
        x, t = np.interp(t_u, t, x), t_u
    r = x - np.polyval(np.polyfit(t, x, 1), t)
    rms = float(np.std(r))
    if rms == 0.0:
        return math.nan, 0.0
    power = np.abs(np.fft.rfft(r * np.hanning(n))) ** 2
    k = 1 + int(np.argmax(power[1:]))
    shift = 0.0
    if 1 < k < len(power) - 1:
        a, b, c = np.log(power[k - 1 : k + 2] + 1e-300)
        den = a - 2 * b + c
        shift = 0.5 * (a - c) / den if den < 0 else 0.0
    cycles = k + shift
    if cycles < 2.5:  # fewer than ~3 periods in the window: not resolved
        return math.nan, rms
    return float(n * dt / cycles), rms


def crossing_period(t, x):
    """Period from the upward crossings of the mean by the detrended series ``x(t)`` (linear
    interpolation between samples; a rise counts once it has gone from half a standard deviation
    below the mean to half a standard deviation above, and its time is the last zero crossing between:
    noise does not add crossings): ``(mean period_s, number of full
    periods)``; ``(nan, 0)`` with fewer than two crossings. Complements :func:`dominant_period` for a
    few large oscillations."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    if len(t) < 3:
        return math.nan, 0
    r = x - np.polyval(np.polyfit(t, x, 1), t)
    band = 0.5 * np.std(r)  # hysteresis (a Schmitt trigger): from below -band to above +band is one crossing
    tc, armed, last = [], False, None
    for i in range(1, len(r)):
        if r[i - 1] < -band:
            armed, last = True, None
        if armed and r[i - 1] < 0 <= r[i]:
            last = t[i - 1] - r[i - 1] * (t[i] - t[i - 1]) / (r[i] - r[i - 1])  # the latest zero crossing
        if armed and last is not None and r[i] > band:
            tc.append(last)
            armed = False
    if len(tc) < 2:
        return math.nan, 0
    return float(np.mean(np.diff(tc))), int(len(tc) - 1)


def standard_error(x, batches=5) -> tuple[float, float]:
    """``(standard error of the mean, effective number of independent samples)`` of a correlated
    series, by overlapping batch means: every run of ``b = N // batches`` consecutive samples is
    averaged, and ``var(mean) = b / (N - b) / (N - b + 1) * sum_j (mean_j - mean)^2`` (Meketon &
    Schmeiser 1984). It holds when a batch spans several correlation times (or, for an oscillation,
    several periods); a shorter window reads low. With five batches its rms is within 7 % of the
    true error for an AR(1) series of ``N / tau >= 20`` (``tau = (1 + rho) / (1 - rho)``; below it,
    and 15-57 % below for ``N / tau`` = 10 down to 1.5) and up to 26 % above it for damped
    oscillations of 4 or more periods per window (``benchmarks/standard_error.py``). Samples are
    taken as equally spaced. The effective sample count is ``var(x) / sem^2``. ``(nan, nan)`` for fewer than ``2 batches`` samples; ``(0, N)`` for a
    constant series."""
    x = np.asarray(x, float)
    n = len(x)
    if n < 2 * batches:
        return math.nan, math.nan
    b = n // batches
    c = np.concatenate([[0.0], np.cumsum(x - x.mean())])
    y = (c[b:] - c[:-b]) / b  # the n - b + 1 overlapping batch means, less the series mean
    var_mean = b / ((n - b) * (n - b + 1)) * float(np.sum(y * y))
    if var_mean <= 0.0:
        return 0.0, float(n)
    return math.sqrt(var_mean), float(np.var(x, ddof=1) / var_mean)


def ratio_standard_error(num, den) -> tuple[float, float]:
    """Standard error of ``mean(num) / mean(den)`` over a correlated series of pairs (a ratio of
    time means of per-snapshot particle means), by linearizing the ratio: the error of the mean of
    ``(num - R den) / mean(den)``, :func:`standard_error`. Returns ``(sem, effective samples)``."""
    num, den = np.asarray(num, float), np.asarray(den, float)
    ratio = num.mean() / den.mean()
    return standard_error((num - ratio * den) / den.mean())


def in_window(t, t_start=0.0, t_end=None):
    """Mask of the times ``t_start <= t <= t_end`` (``None``: no upper bound). Record times are stored
    in float32 in analysis datasets (``--compact``), so an edge admits a record within a few float32
    ulps of it: ``0.3`` keeps the record written as ``0.29999998``."""
    t = np.asarray(t, float)
    tol = 4 * np.finfo(np.float32).eps * max(abs(t_start), abs(t_end or 0.0), 1e-30)
    return (t >= t_start - tol) & (t <= (np.inf if t_end is None else t_end + tol))


def bed_series(run_path, *, t_start=0.0, t_end=None):
    """``(config, t, series)``: a bed run's diagnostics :data:`BED_SERIES` over ``t_start <= t <= t_end``
    (``None``: to the end)."""
    with open_run(run_path) as ds:
        if "bed_height_mean" not in ds:
            raise RunFileError(f"run file {str(run_path)!r}: has no bed diagnostics (not a particle run)")
        cfg = load_config(run_config(ds))
        t = ds["diag_time"].values
        sel = in_window(t, t_start, t_end)
        if np.count_nonzero(sel) < 2:
            window = f"{t_start} <= t <= {t_end}" if t_end is not None else f"t >= {t_start}"
            raise RunFileError(f"run file {str(run_path)!r}: fewer than 2 diagnostics at {window} s (last t = {t[-1]:.4g} s)")
        return cfg, t[sel], {k: ds[k].values[sel] for k in BED_SERIES if k in ds}


def bed_statistics(run_path, *, t_start=0.0, t_end=None) -> dict:
    """Time statistics of a bed run's diagnostics over ``t_start <= t <= t_end`` (``None``: to the
    end), so that runs of different lengths compare over one window (:func:`series_statistics`)."""
    return series_statistics(*bed_series(run_path, t_start=t_start, t_end=t_end))


def series_statistics(cfg, t, series) -> dict:
    """Mean, standard deviation and standard error of the mean (with the effective number of
    independent samples, :func:`standard_error`) of each bed series, the pressure drop and the mean
    vertical gas–solid force per particle also as fractions of the bed's buoyant weight (``None``
    without weight), and the period and rms amplitude of the bed-height oscillation
    (:func:`dominant_period` and :func:`crossing_period` of ``bed_height_mean``)."""
    pt = cfg.particles
    vp = math.pi * pt.diameter**3 / 6.0
    g = abs(pt.gravity[2])
    weight = (pt.density - cfg.fluid.density) * vp * g  # buoyant weight of one particle (N)
    area = cfg.domain.size[0] * cfg.domain.size[1]
    out = {"t_start": float(t[0]), "t_end": float(t[-1]), "samples": int(len(t)),
           "mean": {k: float(np.mean(v)) for k, v in series.items()},
           "std": {k: float(np.std(v)) for k, v in series.items()}}
    errors = {k: standard_error(v) for k, v in series.items()}
    out["sem"] = {k: _none_if_nan(e[0]) for k, e in errors.items()}
    out["effective_samples"] = {k: _none_if_nan(e[1]) for k, e in errors.items()}
    ok = weight > 0  # without gravity (or for neutrally buoyant spheres) there is no weight to compare with
    out["pressure_drop_over_weight"] = out["mean"]["pressure_drop"] / (pt.count * weight / area) if ok and "pressure_drop" in series else None
    out["force_z_over_weight"] = out["mean"]["particle_mean_force_z"] / weight if ok and "particle_mean_force_z" in series else None
    period, rms = dominant_period(t, series["bed_height_mean"])
    out["bed_height_period_s"] = None if math.isnan(period) else period  # None: not resolved (JSON null)
    cp, cycles = crossing_period(t, series["bed_height_mean"])
    out["bed_height_period_crossings_s"] = None if math.isnan(cp) else cp
    out["bed_height_cycles"] = cycles
    out["bed_height_rms"] = rms
    return out


def snapshot_dataset(recs, times, closures, filters, cfg, **attrs) -> xr.Dataset:
    """The per-(time, particle) dataset from :func:`analyze_snapshot` records (one per time)."""
    recs = [dict(r) for r in recs]
    cshape = recs[0].pop("coarse_shape")
    for r in recs[1:]:
        r.pop("coarse_shape")
    stack = {k: np.stack([r[k] for r in recs]) for k in recs[0]}
    n = stack["F_dns"].shape[1]
    coords = {"time": np.asarray(times), "particle": np.arange(n), "xyz": ["x", "y", "z"],
              "closure": list(closures), "filter": list(filters)}
    per_pc = ("time", "particle", "closure", "filter", "xyz")
    dims = {
        "F_dns": ("time", "particle", "xyz"), "pressure_force": ("time", "particle", "xyz"),
        "F_dns_drag": ("time", "particle", "xyz"), "gas_velocity": ("time", "particle", "xyz"),
        "porosity": ("time", "particle", "filter"), "velocity_fluctuation_sq": ("time", "particle"),
        "F_dem": per_pc, "F_dem_drag": per_pc, "F_dem_model_a": per_pc,
    }
    units = {"F_dns": "N", "pressure_force": "N", "F_dns_drag": "N", "gas_velocity": "m/s", "porosity": "1",
             "velocity_fluctuation_sq": "m^2/s^2", "F_dem": "N", "F_dem_drag": "N", "F_dem_model_a": "N"}
    out = xr.Dataset({k: (dims[k], v, {"units": units[k]}) for k, v in stack.items()}, coords=coords)
    out.attrs.update(coarse_cells=json.dumps([int(c) for c in cshape]),
                     convention="F_dem_drag = 3 pi mu d eps F_A(eps, Re) (u - v); F_dem = F_dem_drag / eps (Eq. 1, total); "
                                "F_dem_model_a = F_dem_drag - V_p grad P; F_dns = IB + inner-fluid force - rho_f V_p g; "
                                "F_dns_drag = F_dns + V_p grad P", **attrs)
    out.attrs.update(equilibrium_attrs(cfg))
    return out


def analyze(run_path, *, t_start=0.0, t_end=None, every=1, cell_diameters=3.0, closures=None, filters=FILTERS,
            solid_method="subsample") -> tuple[xr.Dataset, dict]:
    """Analyze the snapshots of a bed run with ``t_start <= time <= t_end`` (every ``every``-th;
    ``t_end = None``: to the run's end). The bed statistics cover the same window.

    Returns ``(dataset, summary)``: the per-(time, particle) dataset and the summary dict.
    """
    import jax

    if not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)  # the coarse graining runs in float64
    closures = list(closures or CLOSURES)
    ds = open_run(run_path)
    if "particle_force" not in ds or "u" not in ds:
        raise RunFileError(f"run file {str(run_path)!r}: not a fluidized-bed run (needs fields and particle forces)")
    cfg = load_config(run_config(ds))
    t = ds["time"].values
    times = np.flatnonzero(in_window(t, t_start, t_end))[::every]
    times = [i for i in times if ds["step"].values[i] > 0]  # the initial state has no force yet
    if not times:
        window = f"in {t_start} <= t <= {t_end} s" if t_end is not None else f"after t = {t_start} s"
        raise RunFileError(f"run file {str(run_path)!r}: no snapshot {window} with a computed force")
    recs = []
    for i in times:
        snap = ds.isel(time=i)
        rec = analyze_snapshot(
            (snap["u"].values, snap["v"].values, snap["w"].values), snap["p"].values,
            snap["particle_position"].values, snap["particle_velocity"].values, snap["particle_force"].values,
            cfg, cell_diameters=cell_diameters, closures=closures, filters=filters, solid_method=solid_method,
        )
        recs.append(rec)
    out = snapshot_dataset(recs, ds["time"].values[times], closures, filters, cfg, run=str(run_path),
                           cell_diameters=cell_diameters)
    ds.close()
    _, bt, series = bed_series(run_path, t_start=t_start, t_end=t_end)
    out = with_bed_series(out, cfg, bt, series)
    summary = summarize(out)
    summary["bed"] = series_statistics(cfg, bt, series)
    return out, summary


def with_bed_series(a: xr.Dataset, cfg, t, series) -> xr.Dataset:
    """``a`` with the bed diagnostics of its window (``<name>(diag_time)``) and the run's config (the
    ``config`` attr, JSON): an analysis dataset then holds what its bed statistics need, and the
    datasets of a run's segments join (:func:`join_analyses`)."""
    a = a.assign({k: ("diag_time", np.asarray(v)) for k, v in series.items()})
    a = a.assign_coords(diag_time=np.asarray(t))
    a.attrs["config"] = json.dumps(cfg.to_dict())
    return a


# compact analysis datasets: the vertical components only (all the summary and calibration use), in
# float32 with zlib; a run continued across machines keeps each segment's in the repository
def compact(a: xr.Dataset) -> xr.Dataset:
    return a.sel(xyz=["z"]) if "xyz" in a.dims else a


def write_analysis(a: xr.Dataset, out, compact_file: bool = False) -> None:
    """Write an analysis dataset to ``out`` (through a partial file, so an existing one is never left
    half-written); ``compact_file``: :func:`compact`, the per-particle fields in float32 with zlib
    (the bed series stay at full precision: they are small, and their means are compared closely)."""
    out = Path(out)
    tmp = out.with_name(out.name + ".partial")
    enc = None
    if compact_file:
        a = compact(a)
        enc = {k: {"dtype": "float32", "zlib": True, "complevel": 6, "shuffle": True}
               for k, v in a.data_vars.items() if v.dtype.kind == "f" and v.dims != ("diag_time",)}
    a.to_netcdf(tmp, engine="h5netcdf", encoding=enc)
    tmp.replace(out)


# keys that may differ between a run's segments (its length, output and name; the IB transfer's code; the time
# step, changed by a restart as after a CFL stop)
_SEGMENT_FREE = {("run", "steps"), ("run", "output"), ("run", "name"), ("ib", "transfer"), ("run", "devices"),
                 ("run", "processes"), ("run", "shard_axis"), ("run", "dt")}


def join_analyses(paths, *, t_start=0.0, t_end=None) -> tuple[xr.Dataset, dict]:
    """Join the analysis datasets of one run's consecutive segments (a run continued from start files,
    :mod:`fluidbed_jax.starts`) into one over ``t_start <= t <= t_end``: ``(dataset, summary)``, the
    summary as :func:`analyze`'s with ``joins`` (the times where one segment ends and the next
    begins). The segments must share every config key that shapes the run and follow each other
    without a gap: each begins at the time the one before ends (its start's time, recorded by both:
    the earlier segment's record is kept, the later one's first, from the rebuilt gas, dropped)."""
    segs = []
    for p in paths:
        a = xr.open_dataset(p, engine="h5netcdf").load()
        if "config" not in a.attrs or "diag_time" not in a.dims:
            raise RunFileError(f"analysis {str(p)!r}: has no bed series and config (written by fluidbed analyze of this version?)")
        segs.append((float(a["diag_time"].values[0]), str(p), a))
    if len(segs) < 2:
        raise RunFileError("join: give the analysis datasets of two or more segments of one run")
    segs.sort(key=lambda x: x[0])
    base = json.loads(segs[0][2].attrs["config"])
    cfg = load_config(base)
    joins, parts = [], []
    for k, (t0, p, a) in enumerate(segs):
        conf = json.loads(a.attrs["config"])
        for sec, vals in conf.items():
            for key, val in vals.items():
                if (sec, key) not in _SEGMENT_FREE and base.get(sec, {}).get(key) != val:
                    raise RunFileError(f"join: {str(p)!r} has {sec}.{key} = {val!r}, {segs[0][1]!r} {base.get(sec, {}).get(key)!r}")
        if k:
            prev_end = float(parts[-1]["diag_time"].values[-1])
            dt = min(conf["run"]["dt"], json.loads(segs[k - 1][2].attrs["config"])["run"]["dt"]) * cfg.run.chunk
            if abs(t0 - prev_end) > 0.5 * dt:
                raise RunFileError(f"join: {str(p)!r} begins at t = {t0:.6g} s, the segment before ends at {prev_end:.6g} s "
                                   "(segments must follow each other: each from the start file of the one before)")
            joins.append(t0)
            a = a.isel(diag_time=slice(1, None))
            a = a.sel(time=a["time"].values[a["time"].values > prev_end + 0.5 * dt]) if a.sizes["time"] else a
        parts.append(a)
    bed_names = [k for k in BED_SERIES if k in parts[0]]
    snaps = xr.concat([a.drop_vars(bed_names + ["diag_time"]) for a in parts], dim="time")
    t = np.concatenate([a["diag_time"].values for a in parts])
    ser = {k: np.concatenate([a[k].values for a in parts]) for k in bed_names}
    tsel = in_window(t, t_start, t_end)
    ssel = in_window(snaps["time"].values, t_start, t_end)
    if np.count_nonzero(tsel) < 2 or not np.any(ssel):
        raise RunFileError(f"join: the joined segments have too few records in t = {t_start}..{t_end} s")
    snaps = snaps.isel(time=np.flatnonzero(ssel))
    snaps.attrs = dict(parts[0].attrs)
    snaps.attrs["run"] = json.dumps([p for _, p, _ in segs])
    out = with_bed_series(snaps, cfg, t[tsel], {k: v[tsel] for k, v in ser.items()})
    out.attrs["joins"] = json.dumps(joins)
    summary = summarize(out)
    summary["bed"] = series_statistics(cfg, t[tsel], {k: v[tsel] for k, v in ser.items()})
    summary["joins"] = joins
    summary["segments"] = [p for _, p, _ in segs]
    return out, summary


def equilibrium_attrs(cfg) -> dict:
    """What the homogeneous-equilibrium prediction needs: ``U0`` (the inflow velocity, m/s; 0 without
    an inflow), gas density and viscosity, particle diameter and the buoyant weight of one particle (N)."""
    pt = cfg.particles
    vp = math.pi * pt.diameter**3 / 6.0
    g = float(np.linalg.norm(pt.gravity))
    u0 = float(cfg.boundary.inflow_velocity)  # 0 unless a face is an inflow (config validation)
    return {"superficial_velocity": u0, "gas_density": cfg.fluid.density, "gas_viscosity": cfg.fluid.viscosity,
            "diameter": pt.diameter, "buoyant_weight": (pt.density - cfg.fluid.density) * vp * g,
            "hydrostatic_buoyancy": cfg.fluid.density * vp * g}


def equilibrium_ratio(closure, porosity, superficial_velocity, diameter, density, viscosity, buoyant_weight) -> float:
    """``F_A(eps, Re_0) / F_needed(eps)``: a closure's drag over the drag that carries the buoyant weight
    ``W`` in a homogeneous bed at porosity ``eps`` and superficial gas velocity ``U0``, particles at
    rest, ``F_needed = eps W / (3 pi mu d U0)``, ``Re_0 = rho d U0 / mu``. In that bed all three
    ratios of :func:`summarize` but ``model_a`` equal it. ``nan`` without gas flow or weight."""
    if not superficial_velocity > 0 or not buoyant_weight > 0:
        return math.nan
    eps = float(porosity)
    slip = jnp.asarray([[0.0, 0.0, superficial_velocity / eps]])  # interstitial slip u - v
    fd = float(np.asarray(drag_force(closure, jnp.asarray([eps]), slip, diameter, density, viscosity))[0, 2])
    return fd / (eps * buoyant_weight)  # (F_d / eps) / W


def _none_if_nan(x):
    return None if x is None or not math.isfinite(x) else float(x)


def summarize(a: xr.Dataset) -> dict:
    """The summary of an :func:`analyze` dataset: the three ratios (module docstring) per closure and
    filter, each with its standard error over the snapshots (``<ratio>_sem``, :func:`ratio_standard_error`;
    ``None`` below 10 snapshots), with the mean porosity, the homogeneous-equilibrium prediction, the per-particle
    distribution and binned ratios; per run the mean DNS force and ``<pressure force> / weight``."""
    fz = a["F_dns"].sel(xyz="z")
    mean_dns = float(fz.mean())
    dns_t = fz.mean("particle").values  # per-snapshot particle means, for the ratios' standard errors
    dns_drag_t = a["F_dns_drag"].sel(xyz="z").mean("particle").values
    hb = float(a.attrs.get("hydrostatic_buoyancy", 0.0))
    fz_eq1 = fz - hb  # the DNS force without the hydrostatic buoyancy
    mean_eq1 = float(fz_eq1.mean())
    mean_dns_drag = float(a["F_dns_drag"].sel(xyz="z").mean())
    weight = float(a.attrs.get("buoyant_weight", math.nan))
    res = {"snapshots": int(a.sizes["time"]), "particles": int(a.sizes["particle"]),
           "coarse_cells": json.loads(a.attrs["coarse_cells"]), "mean_F_dns_z_N": mean_dns,
           "mean_F_dns_drag_z_N": mean_dns_drag,
           "pressure_force_over_weight": _none_if_nan(float(a["pressure_force"].sel(xyz="z").mean()) / weight) if weight > 0 else None,
           "F_dns_over_weight": _none_if_nan(mean_dns / weight) if weight > 0 else None,
           "mean_porosity": {str(f): float(a["porosity"].sel(filter=f).mean()) for f in a["filter"].values},
           "ratio": {}}
    eps_exact = a["porosity"].isel(filter=0).values.ravel()
    fluct = a["velocity_fluctuation_sq"].values.ravel()
    eps_bins = np.quantile(eps_exact, np.linspace(0, 1, 6))
    fl_bins = np.quantile(fluct, np.linspace(0, 1, 6))
    eq_args = {k: float(a.attrs[k]) for k in ("superficial_velocity", "diameter", "buoyant_weight")} if "buoyant_weight" in a.attrs else None
    for c in a["closure"].values:
        for f in a["filter"].values:
            dem = a["F_dem"].sel(closure=c, filter=f, xyz="z")
            key = f"{c}/{f}"
            ratio_each = (dem / fz_eq1).values.ravel()
            demv, dnsv = dem.values.ravel(), fz_eq1.values.ravel()

            def binned(x, edges):
                k = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
                return [{"lo": float(edges[j]), "hi": float(edges[j + 1]),
                         "ratio": float(demv[k == j].mean() / dnsv[k == j].mean()) if np.any(k == j) else None}
                        for j in range(len(edges) - 1)]

            eq1 = float(dem.mean()) / mean_eq1
            drag = float(a["F_dem_drag"].sel(closure=c, filter=f, xyz="z").mean()) / mean_dns_drag
            model_a = float(a["F_dem_model_a"].sel(closure=c, filter=f, xyz="z").mean()) / mean_dns
            eps_mean = float(a["porosity"].sel(filter=f).mean())
            eq = math.nan
            if eq_args is not None:
                eq = equilibrium_ratio(str(c), eps_mean, eq_args["superficial_velocity"], eq_args["diameter"],
                                       float(a.attrs["gas_density"]), float(a.attrs["gas_viscosity"]), eq_args["buoyant_weight"])
            sel = dict(closure=c, filter=f, xyz="z")
            sem = {name: ratio_standard_error(a[var].sel(**sel).mean("particle").values, den)[0]
                   for name, var, den in (("eq1_total", "F_dem", dns_t - hb), ("drag", "F_dem_drag", dns_drag_t),
                                          ("model_a", "F_dem_model_a", dns_t))}
            res["ratio"][key] = {
                "mean_ratio": eq1,
                "eq1_total": eq1,
                "drag": drag,
                "model_a": model_a,
                "eq1_total_sem": _none_if_nan(sem["eq1_total"]),
                "drag_sem": _none_if_nan(sem["drag"]),
                "model_a_sem": _none_if_nan(sem["model_a"]),
                "mean_porosity": eps_mean,
                "equilibrium_prediction": _none_if_nan(eq),
                "per_particle_quartiles": [float(q) for q in np.quantile(ratio_each, [0.25, 0.5, 0.75])],
                "by_porosity": binned(eps_exact, eps_bins),
                "by_velocity_fluctuation": binned(fluct, fl_bins),
            }
    return res


def plot_analysis(a: xr.Dataset, run_path, out_dir, t_start=None) -> list:
    """PNG figures: bed height against time (dashed: its means from ``t_start``, default the first
    analysed snapshot), a particle snapshot (like the seed's Fig. 2), F_DEM against F_DNS and the
    histogram of their ratio. Returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = Path(run_path).stem
    paths = []
    with open_run(run_path) as ds:
        fig, ax = plt.subplots(figsize=(6, 3.2))
        t = ds["diag_time"].values
        t0 = float(a["time"].values.min()) if t_start is None else float(t_start)
        for name, label in (("bed_height_mean", "2 <z>"), ("bed_height_99", "99 % of centres + R")):
            if name in ds:
                y = 1e3 * ds[name].values
                (line,) = ax.plot(t, y, label=label)
                ax.hlines(y[t >= t0].mean(), t0, t[-1], colors=line.get_color(), linestyles="--", lw=0.8)
        ax.axvline(t0, color="0.5", lw=0.8, ls=":")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("bed height (mm)")
        ax.legend()
        ax.grid(alpha=0.3)
        p = out_dir / f"{stem}_bed_height.png"
        fig.tight_layout()
        fig.savefig(p, dpi=120)
        plt.close(fig)
        paths.append(p)
        fig, axes = plt.subplots(1, 2, figsize=(6, 5))
        for ax, k in zip(axes, (0, -1)):
            snap = ds.isel(time=k)
            x = snap["particle_position"].values
            vz = snap["particle_velocity"].values[:, 2]
            sc = ax.scatter(1e3 * x[:, 0], 1e3 * x[:, 2], c=vz, s=8, cmap="coolwarm", vmin=-0.1, vmax=0.1)
            ax.set_aspect("equal")
            ax.set_xlim(0, 1e3 * float(ds["xf"].values[-1]))
            ax.set_ylim(0, 1e3 * float(ds["zf"].values[-1]))
            ax.set_title(f"t = {float(snap['time']):.3f} s")
            ax.set_xlabel("x (mm)")
        axes[0].set_ylabel("z (mm)")
        fig.colorbar(sc, ax=axes, label="v_z (m/s)", shrink=0.7)
        p = out_dir / f"{stem}_particles.png"
        fig.savefig(p, dpi=120)
        plt.close(fig)
        paths.append(p)
    fz = a["F_dns"].sel(xyz="z").values.ravel() - float(a.attrs.get("hydrostatic_buoyancy", 0.0))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    for c in a["closure"].values:
        dem = a["F_dem"].sel(closure=c, filter=a["filter"].values[0], xyz="z").values.ravel()
        axes[0].scatter(1e6 * fz, 1e6 * dem, s=2, alpha=0.4, label=c)
        r = dem / fz
        axes[1].hist(np.clip(r, -1, 3), bins=80, range=(-1, 3), histtype="step", label=c)
    lim = [1e6 * min(fz.min(), 0), 1e6 * fz.max()]
    axes[0].plot(lim, lim, "k--", lw=0.8)
    axes[0].set_xlabel("F_DNS,z less hydrostatic buoyancy (uN)")
    axes[0].set_ylabel("F_DEM,z = F_d,z / eps (Eq. 1, uN)")
    axes[0].legend(markerscale=4, fontsize=7)
    axes[1].set_xlabel("Eq. 1 ratio F_DEM,z / F_DNS,z (per particle)")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    p = out_dir / f"{stem}_dem_vs_dns.png"
    fig.savefig(p, dpi=120)
    plt.close(fig)
    paths.append(p)
    return paths
