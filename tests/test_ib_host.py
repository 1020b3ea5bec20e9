"""The host-loop IB transfers against the XLA transfers: same windows and weights, so the same values
to float64 round-off, on every boundary kind, both kernels, markers in the ghost layers included; and
the same derivatives (the host path differentiates through the XLA transfer)."""

import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.grid import Grid
from fluidbed_jax.ib import host
from fluidbed_jax.ib.transfer import interpolate_all, make_stencils, resolve_transfer, spread_all

pytestmark = pytest.mark.skipif(not host.available(), reason="host transfers need numba on a CPU backend")


def test_host_transfer_is_chosen_only_where_asked():
    from fluidbed_jax.ib.transfer import MarkerSupport, Stencil

    X = _markers(GRIDS["bed"], 4, 0)
    assert isinstance(make_stencils(X, GRIDS["bed"], "roma3", resolve_transfer("host"))[0], MarkerSupport)
    assert isinstance(make_stencils(X, GRIDS["bed"], "roma3", resolve_transfer("xla"))[0], Stencil)
    with pytest.raises(ValueError, match="allowed: xla, host"):
        resolve_transfer("auto")

BED = (("wall", "wall"), ("periodic", "periodic"), ("inflow", "outflow"))
GRIDS = {
    "bed": Grid((7, 6, 9), (7e-3, 6e-3, 9e-3), BED),
    "periodic": Grid((6, 5, 8), (6e-3, 5e-3, 8e-3), (("periodic", "periodic"),) * 3),
}


def _markers(grid, m, seed):
    """Markers over the whole box and half a cell beyond each face (into the ghost layers)."""
    rng = np.random.default_rng(seed)
    L = np.array(grid.size)
    h = np.array(grid.spacing)
    return jnp.asarray(rng.uniform(-0.6 * h, L + 0.6 * h, (m, 3)))


def _fields(grid, seed):
    rng = np.random.default_rng(seed)
    return [jnp.asarray(rng.normal(size=grid.component_shape(c))) for c in range(3)]


@pytest.mark.parametrize("kernel", ["roma3", "peskin4"])
@pytest.mark.parametrize("name", sorted(GRIDS))
def test_host_transfers_equal_xla(name, kernel):
    grid = GRIDS[name]
    X = _markers(grid, 300, 1)
    vals = jnp.asarray(np.random.default_rng(2).normal(size=(300, 3)))
    fields = _fields(grid, 3)
    ref = make_stencils(X, grid, kernel, "xla")
    hst = make_stencils(X, grid, kernel, "host")
    np.testing.assert_allclose(interpolate_all(fields, hst, grid), interpolate_all(fields, ref, grid), rtol=0, atol=1e-13)
    for c, (a, b) in enumerate(zip(spread_all(vals, ref, grid), spread_all(vals, hst, grid))):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-13)
        # the boundary faces of the normal component are never written
        if not grid.periodic(c):
            np.testing.assert_array_equal(np.take(b, [0, b.shape[c] - 1], axis=c), 0.0)


@pytest.mark.slow
def test_host_transfer_derivatives_equal_xla():
    """Reverse mode in the field and the marker positions, and forward mode, through both paths (slow:
    four compilations of the transfers' derivatives; the values of both paths are compared in the
    default suite)."""
    grid = GRIDS["bed"]
    X = _markers(grid, 120, 4)
    fields = _fields(grid, 5)
    w = jnp.asarray(np.random.default_rng(6).normal(size=grid.component_shape(2)))

    def loss(fields, X, transfer):
        st = make_stencils(X, grid, "roma3", transfer)
        U = interpolate_all(fields, st, grid)
        f = spread_all(jnp.cos(U), st, grid)
        return jnp.sum(jnp.sin(U)) + jnp.sum(w * f[2]) + jnp.sum(f[0] ** 2)

    grad = jax.jit(jax.grad(loss, argnums=(0, 1)), static_argnums=2)
    ga, gb = grad(fields, X, "xla"), grad(fields, X, "host")
    for a, b in zip(jax.tree_util.tree_leaves(ga), jax.tree_util.tree_leaves(gb)):
        np.testing.assert_allclose(b, a, rtol=1e-10, atol=1e-9)
    dX = jnp.asarray(np.random.default_rng(7).normal(size=X.shape)) * 1e-4
    tangent = jax.jit(lambda X, dX, transfer: jax.jvp(lambda X: loss(fields, X, transfer), (X,), (dX,))[1], static_argnums=2)
    np.testing.assert_allclose(tangent(X, dX, "host"), tangent(X, dX, "xla"), rtol=1e-10)


def test_host_transfers_vmap():
    grid = GRIDS["bed"]
    X = jnp.stack([_markers(grid, 50, s) for s in range(3)])
    fields = [jnp.stack([_fields(grid, s)[c] for s in range(3)]) for c in range(3)]

    def one(fields, X, transfer):
        return interpolate_all(fields, make_stencils(X, grid, "roma3", transfer), grid)

    np.testing.assert_allclose(jax.vmap(lambda f, X: one(f, X, "host"))(fields, X),
                               jax.vmap(lambda f, X: one(f, X, "xla"))(fields, X), rtol=0, atol=1e-13)


def test_direct_forcing_host_equals_xla():
    """Multidirect forcing (three passes) on all three components: the host branch of
    ``direct_forcing`` (components at once) against the XLA branch (component by component)."""
    from fluidbed_jax.ib.forcing import direct_forcing

    grid = GRIDS["bed"]
    X = _markers(grid, 200, 8)
    target = jnp.asarray(np.random.default_rng(9).normal(size=(200, 3)))
    fields = tuple(_fields(grid, 10))
    out = [direct_forcing(fields, make_stencils(X, grid, "roma3", t), target, 3, 0.3, grid) for t in ("xla", "host")]
    for a, b in zip(jax.tree_util.tree_leaves(out[0]), jax.tree_util.tree_leaves(out[1])):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)


def test_host_spread_does_not_depend_on_the_thread_count():
    """Alternate slabs are spread in parallel: one thread and all threads give the same bits."""
    import numba

    grid = Grid((24, 6, 9), (24e-3, 6e-3, 9e-3), BED)
    X = np.asarray(_markers(grid, 3000, 11))
    vals = np.random.default_rng(12).normal(size=(3000, 3))
    _, spread = host._kernels("roma3")
    pshapes = [tuple(n + (2 if grid.periodic(a) else 6) for a, n in enumerate(grid.component_shape(c))) for c in range(3)]
    T = host.threads()
    out = {}
    try:
        for threads in (1, T):
            numba.set_num_threads(threads)
            out[threads] = [np.zeros(s) for s in pshapes]
            spread(vals, X, *host._axis_params(grid), 6, *out[threads])
    finally:
        numba.set_num_threads(T)
    for a, b in zip(out[1], out[T]):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_bed_run_restarted_with_host_transfers(tmp_path):
    """A 12-sphere bed run 20 steps with the XLA transfers equals, to float64 round-off, the same
    run stopped at step 10 and continued with ``ib.transfer = "host"`` (a restart may change it)."""
    import fluidbed_jax as fb
    from fluidbed_jax.io import read_checkpoint

    bc = {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow",
          "inflow_velocity": 0.5}
    cfg = fb.load_config({
        "run": {"name": "h", "steps": 20, "dt": 1e-5, "chunk": 10, "snapshot_every": 2, "precision": "float64"},
        "domain": {"size": [0.004, 0.003, 0.008], "cells": [24, 18, 48]}, "boundary": bc,
        "particles": {"count": 12, "region": [0, 0, 0, 0.004, 0.003, 0.004]},
    })
    fb.run(cfg, tmp_path / "xla.h5")
    fb.run(cfg.replace({"run.steps": 10}), tmp_path / "mixed.h5")
    fb.run(cfg.replace({"ib.transfer": "host"}), restart=tmp_path / "mixed.h5")
    a, _ = read_checkpoint(tmp_path / "xla.h5")
    b, _ = read_checkpoint(tmp_path / "mixed.h5")
    assert set(a) == set(b) and int(b["step"]) == 20
    for k in a:
        if np.issubdtype(a[k].dtype, np.floating):
            scale = max(float(np.max(np.abs(a[k]))), 1e-30)
            np.testing.assert_allclose(b[k], a[k], rtol=0, atol=1e-9 * scale, err_msg=k)
        else:
            np.testing.assert_array_equal(b[k], a[k], err_msg=k)


def test_loops_are_compiled_once_into_the_cache_directory():
    """The loops are imported from a generated module in ``cache_dir()`` with numba's disk cache on:
    after one call, a fresh dispatcher of the same function and options (what the next process
    builds) loads every compiled signature from that cache and compiles none."""
    interp, spread = host._kernels("roma3")
    grid = GRIDS["bed"]
    X = _markers(grid, 16, 3)
    st = make_stencils(X, grid, "roma3", "host")
    vel = tuple(jnp.ones(grid.component_shape(c)) for c in range(3))
    interpolate_all(vel, st, grid).block_until_ready()
    folder = host.cache_dir()
    for disp in (interp, spread):
        assert Path(disp.py_func.__code__.co_filename).parent == folder
        assert Path(disp.stats.cache_path) == folder / "__pycache__"
    import numba

    options = {k: v for k, v in interp.targetoptions.items() if k != "nopython"}  # njit sets it
    fresh = numba.njit(cache=True, **options)(interp.py_func)
    for sig in interp.signatures:
        fresh.compile(sig)
    assert sum(fresh.stats.cache_hits.values()) == len(interp.signatures) >= 1
    assert not fresh.stats.cache_misses
    # and the next process builds that same module (its name is the source's, not the process's)
    import subprocess
    import sys

    other = subprocess.run([sys.executable, "-c", "from fluidbed_jax.ib import host; "
                            "print(host._kernels('roma3')[0].py_func.__code__.co_filename)"],
                           capture_output=True, text=True, check=True, env=dict(os.environ, JAX_PLATFORMS="cpu"))
    assert other.stdout.strip() == interp.py_func.__code__.co_filename


def test_cache_keeps_the_most_recently_written_loop_modules(tmp_path):
    """Of six versions of one kernel's module the ``keep`` last written stay, each with numba's files;
    the other kernel's module and unrelated files are left alone."""
    pyc = tmp_path / "__pycache__"
    pyc.mkdir()
    stems = [f"fluidbed_jax_ib_host_roma3_{i:016x}" for i in range(6)]
    others = [tmp_path / "fluidbed_jax_ib_host_peskin4_0000000000000000.py", tmp_path / "notes.txt"]
    for i, stem in enumerate(stems):
        for f in (tmp_path / f"{stem}.py", pyc / f"{stem}.interp-47.py311.nbi",
                  pyc / f"{stem}.interp-47.py311.1.nbc"):
            f.write_text("")
            os.utime(f, (1000.0 + i, 1000.0 + i))
    for f in others:
        f.write_text("")
        os.utime(f, (0.0, 0.0))
    host._prune(tmp_path, "roma3", keep=2)
    left = sorted(p.name for p in tmp_path.rglob("*") if p.is_file())
    kept = sorted([f"{s}.py" for s in stems[4:]] + [f"{s}.interp-47.py311.nbi" for s in stems[4:]]
                  + [f"{s}.interp-47.py311.1.nbc" for s in stems[4:]] + [f.name for f in others])
    assert left == kept


@pytest.mark.slow
def test_loops_compile_in_memory_where_the_cache_cannot_be_written(tmp_path, monkeypatch):
    """A cache directory below a file cannot be made: the loops compile in memory, and their
    interpolation equals the XLA transfer's to float64 round-off."""
    from fluidbed_jax.ib.transfer import _pad

    (tmp_path / "f").write_text("")
    monkeypatch.setenv("FLUIDBED_JAX_CACHE", str(tmp_path / "f" / "cache"))
    interp, _ = host._kernels.__wrapped__("roma3")
    assert interp.py_func.__code__.co_filename.startswith("<")
    grid = GRIDS["periodic"]
    X = _markers(grid, 32, 4)
    fields = _fields(grid, 5)
    padded = [np.asarray(_pad(fields[c], grid, 3, c)) for c in range(3)]
    out = np.empty((32, 3))
    interp(*padded, np.asarray(X), *host._axis_params(grid), out)
    ref = interpolate_all(fields, make_stencils(X, grid, "roma3", "xla"), grid)
    np.testing.assert_allclose(out, ref, rtol=0, atol=1e-13)
