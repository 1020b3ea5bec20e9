"""The spheres split over devices (:mod:`fluidbed_jax.ib.split`): each device works on the spheres
near its slab only.

The default tests check the device table against the kernels' own supports on one device (every
marker window corner and every inner-integral point a device holds belongs to a sphere of its row),
and, on two and three virtual devices, the carried marker forces' move from one step's tables to the
next as the spheres move (each marker's value from the one device or neighbour that held it); the
slow one runs a bed on two virtual devices with a capacity below the sphere count against one
device, and an overflowing capacity through the driver's reallocation.
"""

import copy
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
@pytest.mark.parametrize("x_bc", ["wall", "periodic"])
def test_bed_with_spheres_split_equals_one_device(x_bc):
    """Walls on the split axis x, and x periodic (the carried forces' ring wraps: spheres near
    x = 0 and x = L have markers on both ends)."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    bed = copy.deepcopy(BED)
    bed["boundary"].update(x_lo=x_bc, x_hi=x_bc)
    res = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(bed), "5"], env=env, capture_output=True, text=True,
                         timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["most"] < BED["particles"]["count"], out  # each device really works on a subset
    assert out["overflow_2_fit"] == [] and out["2_fit"] < TOL, out
    assert out["overflow_2_short"] == ["device_spheres"], out  # one sphere short: flagged
    assert out["grown_capacity"] > out["most"] - 1 and out["overflow_after_redo"] == [], out
    assert out["2_short"] < TOL, out  # the redone chunk equals one device


REGATHER = textwrap.dedent(
    """
    import json, sys
    import numpy as np, jax, jax.numpy as jnp
    jax.config.update("jax_enable_x64", True)
    from fluidbed_jax.grid import Grid
    from fluidbed_jax.ib.markers import fibonacci_sphere
    from fluidbed_jax.ib.split import device_table, from_table, owning_devices, regather
    from fluidbed_jax.ib.step import table_markers, to_table
    from fluidbed_jax.layout import Layout, tracing
    from fluidbed_jax.sharding import device_mesh

    devices, periodic, cells = int(sys.argv[1]), sys.argv[2] == "1", int(sys.argv[3])
    kind = "periodic" if periodic else "wall"
    R, n, L, h = 0.5e-3, 10, 60, 0.25e-3
    Lx = cells * h
    grid = Grid((cells, 8, 8), (Lx, 2e-3, 2e-3), ((kind, kind), ("wall", "wall"), ("inflow", "outflow")))
    rng = np.random.default_rng(devices)
    pos0 = rng.uniform([R, R, R], [Lx - R, 2e-3 - R, 2e-3 - R], (n, 3))
    if periodic:
        pos0[:2, 0] = [Lx - 0.3 * h, 0.1 * h]  # spheres whose markers wrap across the periodic boundary
    off = jnp.asarray(0.9 * R * fibonacci_sphere(L))
    mf = jnp.asarray(rng.standard_normal((n * L, 3)))
    # every sphere moves 0.7 h along the split axis: the corners of many markers change block
    shift = np.zeros(3); shift[0] = 0.7 * h
    pos1 = pos0 + shift
    lay = Layout(device_mesh(devices), 0)

    def check(mf, pos0, pos1):
        with tracing(lay):
            t0 = device_table(pos0, grid, 0, devices, "roma3", R, n)
            t1 = device_table(pos1, grid, 0, devices, "roma3", R, n)
            old = to_table(mf, grid, "roma3", t0, pos0, off)
            z = jnp.zeros_like(pos1)
            _, _, own1 = table_markers(grid, "roma3", t1, pos1, z, z, off)
            _, _, own0 = table_markers(grid, "roma3", t0, pos0, z, z, off)
            got = regather(old, t1, n, owning_devices(grid, 0, devices, "roma3")).reshape(own1.shape)
            (rows,) = jax.vmap(lambda i: (mf.reshape(n, L, 3)[i].reshape(-1, 3),))(t1.idx)
            want = jnp.where(own1, rows, 0)
            # per marker component, the device that owns it before and after
            owner = lambda own, t: jnp.zeros((n + 1, L, 3), jnp.int32).at[jnp.where(t.valid, t.idx, n)].add(  # noqa: E731
                own.reshape(devices, -1, L, 3) * jnp.arange(devices)[:, None, None, None])[:n]
            count = lambda own, t: jnp.zeros((n + 1, L, 3), jnp.int32).at[jnp.where(t.valid, t.idx, n)].add(  # noqa: E731
                own.reshape(devices, -1, L, 3).astype(jnp.int32))[:n]
            return (jnp.max(jnp.abs(jnp.where(own1, got, 0) - want)), jnp.max(jnp.abs(from_table(old, n) - mf)),
                    jnp.sum(owner(own0, t0) != owner(own1, t1)), jnp.min(count(own0, t0)), jnp.max(count(own1, t1)),
                    jnp.max(t1.count))

    err, back, moved, once0, once1, most = (float(x) for x in jax.jit(check)(mf, jnp.asarray(pos0), jnp.asarray(pos1)))
    print(json.dumps({"err": err, "back": back, "moved": moved, "once0": once0, "once1": once1, "most": most, "n": n}))
    """
)


@pytest.mark.parametrize("devices, periodic, cells", [(3, False, 36), (3, True, 36), (2, True, 36), (8, True, 32)])
def test_carried_marker_forces_follow_their_owner_to_the_next_table(devices, periodic, cells):
    """The last step's marker forces, laid out on the device tables of spheres that have moved 0.7 h
    along the split axis (so that many markers change owner), are regathered from the device and its
    neighbours exactly (each value taken from the one row that held it), and come back per marker
    unchanged (``from_table``); every marker component has exactly one owner. On 8 devices along 32
    periodic cells the corners (in ``[0, 32)``) are owned by devices 0-6 only (blocks of 5 of the 34
    padded points), and the wrap joins device 6 to device 0."""
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}", JAX_PLATFORMS="cpu")
    res = subprocess.run([sys.executable, "-c", REGATHER, str(devices), "1" if periodic else "0", str(cells)], env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["moved"] > 0, out  # some markers did change owner: the neighbours' rows were needed
    assert out["once0"] == 1 and out["once1"] == 1, out  # one owner per marker component, before and after
    assert out["most"] < out["n"], out  # each table a subset
    assert out["err"] == 0.0 and out["back"] == 0.0, out  # copies, no arithmetic: exact
