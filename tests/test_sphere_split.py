"""The spheres split over devices (:mod:`fluidbed_jax.ib.split`): each device works on the spheres
near its slab only.

The default test checks the device table against the kernels' own supports on one device (every
marker window corner and every inner-integral point a device holds belongs to a sphere of its row);
the slow one runs a bed on two virtual devices with a capacity below the sphere count against one
device, and an overflowing capacity through the driver's reallocation.
"""

import json
import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.grid import Grid
from fluidbed_jax.ib.kernels import kernel as ib_kernel
from fluidbed_jax.ib.split import device_table, field_block, inner_width, marker_block
from fluidbed_jax.ib.transfer import component_stencil


def _sphere_points(pos, R, grid, kernel, axis):
    """Per sphere, the set of indices along ``axis`` its markers' window corners (padded, per
    component) and its inner-integral points (field index, per component) take, from the kernels'
    own formulas: markers anywhere on the sphere's surface, and the inner window of
    :mod:`fluidbed_jax.ib.inner`."""
    rng = np.random.default_rng(3)
    u = rng.standard_normal((400, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:6] = np.concatenate([np.eye(3), -np.eye(3)])  # the extreme points along each axis
    h = grid.spacing[0]
    Wi = inner_width(grid, R)
    X = jnp.asarray((pos[:, None, :] + R * u[None]).reshape(-1, 3))
    corner = [np.asarray(component_stencil(X, grid, kernel, c).corner[:, axis]).reshape(len(pos), -1) for c in range(3)]
    out = []
    for s, p in enumerate(pos):
        corners = {c: set(corner[c][s].tolist()) for c in range(3)}
        inner = {}
        for c in range(3):
            off = 0.0 if axis == c else 0.5
            first = int(np.floor((p[axis] - R) / h - off - 0.5)) + 1
            n = grid.component_shape(c)[axis]
            pts = [i % n if grid.periodic(axis) else i for i in range(first, first + Wi)]
            inner[c] = {i for i in pts if 0 <= i < n}
        out.append((corners, inner))
    return out


@pytest.mark.parametrize("devices, periodic", [(2, False), (3, True), (5, False)])
def test_device_table_holds_every_sphere_a_block_reaches(devices, periodic):
    kind = "periodic" if periodic else "wall"
    bc = ((kind, kind), ("wall", "wall"), ("inflow", "outflow"))
    grid = Grid((40, 12, 24), (10e-3, 3e-3, 6e-3), bc)
    R, kernel, axis = 0.5e-3, "roma3", 0
    W = ib_kernel(kernel)[1]
    rng = np.random.default_rng(devices)
    pos = rng.uniform([0.0, R, R], [10e-3, 3e-3 - R, 6e-3 - R], (60, 3))
    if not periodic:
        pos[:, 0] = np.clip(pos[:, 0], R, 10e-3 - R)
    pos[:4, 0] = [R, 10e-3 - R, 5e-3, 2.5e-3] if not periodic else [0.0, 9.99e-3, 5e-3, 2.5e-3]
    table = device_table(jnp.asarray(pos), grid, axis, devices, kernel, R, capacity=60)
    idx, valid = np.asarray(table.idx), np.asarray(table.valid)
    rows = [set(idx[k][valid[k]].tolist()) for k in range(devices)]
    assert all(len(r) < 60 for r in rows), "the split lists fewer spheres than all on each device"
    missing = []
    for s, (corners, inner) in enumerate(_sphere_points(pos, R, grid, kernel, axis)):
        for k in range(devices):
            for c in range(3):
                Bm, Bf = marker_block(grid, c, axis, devices, W), field_block(grid, c, axis, devices)
                reaches = any(k * Bm <= i < (k + 1) * Bm for i in corners[c]) or any(k * Bf <= i < (k + 1) * Bf for i in inner[c])
                if reaches and s not in rows[k]:
                    missing.append((s, k, c))
    assert not missing, missing


SCRIPT = textwrap.dedent(
    """
    import copy, dataclasses, json, sys
    import numpy as np, jax
    jax.config.update("jax_enable_x64", True)
    from fluidbed_jax.config import load_config
    from fluidbed_jax.particles import overflow_reasons
    from fluidbed_jax.scene import fluid_of, initial_state, params_from_config, particles_of, scene_from_config
    from fluidbed_jax.simulate import _reallocate, compiled_chunk

    base, steps = json.loads(sys.argv[1]), int(sys.argv[2])
    rel = lambda a, b: float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / max(float(np.max(np.abs(np.asarray(b)))), 1e-300))
    out, runs = {}, {}
    for devices, cap in ((1, None), (2, "fit"), (2, "short")):
        c = copy.deepcopy(base)
        c["run"]["devices"] = devices
        cfg = load_config(c)
        scene = scene_from_config(cfg)
        state0, params = initial_state(cfg, scene), params_from_config(cfg, scene)
        if cap is not None:
            from fluidbed_jax.ib.split import device_table
            layout = scene.shard_axis, scene.devices, scene.ib.kernel, scene.particles.radius_max
            most = int(np.max(np.asarray(device_table(particles_of(state0)[0], scene.grid, *layout, 1).count)))
            out["auto_capacity"], out["most"] = scene.particles.device_spheres, most
            scene = scene.model.with_particle_scene(scene, dataclasses.replace(
                scene.particles, device_spheres=most if cap == "fit" else most - 1))
        state = compiled_chunk(scene, steps)(state0, params)
        out[f"overflow_{devices}_{cap}"] = overflow_reasons(state.particles)
        if cap == "short":  # the driver's reallocation of an overflowed chunk, then the chunk again
            scene, state0 = _reallocate(scene, state0, state.particles)
            out["grown_capacity"] = scene.particles.device_spheres
            state = compiled_chunk(scene, steps)(state0, params)
            out["overflow_after_redo"] = overflow_reasons(state.particles)
        fl = fluid_of(state)
        runs[(devices, cap)] = list(fl.vel) + [fl.p] + list(particles_of(state)) + [state.force, state.marker_force]
    for key, leaves in runs.items():
        out[f"{key[0]}_{key[1]}"] = max(rel(a, b) for a, b in zip(leaves, runs[(1, None)]))
    print(json.dumps(out))
    """
)

# 12 free spheres across a box twice as wide as tall per device (32 cells along the split x axis),
# walls on x and y, inflow below and outflow above, float64.
BED = {
    "run": {"steps": 5, "dt": 2e-5, "precision": "float64"},
    "domain": {"size": [8e-3, 3e-3, 8e-3], "cells": [32, 12, 32]},
    "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow",
                 "inflow_velocity": 0.5},
    "particles": {"count": 12, "diameter": 1e-3, "init": "random", "region": [0, 0, 0, 8e-3, 3e-3, 4e-3], "seed": 1},
}
# Round-off: the split changes only the order of the sums (pressure contractions, the per-sphere
# sums over devices add one non-zero term per entry); float64, 5 steps.
TOL = 1e-11


@pytest.mark.slow
def test_bed_with_spheres_split_equals_one_device():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    res = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(BED), "5"], env=env, capture_output=True, text=True,
                         timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["most"] < BED["particles"]["count"], out  # each device really works on a subset
    assert out["overflow_2_fit"] == [] and out["2_fit"] < TOL, out
    assert out["overflow_2_short"] == ["device_spheres"], out  # one sphere short: flagged
    assert out["grown_capacity"] > out["most"] - 1 and out["overflow_after_redo"] == [], out
    assert out["2_short"] < TOL, out  # the redone chunk equals one device
