"""Direct (fast-diagonalisation) solvers for the pressure Poisson and viscous Helmholtz problems.

The discrete Laplacian with the boundary conditions of :mod:`fluidbed_jax.grid` is a Kronecker sum
``L = Lx (+) Ly (+) Lz`` of 1-D second-difference matrices. Each 1-D matrix is symmetric, so
``L_a = Q_a diag(lam_a) Q_a^T`` with orthogonal ``Q_a`` (computed once, in float64, by ``numpy.linalg.eigh``
when the solver is built). Then ``(alpha + beta L) x = r`` is solved exactly by

    x = Q (r_hat / (alpha + beta (lam_x + lam_y + lam_z))),   r_hat = Q^T r,

three small dense matmuls forward and three back (Lynch, Rice & Thomas 1964, "fast diagonalisation";
the jax-cfd ``solve_fast_diag`` idea extended to walls and outflow). The eigenbases are exactly the
DCT-II basis (Neumann), the DCT-IV basis (Neumann–Dirichlet: wall below, outflow above), and the
Fourier basis (periodic), so this *is* the spectral solver, applied by matmul; along axis 0 a
persymmetric basis (the same condition at both ends) is applied as two half-size matmuls on the
folded field (:class:`_Axis0Basis`). On all-periodic grids the same eigenvalues are applied by
``rfftn`` instead (``method="fft"``); for a long outflow axis z the DCT-IV is applied through a
half-length complex FFT (``method="dct-fft"``, :class:`_NeumannDirichletFFT`). Which is faster was
measured with ``benchmarks/fluid_step.py`` (docs/results/speed.md) and is what ``default_poisson_method`` picks;
``jax.scipy.fft``'s DCT was slower than the dense matmuls on bounded boxes (docs/results/speed.md, "What did not help").

1-D operators (``h`` the spacing; rows scaled by ``1/h^2``):

* cell-centred, wall/inflow for pressure (Neumann): first/last diagonal ``-1``;
* cell-centred, outflow for pressure / wall for tangential velocity (Dirichlet on the face,
  ghost = -interior): ``-3``;
* face-located along a bounded axis: the two boundary faces are fixed (Dirichlet on the point) and
  decoupled, the ``N-1`` interior faces form the usual ``tridiag(1, -2, 1)``;
* periodic: the circulant ``tridiag(1, -2, 1)`` with corner entries.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec as P

from ..grid import INFLOW, OUTFLOW, PERIODIC, Grid, boundary
from ..grid import dct_fft_applicable as dct_fft_applicable
from ..layout import MESH_AXIS, active

NEUMANN = "neumann"
DIRICHLET_FACE = "dirichlet_face"
DIRICHLET_POINT = "dirichlet_point"


def line_matrix(n: int, lo: str, hi: str, h: float) -> np.ndarray:
    """1-D second-difference matrix (float64) of ``n`` points with the given end conditions."""
    A = np.zeros((n, n))
    i = np.arange(n)
    A[i, i] = -2.0
    A[i[:-1], i[:-1] + 1] = 1.0
    A[i[1:], i[1:] - 1] = 1.0
    if lo == PERIODIC:
        A[0, n - 1] += 1.0
        A[n - 1, 0] += 1.0
    else:
        for end, kind in ((0, lo), (n - 1, hi)):
            if kind == NEUMANN:
                A[end, end] = -1.0
            elif kind == DIRICHLET_FACE:
                A[end, end] = -3.0
            elif kind == DIRICHLET_POINT:
                A[end, :] = 0.0
                A[:, end] = 0.0
            else:
                raise ValueError(f"unknown end condition {kind!r}")
    return A / (h * h)


def _pressure_end(kind: str) -> str:
    return boundary(kind).pressure_end


def _tangential_end(kind: str) -> str:
    return boundary(kind).tangential_end


def pressure_line_matrices(grid: Grid) -> list[np.ndarray]:
    mats = []
    for a in range(3):
        lo, hi = grid.bc[a]
        if lo == PERIODIC:
            mats.append(line_matrix(grid.shape[a], PERIODIC, PERIODIC, grid.spacing[a]))
        else:
            mats.append(line_matrix(grid.shape[a], _pressure_end(lo), _pressure_end(hi), grid.spacing[a]))
    return mats


def velocity_line_matrices(grid: Grid, c: int) -> list[np.ndarray]:
    """1-D matrices of the Laplacian acting on increments of velocity component ``c``."""
    mats = []
    for a in range(3):
        lo, hi = grid.bc[a]
        h = grid.spacing[a]
        if lo == PERIODIC:
            mats.append(line_matrix(grid.shape[a], PERIODIC, PERIODIC, h))
        elif a == c:
            mats.append(line_matrix(grid.shape[a] + 1, DIRICHLET_POINT, DIRICHLET_POINT, h))
        else:
            mats.append(line_matrix(grid.shape[a], _tangential_end(lo), _tangential_end(hi), h))
    return mats


class _Axis0Basis:
    """The eigenbasis of axis 0 (the outermost), applied as a left matmul on ``(n0, n1 n2)``.

    Where the line operator is persymmetric (the same end condition at both ends: walls, inflow
    beside wall, two outflows) with a simple spectrum and ``n0`` even, every eigenvector is
    symmetric or antisymmetric about the middle, and the transform splits in two halves: with
    ``s_j = x_j + x_{n-1-j}`` and ``d_j = x_j - x_{n-1-j}`` (``j < n/2``) the symmetric modes are
    ``Ce^T s`` and the antisymmetric ones ``Co^T d``, half the flops of the dense matmul; the inverse
    gives ``E = Ce X_e``, ``O = Co X_o`` and ``x = [E + O, reversed(E - O)]``. The modes are then
    ordered (symmetric, antisymmetric), and :attr:`lam` in that order. The axis-0 transform pair
    alone, dense / split: x1.45 (128^3) and x1.32 (96 x 36 x 272) in float64, x1.39 and x1.32 in
    float32; the whole Poisson solve x1.06 and x1.08 (docs/results/speed.md). The same split of the middle axis
    (whose transform needs transposes anyway) gave nothing in the whole step: not taken.
    """

    def __init__(self, A: np.ndarray, dtype):
        lam, Q = np.linalg.eigh(A)
        n = A.shape[0]
        parity = np.zeros(n)
        if n % 2 == 0 and np.allclose(A[::-1, ::-1], A, rtol=0, atol=1e-12 * np.abs(A).max()):
            for k in range(n):
                for sign in (1.0, -1.0):
                    if np.allclose(Q[::-1, k], sign * Q[:, k], rtol=0, atol=1e-9):
                        parity[k] = sign
        self.split = bool(np.all(parity != 0) and np.sum(parity > 0) == n // 2)
        if self.split:
            h = n // 2
            even, odd = np.flatnonzero(parity > 0), np.flatnonzero(parity < 0)
            self.C = np.asarray(np.stack([Q[:h, even], Q[:h, odd]]), dtype)  # (2, n/2, n/2)
            self.CT = np.ascontiguousarray(np.swapaxes(self.C, 1, 2))
            self.lam = np.concatenate([lam[even], lam[odd]])
        else:
            self.Q = np.asarray(Q, dtype)
            self.lam = lam

    def forward(self, x):
        """``(n0, m) -> (n0, m)`` coefficients (modes in :attr:`lam`'s order)."""
        if not self.split:
            return self.Q.T @ x
        h = x.shape[0] // 2
        a, b = x[:h], x[::-1][:h]
        return jnp.matmul(self.CT, jnp.stack([a + b, a - b])).reshape(x.shape)

    def inverse(self, X):
        if not self.split:
            return self.Q @ X
        h = X.shape[0] // 2
        Z = jnp.matmul(self.C, X.reshape(2, h, -1))
        return jnp.concatenate([Z[0] + Z[1], (Z[0] - Z[1])[::-1]], axis=0)


def _transform01(b0: _Axis0Basis, Q1, x, inverse: bool):
    """Axes 0 and 1 of ``x (n0, n1, n2)``: axis 0 by :class:`_Axis0Basis` on ``(n0, n1 n2)``, axis 1
    by ``Q1`` (its transpose for the forward transform) as a batched matmul over axis 0 (XLA turns
    the broadcast batched matmul into a plain one plus a transpose back; a true batched matmul with
    ``Q1`` repeated ``n0`` times saves ~0.6 ms per transform on 96 x 36 x 272 but embeds an
    ``n0 n1^2`` constant -- 16 MB at 128^3 -- and adds ~0.5 s of compile there: not taken)."""
    n0, n1, n2 = x.shape
    f = b0.inverse if inverse else b0.forward
    x = f(x.reshape(n0, n1 * n2)).reshape(n0, n1, n2)
    return jnp.matmul((Q1 if inverse else Q1.T)[None], x)


@dataclasses.dataclass(frozen=True, eq=False)
class FastDiagSolver:
    """Solves ``(alpha + beta L) x = r`` exactly for the Kronecker-sum operator ``L``.

    Built outside jit from float64 eigendecompositions; ``alpha``/``beta`` may be traced arrays, so the
    viscous Helmholtz problem keeps viscosity and time step differentiable. Axis 2 is applied as
    ``(n0 n1, n2) @ (n2, n2)``: three plain matmuls without transposes of ``x`` are about 2x faster on
    XLA:CPU than tensordot + moveaxis. Coefficients are in the *spectral order* of
    :meth:`eigenvalue_sum` (axis 0's modes as :class:`_Axis0Basis` orders them).
    """

    b0: _Axis0Basis
    Q1: np.ndarray  # (n1, n1) orthogonal, working dtype
    Q2: np.ndarray  # (n2, n2)
    lam: tuple  # three eigenvalue vectors, float64 numpy, in spectral order

    @classmethod
    def from_matrices(cls, mats, dtype):
        b0 = _Axis0Basis(mats[0], dtype)
        lam1, Q1 = np.linalg.eigh(mats[1])
        lam2, Q2 = np.linalg.eigh(mats[2])
        return cls(b0, np.asarray(Q1, dtype), np.asarray(Q2, dtype), (b0.lam, lam1, lam2))

    def eigenvalue_sum(self):
        lx, ly, lz = self.lam
        return lx[:, None, None] + ly[None, :, None] + lz[None, None, :]

    def forward(self, r):
        n0, n1, n2 = r.shape
        x = _transform01(self.b0, self.Q1, r, inverse=False)
        return (x.reshape(n0 * n1, n2) @ self.Q2).reshape(n0, n1, n2)

    def inverse(self, r):
        n0, n1, n2 = r.shape
        x = (r.reshape(n0 * n1, n2) @ self.Q2.T).reshape(n0, n1, n2)
        return _transform01(self.b0, self.Q1, x, inverse=True)

    def solve(self, r, alpha, beta):
        lam = jnp.asarray(self.eigenvalue_sum(), dtype=r.dtype)
        return self.inverse(self.forward(r) / (alpha + beta * lam))

    def poisson(self, r, inv_lam):
        return self.inverse(self.forward(r) * inv_lam)


def _pseudo_inverse(lam: np.ndarray) -> np.ndarray:
    """1/lam with the null (constant) mode set to zero, fixing the pressure's free constant."""
    scale = np.max(np.abs(lam))
    small = np.abs(lam) < 1e-10 * scale
    return np.where(small, 0.0, 1.0 / np.where(small, 1.0, lam))


class _NeumannDirichletFFT:
    """The Neumann–Dirichlet eigenbasis of the last axis applied by FFT: a DCT-IV of even length ``N``
    through one complex FFT of length ``N/2`` (pre- and post-twiddles; e.g. Britanak, Yip & Rao 2007,
    "Discrete cosine and sine transforms", ch. 2).

    The pressure line operator with a Neumann end at 0 (wall, inflow) and ``p = 0`` on the face at
    ``N`` (outflow) has the eigenvectors ``cos(pi (k + 1/2)(j + 1/2) / N)`` and eigenvalues
    ``(2 cos(pi (k + 1/2) / N) - 2) / h^2``. With ``u_m = x_{2m} + i x_{N-1-2m}`` (m < N/2),

        Y_p = e^{-i pi (4p + 1) / (4N)} FFT_{N/2}(u_m e^{-i pi m / N})_p,
        X_{2p} = Re Y_p,   X_{N-1-2p} = -Im Y_p

    is the DCT-IV ``X_k = sum_j x_j cos(pi (j + 1/2)(k + 1/2) / N)``, which is its own inverse up to
    ``2 / N``. The coefficients stay complex between the two transforms: the division by the
    eigenvalues, the scale ``2 / N`` and the next pre-twiddle are one elementwise pass on ``Y``
    (``u'_m = X'_{2m} + i X'_{N-1-2m} = inv_even Re Y - i inv_odd Im Y``). An outflow at the low
    end is the same problem with the axis reversed.
    """

    def __init__(self, n: int, h: float, flip: bool, dtype):
        if n % 2:
            raise ValueError(f"the DCT-IV by FFT needs an even number of cells along the outflow axis, got {n}")
        self.n, self.flip = n, flip
        cdtype = jnp.complex64 if np.dtype(dtype) == np.float32 else jnp.complex128
        m = np.arange(n // 2)
        self.pre = np.asarray(np.exp(-1j * np.pi * m / n), cdtype)[None, None, :]
        self.post = np.asarray(np.exp(-1j * np.pi * (4 * m + 1) / (4 * n)), cdtype)[None, None, :]
        self.lam = (2.0 * np.cos(np.pi * (np.arange(n) + 0.5) / n) - 2.0) / (h * h)

    def split(self, a: np.ndarray):
        """A mode factor ``(..., N)`` as the (even, odd) halves that multiply ``Re Y`` and ``Im Y``."""
        return a[..., 0::2], a[..., ::-1][..., 0::2]

    def forward(self, x):
        if self.flip:
            x = x[..., ::-1]
        u = (x[..., 0::2] + 1j * x[..., ::-1][..., 0::2]) * self.pre
        return jnp.fft.fft(u, axis=-1) * self.post

    def divide_and_inverse(self, Y, inv_even, inv_odd, dtype):
        """Scale the coefficients (``inv_*`` include ``2 / N``) and transform back to a real field."""
        u = (inv_even * Y.real - 1j * (inv_odd * Y.imag)) * self.pre
        Y = jnp.fft.fft(u, axis=-1) * self.post
        # x_{2p} = Re Y_p and x_{N-1-2p} = -Im Y_p: the odd points, in order, are -Im Y reversed.
        x = jnp.stack([Y.real, -Y.imag[..., ::-1]], axis=-1).reshape(Y.shape[:-1] + (self.n,)).astype(dtype)
        return x[..., ::-1] if self.flip else x


# Smallest outflow-axis length at which "auto" takes the DCT-IV by FFT (docs/results/speed.md: the
# solve alone, dense / dct-fft, is x1.04 at 128 and x1.14 at 192 cells in float64, x0.92 and x1.02
# in float32; x1.37 / x1.09 at 272 and x1.58 / x1.56 at 420).
DCT_FFT_MIN_CELLS = 192


@dataclasses.dataclass(frozen=True, eq=False)
class PressureSolver:
    """Direct solver of ``L phi = r`` for cell-centred pressure.

    ``method``: ``"dense"`` (eigenbasis matmuls on every axis, any boundaries); ``"fft"`` (``rfftn``,
    all-periodic grids); ``"dct-fft"`` (eigenbasis matmuls along x and y, the Neumann–Dirichlet
    basis of the outflow axis z by FFT, :class:`_NeumannDirichletFFT`).
    """

    grid: Grid
    method: str
    dtype: object

    def __post_init__(self):
        mats = pressure_line_matrices(self.grid)
        if self.method == "dense":
            diag = FastDiagSolver.from_matrices(mats, self.dtype)
            object.__setattr__(self, "_diag", diag)
            object.__setattr__(self, "_inv", np.asarray(_pseudo_inverse(diag.eigenvalue_sum()), self.dtype))
        elif self.method == "dct-fft":
            why = dct_fft_applicable(self.grid)
            if why:
                raise ValueError(f"poisson method 'dct-fft': {why}")
            lo, _ = self.grid.bc[2]
            z = _NeumannDirichletFFT(self.grid.shape[2], self.grid.spacing[2], lo == OUTFLOW, self.dtype)
            b0 = _Axis0Basis(mats[0], self.dtype)
            lam1, Q1 = np.linalg.eigh(mats[1])
            lsum = b0.lam[:, None, None] + lam1[None, :, None] + z.lam[None, None, :]
            inv = _pseudo_inverse(lsum) * (2.0 / self.grid.shape[2])  # 2/N: the DCT-IV applied twice
            object.__setattr__(self, "_z", z)
            object.__setattr__(self, "_b01", (b0, np.asarray(Q1, self.dtype)))
            object.__setattr__(self, "_inv", tuple(np.asarray(a, self.dtype) for a in z.split(inv)))
        elif self.method == "fft":
            if not all(self.grid.periodic(a) for a in range(3)):
                raise ValueError("poisson method 'fft' needs a grid periodic on all axes")
            h = self.grid.spacing
            n = self.grid.shape
            ks = [np.fft.fftfreq(n[0]), np.fft.fftfreq(n[1]), np.fft.rfftfreq(n[2])]
            lam = [(2.0 * np.cos(2.0 * np.pi * k) - 2.0) / (hh * hh) for k, hh in zip(ks, h)]
            lsum = lam[0][:, None, None] + lam[1][None, :, None] + lam[2][None, None, :]
            object.__setattr__(self, "_inv", np.asarray(_pseudo_inverse(lsum), self.dtype))
        else:
            raise ValueError(f"unknown poisson method {self.method!r}")

    def __call__(self, r):
        lay = active()
        if lay is not None and self.sharded_applicable(lay.axis, lay.devices):
            return self.sharded(r, lay.mesh, lay.axis)
        if self.method == "dense":
            return self._diag.poisson(r, self._inv)
        if self.method == "dct-fft":
            b0, Q1 = self._b01
            Y = self._z.forward(_transform01(b0, Q1, r, inverse=False))
            return _transform01(b0, Q1, self._z.divide_and_inverse(Y, *self._inv, r.dtype), inverse=True)
        rh = jnp.fft.rfftn(r)
        return jnp.fft.irfftn(rh * self._inv, s=r.shape).astype(r.dtype)

    def sharded_applicable(self, axis: int, devices: int) -> bool:
        """Whether :meth:`sharded` applies: a dense or DCT-FFT solve split along x or y, with both
        horizontal cell counts divisible by the device count (otherwise XLA partitions the solve)."""
        n = self.grid.shape
        return self.method in ("dense", "dct-fft") and axis in (0, 1) and n[0] % devices == 0 and n[1] % devices == 0

    def sharded(self, r, mesh, axis: int):
        """The solve on a field split into slabs along ``axis`` (0 or 1) over ``mesh``: a pencil
        transpose. Each device transforms its slab along the other horizontal axis, an all-to-all
        re-splits the field along that axis, the split axis's transform, the z transform, the division
        by the eigenvalues and the inverse transforms of both run locally, and a second all-to-all
        restores the slabs before the last inverse transform. Exact in exact arithmetic (the
        separable transforms commute); it moves ``2 (P - 1) / P^2`` of the field per device per solve.
        """
        other = 1 - axis
        if self.method == "dense":
            b0, Q1, invs = self._diag.b0, self._diag.Q1, (self._inv,)
        else:
            (b0, Q1), invs = self._b01, self._inv

        def along(x, a, inverse):
            if a == 0:
                f = b0.inverse if inverse else b0.forward
                return f(x.reshape(x.shape[0], -1)).reshape(x.shape)
            return jnp.matmul((Q1 if inverse else Q1.T)[None], x)

        def z_solve(x, invs):  # z whole on every device: forward, divide, inverse
            if self.method == "dense":
                n2, Q2 = x.shape[2], self._diag.Q2
                y = (x.reshape(-1, n2) @ Q2).reshape(x.shape) * invs[0]
                return (y.reshape(-1, n2) @ Q2.T).reshape(x.shape)
            return self._z.divide_and_inverse(self._z.forward(x), *invs, x.dtype)

        def local(r, *invs):
            x = along(r, other, False)
            x = jax.lax.all_to_all(x, MESH_AXIS, split_axis=other, concat_axis=axis, tiled=True)
            x = along(z_solve(along(x, axis, False), invs), axis, True)
            x = jax.lax.all_to_all(x, MESH_AXIS, split_axis=axis, concat_axis=other, tiled=True)
            return along(x, other, True)

        slab = P(*([None] * axis), MESH_AXIS)
        pencil = P(*([None] * other), MESH_AXIS)
        return jax.shard_map(local, mesh=mesh, in_specs=(slab,) + (pencil,) * len(invs), out_specs=slab)(r, *invs)


def default_poisson_method(grid: Grid) -> str:
    """The faster method by benchmark: ``"fft"`` when every axis is periodic; ``"dct-fft"`` for an
    outflow axis z of at least :data:`DCT_FFT_MIN_CELLS` (even) cells; dense eigenbases otherwise."""
    if all(grid.periodic(a) for a in range(3)):
        return "fft"
    if dct_fft_applicable(grid) is None and grid.shape[2] >= DCT_FFT_MIN_CELLS:
        return "dct-fft"
    return "dense"


def check_bcs_solvable(grid: Grid) -> None:
    """A closed box with inflow but no outflow has no divergence-free solution."""
    if grid.has(INFLOW) and not grid.has(OUTFLOW):
        raise ValueError("an inflow face needs an outflow face somewhere (mass must leave the box)")
