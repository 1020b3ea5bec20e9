"""The paper's boundary set (walls on four sides, uniform inflow below, constant-pressure outflow
above): every step conserves mass to round-off."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.config import load_config
from fluidbed_jax.scene import initial_state, make_step, params_from_config, scene_from_config
from fluidbed_jax.simulate import diagnostics


def _cfg(precision, initial):
    return load_config(
        {
            "run": {"steps": 60, "dt": 1e-4, "precision": precision},
            "initial": initial,
            "domain": {"size": [0.004, 0.003, 0.008], "cells": [8, 6, 16]},
            "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall",
                         "z_lo": "inflow", "z_hi": "outflow", "inflow_velocity": 0.5},
        }
    )


def _run(cfg, steps):
    """Scan ``steps`` steps from the config's initial state; the final state and per-step diagnostics."""
    scene = scene_from_config(cfg)
    step = make_step(scene)
    params = params_from_config(cfg, scene)

    def body(s, _):
        s = step(s, params)
        return s, dict(diagnostics(s, params, scene.grid), time=s.time)

    return jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps))(initial_state(cfg, scene))


PLUG = {"kind": "uniform", "velocity": [0.0, 0.0, 0.5]}
REST = {"kind": "rest"}


@pytest.mark.parametrize(
    "precision,initial,tol",
    [
        ("float32", PLUG, 1e-6),
        ("float64", PLUG, 1e-12),
        ("float64", REST, 1e-12),
        # Impulsive start from rest in float32: the first projection builds the potential flow, whose
        # pressure spans the whole column (|phi| ~ rho U0 Lz / dt), so its gradient carries a relative
        # round-off of about eps * Lz / h = eps * nz (2e-6 here); later steps are back at ~1e-7.
        ("float32", REST, 5 * np.finfo(np.float32).eps * 16),
    ],
)
def test_every_step_conserves_mass(precision, initial, tol):
    _check_mass(_cfg(precision, initial), tol)


@pytest.mark.parametrize("precision,tol", [("float64", 1e-12), ("float32", 5 * np.finfo(np.float32).eps * 16)])
def test_every_step_conserves_mass_with_the_outflow_axis_by_fft(precision, tol):
    """The same from rest with ``numerics.poisson = "dct-fft"`` (the outflow axis's basis by FFT)."""
    _check_mass(_cfg(precision, REST).replace({"numerics.poisson": "dct-fft"}), tol)


def _check_mass(cfg, tol):
    final, d = _run(cfg, cfg.run.steps)
    div, imbalance = d["relative_divergence"], d["outflow_minus_inflow"] / d["inflow_flux"]
    assert np.all(np.asarray(div) < tol)
    assert np.all(np.abs(np.asarray(imbalance)) < tol)
    # The inflow face holds U0 and the flow leaves through the top.
    assert float(jnp.min(final.vel[2][:, :, 0])) == pytest.approx(0.5, rel=1e-6)
    assert float(jnp.mean(final.vel[2][:, :, -1])) == pytest.approx(0.5, rel=1e-5)


def test_inflow_ramp_is_linear_and_conserves_mass():
    """boundary.inflow_ramp_time = T: the inflow flux is U0 A min(1, t/T) after every step and the
    outflow carries the same (float64 round-off)."""
    cfg = _cfg("float64", REST).replace({"boundary.inflow_ramp_time": 2e-3, "run.steps": 30})
    _, d = _run(cfg, 30)
    t, q_in, imb = d["time"], d["inflow_flux"], d["outflow_minus_inflow"]
    area = 0.004 * 0.003
    expected = 0.5 * area * np.minimum(1.0, np.asarray(t) / 2e-3)
    np.testing.assert_allclose(np.asarray(q_in), expected, rtol=1e-12)
    assert np.all(np.abs(np.asarray(imb)) < 1e-12 * area)
