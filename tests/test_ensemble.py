"""Ensembles: vmapped members against the same members run one at a time."""

import numpy as np
import pytest

import fluidbed_jax as fb
from fluidbed_jax.config import ConfigError
from fluidbed_jax.ensemble import run_ensemble

CH = {
    "run": {"name": "ens", "steps": 40, "dt": 1e-4, "chunk": 20, "precision": "float64"},
    "domain": {"size": [0.004, 0.003, 0.008], "cells": [8, 6, 16]},
    "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow",
                 "inflow_velocity": 0.5, "inflow_ramp_time": 2e-3},
    "fluid": {"density": 1.2, "viscosity": 1.8e-5},
}


def test_members_equal_separate_runs(tmp_path):
    """Three inflow velocities and viscosities in one vmapped call: each member's diagnostics equal
    those of the same config run alone through the run driver to round-off (measured: 1 ulp, 3e-16
    relative; vmap batches the pressure solve's matmuls differently, so not bitwise)."""
    cfg = fb.load_config(CH)
    u0, mu = [0.3, 0.5, 0.7], [1.8e-5, 3e-5, 1.8e-5]
    ds = run_ensemble(cfg, {"boundary.inflow_velocity": u0, "fluid.viscosity": mu})
    assert ds["kinetic_energy"].dims == ("member", "time") and ds.sizes == {"member": 3, "time": 2}
    np.testing.assert_allclose(ds["boundary.inflow_velocity"], u0)
    for i in range(3):
        alone = fb.run(cfg.replace({"boundary.inflow_velocity": u0[i], "fluid.viscosity": mu[i]}), tmp_path / f"m{i}.h5", progress=False)
        with fb.open_run(alone["path"]) as run_ds:
            for name in ("kinetic_energy", "outflow_flux", "pressure_drop" if "pressure_drop" in run_ds else "max_velocity"):
                np.testing.assert_allclose(ds[name].values[i], run_ds[name].values[1:], rtol=1e-13, err_msg=name)
    # past the inflow ramp (2e-3 s) the outflow carries each member's own U0
    np.testing.assert_allclose(ds["outflow_flux"].values[:, -1], np.asarray(u0) * 0.004 * 0.003, rtol=1e-10)


def test_bad_members_are_refused():
    cfg = fb.load_config(CH)
    with pytest.raises(ConfigError, match="same number of values"):
        run_ensemble(cfg, {"boundary.inflow_velocity": [0.3, 0.5], "fluid.viscosity": [1e-5]})
    with pytest.raises(ConfigError, match="not a parameter or start"):
        run_ensemble(cfg, {"run.dt": [1e-4, 2e-4]})
    with pytest.raises(ConfigError, match="advective CFL"):  # each member is validated: 1 m/s needs a smaller dt
        run_ensemble(cfg, {"boundary.inflow_velocity": [0.5, 1.0]})
