"""Immersed-boundary transfers as compiled host loops (CPU): interpolation and spreading per marker.

XLA:CPU runs the windowed gather and scatter-add of :mod:`fluidbed_jax.ib.transfer` serially and
around them builds the stencils (window corners and 1-D weights) as a separate pass through
memory. Here one compiled loop over the markers does it all: for each marker it evaluates the
three 1-D weight vectors in registers, then reads (interpolation) or adds into (spreading) its
``W^3`` window of the padded field. The window corners, weights, periodic wrap, wall clipping and
the never-written boundary faces are those of :func:`fluidbed_jax.ib.transfer.make_stencils`, so
the two paths give the same values to round-off (``tests/test_ib_host.py``).

The loops are compiled by numba and called from the traced step through ``jax.pure_callback``.
Derivatives go through :func:`jax.custom_jvp`: the value comes from the host loop, the tangent
from the XLA transfer (which is linear in the field and differentiable in the marker positions),
so forward and reverse mode are exact and only a differentiated step pays for the XLA path.
Under ``vmap`` the callback runs member by member. On a device split (``run.devices`` > 1) or a
non-CPU backend the step uses the XLA transfers whatever ``ib.transfer`` says.

Interpolation runs its markers on all threads (numba's thread count, at most the cores this process
may run on: ``NUMBA_NUM_THREADS`` or ``taskset`` set it); spreading bins the markers into slabs along
x and spreads alternate slabs in parallel, whose windows never overlap, so every point receives its
additions in the same order for any number of threads: the results do not depend on it.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .kernels import KERNELS, PIECES, ROMA3_CENTRED

try:  # numba is optional (the [host] extra); without it the config refuses ib.transfer = "host"
    import numba

    HAVE_NUMBA = True
except Exception:  # pragma: no cover - exercised only where numba cannot load
    numba = None
    HAVE_NUMBA = False


def available() -> bool:
    """Whether the host transfers can run here: numba loads and JAX's default backend is the CPU."""
    return HAVE_NUMBA and jax.default_backend() == "cpu"


def _phi_source(kernel: str) -> tuple[int, str]:
    """Width and the source of ``phi(r)`` (r in grid spacings) of a kernel, from its pieces in
    :data:`fluidbed_jax.ib.kernels.PIECES` (``sqrt`` clamps its argument at 0, as ``safe_sqrt``)."""
    if kernel not in PIECES:
        raise ValueError(f"kernel {kernel!r}; the host transfers know {', '.join(PIECES)}")
    body = "".join(f"    if a <= {bound!r}:\n        return {expr}\n" for bound, expr in PIECES[kernel])
    return KERNELS[kernel][1], "\ndef phi(r):\n    a = abs(r)\n" + body + "    return 0.0\n"


def _loops_source(W: int, roma3: bool) -> str:
    """Source of ``support``, ``interp`` and ``spread`` for the three components, window unrolled.

    Per marker and axis two supports are evaluated, the face one (the component along that axis)
    and the cell-centre one (the two others); the weights live in scalars (registers): held in
    small arrays, every store into a field may alias them as far as the compiler knows, and the
    loops run about 2x slower.
    """
    J = range(W)
    wi = ", ".join(f"w{j}" for j in J)
    ws = ", ".join(f"v{j}" for j in J)
    if roma3:
        # unclipped window: the three roma3 weights from one square root
        root, centred = ROMA3_CENTRED
        weights = f"""
    r = s - first - 1.0
    if -0.5 <= r <= 0.5:
        q = {root}
        w0, w1, w2 = {", ".join(centred)}
    else:
        w0, w1, w2 = phi(s - first), phi(s - first - 1), phi(s - first - 2)"""
    else:
        weights = "".join(f"\n    w{j} = phi(s - first - {j})" for j in J)
    src = f"""
def support(x, h, off, n, periodic, normal):
    s = x / h - off
    first = int(math.floor(s - {0.5 * W - 1.0!r}))
    if not periodic:
        corner = min(max(first + {W}, 0), n + {W})
        first = corner - {W}
    else:
        corner = first % n{weights}
    {ws} = {wi}
    if normal and not periodic:
""" + "".join(f"""        if first + {j} == 0 or first + {j} == n - 1:
            v{j} = 0.0
""" for j in J) + f"""    return corner, {wi}, {ws}
"""
    axes = "xyz"

    def supports(indent):
        # for axis a: face support (f) and centre support (c), interpolation (w) and spreading (v) weights
        out = ""
        for a, name in enumerate(axes):
            for kind, off, n, normal in (("f", "0.0", f"nf[{a}]", "True"), ("c", "0.5", f"nc[{a}]", "False")):
                wn = ", ".join(f"w{name}{kind}{j}" for j in J)
                vn = ", ".join(f"v{name}{kind}{j}" for j in J)
                out += (f"{indent}k{name}{kind}, {wn}, {vn} = "
                        f"support(X[m, {a}], h[{a}], {off}, {n}, periodic[{a}], {normal})\n")
        return out

    def kinds(c):
        return ["f" if a == c else "c" for a in range(3)]

    def head(signature, fields, loop):
        # flat views of the three padded fields and their strides, then the marker loop
        out = f"\n\ndef {signature}:\n"
        out += "    " + ", ".join(f"f{c}" for c in range(3)) + " = " + ", ".join(f"{f}.reshape(-1)" for f in fields) + "\n"
        for c, f in enumerate(fields):
            out += f"    t{c} = {f}.shape[2]\n    s{c} = {f}.shape[1] * t{c}\n"
        return out + f"    for m in {loop}:\n" + supports("        ")

    # markers are independent in interpolation: prange (a plain range where compiled serially)
    src += head("interp(pu, pv, pw, X, h, nc, nf, periodic, out)", ("pu", "pv", "pw"), "prange(X.shape[0])")
    for c in range(3):
        kx, ky, kz = kinds(c)
        src += f"        p = kx{kx} * s{c} + ky{ky} * t{c} + kz{kz}\n        acc = 0.0\n"
        for i in J:
            for j in J:
                row = " + ".join(f"f{c}[p + {i} * s{c} + {j} * t{c} + {k}] * wz{kz}{k}" for k in J)
                src += f"        acc += wx{kx}{i} * wy{ky}{j} * ({row})\n"
        src += f"        out[m, {c}] = acc\n"
    # spreading adds into shared points: markers perm[lo:hi] (one slab of the box, one thread's share)
    src += head("spread_list(values, X, perm, lo, hi, h, nc, nf, periodic, ou, ov, ow)", ("ou", "ov", "ow"),
                "perm[lo:hi]")
    for c in range(3):
        kx, ky, kz = kinds(c)
        src += f"        p = kx{kx} * s{c} + ky{ky} * t{c} + kz{kz}\n        val = values[m, {c}]\n"
        for i in J:
            for j in J:
                src += f"        g = vx{kx}{i} * vy{ky}{j} * val\n"
                for k in J:
                    src += f"        f{c}[p + {i} * s{c} + {j} * t{c} + {k}] += g * vz{kz}{k}\n"
    return src


_SPREAD_DRIVER = """
def spread(values, X, h, nc, nf, periodic, B, ou, ov, ow):
    # markers binned into slabs of B cells along x (by the cell holding them) and spread slab by slab:
    # first the even slabs in parallel, then the odd ones; with B >= 2 W the windows of two slabs of
    # one colour never share a point. On a periodic x axis the last slab, which wraps onto the first,
    # goes alone at the end. Every point receives its additions in the same order for any number of
    # threads: slab by slab, markers in their order within a slab.
    M = X.shape[0]
    S = max(1, nc[0] // B)
    slab = np.empty(M, np.int64)
    count = np.zeros(S + 1, np.int64)
    for m in range(M):
        i = int(math.floor(X[m, 0] / h[0]))
        # the cell holding the marker (periodic: wrapped; bounded: markers beyond a face to its cell)
        i = i % nc[0] if periodic[0] else min(max(i, 0), nc[0] - 1)
        k = i // B
        k = min(k, S - 1)
        slab[m] = k
        count[k + 1] += 1
    for k in range(S):
        count[k + 1] += count[k]
    fill = count[:S].copy()
    perm = np.empty(M, np.int64)
    for m in range(M):
        perm[fill[slab[m]]] = m
        fill[slab[m]] += 1
    last = S - 1 if (periodic[0] and S > 1) else S
    for colour in range(2):
        for q in prange((last - colour + 1) // 2):
            k = 2 * q + colour
            spread_list(values, X, perm, count[k], count[k + 1], h, nc, nf, periodic, ou, ov, ow)
    if last < S:
        spread_list(values, X, perm, count[last], count[S], h, nc, nf, periodic, ou, ov, ow)
"""


def threads() -> int:
    """Threads the host loops use: numba's count, at most the cores this process may run on."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - platforms without affinity masks
        cores = os.cpu_count() or 1
    return max(1, min(numba.config.NUMBA_NUM_THREADS, cores))


_MODULE_HEADER = """# generated by fluidbed_jax.ib.host: the IB transfer loops for one kernel (do not edit)
import math

import numba
import numpy as np
from numba import prange

# contraction and reassociation allowed; no no-NaN / no-infinity flags, so a NaN in the field still
# reaches the marker values and the run's guards. CACHE is set by the importer.
_JIT = dict(fastmath={"contract", "reassoc", "nsz", "arcp", "afn"}, nogil=True, cache=CACHE)


def sqrt(x):  # the kernels' square root, clamped at 0 as safemath.safe_sqrt
    return math.sqrt(max(x, 0.0))
"""

_DECORATORS = {"sqrt": "@numba.njit(inline='always', **_JIT)", "phi": "@numba.njit(inline='always', **_JIT)", "support": "@numba.njit(inline='always', **_JIT)",
               "spread_list": "@numba.njit(**_JIT)", "interp": "@numba.njit(parallel=True, **_JIT)",
               "spread": "@numba.njit(parallel=True, **_JIT)"}


def _module_source(kernel: str) -> str:
    W, phi_src = _phi_source(kernel)
    src = _MODULE_HEADER + phi_src + _loops_source(W, kernel == "roma3") + _SPREAD_DRIVER
    for name, deco in _DECORATORS.items():
        src = src.replace(f"\ndef {name}(", f"\n{deco}\ndef {name}(", 1)
    return src


def cache_dir() -> Path:
    """Where the generated loop modules and numba's compiled copies of them live:
    ``FLUIDBED_JAX_CACHE``, else ``$XDG_CACHE_HOME/fluidbed_jax`` (``~/.cache/fluidbed_jax``)."""
    if os.environ.get("FLUIDBED_JAX_CACHE"):
        return Path(os.environ["FLUIDBED_JAX_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fluidbed_jax"


CACHE_KEEP = 4  # loop modules kept per kernel in the cache directory, the most recently written


def _prune(folder: Path, kernel: str, keep: int = CACHE_KEEP) -> None:
    """Remove all but the ``keep`` most recently written loop modules of ``kernel`` from ``folder``,
    with numba's compiled copies of them. Each source or numba version writes a module of its own;
    keeping a few lets installs of different versions share the folder without recompiling. (A
    module's modification time is not refreshed on use: numba's cache index records it and would
    discard the compiled loops.)"""
    try:  # another process may prune the same folder at once: a file gone meanwhile is skipped
        mods = sorted(folder.glob(f"fluidbed_jax_ib_host_{kernel}_*.py"),
                      key=lambda f: f.stat().st_mtime, reverse=True)
    except OSError:
        return
    for old in mods[keep:]:
        for f in [old, *(folder / "__pycache__").glob(f"{old.stem}.*")]:
            try:
                f.unlink()
            except OSError:  # removed by another process, or not ours to remove
                pass


@functools.lru_cache(maxsize=None)
def _kernels(kernel: str):
    """``(interp, spread)`` compiled loops for one kernel (its width unrolled at compile time):
    interpolation over all markers and spreading slab by slab, both threaded.

    The generated source is written to :func:`cache_dir` under a name that hashes it and numba's
    version, and imported from there with numba's on-disk cache, so only the first process compiles
    (20-30 s); the :data:`CACHE_KEEP` most recently written versions per kernel are kept. Where that
    directory cannot be written the loops compile in memory in every process.
    """
    src = _module_source(kernel)
    key = hashlib.sha256((src + numba.__version__).encode()).hexdigest()[:16]
    name = f"fluidbed_jax_ib_host_{kernel}_{key}"
    try:
        folder = cache_dir()
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{name}.py"
        if not path.is_file() or path.read_text() != src:
            tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
            tmp.write_text(src)
            os.replace(tmp, path)
            _prune(folder, kernel)
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        mod.CACHE = True
        sys.modules[name] = mod  # numba's cache finds a function's globals by its module's name
        spec.loader.exec_module(mod)
        ns = vars(mod)
    except OSError:
        ns = {"CACHE": False, "__name__": name}
        exec(compile(src, f"<{name}>", "exec"), ns)
    return ns["interp"], ns["spread"]


def _axis_params(grid):
    """Per-axis constants: spacing, cells, faces, periodic."""
    h = np.array(grid.spacing, np.float64)
    nc = np.array(grid.shape, np.int64)
    nf = np.array([grid.n_faces(a) for a in range(3)], np.int64)
    periodic = np.array([grid.periodic(a) for a in range(3)], np.bool_)
    return h, nc, nf, periodic


@functools.lru_cache(maxsize=None)
def transfers(grid, kernel: str, pshapes: tuple, tangents):
    """``(interpolate, spread)`` of the three velocity components on padded fields of ``pshapes``.

    ``interpolate(pu, pv, pw, X) -> (M, 3)`` and ``spread(values (M, 3), X) -> (pu, pv, pw)``, both
    traceable, with :func:`jax.custom_jvp` rules through ``tangents``: the pair of XLA transfers
    ``interp(grid, kernel, pu, pv, pw, X)`` and ``spread(grid, kernel, pshapes, values, X)`` of
    :mod:`fluidbed_jax.ib.transfer` (module docstring), which the caller passes in.
    """
    interp_loop, spread_loop = _kernels(kernel)
    params = _axis_params(grid)
    slab = 2 * _phi_source(kernel)[0]  # cells per slab of the spread: windows of slabs k and k + 2 are apart
    xla_interp = functools.partial(tangents[0], grid, kernel)
    xla_spread = functools.partial(tangents[1], grid, kernel, pshapes)

    def host_interp(pu, pv, pw, X):
        X = np.asarray(X)
        out = np.empty((X.shape[0], 3), pu.dtype)
        numba.set_num_threads(threads())
        interp_loop(np.asarray(pu), np.asarray(pv), np.asarray(pw), X, *params, out)
        return out

    def host_spread(values, X):
        outs = [np.zeros(s, values.dtype) for s in pshapes]
        numba.set_num_threads(threads())
        spread_loop(np.asarray(values), np.asarray(X), *params, slab, *outs)
        return tuple(outs)

    @jax.custom_jvp
    def interpolate(pu, pv, pw, X):
        shape = jax.ShapeDtypeStruct((X.shape[0], 3), pu.dtype)
        return jax.pure_callback(host_interp, shape, pu, pv, pw, X, vmap_method="sequential")

    @jax.custom_jvp
    def spread(values, X):
        shapes = tuple(jax.ShapeDtypeStruct(s, values.dtype) for s in pshapes)
        return jax.pure_callback(host_spread, shapes, values, X, vmap_method="sequential")

    @interpolate.defjvp
    def _interpolate_jvp(primals, tangents):
        return interpolate(*primals), jax.jvp(xla_interp, primals, tangents)[1]

    @spread.defjvp
    def _spread_jvp(primals, tangents):
        return spread(*primals), jax.jvp(xla_spread, primals, tangents)[1]

    return interpolate, spread
