"""Force balance of a suspension: in a fully periodic box whose mean gas velocity is held fixed
(``fluid.hold_mean_velocity``), the only vertical forces on the spheres are gravity, buoyancy and the
gas force (contacts cancel in the sum), so once the spheres settle at their terminal velocity the
time-averaged gas–solid force per sphere equals its buoyant weight W = (rho_p - rho_f) V_p g,
whatever the IB error in the terminal velocity. This checks the coupling as a whole: the IB force,
the inner-fluid term, the buoyancy convention of ``BedState.force`` and the flux control.

Tolerance: from rest, the mean velocity approaches terminal as exp(-t/tau) with the Stokes time
tau = (rho_p + rho_f/2) d^2 / (18 mu) = 5.8 ms (Re_t ~ 0.5 here). Over the window [t1, t2] the mean
force is W - m (v(t2) - v(t1)) / (t2 - t1), i.e. short of W by v_t (e^{-t1/tau} - e^{-t2/tau}) /
(g (t2 - t1)) rho_p / (rho_p - rho_f) = 0.9 % for t1 = 20 ms, t2 = 40 ms and the unhindered Stokes v_t
= 4.9 cm/s (hindrance lowers it). The test allows 3 % (3x, for the Oseen correction and the force
ripple of markers crossing cells) and checks that the window is short of W, not above it.
"""

import math

import numpy as np
import pytest

import fluidbed_jax as fb

RHO_P, RHO_F, MU, D = 1000.0, 100.0, 1e-2, 1e-3


@pytest.mark.slow
def test_time_averaged_gas_force_equals_buoyant_weight(tmp_path):
    periodic = {f"{a}_{s}": "periodic" for a in "xyz" for s in ("lo", "hi")}
    cfg = fb.load_config({
        "run": {"name": "fb", "steps": 2000, "dt": 2e-5, "chunk": 50, "precision": "float32", "snapshot_every": 0},
        "domain": {"size": [0.004, 0.004, 0.004], "cells": [24, 24, 24]},
        "boundary": periodic,
        "fluid": {"density": RHO_F, "viscosity": MU, "hold_mean_velocity": True},
        "particles": {"count": 8, "diameter": D, "density": RHO_P, "init": "lattice", "lattice_spacing": 2.0},
        "ib": {"iterations": 1},
    })
    res = fb.run(cfg, tmp_path / "s.h5")
    with fb.open_run(res["path"]) as ds:
        t = ds["diag_time"].values
        fz = ds["particle_mean_force_z"].values
        vz_max = float(ds["particle_max_speed"].values[-1])
    weight = (RHO_P - RHO_F) * math.pi / 6 * D**3 * 9.81
    window = (t > 0.02 + 1e-9) & (t <= 0.04 + 1e-9)
    ratio = float(np.mean(fz[window])) / weight
    v_stokes = (RHO_P - RHO_F) * 9.81 * D**2 / (18 * MU)
    assert 0.0 < vz_max < v_stokes  # settling, hindered below the single-sphere Stokes velocity
    assert ratio == pytest.approx(1.0, abs=0.03)
    assert ratio < 1.0 + 0.005  # the approach to terminal velocity leaves the mean force below W
