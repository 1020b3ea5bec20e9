"""Gradients of time-averaged diagnostics with respect to config keys (fluidbed_jax.sensitivity)."""

import json
import math

import jax
import numpy as np
import pytest

import fluidbed_jax as fb
from fluidbed_jax.cli import main
from fluidbed_jax.sensitivity import make_objective, sensitivity

L = 2.0 * math.pi
N = 16
TG = {
    "run": {"name": "tg", "steps": 40, "dt": 0.02, "chunk": 40, "precision": "float64"},
    "domain": {"size": [L, L, L / 8], "cells": [N, N, 2]},
    "fluid": {"density": 1.0, "viscosity": 0.1},
    "initial": {"kind": "taylor-green", "amplitude": 1.0},
}


def _tg_mean_ke(nu, steps, dt, ke0):
    """Mean over steps 1..n of KE0 exp(-2 nu lam t) and its nu-derivative, with lam = 2 (4/h^2) sin^2(h/2):
    the MAC Laplacian's eigenvalue of the Taylor-Green mode (sin x cos y) on spacing h, so only the
    time integration's error remains."""
    h = L / N
    lam = 2.0 * (4.0 / h**2) * math.sin(h / 2) ** 2
    t = dt * np.arange(1, steps + 1)
    e = ke0 * np.exp(-2.0 * nu * lam * t)
    return e.mean(), (-2.0 * lam * t * e).mean()


def test_viscosity_gradient_of_decaying_taylor_green():
    """d<KE>/d(viscosity) of the decaying Taylor-Green vortex: against the decay of the discrete mode
    (the explicit time step's error: O(nu lam dt)^2 ~ 1e-4 relative here) and against a central
    difference (step 1e-4 relative: truncation ~1e-8). The other ways to the same gradient are in
    :func:`test_every_mode_gives_the_same_taylor_green_gradient` (slow)."""
    cfg = fb.load_config(TG)
    rev = sensitivity(cfg, "kinetic_energy", ["fluid.viscosity"])
    g = rev["gradient"]["fluid.viscosity"]
    # 1/2 rho int(u^2 + v^2) dV of the TG field (<u^2 + v^2> = 1/2), as the diagnostic sums it: from
    # face values averaged to cell centres, which scales the mode's amplitude by cos(h/2)
    ke0 = 0.5 * (L * L * L / 8) * 0.5 * math.cos(L / N / 2) ** 2
    mean, dmean = _tg_mean_ke(0.1, 40, 0.02, ke0)
    assert rev["value"] == pytest.approx(mean, rel=2e-4)
    assert g == pytest.approx(dmean, rel=5e-4)
    f, theta = make_objective(cfg, "kinetic_energy", ["fluid.viscosity"])
    assert g == pytest.approx(_central_difference(f, theta, "fluid.viscosity", 1e-4), rel=1e-6)
    with pytest.raises(fb.ConfigError, match="reverse mode only"):
        sensitivity(cfg, "kinetic_energy", ["fluid.viscosity"], mode="forward", checkpointing="recursive")


@pytest.mark.slow
def test_every_mode_gives_the_same_taylor_green_gradient():
    """Forward mode equal to reverse mode, the segmented (recomputing) backward pass equal to the
    stored one, and diffrax's RecursiveCheckpointAdjoint driving the same steps: the same value and
    gradient."""
    cfg = fb.load_config(TG)
    rev = sensitivity(cfg, "kinetic_energy", ["fluid.viscosity"])
    g = rev["gradient"]["fluid.viscosity"]
    fwd = sensitivity(cfg, "kinetic_energy", ["fluid.viscosity"], mode="forward")
    stored = sensitivity(cfg, "kinetic_energy", ["fluid.viscosity"], segment=0)
    assert fwd["gradient"]["fluid.viscosity"] == pytest.approx(g, rel=1e-12)
    assert stored["gradient"]["fluid.viscosity"] == pytest.approx(g, rel=1e-12)
    rec = sensitivity(cfg, "kinetic_energy", ["fluid.viscosity"], checkpointing="recursive", checkpoints=5)
    assert rec["value"] == pytest.approx(rev["value"], rel=1e-13)
    assert rec["gradient"]["fluid.viscosity"] == pytest.approx(g, rel=1e-12)


BED = {
    "run": {"name": "sb", "steps": 8, "dt": 2e-5, "chunk": 8, "precision": "float64"},
    "domain": {"size": [0.003, 0.003, 0.006], "cells": [12, 12, 24]},
    "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow", "inflow_velocity": 0.5,
                 "inflow_ramp_time": 1e-4},
    "particles": {"count": 1, "diameter": 1e-3, "init": "lattice", "region": [0.0009, 0.0009, 0.002, 0.0021, 0.0021, 0.0032]},
}


def _central_difference(f, theta, key, rel):
    fj = jax.jit(f)
    eps = rel * theta[key]
    up, dn = dict(theta), dict(theta)
    up[key] += eps
    dn[key] -= eps
    fd = (float(fj(up)) - float(fj(dn))) / (2 * eps)
    assert fj._cache_size() == 1  # a parameter's value is an array leaf: no recompilation
    return fd


TINY = {
    "run": {"name": "tiny", "steps": 3, "dt": 2e-5, "chunk": 3, "precision": "float64"},
    "domain": {"size": [0.0025, 0.0025, 0.0025], "cells": [10, 10, 10]},
    "particles": {"count": 1, "diameter": 1e-3, "init": "lattice", "region": [0.0001, 0.0001, 0.0001, 0.0024, 0.0024, 0.0024]},
}


def test_coupled_step_forward_gradient_matches_central_difference():
    """The coupled step (gas, IB forcing, a free sphere's Newton-Euler) differentiated in forward mode
    through 3 steps of a sphere released in a periodic box: d<force z>/d(particle density) against a
    central difference (step 1e-5 relative, float64: truncation ~1e-10, round-off ~1e-11 / 1e-5). The
    density enters through the sphere's acceleration, so the tangent runs through the IB force, the
    particle update and back into the gas. The smallest case whose forward compile fits the default
    suite (~30 s on 2 cores: one compiled jvp serves both sides); the bed with walls and reverse mode is the
    slow test below."""
    cfg = fb.load_config(TINY)
    f, theta = make_objective(cfg, "particle_mean_force_z", ["particles.density"])
    key = "particles.density"
    # one compiled function gives the tangent and, at theta +- eps, the primal values of the difference
    jvp = jax.jit(lambda th: jax.jvp(f, (th,), ({k: 1.0 if k == key else 0.0 for k in th},)))
    value, tangent = jvp(theta)
    eps = 1e-5 * theta[key]
    up, dn = (jvp({**theta, key: theta[key] + s * eps})[0] for s in (1.0, -1.0))
    assert jvp._cache_size() == 1  # the density is an array leaf: no recompilation
    fd = (float(up) - float(dn)) / (2 * eps)
    assert fd != 0.0 and float(value) != 0.0
    assert float(tangent) == pytest.approx(fd, rel=1e-5)


@pytest.mark.slow
def test_coupled_bed_gradients_forward_reverse_and_differences():
    """A fluidized-bed step (gas, IB, a free sphere among walls, inflow and outflow) differentiated
    through 8 steps, two keys (particle density, inflow velocity): reverse mode matches central
    differences (step 1e-5 relative, float64: truncation ~1e-10, round-off ~1e-11 / 1e-5) and forward
    mode equals reverse mode to round-off. Slow: compiling the bed step's backward pass takes
    minutes on 2 cores."""
    cfg = fb.load_config(BED)
    keys = ["particles.density", "boundary.inflow_velocity"]
    rev = sensitivity(cfg, "particle_mean_force_z", keys)
    fwd = sensitivity(cfg, "particle_mean_force_z", keys, mode="forward")
    f, theta = make_objective(cfg, "particle_mean_force_z", keys)
    for k in keys:
        assert rev["gradient"][k] == pytest.approx(_central_difference(f, theta, k, 1e-5), rel=1e-4), k
        assert fwd["gradient"][k] == pytest.approx(rev["gradient"][k], rel=1e-10), k


def test_sensitivity_cli_json_and_bad_input(tmp_path, capsys):
    path = tmp_path / "tg.toml"
    cfg = {**TG, "run": {**TG["run"], "steps": 4}}
    path.write_text("".join(f"[{sec}]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in vals.items()) for sec, vals in cfg.items()))
    assert main(["sensitivity", str(path), "--objective", "kinetic_energy", "--wrt", "fluid.viscosity", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"objective", "value", "gradient", "wall_s"} and out["gradient"]["fluid.viscosity"] < 0
    for args, what in (
        (["--objective", "nope", "--wrt", "fluid.viscosity"], "not a diagnostic"),
        (["--objective", "kinetic_energy", "--wrt", "particles.restitution"], "not a differentiable parameter"),
        (["--objective", "kinetic_energy", "--wrt", "fluid.viscosity", "--window", "1.0", "2.0"], "starts after"),
    ):
        assert main(["sensitivity", str(path), *args]) == 2
        assert what in capsys.readouterr().err


def test_keys_that_shape_the_start_are_refused():
    """The gradient holds the initial state fixed, so keys the initial state depends on are refused:
    the inflow velocity without a start-up ramp (the initial inflow faces carry it)."""
    from fluidbed_jax.config import ConfigError
    from fluidbed_jax.sensitivity import check_request

    bed = {**BED, "boundary": {k: v for k, v in BED["boundary"].items() if k != "inflow_ramp_time"}}
    with pytest.raises(ConfigError, match="inflow ramp"):
        check_request(fb.load_config(bed), "particle_mean_force_z", ["boundary.inflow_velocity"])
    assert check_request(fb.load_config(BED), "particle_mean_force_z", ["boundary.inflow_velocity"], window=(0, 1.0))[1] == (0.0, 8 * 2e-5)
    # the diameter of CFD-DEM particles sets the initial porosity, that of fixed spheres their stencils
    cfd = fb.load_config("configs/cpu_bed_cfddem.toml").replace({"particles.count": 20})
    with pytest.raises(ConfigError, match="initial state depends on it .initial porosity."):
        check_request(cfd, "particle_mean_force_z", ["particles.diameter"])
    fixed = fb.load_config("configs/fixed_array.toml").replace({"domain.cells": [16, 16, 16], "particles.count": 2})
    with pytest.raises(ConfigError, match="precomputed stencils"):
        check_request(fixed, "particle_mean_force_z", ["particles.diameter"])
    with pytest.raises(ConfigError, match="allowed: fluid.density, fluid.viscosity, boundary.inflow_velocity, particles.diameter$"):
        check_request(fixed, "particle_mean_force_z", ["particles.density"])


@pytest.mark.slow
def test_steady_array_force_tangent_matches_central_differences():
    """Forward-mode tangent of a steady state (fixed spheres, periodic box) carried from zero to its
    own fixed point: d(mean force)/d(viscosity) and d(force on sphere 1)/d(position of sphere 0)
    against central differences of steady states (float64; steady to 1e-9 per chunk, so the
    differences with steps 1e-4 mu and 1e-3 d are good to ~1e-5, their truncation ~1e-7)."""
    from fluidbed_jax.cases._arrays import steady_force_jvp, steady_periodic
    from fluidbed_jax.cases.random_array import random_array_positions

    x, L = random_array_positions(4, 0.3, 0, 1.0)
    mu = 1.0 / 20.0
    kw = dict(density=1.0, velocity=1.0, kernel="roma3", retraction=0.3, iterations=1, dtype="float64", tol=1e-9, cfl=0.25)
    run = lambda x, mu, chunk=None: steady_periodic(x, 0.5, (L,) * 3, (12,) * 3, viscosity=mu, chunk=chunk, **kw)  # noqa: E731
    r = run(x, mu)
    dpos = np.zeros((2, 4, 3))
    dpos[1, 0, 0] = 1.0
    j = steady_force_jvp(r, d_positions=dpos, d_viscosity=np.array([1.0, 0.0]), tol=1e-8)
    assert j["converged"]
    dmu = 1e-4 * mu
    fd_mu = (run(x, mu + dmu, r["chunk"])["force_mean"] - run(x, mu - dmu, r["chunk"])["force_mean"]) / (2 * dmu)
    np.testing.assert_allclose(j["force"][0, :, 0].mean(), fd_mu, rtol=1e-5)
    h = 1e-3
    xp, xm = x.copy(), x.copy()
    xp[0, 0] += h
    xm[0, 0] -= h
    fd_x = (run(xp, mu, r["chunk"])["force"] - run(xm, mu, r["chunk"])["force"]) / (2 * h)
    np.testing.assert_allclose(j["force"][1, :, 0], fd_x, rtol=1e-4, atol=1e-4 * np.max(np.abs(fd_x)))
