"""The unresolved CFD-DEM model: volume-averaged continuity to solver round-off, and two-way coupling
that conserves total momentum (gas + particles + the pressure impulse the particles receive in the
next step) in a periodic box without gravity."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax import cfd_dem as cd
from fluidbed_jax.cases.random_array import random_array_positions
from fluidbed_jax.fluid.step import FluidParams
from fluidbed_jax.grid import Grid
from fluidbed_jax.particles import ParticleParams, init_state, particle_scene

PER = (("periodic", "periodic"),) * 3


@pytest.fixture(scope="module", params=["trilinear", pytest.param("pcm", marks=pytest.mark.slow), pytest.param("gaussian", marks=pytest.mark.slow)])
def periodic_suspension(request):
    """32 spheres (d = 1 mm) moving at random through a random gas flow in a periodic 12 mm box of
    4^3 gas cells, float64, dt = 1e-4 s (the porosity of a cell changes by up to 7e-4 per step), for
    each particle-gas mapping (Gaussian: standard deviation 1.5 d)."""
    with jax.enable_x64(True):
        L = 0.012
        grid = Grid((4, 4, 4), (L, L, L), PER)
        x, Lb = random_array_positions(32, 0.1, 0, 1e-3)
        x = x * (L / Lb)
        rng = np.random.default_rng(0)
        pscene = particle_scene(32, (L, L, L), PER, 5e-4, x)
        ps = init_state(pscene, x, 0.3 * rng.standard_normal(x.shape), dtype=jnp.float64)
        scene = cd.CFDDEMScene(grid, pscene, "beetstra", "float64", mapping=request.param,
                               smoothing_length=1.5e-3 if request.param == "gaussian" else 0.0)
        st = cd.init_state(ps, scene, 5e-4)
        vel = tuple(0.2 * jnp.asarray(rng.standard_normal(grid.component_shape(c))) for c in range(3))
        st = cd.CFDDEMState(gas=cd.GasState(vel=vel, p=st.gas.p, eps=st.gas.eps, time=st.gas.time, step=st.gas.step),
                            particles=st.particles, force=st.force, drag=st.drag, torque=st.torque)
        fp = FluidParams(density=1.2, viscosity=1.8e-5, dt=1e-4, body_force=jnp.zeros(3), inflow_velocity=0.0)
        params = cd.CFDDEMParams(fluid=fp, particles=ParticleParams(5e-4, 1000.0, gravity=(0.0, 0.0, 0.0)))
        step = jax.jit(cd.make_cfd_dem_step(scene))
        states = [st]
        for _ in range(12 if request.param == "trilinear" else 6):
            states.append(step(states[-1], params))
        yield scene, params, states


def _total_momentum(st, scene, params):
    m = 1000.0 * np.pi / 6 * 1e-9
    _, fpress = cd.particle_gas_force(st.gas, st.particles, params, scene)  # the pending pressure impulse
    return (np.asarray(cd.gas_momentum(st, scene, params)) + m * np.asarray(jnp.sum(st.particles.vel, axis=0))
            + float(params.fluid.dt) * np.asarray(jnp.sum(fpress, axis=0)))


def test_volume_averaged_continuity_holds_to_round_off(periodic_suspension):
    scene, params, states = periodic_suspension
    with jax.enable_x64(True):
        rates = []
        for old, new in zip(states[:-1], states[1:]):
            r = np.asarray(cd.continuity_residual(old, new, scene, params))
            rates.append(np.max(np.abs(np.asarray(new.gas.eps - old.gas.eps))) / float(params.fluid.dt))
            assert np.max(np.abs(r)) < 1e-11 * max(rates[-1], 1.0)
        assert max(rates) > 1.0  # the particles do move the porosity (with PCM only when one changes cell)


def test_two_way_coupling_conserves_momentum(periodic_suspension):
    scene, params, states = periodic_suspension
    with jax.enable_x64(True):
        p0 = _total_momentum(states[0], scene, params)
        scale = np.abs(np.asarray(cd.gas_momentum(states[0], scene, params))).max()
        moved = np.abs(np.asarray(cd.gas_momentum(states[-1], scene, params)) - np.asarray(cd.gas_momentum(states[0], scene, params))).max()
        assert moved > 1e-3 * scale  # the gas exchanges momentum with the particles
        for st in states[1:]:
            np.testing.assert_allclose(_total_momentum(st, scene, params), p0, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("porosity", [0.45, pytest.param(0.5, marks=pytest.mark.slow)])
def test_packed_bed_pressure_gradient_is_ergun(porosity):
    """A fixed homogeneous bed (FCC lattice, gas cells of 2 unit cells) at two superficial velocities
    below minimum fluidization: with the Ergun closure the steady model-A momentum balance is Ergun's
    equation, so the pressure gradient over the bed's inner cells equals it to round-off (a wrong
    deposit, interpolation, drag sign or porosity weighting shows at O(1)). The other velocity, 0.1 m/s at
    porosity 0.45, is tested through the CLI (test_validate_cli)."""
    from fluidbed_jax.cases.cfd_dem_cases import ergun_gradient, packed_bed

    for u0 in (0.2,) if porosity == 0.45 else (0.1, 0.2):
        r = packed_bed(u0=u0, porosity=porosity, closure="ergun_wen_yu", steps=100)
        assert r["measured"]["porosity"] == pytest.approx(porosity, rel=1e-12)
        assert r["measured"]["pressure_gradient"] == pytest.approx(ergun_gradient(porosity, u0), rel=1e-10)


def test_single_particle_settles_at_its_closure_terminal_velocity():
    """One sphere settling with one-way coupling against Newton's law with the closure's drag
    (diffrax, rtol 1e-10): the velocity after 0.2 s (Re ~ 112) agrees to first order in dt (the error
    halves with dt, 1.7e-5 -> 8.6e-6 -> 4.6e-6 of the speed at dt = 2e-5, 1e-5, 5e-6 s), and the whole
    trajectory within 5e-5 of the final speed."""
    from fluidbed_jax.cases.cfd_dem_cases import settling_cfddem

    errs = []
    for dt in (2e-5, 1e-5):
        r = settling_cfddem(closure="beetstra", time=0.2, dt=dt)
        assert r["error"]["max_deviation_over_final"] < 5e-5
        errs.append(abs(r["error"]["final_relative"]))
    assert 1.6 < errs[0] / errs[1] < 2.4
    assert r["measured"]["re_final"] == pytest.approx(112.1, rel=1e-3)


CFD_BED = {
    "run": {"name": "cd", "model": "cfd-dem", "steps": 40, "dt": 1e-5, "chunk": 10, "snapshot_every": 2, "precision": "float32"},
    "domain": {"size": [0.006, 0.006, 0.012], "cells": [2, 2, 4]},
    "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow",
                 "inflow_velocity": 0.5},
    "particles": {"count": 30, "init": "random", "region": [0, 0, 0, 0.006, 0.006, 0.006], "velocity": [0.0, 0.0, 0.0]},
    "cfd_dem": {"closure": "ergun_wen_yu"},
}


@pytest.mark.slow
def test_cfd_dem_run_restarts_bitwise(tmp_path, capsys):
    """The unresolved model through the run driver: the run file layout of a bed (gas fields on the
    coarse cells, particles, bed diagnostics) and a restart equal to the uninterrupted run bitwise."""
    import fluidbed_jax as fb
    from fluidbed_jax.io import read_checkpoint

    with pytest.raises(fb.ConfigError, match="gas cells"):
        fb.load_config({**CFD_BED, "domain": {"size": [0.006, 0.006, 0.012], "cells": [6, 6, 12]}})
    cfg = fb.load_config(CFD_BED)
    full = fb.run(cfg, tmp_path / "full.h5")
    fb.run(cfg.replace({"run.steps": 20}), tmp_path / "half.h5")
    fb.run(cfg, restart=tmp_path / "half.h5")
    a, _ = read_checkpoint(tmp_path / "full.h5")
    b, _ = read_checkpoint(tmp_path / "half.h5")
    assert "porosity" in a
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    with fb.open_run(full["path"]) as ds:
        assert ds["p"].shape[1:] == (2, 2, 4) and ds["particle_force"].shape[1:] == (30, 3)
        assert np.all(np.isfinite(ds["bed_height_mean"].values)) and np.all(ds["pressure_drop"].values[1:] > 0)
        heights = ds["bed_height_mean"].values
    # analyze: a CFD-DEM run has no resolved force, so its bed statistics only, over the whole run
    import json

    from fluidbed_jax.cli import main

    assert main(["analyze", str(full["path"]), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["model"] == "cfd-dem" and set(summary) == {"model", "bed"}
    assert summary["bed"]["mean"]["bed_height_mean"] == pytest.approx(float(np.mean(heights)), rel=1e-6)


@pytest.mark.slow
def test_cfd_dem_clock_is_origin_plus_step_dt(tmp_path):
    """The gas clock reads step * dt as the DNS's does, to the last bit of float32 (a running sum
    drifted by 1.2e-3 s over 3e5 steps); a checkpoint whose clock was such a sum goes on from its
    own time, so the record's time never steps back."""
    import h5py

    import fluidbed_jax as fb

    cfg = fb.load_config(CFD_BED)
    fb.run(cfg.replace({"run.steps": 20}), tmp_path / "a.h5")
    with fb.open_run(tmp_path / "a.h5") as ds:
        t = np.asarray(ds["diag_time"], np.float32)
    np.testing.assert_array_equal(t, np.float32(1e-5) * np.arange(0, 21, 10, dtype=np.float32))
    drift = 0.5e-5  # half a step ahead, as a running sum's error after ~1e5 steps
    with h5py.File(tmp_path / "a.h5", "r+") as h:
        h["checkpoint/time"][()] = np.float32(20e-5 + drift)
    fb.run(cfg, restart=tmp_path / "a.h5")
    with fb.open_run(tmp_path / "a.h5") as ds:
        t = np.asarray(ds["diag_time"])
    assert np.all(np.diff(t) > 0)
    np.testing.assert_allclose(t[-2:], [30e-5 + drift, 40e-5 + drift], rtol=1e-6)


@pytest.mark.slow
def test_minimum_fluidization_approaches_the_closure_balance():
    """U_mf of a simple-cubic stack against the closure's homogeneous balance: the stack's ends (its
    top cell is looser) raise it by an amount that halves when the stack doubles (measured +13.6 % and
    +6.0 % for 18 and 36 layers; +14.6 % for 18 layers ramped twice as slowly, so the ramp is not
    the cause); extrapolated linearly in 1 / height the bed's U_mf is the closure's within 3 %."""
    from fluidbed_jax.cases.cfd_dem_cases import min_fluidization

    e = {n: min_fluidization(layers=n, ramp_time=0.03)["error"]["u_mf_relative"] for n in (18, 36)}
    assert 0.0 < e[36] < e[18]
    assert abs(2 * e[36] - e[18]) < 0.03


@pytest.mark.slow
def test_run_diagnostics_are_the_volume_averaged_continuity():
    """The run's gas diagnostics of a CFD-DEM bed are those of the superficial velocity eps u: the
    inflow carries U0 times the inlet area, outflow equals inflow (the spheres stay in the box, so the
    gas volume does not change), and the largest divergence of eps u is the largest rate of change
    of a cell's porosity over the step, -d eps/dt, to round-off, while four spheres fall."""
    import fluidbed_jax as fb
    from fluidbed_jax import simulate

    cfg = fb.load_config({
        "run": {"name": "cd", "model": "cfd-dem", "steps": 20, "dt": 1e-5, "chunk": 10, "precision": "float64"},
        "domain": {"size": [0.003, 0.003, 0.006], "cells": [2, 2, 4]},
        "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow",
                     "inflow_velocity": 0.5},
        "particles": {"count": 4, "diameter": 1e-3, "init": "lattice", "region": [0, 0, 0.001, 0.003, 0.003, 0.004],
                      "velocity": [0.0, 0.0, -0.3]},
    })  # fmt: skip
    scene = fb.scene_from_config(cfg)
    params = fb.params_from_config(cfg, scene)
    before = fb.advance(scene, fb.initial_state(cfg, scene), params, 9, chunk=1)  # one compiled step
    after = fb.advance(scene, before, params, 1, chunk=1)
    d = simulate.compiled_diagnostics(scene)(after, params)
    deps_dt = float(jnp.max(jnp.abs(after.gas.eps - before.gas.eps))) / 1e-5
    flux = 0.5 * 0.003 * 0.003
    assert float(d["inflow_flux"]) == pytest.approx(flux, rel=1e-12)
    assert abs(float(d["outflow_minus_inflow"])) < 1e-12 * flux
    assert deps_dt > 1.0  # 1/s: the spheres move through the cells
    assert float(d["max_divergence"]) == pytest.approx(deps_dt, rel=1e-9)


def test_gas_kinetic_energy_carries_the_porosity():
    """The CFD-DEM gas's kinetic energy is (1/2) rho eps |u|^2 over the cells: for a uniform velocity
    U along x on a periodic grid with porosity eps_f on the x-faces, (1/2) rho U^2 V_cell sum_f eps_f
    (each cell holds the mean of its two faces); without porosities, (1/2) rho U^2 V_box."""
    from fluidbed_jax.fluid.step import zero_state
    from fluidbed_jax.grid import PERIODIC
    from fluidbed_jax.simulate import fluid_diagnostics

    g = Grid((4, 3, 5), (0.004, 0.003, 0.005), ((PERIODIC, PERIODIC),) * 3)
    st = zero_state(g, jnp.float64)
    U, rho = 0.7, 1.2
    st = type(st)(vel=(jnp.full(g.component_shape(0), U),) + st.vel[1:], p=st.p, tendency=st.tendency, time=st.time, step=st.step)
    fp = FluidParams(*(jnp.asarray(x, jnp.float64) for x in (rho, 1.8e-5, 1e-5, np.zeros(3), 0.0)))
    eps = [jnp.asarray(np.random.default_rng(1).uniform(0.4, 0.9, g.component_shape(c))) for c in range(3)]
    V = 1e-9
    assert float(fluid_diagnostics(st, fp, g)["kinetic_energy"]) == pytest.approx(0.5 * rho * U**2 * 60 * V, rel=1e-12)
    ke = float(fluid_diagnostics(st, fp, g, face_porosity=eps)["kinetic_energy"])
    assert ke == pytest.approx(0.5 * rho * U**2 * V * float(jnp.sum(eps[0])), rel=1e-12)


def test_drag_correction_factor(periodic_suspension):
    """cfd_dem.correction multiplies each particle's drag by exp(a0 + a1 (1 - eps) + a2 T*), with eps
    the porosity interpolated to the particle and T* its squared velocity fluctuation about its cell's
    mean particle velocity, per component, over U0^2; (0, 0, 0) leaves the drag unchanged bitwise."""
    import equinox as eqx

    from fluidbed_jax.closures import coarse_grain as cg

    scene, params, states = periodic_suspension
    st = states[-1]
    with jax.enable_x64(True):
        base, _ = cd.particle_gas_force(st.gas, st.particles, params, scene)
        p0 = eqx.tree_at(lambda p: p.correction, params, jnp.zeros(3))
        np.testing.assert_array_equal(np.asarray(cd.particle_gas_force(st.gas, st.particles, p0, scene)[0]), np.asarray(base))
        fp = eqx.tree_at(lambda f: f.inflow_velocity, params.fluid, jnp.asarray(0.5))
        p1 = eqx.tree_at(lambda p: (p.correction, p.fluid), params, (jnp.asarray([0.3, 1.5, 2.0]), fp))
        got = np.asarray(cd.particle_gas_force(st.gas, st.particles, p1, scene)[0])
        eps = np.asarray(cg.interpolate(st.gas.eps, scene.grid, st.particles.pos, **scene.map_kw))
        pos, vel = np.asarray(st.particles.pos), np.asarray(st.particles.vel)
        cell = [tuple(c) for c in np.floor(pos / 0.003).astype(int)]
        theta = np.empty(len(pos))
        for i, c in enumerate(cell):
            members = [j for j, cj in enumerate(cell) if cj == c]
            theta[i] = np.sum((vel[i] - vel[members].mean(axis=0)) ** 2) / 3.0
        assert np.ptp(theta) > 0  # cells with several particles
        factor = np.exp(0.3 + 1.5 * (1 - eps) + 2.0 * theta / 0.25)
        np.testing.assert_allclose(got, factor[:, None] * np.asarray(base), rtol=1e-12)
