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
        return s, dict(diagnostics(s, params, scene), time=s.time)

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


def _channel(N):
    """Plane channel (walls at y = 0, H; periodic x; uniform inflow U at z = 0, outflow at z = 6 H),
    Re = U H / nu = 1, run to steady state (12 H / U) with Crank-Nicolson viscosity: the steady w at
    the faces z = 5 H, the cell-centre pressure, the spacing."""
    H, U, L = 1e-3, 0.01, 6e-3
    h = H / N
    nz = round(L / h)
    dt = 0.15 * h / U
    steps = int(12 * H / U / dt)
    cfg = load_config({
        "run": {"steps": steps, "dt": dt, "precision": "float64"},
        "domain": {"size": [2 * h, H, L], "cells": [2, N, nz]},
        "fluid": {"density": 1.0, "viscosity": U * H},
        "numerics": {"viscous": "crank-nicolson"},
        "boundary": {"x_lo": "periodic", "x_hi": "periodic", "y_lo": "wall", "y_hi": "wall",
                     "z_lo": "inflow", "z_hi": "outflow", "inflow_velocity": U},
        "initial": {"kind": "uniform", "velocity": [0.0, 0.0, U]},
    })  # fmt: skip
    scene = scene_from_config(cfg)
    step = make_step(scene)
    params = params_from_config(cfg, scene)
    s = jax.jit(lambda s: jax.lax.fori_loop(0, steps, lambda i, s: step(s, params), s))(initial_state(cfg, scene))
    return np.asarray(s.vel[2])[0, :, round(5 * N)], np.asarray(s.p)[0], h, H, U


def test_channel_profile_and_pressure_gradient_at_eight_cells():
    """The default suite's inflow/outflow check on the velocity profile: the channel at 8 cells across
    its height against plane Poiseuille, w = (3/2) U (1 - eta^2) and dp/dz = -12 mu U / H^2. The
    scheme is second order (the slow test below: orders 1.7-2.3), its error at h = H/8 is
    ~2 (h/H)^2 = 0.031; measured 0.022 (profile) and 0.0303 = 2 / (N^2 + 2) (gradient). A wrong viscosity moves the
    gradient by its factor, a first-order wall or outflow treatment the profile by ~h/H = 0.12."""
    N = 8
    w, p, h, H, U = _channel(N)
    eta = 2 * (np.arange(N) + 0.5) * h / H - 1
    assert np.max(np.abs(w - 1.5 * U * (1 - eta**2))) / U < 2 * (h / H) ** 2
    G = -12 * (U * H) * U / H**2
    dpdz = (p[:, 5 * N].mean() - p[:, 4 * N].mean()) / (N * h)
    assert abs(dpdz / G - 1) < 2 * (h / H) ** 2  # the discrete solution's error is 2 / (N^2 + 2)


@pytest.mark.slow
def test_channel_develops_poiseuille_at_second_order_with_zero_outflow_pressure():
    """Downstream of the uniform inflow the channel flow is plane Poiseuille, w = (3/2) U (1 - eta^2),
    dp/dz = -12 mu U / H^2, and the outflow face holds p = 0 (the last cell centre, h/2 upstream,
    at |dp/dz| h / 2). The MAC scheme is second order: the errors fall by ~4 per halving of h."""
    vel_err, grad_err, outflow = [], [], []
    for N in (8, 16, 32):
        w, p, h, H, U = _channel(N)
        eta = 2 * (np.arange(N) + 0.5) * h / H - 1
        vel_err.append(np.max(np.abs(w - 1.5 * U * (1 - eta**2))) / U)
        G = -12 * (U * H) * U / H**2
        k4, k5 = round(4 * N), round(5 * N)
        dpdz = (p[:, k5].mean() - p[:, k4].mean()) / ((k5 - k4) * h)
        grad_err.append(abs(dpdz / G - 1))
        outflow.append(p[:, -1].mean() / (abs(G) * h / 2))
    for e in (vel_err, grad_err):
        orders = np.log2(np.asarray(e[:-1]) / np.asarray(e[1:]))
        assert np.all((orders > 1.7) & (orders < 2.3)), (e, orders)
    assert vel_err[-1] < 2e-3 and grad_err[-1] < 3e-3
    np.testing.assert_allclose(outflow, 1.0, atol=0.04)
